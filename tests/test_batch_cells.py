"""Batch mode (several jobs or a folder) with cell jobs and with the single-job options: a batch
of one job gives what the job alone gives (JSON, result.yaml, poses.csv, report.md byte for byte)."""

import filecmp
import json
import re
import shutil
import xml.etree.ElementTree as ET

import pytest
from conftest import JOBS

from cellplace import batch
from cellplace.cli import cli

CELL3, CELL2 = "cell-3-stations.yaml", "cell-2-stations-fixed-base.yaml"

#: a cell that cannot be made feasible: the base is fixed and the far station moves in x within
#: 2900..3100 mm only (the KR 6 R700 reaches about 0.7 m)
FAR_CELL = """\
name: far
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base2world: {xyz: [0, 0, 0]}
stations:
  - name: near
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [400, 0, 0]}
  - name: far
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [3000, 0, 0]}
    optimize:
      variables: [x]
      bounds: {x: [2900, 3100]}
"""


def per_pose(text):
    """A job's text with ``optimize: continuity: false`` (per-pose feasibility only)."""
    assert "continuity" not in text
    text, n = re.subn(r"\noptimize:[^\n]*\n", "\\g<0>  continuity: false\n", text, count=1)
    assert n == 1
    return text


@pytest.fixture
def mixed(tmp_path):
    """mixed/: two cells, a classic feasible job, and the impossible cell in a subfolder. The
    classic job is hex-19 per pose (continuity: false): its C0 is not one motion (joint 3 wraps)."""
    root = tmp_path / "mixed"
    (root / "sub").mkdir(parents=True)
    for name in (CELL3, CELL2):
        shutil.copy(JOBS / name, root / name)
    (root / "hex-19.yaml").write_text(per_pose((JOBS / "hex-19.yaml").read_text(encoding="utf-8")), encoding="utf-8")
    (root / "sub" / "far.yaml").write_text(FAR_CELL, encoding="utf-8")
    return root


def _rows(stdout):
    lines = stdout.splitlines()
    return {ln.split()[0]: ln.split()[1:] for ln in lines[2:-1]}, lines


def test_check_batch_has_one_row_per_cell(runner, mixed):
    res = runner.invoke(cli, ["check", str(mixed), "-j", "1", "-q"])
    assert res.exit_code == 1, res.output
    rows, lines = _rows(res.stdout)
    assert rows[str(mixed / CELL3)][:2] == ["NO", "29/55"]  # as `check cell-3-stations.yaml` alone
    assert rows[str(mixed / CELL2)][:2] == ["NO", "18/46"]
    assert rows[str(mixed / "hex-19.yaml")][:2] == ["yes", "0/38"]
    assert rows[str(mixed / "sub" / "far.yaml")][:2] == ["NO", "4/8"]
    assert lines[-1] == "4 jobs (check): 1 feasible, 3 infeasible; exit code 1"
    assert res.stderr == ""  # no "bad input" for a cell


def test_check_batch_cell_json_is_the_cell_document(runner, mixed):
    res = runner.invoke(cli, ["check", str(mixed / CELL3), str(mixed / "hex-19.yaml"), "--json", "-j", "1"])
    alone = runner.invoke(cli, ["check", str(mixed / CELL3), "--json"])
    assert res.exit_code == alone.exit_code == 1
    cell, classic = json.loads(res.stdout)["jobs"]
    assert cell["cell"] is True and classic["cell"] is False
    assert cell["check"] == json.loads(alone.stdout)
    assert cell["poses"] == 55 and cell["poses_failing"] == 29 and cell["status"] == "infeasible"
    worst = min(s["worst_margin_deg"] for s in cell["check"]["stations"] if s["worst_margin_deg"] is not None)
    assert cell["worst_margin_deg"] == pytest.approx(worst, abs=1e-12)


def test_junit_names_the_failing_poses_per_station(runner, mixed, tmp_path):
    report = tmp_path / "check.xml"
    runner.invoke(cli, ["check", str(mixed), "-j", "1", "-q", "--junit", str(report)])
    cases = {c.get("name"): c for c in ET.parse(report).getroot().iter("testcase")}
    assert cases["hex-19.yaml"].find("failure") is None
    failure = cases["far.yaml"].find("failure")
    message = failure.get("message")
    assert message.startswith("4/8 poses infeasible; station far: 4/4 poses failing ((0,0): out of reach by ")
    assert "station near" not in message  # the feasible station is not named
    assert "far (1,1): out of reach by" in failure.text
    three = cases[CELL3].find("failure").get("message")
    assert "station input: 23/40 poses failing (" in three and "station output: 6/12 poses failing (" in three
    assert "station fixture" not in three


def test_annotation_points_at_the_first_failing_stations_frame(runner, mixed):
    res = runner.invoke(cli, ["check", str(mixed / "sub"), "-j", "1", "-q", "--annotations"])
    (note,) = [ln for ln in res.stdout.splitlines() if ln.startswith("::error")]
    lines = FAR_CELL.splitlines()
    far_frame = 1 + next(i for i, ln in enumerate(lines) if "frame: {xyz: [3000" in ln)
    assert note.startswith(
        f"::error file={mixed / 'sub' / 'far.yaml'},line={far_frame},title=cellplace%3A infeasible::"
    )


def test_one_cell_with_junit_writes_its_case(runner, tmp_path):
    """A cell alone honours --junit / --annotations as a classic job does."""
    report = tmp_path / "one.xml"
    res = runner.invoke(cli, ["check", str(JOBS / CELL3), "--junit", str(report), "--annotations"])
    assert res.exit_code == 1
    assert res.stdout.startswith(f"::error file={JOBS / CELL3},line=")
    (case,) = ET.parse(report).getroot().iter("testcase")
    assert case.find("failure").get("message").startswith("29/55 poses infeasible; station input: 23/40")


def _same_files(a, b, names=("result.yaml", "poses.csv", "report.md")):
    for name in names:
        assert filecmp.cmp(a / name, b / name, shallow=False), name


@pytest.mark.parametrize(
    "name, options",
    [
        (CELL3, []),
        ("hex-19.yaml", ["--starts", "2", "--candidates", "64", "--seed", "3", "--objective", "margin"]),
        ("paper-5x6.yaml", ["--starts", "1", "--seed", "7", "--config", "auto", "--stamp"]),
    ],
)
def test_batch_of_one_job_equals_the_job_alone(runner, tmp_path, name, options):
    """The batch path runs each job as `optimize JOB` alone does, with the same options."""
    folder = tmp_path / "jobs"
    folder.mkdir()
    shutil.copy(JOBS / name, folder / name)
    common = ["--no-timing", "--no-plots", "--json", "-q", *options]
    alone = runner.invoke(cli, ["optimize", str(folder / name), "--out", str(tmp_path / "alone"), *common])
    many = runner.invoke(cli, ["optimize", str(folder), "--out", str(tmp_path / "many"), "-j", "1", *common])
    assert alone.exit_code == many.exit_code == 0, many.output
    (item,) = json.loads(many.stdout)["jobs"]
    doc, one = item["optimize"], json.loads(alone.stdout)
    stem = name.removesuffix(".yaml")
    assert doc.pop("files") == [
        f.replace(str(tmp_path / "alone"), str(tmp_path / "many" / stem)) for f in one.pop("files")
    ]
    assert doc == one
    assert "timing" not in item and "timing" not in doc and "seconds" not in doc
    if "--stamp" in options:  # a date: the same minute in both, in the header only
        a, m = (tmp_path / "alone" / "result.yaml").read_text(), (tmp_path / "many" / stem / "result.yaml").read_text()
        assert "# generated: " in a and "# generated: " in m
        return
    _same_files(tmp_path / "alone", tmp_path / "many" / stem)


def test_no_timing_drops_the_time_column(runner, mixed):
    args = ["optimize", str(mixed / CELL2), str(mixed / "hex-19.yaml"), "-j", "1", "-q"]
    timed, untimed = runner.invoke(cli, args), runner.invoke(cli, [*args, "--no-timing"])
    assert timed.exit_code == untimed.exit_code == 0
    assert timed.stdout.splitlines()[0].split()[-2:] == ["time", "s"]
    head = untimed.stdout.splitlines()[0].split()
    assert "time" not in head and head[-2:] == ["tolerance", "held"]  # hex-19 reports its tolerance
    rows, _ = _rows(untimed.stdout)
    assert rows[str(mixed / CELL2)][-1] == "-"  # a cell reports no tolerance
    assert rows[str(mixed / "hex-19.yaml")][-5:][0].startswith("\u00b1")  # "+-12.073 mm / +-1.2073 deg"
    again = runner.invoke(cli, [*args, "--no-timing"])
    assert again.stdout == untimed.stdout  # two runs print the same bytes


def test_infeasible_cell_in_a_batch_writes_its_files_and_says_proved(runner, mixed, tmp_path):
    out = tmp_path / "out"
    res = runner.invoke(cli, ["optimize", str(mixed), "--out", str(out), "-j", "1", "-q", "--no-plots", "--json"])
    assert res.exit_code == 1, res.output
    items = {j["file"]: j for j in json.loads(res.stdout)["jobs"]}
    far = items[str(mixed / "sub" / "far.yaml")]
    assert far["status"] == "infeasible" and far["cell"] and far["poses_failing"] == 4
    # the base is fixed and the far station's bounds keep it out of reach: proved (cellsearch.prove_cell)
    assert far["optimize"]["verdict"] == "proved_infeasible"
    assert far["optimize"]["summary"].startswith("no feasible frame exists: station far (the robot base is fixed")
    assert sorted(p.name for p in (out / "sub" / "far").iterdir()) == ["poses.csv", "report.md", "result.yaml"]
    for name in (CELL3, CELL2):
        assert items[str(mixed / name)]["status"] == "feasible"
        folder = out / name.removesuffix(".yaml")
        assert runner.invoke(cli, ["check", str(folder / "result.yaml")]).exit_code == 0  # the result checks


@pytest.mark.parametrize(
    "option, value",
    [("--config", "front-up-noflip")],  # --starts, --candidates, --seed, --workers: the cell's global stage
)
def test_cell_refuses_what_it_does_not_take_in_one_line(runner, mixed, tmp_path, option, value):
    extra = []
    alone = runner.invoke(cli, ["optimize", str(mixed / CELL3), option, value, *extra])
    many = runner.invoke(
        cli, ["optimize", str(mixed / CELL3), str(mixed / CELL2), option, value, "-j", "1", "-q", *extra]
    )
    assert alone.exit_code == many.exit_code == 2
    (line,) = alone.stderr.strip().splitlines()
    assert line.startswith(f"Error: {mixed / CELL3}: (option {option}): {option} is not for a cell job")
    assert [ln for ln in many.stderr.splitlines() if ln.startswith("Error:")][0] == line
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_check_batch_refuses_max_rows(runner, mixed):
    res = runner.invoke(cli, ["check", str(mixed), "--max-rows", "5"])
    assert res.exit_code == 2 and "--max-rows" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_export_in_a_batch_goes_into_each_jobs_folder(runner, tmp_path):
    folder = tmp_path / "jobs"
    folder.mkdir()
    for name in ("hex-19.yaml", "paper-5x6.yaml"):
        shutil.copy(JOBS / name, folder / name)
    out = tmp_path / "out"
    res = runner.invoke(cli, ["optimize", str(folder), "--out", str(out), "--export", "json", "--no-plots", "-j", "1"])
    assert res.exit_code == 0, res.output
    alone = runner.invoke(
        cli, ["optimize", str(folder / "hex-19.yaml"), "--out", str(tmp_path / "a"), "--export", "json", "--no-plots"]
    )
    assert alone.exit_code == 0
    exported = sorted(p.name for p in (out / "hex-19" / "json").iterdir())
    assert exported and exported == sorted(p.name for p in (tmp_path / "a" / "json").iterdir())
    for name in exported:
        assert (out / "hex-19" / "json" / name).read_bytes() == (tmp_path / "a" / "json" / name).read_bytes()
    assert (out / "paper-5x6" / "json").is_dir()
    res = runner.invoke(cli, ["optimize", str(folder), "--export", "json"])
    assert res.exit_code == 2 and "--export needs --out" in res.stderr


def test_outcome_of_a_cell_check_counts_every_station():
    from cellplace.cell import check_cell, load_cell

    checked = check_cell(load_cell(JOBS / CELL3))
    o = batch.outcome_from_cell_check("c.yaml", checked)
    assert o.code == 1 and o.n_poses == 55 and o.n_failing == 55 - checked.n_feasible
    assert [s["name"] for s in o.stations] == ["input", "fixture", "output"]
    assert sum(s["n_failing"] for s in o.stations) == o.n_failing
    assert [s["feasible"] for s in o.stations] == [False, True, False]
    assert all(f.startswith(("input (", "output (")) for f in o.failing)


def test_update_in_a_batch_rewrites_each_job_as_alone(runner, tmp_path):
    folder, alone = tmp_path / "jobs", tmp_path / "alone"
    folder.mkdir()
    alone.mkdir()
    for name in ("hex-19.yaml", "tray-7x9-kr6-edge.yaml"):
        shutil.copy(JOBS / name, folder / name)
        shutil.copy(JOBS / name, alone / name)
    res = runner.invoke(cli, ["optimize", str(folder), "--update", "-j", "1", "-q"])
    assert res.exit_code == 0, res.output
    assert f"wrote {folder / 'hex-19.yaml'}" in res.stdout.splitlines()
    for name in ("hex-19.yaml", "tray-7x9-kr6-edge.yaml"):
        one = runner.invoke(cli, ["optimize", str(alone / name), "--update", "-q"])
        assert one.exit_code == 0, one.output
        assert (folder / name).read_bytes() == (alone / name).read_bytes() != (JOBS / name).read_bytes()
        assert runner.invoke(cli, ["check", str(folder / name)]).exit_code == 0


def test_every_bundled_job_has_the_same_verdict_alone_and_in_a_batch(runner, tmp_path):
    """The batch's exit code per job is the job's own (the motion too, where a job requires one)."""
    names = sorted(p.name for p in JOBS.glob("*.yaml"))
    res = runner.invoke(cli, ["check", *(str(JOBS / n) for n in names), "--json", "-j", "1", "-q"])
    items = {j["file"]: j for j in json.loads(res.stdout)["jobs"]}
    assert len(items) == len(names)
    for name in names:
        alone = runner.invoke(cli, ["check", str(JOBS / name), "--json"])
        assert items[str(JOBS / name)]["exit_code"] == alone.exit_code, name
        assert items[str(JOBS / name)]["check"] == json.loads(alone.stdout), name


def test_pool_with_cells_gives_the_same_outcomes_as_in_process(mixed):
    from test_batch import cellplace

    one = cellplace("check", str(mixed), "--jobs", "1", "--json", cwd=mixed)
    two = cellplace("check", str(mixed), "--jobs", "2", "--json", cwd=mixed)
    assert one.returncode == two.returncode == 1, two.stderr
    strip = lambda d: [{k: v for k, v in j.items() if k != "timing"} for j in d["jobs"]]  # noqa: E731
    assert strip(json.loads(one.stdout)) == strip(json.loads(two.stdout))
    assert [j["cell"] for j in json.loads(two.stdout)["jobs"]] == [True, True, False, True]


def test_a_required_motion_decides_in_a_batch_as_alone(runner, tmp_path):
    """Every pose feasible, but the job requires one motion (optimize: continuity: true) and the
    paper's unconstrained optimum (optimised with continuity: false) wraps joint 3: exit 1 alone
    and in a batch (next to a job feasible per pose), the message says why."""
    out, lax, hex19 = tmp_path / "o", tmp_path / "lax.yaml", tmp_path / "hex-19.yaml"
    lax.write_text(per_pose((JOBS / "paper-5x6.yaml").read_text(encoding="utf-8")), encoding="utf-8")
    hex19.write_text(per_pose((JOBS / "hex-19.yaml").read_text(encoding="utf-8")), encoding="utf-8")
    assert runner.invoke(cli, ["optimize", str(lax), "--out", str(out), "--no-plots"]).exit_code == 0
    text = (out / "result.yaml").read_text(encoding="utf-8")
    assert "\noptimize:\n  continuity: false\n" in text
    strict = tmp_path / "strict.yaml"
    strict.write_text(text.replace("\n  continuity: false\n", "\n  continuity: true\n"), encoding="utf-8")
    alone = runner.invoke(cli, ["check", str(strict)])
    assert alone.exit_code == 1 and "30/30 poses feasible" in alone.stdout
    many = runner.invoke(cli, ["check", str(strict), str(hex19), "-j", "1", "-q", "--annotations"])
    assert many.exit_code == 1
    (note,) = [ln for ln in many.stdout.splitlines() if ln.startswith("::error")]
    assert "title=cellplace%3A infeasible::" in note and "motion break" in note and "wrap of joint 3" in note
    rows, _ = _rows(many.stdout.replace(note + "\n", ""))
    assert rows[str(strict)][:2] == ["NO", "0/30"]


def test_one_cell_optimize_with_junit_writes_its_case(runner, tmp_path):
    far = tmp_path / "far.yaml"
    far.write_text(FAR_CELL, encoding="utf-8")
    report = tmp_path / "o.xml"
    res = runner.invoke(cli, ["optimize", str(far), "--junit", str(report), "-q"])
    assert res.exit_code == 1
    (case,) = ET.parse(report).getroot().iter("testcase")
    assert case.find("failure").get("message").startswith("4/8 poses infeasible; station far: 4/4 poses failing")
    ok = runner.invoke(cli, ["optimize", str(JOBS / CELL2), "--junit", str(report), "-q"])
    assert ok.exit_code == 0
    (case,) = ET.parse(report).getroot().iter("testcase")
    assert case.find("failure") is None and case.find("error") is None
