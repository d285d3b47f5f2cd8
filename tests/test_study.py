"""cellplace study: the format, validation of every variant, local pool / Dask / in-process give the
same table, and a study stopped midway resumes with only the rest."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from cellplace import study as st
from cellplace.cli import cli
from cellplace.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "jobs" / "studies" / "plate-robots.yaml"


def write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def small_study(tmp_path, axes, extra=""):
    """A study of the paper's job (30 poses, fast) with ``axes`` (YAML text)."""
    shutil.copy(ROOT / "jobs" / "paper-5x6.yaml", tmp_path / "paper-5x6.yaml")
    return write(tmp_path / "s.yaml", f"name: small\nbase: paper-5x6.yaml\naxes:\n{axes}{extra}")


def tables(out):
    return (Path(out) / "study.csv").read_bytes(), (Path(out) / "study.jsonl").read_bytes()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The example study run in this process (jobs=1): its records and tables."""
    out = tmp_path_factory.mktemp("ref")
    study = st.load_study(EXAMPLE)
    records, n_run = st.run_study(study, out, jobs=1)
    st.write_tables(out, study, records)
    assert n_run == len(study.variants) == 6
    return study, records, tables(out)


# -- format and validation ----------------------------------------------------------------


def test_example_expands_to_the_product_in_axis_order():
    study = st.load_study(EXAMPLE)
    assert study.n_product == 6
    assert [v.id for v in study.variants] == [f"v{i:04d}" for i in range(6)]
    robots = [v.values["robot"] for v in study.variants]
    heights = [v.values["base2world.xyz.2"] for v in study.variants]
    assert robots == ["kuka-kr6-r700-sixx"] * 2 + ["abb-irb120-3-0.58"] * 2 + ["yaskawa-gp8"] * 2
    assert heights == [0, 300] * 3  # the last axis varies fastest
    assert study.variants[3].data["base2world"]["xyz"] == [0, 0, 300]
    assert study.variants[3].data["robot"] == "abb-irb120-3-0.58"
    assert study.region == ("robot", "base2world.xyz.2") and study.bars == "robot"


def test_set_key_creates_missing_frames_and_refuses_what_is_in_the_way():
    data = {"robot": "x", "box": {"counts": [2, 3]}}
    st.set_key(data, ["base2world", "xyz", 2], 250)
    assert data["base2world"] == {"xyz": [0, 0, 250]}
    st.set_key(data, ["box", "counts", 0], 7)
    assert data["box"]["counts"] == [7, 3]
    with pytest.raises(ValueError, match="no element 5"):
        st.set_key(data, ["box", "counts", 5], 1)
    with pytest.raises(ValueError, match="not a mapping"):
        st.set_key(data, ["robot", "name"], 1)


@pytest.mark.parametrize(
    "axes, key, what",
    [
        ("  robot: [weiss-6r, no-such-robot]\n", "axes.robot[1]", "no-such-robot"),
        ("  box.counts: [[5, 6], [5, 0]]\n", "axes.box.counts[1]", ">= 1"),
        ("  configuration: [0, 9]\n", "axes.configuration[1]", "outside 0..7"),
        ("  optimize.tolerance.xyz: [[1, 1, 1], [1, 1, 500]]\n", "axes.optimize.tolerance.xyz[1]", "< 100"),
        ("  boxx.counts: [[5, 6]]\n", "axes.boxx.counts[0]", "unknown key 'boxx'"),
        ("  robot: []\n", "axes.robot", "at least 1"),
        ("  frame.xyz.7: [1]\n", "axes.frame.xyz.7", "no element 7"),
    ],
)
def test_a_bad_axis_value_names_the_study_file_and_the_axis(tmp_path, axes, key, what):
    path = small_study(tmp_path, axes)
    with pytest.raises(InputError) as info:
        st.load_study(path)
    err = info.value
    assert err.file == str(path)
    assert err.key == key
    assert what in err.message


def test_cli_bad_input_is_one_line_exit_2(tmp_path):
    path = small_study(tmp_path, "  robot: [weiss-6r, no-such-robot]\n")
    res = CliRunner().invoke(cli, ["study", str(path), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"Error: {path}") and "axes.robot[1]" in lines[0]
    assert "Traceback" not in res.output
    assert not (tmp_path / "o").exists()  # nothing ran


def test_missing_base_and_bad_sample(tmp_path):
    path = write(tmp_path / "s.yaml", "base: nowhere.yaml\naxes: {robot: [weiss-6r]}\n")
    with pytest.raises(InputError, match="job file not found") as info:
        st.load_study(path)
    assert info.value.key == "base"
    path = small_study(tmp_path, "  robot: [weiss-6r]\n", "seed: 3\n")
    with pytest.raises(InputError, match="sample") as info:
        st.load_study(path)
    assert info.value.key == "seed"


def test_inline_base_job(tmp_path):
    text = (ROOT / "jobs" / "paper-5x6.yaml").read_text(encoding="utf-8")
    import yaml

    job = yaml.safe_load(text)
    path = write(tmp_path / "inline.yaml", yaml.safe_dump({"base": job, "axes": {"box.spacing": [[50, 50], [60, 60]]}}))
    study = st.load_study(path)
    assert [v.data["box"]["spacing"] for v in study.variants] == [[50, 50], [60, 60]]
    assert study.base_file == path


def test_seeded_sample_is_a_stable_subset_with_product_ids(tmp_path):
    axes = "  configuration: [0, 1, 2, 3]\n  box.spacing.0: [40, 45, 50, 55, 60]\n"
    full = st.load_study(small_study(tmp_path, axes))
    a = st.load_study(small_study(tmp_path, axes, "sample: 6\nseed: 11\n"))
    b = st.load_study(small_study(tmp_path, axes, "sample: 6\nseed: 11\n"))
    c = st.load_study(small_study(tmp_path, axes, "sample: 6\nseed: 12\n"))
    ids = [v.id for v in a.variants]
    assert len(ids) == 6 and ids == sorted(ids) and ids == [v.id for v in b.variants]
    assert ids != [v.id for v in c.variants]
    by_id = {v.id: v for v in full.variants}
    for v in a.variants:  # a sampled variant is the product's variant of the same id
        assert v.values == by_id[v.id].values and v.digest == by_id[v.id].digest


# -- running ---------------------------------------------------------------------------


def test_records_hold_what_a_designer_needs(reference):
    study, records, (csv_bytes, jsonl_bytes) = reference
    assert [r["variant"] for r in records] == [v.id for v in study.variants]
    for r in records:
        assert r["verdict"] in ("feasible", "proved_infeasible", "not_found")
        assert r["feasible"] == (r["verdict"] == "feasible")
        assert set(r["frame"]) == {"xyz", "abc"}
        if r["feasible"]:
            assert r["poses_feasible"] == r["poses"] == 192
            assert r["worst_margin_deg"] >= 5 - 1e-6  # the job's min_margin
    lines = jsonl_bytes.decode().splitlines()
    assert len(lines) == 6
    assert all("timing" not in json.loads(line) for line in lines)
    header = csv_bytes.decode().splitlines()[0].split(",")
    assert header[:3] == ["variant", "robot", "base2world.xyz.2"]
    for col in ("feasible", "verdict", "distance_mm", "worst_margin_deg", "held_mm", "x_mm", "c_deg"):
        assert col in header


def test_a_variant_record_is_the_optimize_command_result(reference):
    """The study's record of one variant equals 'cellplace optimize' of that job, written out."""
    import yaml

    from cellplace.check import check, verify
    from cellplace.job import job_from_data
    from cellplace.optimize import optimize_job

    study, records, _ = reference
    v = study.variants[2]
    job = job_from_data(yaml.safe_load(json.dumps(st._plain(v.data))), file=study.base_file)
    r = optimize_job(job)
    assert verify(job, check(job, r.frame, r.configuration)) == records[2]["feasible"]
    assert records[2]["distance_mm"] == pytest.approx(r.distance * 1000, abs=1e-6)


def test_process_pool_gives_the_same_bytes(reference, tmp_path):
    study, _, expected = reference
    records, n_run = st.run_study(study, tmp_path, jobs=2)
    st.write_tables(tmp_path, study, records)
    assert n_run == 6
    assert tables(tmp_path) == expected


def test_dask_cluster_gives_the_same_bytes(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    study, _, expected = reference
    with (
        distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
    ):
        seen = []
        records, n_run = st.run_study(study, tmp_path, scheduler=client, on_result=seen.append)
    st.write_tables(tmp_path, study, records)
    assert n_run == 6 and len(seen) == 6
    assert tables(tmp_path) == expected


class Stop(Exception):
    pass


def test_a_stopped_study_resumes_with_only_the_rest(reference, tmp_path):
    study, _, expected = reference
    k = 2

    def stop_after_k(rec, seen=[]):  # noqa: B006
        seen.append(rec["variant"])
        if len(seen) == k:
            raise Stop

    with pytest.raises(Stop):
        st.run_study(study, tmp_path, jobs=1, on_result=stop_after_k)
    kept = sorted(p.name for p in (tmp_path / "variants").iterdir())
    assert kept == ["v0000.json", "v0001.json"]
    # a half-written temporary file of a killed writer is ignored, a torn record is run again
    write(tmp_path / "variants" / ".v0002.json.abc.tmp", '{"variant": "v0002", "dig')
    write(tmp_path / "variants" / "v0003.json", '{"variant": "v0003", "digest": "')
    ran = []
    records, n_run = st.run_study(study, tmp_path, jobs=1, on_result=lambda r: ran.append(r["variant"]))
    assert n_run == 4 and ran == ["v0002", "v0003", "v0004", "v0005"]
    st.write_tables(tmp_path, study, records)
    assert tables(tmp_path) == expected
    # a third run computes nothing
    assert st.run_study(study, tmp_path, jobs=1)[1] == 0


def test_a_changed_variant_is_run_again(reference, tmp_path):
    """A kept variant counts only if its job data is unchanged (digest): edit the base, rerun all."""
    study, records, _ = reference
    for r in records[:3]:
        st._save(tmp_path, r)
    assert st.run_study(study, tmp_path, jobs=1)[1] == 3
    forged = dict(records[0], digest="0" * 16)
    st._save(tmp_path, forged)
    assert len(st.load_done(study, tmp_path)) == 5


def test_cli_example_study_and_resume(reference, tmp_path):
    study, records, expected = reference
    for r in records[:4]:  # as if a run was stopped after four variants
        st._save(tmp_path, r)
    res = CliRunner().invoke(cli, ["study", str(EXAMPLE), "--out", str(tmp_path), "--jobs", "1", "--json"])
    assert res.exit_code == (0 if all(r["feasible"] for r in records) else 1), res.output
    doc = json.loads(res.output)
    assert doc["ran"] == 2 and doc["kept"] == 4 and doc["variants"] == 6
    assert tables(tmp_path) == expected
    for name in ("region.png", "best.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_exit_1_when_some_variant_is_infeasible(tmp_path):
    # x bounded far outside the paper robot's reach: that variant cannot be feasible
    axes = "  optimize.bounds.x: [[200, 800], [3000, 3100]]\n"
    path = small_study(tmp_path, axes)
    res = CliRunner().invoke(cli, ["study", str(path), "--out", str(tmp_path / "o"), "--jobs", "1", "--no-plots"])
    assert res.exit_code == 1, res.output
    rows = [json.loads(line) for line in (tmp_path / "o" / "study.jsonl").read_text().splitlines()]
    assert [r["feasible"] for r in rows] == [True, False]
    assert rows[1]["verdict"] in ("proved_infeasible", "not_found")


def test_the_documented_study_file_loads(tmp_path):
    """The study file of docs/studies.md, with its base made absolute, loads and samples 4 of 6."""
    import re

    text = (ROOT / "docs" / "studies.md").read_text(encoding="utf-8")
    block = re.search(r"```yaml\n(.*?)```", text, re.S).group(1)
    block = block.replace("../plate-96-kr6.yaml", str(ROOT / "jobs" / "plate-96-kr6.yaml"))
    study = st.load_study(write(tmp_path / "doc.yaml", block))
    assert study.n_product == 6 and len(study.variants) == 4
    assert study.region == ("robot", "base2world.xyz.2") and study.bars == "robot"


def test_pool_worker_init_gives_one_blas_thread_and_the_core():
    # a pool worker is one process on one core: worker_init sets one BLAS thread before numpy
    # loads (two workers would otherwise run a BLAS thread per core each) and preloads the core
    import os
    import subprocess
    import sys

    probe = (
        "import sys\n"
        "from cellplace.study import WORKER_MODULES, worker_init\n"
        "assert 'numpy' not in sys.modules\n"
        "worker_init()\n"
        "from threadpoolctl import threadpool_info\n"
        "blas = [i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas']\n"
        "print(blas, all(m in sys.modules for m in WORKER_MODULES))\n"
    )
    env = {
        k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    }
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    blas, preloaded = out.stdout.rsplit("]", 1)
    assert blas.strip("[ ") and set(blas.strip("[ ").split(", ")) == {"1"}
    assert preloaded.strip() == "True"
