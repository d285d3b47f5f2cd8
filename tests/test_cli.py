"""The command line through click's CliRunner: exit codes, JSON shape, CSV, one-line errors."""

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import JOBS, ROOT, weiss_with_limits

from cellplace import fileio
from cellplace.check import CSV_COLUMNS
from cellplace.cli import cli
from cellplace.cli import render as cli_render

POSE_KEYS = {"index", "tcp", "q", "v", "reachable", "within_limits", "feasible", "reasons"}


def run(runner, *args):
    return runner.invoke(cli, [str(a) for a in args])


def assert_one_line_error(result, *fragments):
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("Error: ")
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "Traceback" not in result.output
    assert result.stdout == ""
    assert result.exception is None or isinstance(result.exception, SystemExit)


# ---------------------------------------------------------------------------- help


@pytest.mark.parametrize("command", [[], ["robots"], ["fk"], ["ik"], ["check"]])
def test_every_command_has_help_with_example(runner, command):
    result = run(runner, *command, "--help")
    assert result.exit_code == 0
    assert "Example" in result.output
    assert "cellplace" in result.output


def test_help_does_not_import_scipy_or_matplotlib():
    code = "import sys, cellplace.cli; print(sorted(m for m in ('scipy', 'matplotlib', 'rich') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ---------------------------------------------------------------------------- robots, fk, ik


def test_robots_lists_builtins(runner):
    result = run(runner, "robots", "--json")
    assert result.exit_code == 0
    names = [r["name"] for r in json.loads(result.stdout)["robots"]]
    assert "weiss-6r" in names and "kuka-kr6-r700-sixx" in names
    table = run(runner, "robots")
    assert table.exit_code == 0 and "weiss-6r" in table.output and "680.0" in table.output


def test_fk_reference_and_json(runner):
    result = run(runner, "fk", "weiss-6r", 0, 0, 0, 0, 0, 0, "--json")
    assert result.exit_code == 0
    doc = json.loads(result.stdout)
    for key in ("flange", "tcp"):
        assert set(doc[key]) >= {"xyz", "abc", "matrix"}
    assert doc["flange"]["xyz"] == pytest.approx([315, 0, 365])  # the paper's WCP at q = 0
    assert doc["tcp"]["xyz"] == pytest.approx([315, 0, 465])


def test_fk_negative_values_and_table(runner):
    result = run(runner, "fk", "weiss-6r", 0, -90, -90, 0, 0, 0)  # q3 = -90: stretched
    assert result.exit_code == 0, result.output
    assert "flange" in result.output and "tcp" in result.output
    doc = json.loads(run(runner, "fk", "weiss-6r", 0, 0, -90, 0, 0, 0, "--json").stdout)
    assert doc["flange"]["xyz"] == pytest.approx([680, 0, 0], abs=1e-9)


def test_ik_json_eight_solutions(runner):
    result = run(runner, "ik", "weiss-6r", "--frame", "500 0 215 0 180 0", "--json")
    assert result.exit_code == 0
    sols = json.loads(result.stdout)["solutions"]
    assert [s["configuration"] for s in sols] == list(range(8))
    for s in sols:
        assert set(s) >= {"configuration", "name", "q", "v", "reachable", "within_limits"}
        assert len(s["q"]) == 6
    assert sols[0]["name"] == "front-up-noflip" and sols[0]["reachable"]


def test_ik_out_of_reach_virtual(runner):
    plain = json.loads(run(runner, "ik", "weiss-6r", "--frame", "900 0 215 0 180 0", "--config", "0", "--json").stdout)
    (sol,) = plain["solutions"]
    assert not sol["reachable"] and sol["q"] is None
    assert sol["v"] == pytest.approx(np.sqrt(900**2 + 315**2) - 680, abs=1e-6)
    virtual = json.loads(
        run(runner, "ik", "weiss-6r", "--frame", "900 0 215 0 180 0", "--config", "0", "--virtual", "--json").stdout
    )
    (vsol,) = virtual["solutions"]
    assert vsol["q"] is None and vsol["within_limits"] is None  # no solution, and not called one
    assert vsol["q_virtual"][2] == pytest.approx(-90)  # the virtual robot stretched towards the target


def test_ik_table(runner):
    result = run(runner, "ik", "weiss-6r", "--frame", "500,0,215,0,180,0")
    assert result.exit_code == 0
    assert "front-up-noflip" in result.output and "back-down-flip" in result.output


# ---------------------------------------------------------------------------- check


def per_pose(path, name):
    """A copy of the job at ``path`` with ``optimize: continuity: false`` (per-pose feasibility only)."""
    text = Path(path).read_text(encoding="utf-8")
    assert "continuity" not in text
    text, n = re.subn(r"\noptimize:[^\n]*\n", "\\g<0>  continuity: false\n", text, count=1)
    assert n == 1
    out = Path(name)
    out.write_text(text, encoding="utf-8")
    return out


@pytest.mark.parametrize(
    ("name", "code"), [("paper-5x6.yaml", 1), ("plate-96-kr6.yaml", 0), ("hex-19.yaml", 1), ("impossible.yaml", 1)]
)
def test_bundled_jobs_exit_codes(runner, name, code):
    """hex-19: every pose feasible at C0, but not one motion (joint 3 wraps): exit 1 by default."""
    result = run(runner, "check", JOBS / name)
    assert result.exit_code == code, result.output
    assert "poses feasible" in result.output.splitlines()[-1]


def test_check_frame_override_makes_paper_job_feasible(runner, tmp_path):
    """--frame replaces C0: every pose feasible there (per pose: continuity: false); with the
    default continuity on, the same frame is not one motion (joint 6 wraps): exit 1."""
    lax = per_pose(JOBS / "paper-5x6.yaml", tmp_path / "paper.yaml")
    result = run(runner, "check", lax, "--frame", "350 -125 0 0 0 0")
    assert result.exit_code == 0
    assert result.output.splitlines()[-1].startswith("30/30 poses feasible")
    assert run(runner, "check", lax).output.splitlines()[-1].startswith("0/30 poses feasible")  # C0 is not
    strict = run(runner, "check", JOBS / "paper-5x6.yaml", "--frame", "350 -125 0 0 0 0")
    assert strict.exit_code == 1
    assert strict.output.splitlines()[-1].startswith("30/30 poses feasible")
    assert "motion breaks: wrap of joint 6 between" in strict.output


def test_hex_c0_is_feasible_but_not_one_motion(runner, tmp_path):
    """By default (continuity on) a motion break fails check (exit 1), as with continuity: true;
    with optimize: continuity: false it is a warning (exit 0)."""
    text = (JOBS / "hex-19.yaml").read_text()
    assert "\noptimize:\n" in text and "continuity" not in text
    job = tmp_path / "hex.yaml"
    job.write_text(text.replace("\noptimize:\n", "\noptimize:\n  continuity: true\n", 1))
    lax = run(runner, "check", per_pose(JOBS / "hex-19.yaml", tmp_path / "lax.yaml"))
    default = run(runner, "check", JOBS / "hex-19.yaml")
    strict = run(runner, "check", job)
    assert strict.exit_code == default.exit_code == 1 and lax.exit_code == 0, lax.output
    for r in (lax, default, strict):
        assert r.output.splitlines()[-1].startswith("38/38 poses feasible")
        assert "wrap of joint 3 between" in r.output
    assert "motion breaks (warning" in lax.output
    assert "(warning" not in default.output and "(warning" not in strict.output
    assert default.output.replace(str(JOBS / "hex-19.yaml"), "J") == strict.output.replace(str(job), "J")


def test_check_paper_job_summary_lists_failures(runner):
    result = run(runner, "check", JOBS / "paper-5x6.yaml")
    last = result.output.splitlines()[-1]
    assert last.startswith("0/30 poses feasible: (0,0) out of reach by ")
    assert "FAIL" in result.output


def test_check_json_document(runner):
    result = run(runner, "check", JOBS / "plate-96-kr6.yaml", "--json")
    assert result.exit_code == 0
    doc = json.loads(result.stdout)
    assert doc["feasible"] is True
    assert doc["configuration"] == 0
    assert set(doc["frame"]) >= {"xyz", "abc", "matrix"}
    assert doc["frame"]["xyz"] == pytest.approx([420, -50, 100])
    assert len(doc["poses"]) == 192
    pose = doc["poses"][0]
    assert set(pose) >= POSE_KEYS
    assert pose["index"] == [0, 0] and pose["operation"] == "approach"
    assert set(pose["tcp"]) == {"xyz", "abc"} and len(pose["q"]) == 6
    assert isinstance(pose["reasons"], list)


def test_check_json_infeasible_exit_1(runner):
    result = run(runner, "check", JOBS / "paper-5x6.yaml", "--json")
    assert result.exit_code == 1
    doc = json.loads(result.stdout)
    assert doc["feasible"] is False
    assert all(p["reasons"][0].startswith("out of reach by") for p in doc["poses"])


def test_check_config_option(runner):
    result = run(runner, "check", JOBS / "plate-96-kr6.yaml", "--config", "front-up-flip", "--json")
    doc = json.loads(result.stdout)
    assert doc["configuration"] == 4
    assert all(p["q"][4] < 0 for p in doc["poses"] if p["reachable"])


def test_check_csv(runner, tmp_path):
    job = per_pose(JOBS / "hex-19.yaml", tmp_path / "hex.yaml")  # feasible per pose (C0 is not one motion)
    out = tmp_path / "csv" / "poses.csv"
    out.parent.mkdir()
    result = run(runner, "check", job, "--csv", out)
    assert result.exit_code == 0
    with out.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 1 + 38
    assert rows[1][:3] == ["0", "0", "approach"]
    assert [p.name for p in out.parent.iterdir()] == ["poses.csv"]  # no temp file left


def test_check_csv_unwritable_leaves_nothing(runner, tmp_path):
    out = tmp_path / "missing-dir" / "poses.csv"
    result = run(runner, "check", JOBS / "hex-19.yaml", "--csv", out)
    assert_one_line_error(result, str(out), "cannot write")
    assert not out.parent.exists()


def test_atomic_write_keeps_old_file_on_error(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")

    class Boom(Exception):
        pass

    with pytest.raises(Boom), fileio.atomic_writer(path) as fh:
        fh.write("half")
        raise Boom
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    fileio.atomic_write(path, "new")
    assert path.read_text() == "new"


def test_check_rich_table_on_terminal(runner, monkeypatch):
    monkeypatch.setattr(cli_render, "stdout_is_terminal", lambda: True)
    result = run(runner, "check", JOBS / "paper-5x6.yaml", "--max-rows", "3")
    assert result.exit_code == 1
    assert "FAIL" in result.output and "━" in result.output  # rich's table rules
    assert "27 more poses not shown" in result.output


# ---------------------------------------------------------------------------- bad input

GOOD = {
    "robot": "robot: weiss-6r",
    "box": "box: {counts: [5, 6], spacing: [50, 50]}",
    "tcp2slot": "tcp2slot: {abc: [0, 180, 0]}",
    "frame": "frame: {xyz: [400, 0, 0]}",
}


def job_text(**replace):
    parts = dict(GOOD)
    for key, value in replace.items():
        if value is None:
            parts.pop(key)
        else:
            parts[key] = value
    return "\n".join(parts.values()) + "\n"


BAD_JOBS = {
    "missing-robot": (job_text(robot=None), ["(top level)", "missing key 'robot'"]),
    "missing-counts": (job_text(box="box: {spacing: [50, 50]}"), ["box", "missing key 'counts'"]),
    "unknown-key-typo": (
        job_text(box="box: {counts: [5, 6], spacing: [50, 50], layuot: grid}"),
        ["box.layuot", "did you mean 'layout'"],
    ),
    "unknown-top-key": (job_text() + "tcp2slt: {}\n", [":5: tcp2slt", "did you mean 'tcp2slot'"]),
    "counts-wrong-type": (
        job_text(box="box: {counts: five, spacing: [50, 50]}"),
        ["box.counts", "expected a list of 2"],
    ),
    "counts-float": (job_text(box="box: {counts: [5.5, 6], spacing: [50, 50]}"), ["box.counts[0]", "whole number"]),
    "counts-zero": (job_text(box="box: {counts: [0, 6], spacing: [50, 50]}"), ["box.counts[0]", ">= 1"]),
    "spacing-zero": (job_text(box="box: {counts: [5, 6], spacing: [50, 0]}"), ["box.spacing[1]", "> 0"]),
    "spacing-negative": (job_text(box="box: {counts: [5, 6], spacing: [-5, 50]}"), ["box.spacing[0]", "> 0"]),
    "unknown-robot": (job_text(robot="robot: weiss6r"), [":1: robot:", "unknown robot", "did you mean 'weiss-6r'"]),
    "robot-path-missing": (
        job_text(robot="robot: robots/nothere.yaml"),
        [":1: robot:", "robot file not found", "nothere.yaml"],
    ),
    "robot-not-string": (job_text(robot="robot: 12"), ["robot", "expected a non-empty string"]),
    "config-out-of-range": (job_text() + "configuration: 8\n", [":5: configuration", "outside 0..7"]),
    "config-unknown-name": (
        job_text() + "configuration: sideways\n",
        ["configuration", "unknown configuration 'sideways'"],
    ),
    "layout-unknown": (
        job_text(box="box: {layout: circle, counts: [5, 6], spacing: [50, 50]}"),
        ["box.layout", "unknown layout 'circle'"],
    ),
    "list-position-bad": (
        job_text(box="box: {layout: list, positions: [[1, 2], [1]]}"),
        ["box.positions[1]", "[x, y] or [x, y, z]"],
    ),
    "frame-xyz-short": (job_text(frame="frame: {xyz: [1, 2]}"), ["frame.xyz", "expected a list of 3 values"]),
    "frame-missing": (job_text(frame=None), ["missing key 'frame'"]),
    "operation-both": (
        job_text() + "operations: [{name: a, offset: {}, tcp2slot: {}}]\n",
        ["operations[0]", "at most one"],
    ),
    "operation-no-name": (
        job_text() + "operations: [{offset: {xyz: [0, 0, -5]}}]\n",
        ["operations[0]", "missing key 'name'"],
    ),
    "optimize-variable": (
        job_text() + "optimize: {variables: [x, w]}\n",
        ["optimize.variables[1]", "unknown variable 'w'"],
    ),
    "optimize-bounds": (
        job_text() + "optimize: {variables: [x], bounds: {x: [5, -5]}}\n",
        ["optimize.bounds.x", "lo < hi"],
    ),
    "optimize-objective": (
        job_text() + "optimize: {objective: fastest}\n",
        ["optimize.objective", "unknown objective 'fastest'"],
    ),
    "optimize-typo": (job_text() + "optimize: {solvr: slsqp}\n", ["optimize.solvr", "did you mean 'solver'"]),
    "yaml-syntax": ("robot: weiss-6r\nbox: {counts: [5, 6]\ntcp2slot: {}\n", ["(YAML syntax)", "expected valid YAML"]),
    "yaml-tag-not-executed": (
        job_text(robot="robot: !!python/object/apply:os.system ['echo hacked']"),
        ["(YAML syntax)"],
    ),
    "not-a-mapping": ("- just\n- a list\n", ["(top level)", "expected a mapping"]),
}


@pytest.mark.parametrize("case", sorted(BAD_JOBS))
def test_bad_job_files(runner, write_file, case):
    text, fragments = BAD_JOBS[case]
    path = write_file(f"{case}.yaml", text)
    result = run(runner, "check", path)
    assert_one_line_error(result, f"Error: {path}", *fragments)
    assert "hacked" not in result.output


def test_yaml_syntax_error_has_line(runner, write_file):
    path = write_file("syntax.yaml", "robot: weiss-6r\nbox:\n  counts: [5, 6\n  spacing: [1, 1]\n")
    result = run(runner, "check", path)
    assert_one_line_error(result, f"Error: {path}:")
    assert result.stderr.startswith(f"Error: {path}:4: (YAML syntax): ")  # the line of the bad flow sequence


def test_missing_job_file(runner, tmp_path):
    result = run(runner, "check", tmp_path / "nope.yaml")
    assert_one_line_error(result, "nope.yaml", "file not found")


def test_bad_robot_file_named_in_error(runner, write_file):
    write_file("broken.yaml", weiss_with_limits([10] * 6, [-10] * 6))
    path = write_file("job.yaml", job_text(robot="robot: broken.yaml"))
    result = run(runner, "check", path)
    assert_one_line_error(result, "broken.yaml", "limits.min[0]", "min < max")


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["check", JOBS / "paper-5x6.yaml", "--frame", "1 2"], ["cellplace check: --frame:", "six numbers"]),
        (["check", JOBS / "paper-5x6.yaml", "--frame", "1 2 x 0 0 0"], ["--frame", "expected numbers"]),
        (["check", JOBS / "paper-5x6.yaml", "--config", "9"], ["--config", "outside 0..7"]),
        (["check", JOBS / "paper-5x6.yaml", "--config", "upside"], ["--config", "unknown configuration"]),
        (["check"], ["cellplace check", "Missing argument 'JOB'"]),
        (["check", JOBS / "paper-5x6.yaml", "--jsn"], ["cellplace check", "No such option", "--jsn"]),
        (["chek"], ["No such command 'chek'"]),
        (["fk", "weiss-6r", 0, 0], ["cellplace fk:", "expected 6 values", "Q1 Q2 Q3 Q4 Q5 Q6"]),
        (["fk", "weiss-6r", 0, 0, 0, 0, 0, "x"], ["'x' is not a valid float"]),
        (["fk", "nosuchbot", 0, 0, 0, 0, 0, 0], ["nosuchbot", "unknown robot"]),
        (["ik", "weiss-6r"], ["Missing option '--frame'"]),
        (["ik", "weiss-6r", "--frame", "1 2 3 4 5 nan"], ["--frame", "finite"]),
        (["ik", "weiss-6r", "--frame", "500 0 215"], ["--frame", "six numbers"]),
        (["fk", "weiss-6r", 0, 0, 0, 0, 0, "nan"], ["Q1..Q6", "finite"]),
        (["fk", "weiss-6r", 0, 0, 0, "inf", 0, 0], ["Q1..Q6", "finite"]),
    ],
)
def test_bad_command_lines(runner, args, fragments):
    assert_one_line_error(run(runner, *args), *fragments)


def test_main_entry_point_exit_codes(tmp_path):
    """The console script's function: same exit codes outside CliRunner."""
    code = "import sys; from cellplace.cli import main; sys.argv = ['cellplace'] + sys.argv[1:]; main()"
    lax = per_pose(JOBS / "hex-19.yaml", tmp_path / "hex.yaml")  # feasible per pose
    ok = subprocess.run([sys.executable, "-c", code, "check", str(lax)], cwd=ROOT, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    no = subprocess.run(
        [sys.executable, "-c", code, "check", str(JOBS / "hex-19.yaml")], cwd=ROOT, capture_output=True, text=True
    )
    assert no.returncode == 1, no.stderr  # not one motion (continuity on by default)
    bad = subprocess.run(
        [sys.executable, "-c", code, "check", str(tmp_path / "x.yaml")], cwd=ROOT, capture_output=True, text=True
    )
    assert bad.returncode == 2
    assert bad.stderr.startswith("Error: ") and len(bad.stderr.strip().splitlines()) == 1


def test_reader_going_away_is_not_reported_as_infeasible(tmp_path):
    """'cellplace check ... | head': click ends with 1 on EPIPE, which means 'infeasible' here;
    cellplace exits 141 (128 + SIGPIPE) instead."""
    job = tmp_path / "big.yaml"
    job.write_text(
        (JOBS / "plate-96-kr6.yaml")
        .read_text(encoding="utf-8")
        .replace("counts: [8, 12]", "counts: [60, 60]")
        .replace("spacing: [9, 9]", "spacing: [1, 1]")
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "cellplace", "check", str(job), "--max-rows", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        cwd=JOBS.parent,
    )
    assert (
        subprocess.run(  # the job is feasible: exit 0 when read to the end
            [sys.executable, "-m", "cellplace", "check", str(job)], capture_output=True, cwd=JOBS.parent
        ).returncode
        == 0
    )
    proc.stdout.readline()
    proc.stdout.close()  # far more than a pipe buffer is still to come
    assert proc.wait(timeout=60) == 141
