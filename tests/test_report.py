"""report: the files of ``optimize --out`` and ``sweep --out``, optimize's JSON document, atomicity."""

import csv
import json
import math
import re
import shutil

import numpy as np
import pytest
from conftest import JOBS, ROBOTS

from cellplace import check, documents, optimize, plots, report
from cellplace import transforms as tf
from cellplace.job import frame_dict, load_job, parse_job
from cellplace.kinematics import CONFIG_NAMES
from cellplace.robot import load_robot
from cellplace.sweep import sweep

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
OPTIMIZE_FILES = {
    "result.yaml",
    "poses.csv",
    "report.md",
    "plan.png",
    "placement.png",
    "history.png",
    "heatmap_v.png",
    "heatmap_margin.png",
    "joint_ranges.png",
}


def assert_png(path):
    """A non-empty PNG that matplotlib reads back as an image of reasonable size."""
    import matplotlib.image as mpimg

    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert len(data) > 5000, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300, (path, img.shape)
    assert float(np.ptp(img[..., :3])) > 0.1, f"{path} is blank"


@pytest.fixture(scope="module")
def paper():
    """The paper's job optimised (default: nearest, SLSQP), before/after checks and --config auto."""
    job = load_job(JOBS / "paper-5x6.yaml")
    result = optimize.optimize_job(job)
    before = check.check(job)
    after = check.check(job, result.frame, result.configuration)
    best, configurations = optimize.optimize_all_configurations(job)
    return job, result, before, after, best, configurations


@pytest.fixture(scope="module")
def paper_out(paper, tmp_path_factory):
    job, result, before, after, best, configurations = paper
    out = tmp_path_factory.mktemp("optimize") / "out"
    written = report.write_optimize_outputs(out, job, result, before, after, configurations=configurations)
    return out, written


@pytest.fixture(scope="module")
def too_big():
    """A job infeasible by construction (a 1.2 m box for a 680 mm arm), optimised."""
    text = """
    name: too-big
    robot: weiss-6r
    box: {layout: grid, counts: [4, 4], spacing: [400, 400]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: 0
    frame: {xyz: [-600, -600, 0]}
    optimize: {variables: [x, y], objective: feasibility, max_iterations: 30}
    """
    import textwrap

    job = parse_job(textwrap.dedent(text), file="too-big.yaml", job_dir=".")
    result = optimize.optimize_job(job)
    return job, result, check.check(job), check.check(job, result.frame, result.configuration)


# ---------------------------------------------------------------------------------------
# optimize --out


def test_optimize_outputs_are_written(paper_out):
    out, written = paper_out
    assert {p.name for p in written} == OPTIMIZE_FILES
    assert all(p.parent == out and p.is_file() and p.stat().st_size > 0 for p in written)
    assert {p.name for p in out.iterdir()} == OPTIMIZE_FILES  # no temporary leftovers
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]
    for p in written:
        if p.suffix == ".png":
            assert_png(p)


def test_result_yaml_is_a_feasible_job(paper, paper_out):
    job, result, *_ = paper
    out, _ = paper_out
    assert result.feasible
    loaded = load_job(out / "result.yaml")
    assert loaded.configuration == result.configuration
    np.testing.assert_allclose(loaded.box2world, result.frame, atol=1e-12)
    np.testing.assert_allclose(loaded.slot2box, job.slot2box, atol=1e-12)
    assert loaded.optimize.variables == job.optimize.variables
    assert check.check(loaded).all_feasible


def test_result_yaml_sets_the_configuration_and_moves_robot_paths(tmp_path):
    """A robot given by a relative path still loads from DIR; the configuration is the result's."""
    (tmp_path / "cell" / "robots").mkdir(parents=True)
    shutil.copy(ROBOTS / "weiss-6r.yaml", tmp_path / "cell" / "robots" / "my-robot.yaml")
    text = (JOBS / "paper-5x6.yaml").read_text(encoding="utf-8")
    text = re.sub(r"^robot: .*$", "robot: robots/my-robot.yaml", text, flags=re.M)
    (tmp_path / "cell" / "job.yaml").write_text(text, encoding="utf-8")
    job = load_job(tmp_path / "cell" / "job.yaml")
    result = optimize.optimize_job(job, configuration=4)
    out = tmp_path / "results" / "run 1"
    out.mkdir(parents=True)
    (out / "result.yaml").write_text(report.result_job_yaml(job, result, out), encoding="utf-8")
    loaded = load_job(out / "result.yaml")
    assert loaded.configuration == 4
    assert "configuration: front-up-flip" in (out / "result.yaml").read_text(encoding="utf-8")
    assert "robot: ../../cell/robots/my-robot.yaml" in (out / "result.yaml").read_text(encoding="utf-8")
    assert result.feasible and check.check(loaded).all_feasible


def test_poses_csv(paper, paper_out):
    _, _, _, after, *_ = paper
    out, _ = paper_out
    with open(out / "poses.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == check.CSV_COLUMNS
    assert len(rows) == 1 + after.n
    q1 = np.array([float(r[check.CSV_COLUMNS.index("q1_deg")]) for r in rows[1:]])
    np.testing.assert_allclose(q1, np.degrees(after.q[:, 0]), atol=1e-6)
    assert all(r[check.CSV_COLUMNS.index("feasible")] == "true" for r in rows[1:])


def test_report_md(paper, paper_out):
    job, result, _, after, _, configurations = paper
    out, _ = paper_out
    text = (out / "report.md").read_text(encoding="utf-8")
    d = frame_dict(result.frame)
    for v in d["xyz"]:
        assert f"{v:.3f}" in text
    for v in d["abc"]:
        assert f"{round(v, 4) + 0.0:.4f}" in text
    for row in d["matrix"]:  # the 4x4 matrix, translation in mm
        assert "  ".join(f"{v + 0.0:12.6f}" for v in row) in text
    assert ", ".join(f"{v + 0.0:.9f}" for v in d["quaternion"]) in text
    assert "quaternion (w, x, y, z)" in text
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert set(links) >= {"placement.png", "history.png", "heatmap_v.png", "heatmap_margin.png", "joint_ranges.png"}
    assert "poses.csv" in links
    for link in links:
        assert (out / link).is_file(), link
    for needle in ("slsqp", CONFIG_NAMES[result.configuration], f"| iterations (chosen run) | {result.nit} |"):
        assert needle in text
    assert f"| evaluations (chosen run) | {result.nfev} |" in text
    assert "distance to C0" in text and "worst joint margin" in text
    # the per-pose table: one row per pose
    assert len(re.findall(r"^\| \(\d+,\d+\) \| (ok|FAIL) \|", text, flags=re.M)) == after.n
    # the --config auto table: eight configurations, one chosen
    assert "## Configurations" in text
    for s in range(8):
        assert f"| {s} | {CONFIG_NAMES[s]} | yes |" in text
    assert text.count("**chosen**") == 1
    assert "Poses still failing" not in text


def test_infeasible_result_reports_failing_poses(too_big, tmp_path):
    job, result, before, after = too_big
    assert not result.feasible and not after.all_feasible
    written = report.write_optimize_outputs(tmp_path / "fail", job, result, before, after)
    assert {p.name for p in written} == OPTIMIZE_FILES
    text = (tmp_path / "fail" / "report.md").read_text(encoding="utf-8")
    # not feasible; called infeasible only with the certificate's proof (issue 9: this box is
    # larger than the robot's reach, which cellplace.certificates proves)
    assert "**no feasible frame exists** (proved)" in text and "## Poses still failing" in text
    assert "Verdict: no feasible frame exists: the wrist centres of" in text
    for i in np.flatnonzero(~after.feasible):
        assert f"- {after.label(i)}: out of reach by " in text
    assert not check.check(load_job(tmp_path / "fail" / "result.yaml")).all_feasible
    for p in written:
        if p.suffix == ".png":
            assert_png(p)


@pytest.mark.parametrize("where", ["placement", "joint_ranges"])
def test_failure_mid_way_leaves_old_files(paper, tmp_path, monkeypatch, where):
    job, result, before, after, *_ = paper
    out = tmp_path / "out"
    out.mkdir()
    (out / "result.yaml").write_text("old result\n", encoding="utf-8")
    (out / "notes.txt").write_text("mine\n", encoding="utf-8")

    def boom(*args, **kwargs):
        raise RuntimeError("plot failed")

    monkeypatch.setattr(plots, where, boom)
    with pytest.raises(RuntimeError, match="plot failed"):
        report.write_optimize_outputs(out, job, result, before, after)
    assert (out / "result.yaml").read_text(encoding="utf-8") == "old result\n"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "result.yaml"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary folder left


def test_failure_does_not_create_the_folder(paper, tmp_path, monkeypatch):
    job, result, before, after, *_ = paper
    monkeypatch.setattr(plots, "history", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("no")))
    with pytest.raises(RuntimeError):
        report.write_optimize_outputs(tmp_path / "new", job, result, before, after)
    assert list(tmp_path.iterdir()) == []


def test_rewrite_replaces_files_and_keeps_others(paper, paper_out, tmp_path):
    job, result, before, after, *_ = paper
    out = tmp_path / "out"
    out.mkdir()
    (out / "result.yaml").write_text("old\n", encoding="utf-8")
    (out / "keep.me").write_text("x", encoding="utf-8")
    report.write_optimize_outputs(out, job, result, before, after)
    assert (out / "keep.me").read_text(encoding="utf-8") == "x"
    assert load_job(out / "result.yaml").configuration == result.configuration
    assert {p.name for p in out.iterdir()} == OPTIMIZE_FILES | {"keep.me"}
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "## Configurations" not in text  # not given this time


# ---------------------------------------------------------------------------------------
# optimize --json


def test_optimize_document(paper):
    job, result, before, after, best, configurations = paper
    doc = documents.optimize_document(job, result, after, configurations=configurations)
    json.dumps(doc, allow_nan=False)  # strict JSON
    base = documents.check_document(after)
    for key in ("feasible", "configuration", "frame", "poses"):
        assert doc[key] == json.loads(json.dumps(base[key])), key
    assert doc["feasible"] is True and len(doc["poses"]) == after.n
    assert set(doc["frame"]) >= {"xyz", "abc", "matrix", "quaternion"}
    assert doc["solver"] == "slsqp"
    assert doc["iterations"] == result.nit and doc["evaluations"] == result.nfev
    assert doc["objective"]["name"] == "nearest"
    assert math.isclose(doc["objective"]["value"], result.distance * 1000, rel_tol=1e-12)
    assert math.isclose(doc["distance_to_initial_mm"], result.distance * 1000, rel_tol=1e-12)
    assert doc["initial_frame"] == frame_dict(job.box2world)
    assert math.isclose(doc["worst_margin_deg"], float(np.degrees(after.margin_min.min())), abs_tol=1e-9)
    assert doc["timing"]["seconds"] >= 0 and isinstance(doc["message"], str)
    assert [c["configuration"] for c in doc["timing"]["configurations"]] == list(range(8))
    assert "seconds" not in doc and all("seconds" not in c for c in doc["configurations"])
    cfg = doc["configurations"]
    assert [c["configuration"] for c in cfg] == list(range(8))
    assert sum(c["chosen"] for c in cfg) == 1
    for c in cfg:
        assert set(c) >= {"feasible", "objective", "iterations", "worst_margin_deg", "name"}
    assert "configurations" not in documents.optimize_document(job, result, after)


# ---------------------------------------------------------------------------------------
# sweep --out


@pytest.fixture(scope="module")
def paper_sweep():
    """The paper's Fig. 3 line: TCP (500, 0, 215) -> (1300, 0, 215) mm, tool down, s = 0."""
    robot = load_robot("weiss-6r")
    abc = np.radians([0.0, 180.0, 0.0])
    f0 = tf.frame_from_xyzabc(np.array([0.5, 0.0, 0.215]), abc)
    f1 = tf.frame_from_xyzabc(np.array([1.3, 0.0, 0.215]), abc)
    return sweep(robot, f0, f1, 401, 0, 1e-3)


def test_sweep_outputs_and_paper_numbers(paper_sweep, tmp_path):
    written = report.write_sweep_outputs(tmp_path / "sw", paper_sweep)
    assert [p.name for p in written] == ["sweep.csv", "sweep_joints.png", "sweep_elbow_zoom.png"]
    for p in written[1:]:
        assert_png(p)
    with open(written[0], newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header == [
        "s_mm", "x_mm", "y_mm", "z_mm",
        "q1_deg", "q2_deg", "q3_deg", "q4_deg", "q5_deg", "q6_deg",
        "v_mm", "lateral_mm",
        "q1s_deg", "q2s_deg", "q3s_deg", "q4s_deg", "q5s_deg", "q6s_deg",
        "distortion_mm",
    ]  # fmt: skip
    assert len(rows) == 1 + 401
    col = {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(header)}
    x = col["x_mm"]
    np.testing.assert_allclose(x, np.linspace(500, 1300, 401), atol=1e-9)
    np.testing.assert_allclose(col["s_mm"], x - 500, atol=1e-9)
    assert np.all(col["y_mm"] == 0) and np.all(col["z_mm"] == 215)
    boundary = math.sqrt(680**2 - 315**2)  # 602.6 mm
    inside, outside = x < boundary - 1e-6, x > boundary + 1e-6
    assert np.all(col["v_mm"][inside] == 0.0)
    np.testing.assert_allclose(col["v_mm"][outside], np.sqrt(x[outside] ** 2 + 315**2) - 680, atol=1e-6)
    for name in ("q1_deg", "q4_deg", "q6_deg", "q1s_deg", "q4s_deg", "q6s_deg"):
        assert np.ptp(col[name]) <= 1e-6, name
    assert np.all(col["lateral_mm"] == 0)
    # the exact elbow is stretched (q3 = -90 deg) beyond the boundary, bent before it
    assert np.all(np.abs(col["q3_deg"][outside] + 90) < 1e-6)
    assert np.all(col["q3_deg"][inside] < -90)
    # smoothing changes joints only just inside the boundary (within 1 mm here)
    differs = np.abs(col["q3s_deg"] - col["q3_deg"]) > 1e-9
    assert np.all(np.abs(x[differs] - boundary) < 1.0)
    assert np.all(col["distortion_mm"] >= 0)


def test_sweep_outputs_atomic(paper_sweep, tmp_path, monkeypatch):
    out = tmp_path / "sw"
    out.mkdir()
    (out / "sweep.csv").write_text("old\n", encoding="utf-8")
    monkeypatch.setattr(plots, "sweep_elbow_zoom", lambda *a, **k: (_ for _ in ()).throw(ValueError("x")))
    with pytest.raises(ValueError):
        report.write_sweep_outputs(out, paper_sweep)
    assert (out / "sweep.csv").read_text(encoding="utf-8") == "old\n"
    assert [p.name for p in out.iterdir()] == ["sweep.csv"]
    assert [p.name for p in tmp_path.iterdir()] == ["sw"]
