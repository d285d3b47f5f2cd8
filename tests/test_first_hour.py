"""Issue 13, output that never misleads: a new user's first hour with the command line.

Out-of-reach joints are labelled as the virtual robot's, the shoulder distance is the
target's, tables keep what a user must type at 80 and 120 columns, usage errors say
what to type, job files take the CLI's frame form and integral floats, and the margin
objective says when no placement can change the worst margin.
"""

import csv
import json
import re

import numpy as np
import pytest
from conftest import JOBS

from cellplace.check import _singularity_measures, check
from cellplace.cli import cli
from cellplace.cli import render as cli_render
from cellplace.job import load_job, parse_job
from cellplace.robot import builtin_names

PAPER = JOBS / "paper-5x6.yaml"


def run(runner, *args, env=None):
    return runner.invoke(cli, [str(a) for a in args], env=env)


def one_pose_job(frame, robot="weiss-6r"):
    return parse_job(
        f"""
        robot: {robot}
        box: {{layout: list, positions: [[0, 0, 0]]}}
        tcp2slot: {{abc: [0, 180, 0]}}
        frame: "{frame}"
        """.replace("\n        ", "\n")
    )


# ---------------------------------------------------------------------------- A1 virtual joints


def test_check_json_labels_virtual_joints_of_unreachable_poses(runner):
    doc = json.loads(run(runner, "check", PAPER, "--json").stdout)  # C0 is out of reach everywhere
    for pose in doc["poses"]:
        assert not pose["reachable"]
        assert pose["q"] is None and pose["within_limits"] is None and pose["margin"] is None
        assert len(pose["q_virtual"]) == 6 and pose["beyond"] == []
    ok = json.loads(run(runner, "check", PAPER, "--frame", "350 -125 0 0 0 0", "--json").stdout)
    for pose in ok["poses"]:
        assert len(pose["q"]) == 6 and pose["q_virtual"] is None and pose["within_limits"] is True


def test_check_csv_leaves_joint_columns_empty_when_out_of_reach(runner, tmp_path):
    out = tmp_path / "poses.csv"
    run(runner, "check", PAPER, "--csv", out)
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert len(rows) == 30
    for row in rows:
        assert row["reachable"] == "false" and row["within_limits"] == "" and row["q1_deg"] == ""
        assert row["margin_deg"] == "" and len(row["q_virtual_deg"].split()) == 6


def test_ik_table_says_no_solution_instead_of_in_limits_yes(runner):
    result = run(runner, "ik", "weiss-6r", "--frame", "900 0 215 0 180 0")
    row = next(line for line in result.output.splitlines() if "front-up-noflip" in line)
    assert "yes" not in row and "-" in row
    assert "no solution" in result.output
    virtual = run(runner, "ik", "weiss-6r", "--frame", "900 0 215 0 180 0", "--virtual")
    row = next(line for line in virtual.output.splitlines() if "front-up-noflip" in line)
    assert "virtual" in row and "(-90.000)" in row and "yes" not in row


# ---------------------------------------------------------------------------- A2 shoulder distance


def test_shoulder_distance_is_the_targets_even_out_of_reach():
    job = one_pose_job("0 0 1200 0 0 0")  # TCP on axis 1, far above: WCP on axis 1, out of reach
    res = check(job)
    assert not res.reachable[0]
    assert res.shoulder[0] == pytest.approx(0.0, abs=1e-12)  # the folded arm said 50 mm
    job = one_pose_job("900 0 215 0 0 0")  # out of reach along x: the WCP is 900 mm out
    assert check(job).shoulder[0] * 1000 == pytest.approx(900, abs=1e-6)


def test_shoulder_distance_of_reachable_poses_equals_the_arms():
    job = load_job(PAPER)
    ok = check(job, one_pose_job("350 -125 0 0 0 0").box2world)
    assert ok.reachable.all() and ok.n == 30
    _, arm, _ = _singularity_measures(job.robot, job.robot.theta_from_q(ok.q))
    np.testing.assert_allclose(ok.shoulder, arm, atol=1e-9)


# ---------------------------------------------------------------------------- A3 tables


@pytest.fixture
def terminal(monkeypatch):
    monkeypatch.setattr(cli_render, "stdout_is_terminal", lambda: True)


@pytest.mark.parametrize("columns", [80, 120])
def test_robots_table_never_truncates_names(runner, terminal, columns):
    result = run(runner, "robots", env={"COLUMNS": str(columns)})
    assert result.exit_code == 0
    lines = result.output.splitlines()
    assert max(len(line.rstrip()) for line in lines if "not shown" not in line) <= columns
    assert "…" not in result.output
    for name in builtin_names():
        assert re.search(rf"^\s*{re.escape(name)}\s", result.output, flags=re.M), name
    assert "-170..170" in result.output  # limits stay
    assert "901.0" in result.output  # reach stays
    if columns == 80:
        assert "not shown at 80 columns: 'robot'" in result.output
    else:
        assert "not shown" not in result.output and "KUKA KR 6 R700 sixx" in result.output


@pytest.mark.parametrize("columns", [80, 120])
def test_ik_and_check_tables_fit_and_say_what_they_drop(runner, terminal, columns):
    result = run(runner, "ik", "weiss-6r", "--frame", "500 0 215 0 180 0", env={"COLUMNS": str(columns)})
    table = [line for line in result.output.splitlines() if re.match(r"^\s*\d\s", line)]
    assert len(table) == 8 and all(len(line.rstrip()) <= columns for line in table)
    assert all(line.rstrip().endswith("yes") for line in table)  # the last column is not cut off
    if columns == 80:
        assert "not shown at 80 columns" in result.output and "'configuration'" in result.output
    else:
        assert "front-up-noflip" in result.output and "not shown" not in result.output
    check_out = run(runner, "check", PAPER, "--frame", "350 -125 0 0 0 0", env={"COLUMNS": str(columns)})
    assert "(4,5)" in check_out.output and "…" not in check_out.output


# ---------------------------------------------------------------------------- A4 usage errors


def one_line(result):
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ")
    return lines[0]


def test_unquoted_frame_says_to_quote_it(runner):
    line = one_line(run(runner, "check", PAPER, "--frame", "350", "-125", "0", "0", "0", "0"))
    assert "quoted" in line and '--frame "350 -125 0 0 0 0"' in line
    line = one_line(run(runner, "ik", "weiss-6r", "--frame", "500", "0", "215", "0", "180", "0"))
    assert 'quote the numbers as one argument: --frame "x y z a b c"' in line


def test_fk_with_too_few_joints_names_fk(runner):
    line = one_line(run(runner, "fk", "weiss-6r", "0", "0", "0"))
    assert line.startswith("Error: cellplace fk: Q1 Q2 Q3 Q4 Q5 Q6: expected 6 values")
    assert "'cellplace fk --help'" in line


def test_job_file_takes_the_cli_frame_form(runner, tmp_path):
    text = PAPER.read_text(encoding="utf-8")
    text = re.sub(r"frame:[^\n]*\n  xyz: \[1500, 0, 0\]\n  abc: \[0, 0, 0\]\n", 'frame: "350 -125 0 0 0 0"\n', text)
    job = tmp_path / "job.yaml"
    job.write_text(text, encoding="utf-8")
    # the frame is read as the CLI's --frame: every pose feasible there (at C0 none is); with
    # continuity on (the default) the poses there are not one motion (joint 6 wraps): exit 1
    res = run(runner, "check", job)
    assert res.exit_code == 1 and res.output.splitlines()[-1].startswith("30/30 poses feasible")
    assert "motion breaks: wrap of joint 6 between" in res.output
    assert res.output == run(runner, "check", PAPER, "--frame", "350 -125 0 0 0 0").output.replace(str(PAPER), str(job))
    job.write_text(text.replace('"350 -125 0 0 0 0"', '"350 -125 0"'), encoding="utf-8")
    line = one_line(run(runner, "check", job))
    assert "frame: expected a frame {xyz: [x, y, z] (mm), abc: [a, b, c] (deg)}" in line and '"x y z a b c"' in line


# ---------------------------------------------------------------------------- A5 job-file wording


def test_integral_floats_count_as_whole_numbers(runner, tmp_path):
    job = tmp_path / "job.yaml"
    job.write_text(PAPER.read_text(encoding="utf-8").replace("counts: [5, 6]", "counts: [4.0, 5]"), encoding="utf-8")
    assert load_job(job).counts == (4, 5)
    job.write_text(PAPER.read_text(encoding="utf-8").replace("counts: [5, 6]", "counts: [4.5, 5]"), encoding="utf-8")
    line = one_line(run(runner, "check", job))
    assert "box.counts[0]: expected a whole number, got 4.5, which has a fractional part" in line


def test_missing_frame_says_what_it_is(runner, tmp_path):
    text = re.sub(r"frame:[^\n]*\n  xyz: \[1500, 0, 0\]\n  abc: \[0, 0, 0\]\n", "", PAPER.read_text(encoding="utf-8"))
    job = tmp_path / "job.yaml"
    job.write_text(text, encoding="utf-8")
    line = one_line(run(runner, "check", job))
    assert "missing key 'frame': the initial box frame C0" in line
    assert "frame: {xyz: [500, 0, 0], abc: [0, 0, 0]}" in line


# ---------------------------------------------------------------------------- A6 margin


def test_margin_says_when_no_placement_can_change_it(runner):
    doc = json.loads(run(runner, "optimize", PAPER, "--objective", "margin", "--json").stdout)
    obj = doc["objective"]
    assert obj["value"] == pytest.approx(0.0, abs=1e-6) and obj["limiting_joint"] == 4
    assert obj["invariant"] is True and "no placement can change the worst margin" in obj["note"]
    text = run(runner, "optimize", PAPER, "--objective", "margin").output
    assert "note: no placement can change the worst margin: joint 4" in text
    # in back-up-noflip the margin does depend on the placement: no such note
    doc = json.loads(run(runner, "optimize", PAPER, "--objective", "margin", "--config", "1", "--json").stdout)
    assert doc["objective"]["invariant"] is False and "note" not in doc["objective"]
    assert doc["objective"]["value"] > 45


def test_no_margin_is_reported_for_poses_out_of_reach(runner, tmp_path):
    """Nothing in reach at all: the worst margin is none (JSON null), not the virtual robot's."""
    job = tmp_path / "far.yaml"
    job.write_text(
        "robot: weiss-6r\n"
        "box: {layout: grid, counts: [3, 3], spacing: [50, 50]}\n"
        "tcp2slot: {abc: [0, 180, 0]}\n"
        'frame: "5000 0 0 0 0 0"\n'
        "optimize: {variables: [z], bounds: {z: [-10, 10]}, objective: margin}\n",
        encoding="utf-8",
    )
    result = run(runner, "optimize", job, "--json", "--out", tmp_path / "out")
    assert result.exit_code == 1
    doc = json.loads(result.stdout)
    assert doc["worst_margin_deg"] is None and doc["objective"]["value"] is None
    assert all(p["margin"] is None and p["q"] is None for p in doc["poses"])
    report = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "| worst joint margin | none: no pose in reach (no joint solution, no margin) |" in report
    text = run(runner, "optimize", job).output
    assert "worst joint-limit margin: none (no pose in reach" in text
