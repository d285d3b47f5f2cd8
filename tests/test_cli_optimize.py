"""``cellplace optimize`` through click's CliRunner: verified results, outputs, JSON, exit codes."""

import csv
import json
import re

import pytest
from conftest import JOBS
from test_cli import assert_one_line_error, run

from cellplace import cli as cli_mod
from cellplace import optimize as opt
from cellplace.cli import options as cli_options
from cellplace.cli import render as cli_render

PAPER = JOBS / "paper-5x6.yaml"
DESIGN_KEYS = {
    "feasible",
    "configuration",
    "frame",
    "poses",
    "solver",
    "iterations",
    "evaluations",
    "objective",
    "timing",  # DESIGN's later contract: the run-dependent seconds only under 'timing'
    "initial_frame",
}
POSE_KEYS = {"index", "tcp", "q", "v", "reachable", "within_limits", "feasible", "reasons"}

#: infeasible at any placement, small enough for a fast test: a 1.5 m x 1.5 m box of 16
#: positions for the paper's robot (WCP reach 680 mm)
TOO_BIG = """\
name: too-big
robot: weiss-6r
box: {counts: [4, 4], spacing: [500, 500]}
tcp2slot: {abc: [0, 180, 0]}
frame: {xyz: [-750, -750, 0]}
optimize: {variables: [x, y, z, a], objective: feasibility}
"""


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module", params=["slsqp", "trust-constr"])
def paper_run(request, tmp_path_factory):
    from click.testing import CliRunner

    out = tmp_path_factory.mktemp(f"paper-{request.param}")
    result = CliRunner().invoke(cli_mod.cli, ["optimize", str(PAPER), "--solver", request.param, "--out", str(out)])
    return request.param, out, result


def test_paper_job_feasible_with_both_solvers(paper_run):
    solver, out, result = paper_run
    assert result.exit_code == 0, result.output
    text = result.output
    assert "feasible: yes (exact check: 30/30 poses feasible)" in text
    assert f"solver: {solver}; chosen run: " in text and " iterations, " in text and " evaluations (" in text
    assert "initial frame C0: xyz (1500.0 0.0 0.0) mm" in text and "0/30 poses feasible" in text
    for word in ("optimum C:", "distance to C0:", "worst joint-limit margin:"):
        assert word in text
    assert "failing poses" not in text


def test_paper_outputs_written_and_result_passes_check(paper_run, runner):
    _, out, result = paper_run
    names = {p.name for p in out.iterdir()}
    assert {"result.yaml", "poses.csv", "report.md"} <= names
    assert any(n.endswith(".png") for n in names)
    assert not any(n.endswith(".tmp") for n in names)
    for name in names:
        assert f"wrote {out / name}" in result.output
    assert len(read_rows(out / "poses.csv")) == 30
    check = run(runner, "check", out / "result.yaml")
    assert check.exit_code == 0, check.output
    assert check.output.splitlines()[-1].startswith("30/30 poses feasible")


def test_json_document_has_the_design_keys(runner):
    result = run(runner, "optimize", PAPER, "--json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)  # one JSON document, nothing else on stdout
    assert set(doc) >= DESIGN_KEYS
    assert doc["feasible"] is True and doc["configuration"] == 0 and doc["solver"] == "slsqp"
    assert doc["objective"]["name"] == "nearest"
    assert doc["objective"]["value"] == pytest.approx(doc["distance_to_initial_mm"])
    for frame in (doc["frame"], doc["initial_frame"]):
        assert set(frame) >= {"xyz", "abc", "matrix"}
        assert len(frame["matrix"]) == 4 and all(len(row) == 4 for row in frame["matrix"])
    assert doc["initial_frame"]["xyz"] == pytest.approx([1500, 0, 0])
    assert isinstance(doc["iterations"], int) and isinstance(doc["evaluations"], int) and doc["timing"]["seconds"] >= 0
    assert len(doc["poses"]) == 30
    for pose in doc["poses"]:
        assert set(pose) >= POSE_KEYS and pose["feasible"] and len(pose["q"]) == 6
    assert {tuple(p["index"]) for p in doc["poses"]} == {(k, m) for k in range(5) for m in range(6)}


def test_default_writes_no_files(runner, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = run(runner, "optimize", PAPER.resolve())
    assert result.exit_code == 0 and list(tmp_path.iterdir()) == []
    assert "wrote" not in result.output


def test_infeasible_job_exits_1_and_writes_outputs(runner, write_file, tmp_path):
    job = write_file("too-big.yaml", TOO_BIG)
    out = tmp_path / "out"
    result = run(runner, "optimize", job, "--out", out)
    assert result.exit_code == 1, result.output
    assert "feasible: NO" in result.output
    assert "failing poses (" in result.output and "out of reach by" in result.output
    assert (out / "result.yaml").is_file() and (out / "report.md").is_file()
    assert any(p.suffix == ".png" for p in out.iterdir())
    rows = read_rows(out / "poses.csv")
    assert len(rows) == 16
    failing = [r for r in rows if r["feasible"] == "false"]
    assert failing and all("out of reach" in r["reasons"] for r in failing)
    assert run(runner, "check", out / "result.yaml").exit_code == 1  # the best frame, still failing
    doc = json.loads(run(runner, "optimize", job, "--json").stdout)
    assert doc["feasible"] is False
    assert any(p["reasons"] and not p["feasible"] for p in doc["poses"])


def test_bundled_impossible_job_exits_1(runner):
    # without --out: its 900-pose plots take seconds (the outputs are tested on TOO_BIG above)
    result = run(runner, "optimize", JOBS / "impossible.yaml")
    assert result.exit_code == 1, result.output
    assert "feasible: NO" in result.output
    assert "more (--out DIR writes them all to DIR/poses.csv)" in result.output


def test_config_auto_table_and_json(runner):
    result = run(runner, "optimize", PAPER, "--config", "auto")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    names = ("front-up-noflip", "back-up-noflip", "front-down-noflip", "back-down-noflip")
    names += tuple(n.replace("noflip", "flip") for n in names)
    table = [line for line in lines if line.lstrip("* ")[:1].isdigit() and set(names) & set(line.split())]
    assert len(table) == 8 and sum(line.startswith("* ") for line in table) == 1
    assert all(" yes " in line for line in table)  # every configuration reaches the paper's box
    doc = json.loads(run(runner, "optimize", PAPER, "--config", "auto", "--json").stdout)
    assert doc["feasible"] is True
    assert sorted(c["configuration"] for c in doc["configurations"]) == list(range(8))
    (chosen,) = [c for c in doc["configurations"] if c["chosen"]]
    assert chosen["configuration"] == doc["configuration"]
    frame = " ".join(str(v) for v in doc["frame"]["xyz"] + doc["frame"]["abc"])
    check = run(runner, "check", PAPER, "--frame", frame, "--config", doc["configuration"])
    assert check.exit_code == 0, check.output


def fast_plots(monkeypatch):
    """Replace the PNG writers by empty files (these tests are about result.yaml, not the figures)."""
    from cellplace import plots

    for name in ("placement", "history", "heatmaps", "joint_ranges"):
        monkeypatch.setattr(plots, name, lambda path, *args: path.write_bytes(b""))


def test_config_override_is_kept_in_result_yaml(runner, tmp_path, monkeypatch):
    fast_plots(monkeypatch)
    result = run(runner, "optimize", PAPER, "--config", "front-down-flip", "--out", tmp_path)
    assert result.exit_code == 0, result.output
    assert "configuration 6 (front-down-flip)" in result.output
    doc = json.loads(run(runner, "check", tmp_path / "result.yaml", "--json").stdout)
    assert doc["feasible"] is True and doc["configuration"] == 6


@pytest.mark.parametrize("objective", ["margin", "feasibility"])
def test_objective_option(runner, objective):
    result = run(runner, "optimize", PAPER, "--objective", objective, "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["objective"]["name"] == objective


def test_progress_display_on_a_terminal(runner, monkeypatch):
    calls = []
    real = cli_render.Progress.__call__

    def spy(self, phase, iteration, value):
        calls.append((phase, iteration))
        real(self, phase, iteration, value)

    monkeypatch.setattr(cli_render, "stderr_is_terminal", lambda: True)
    monkeypatch.setattr(cli_render.Progress, "__call__", spy)
    result = run(runner, "optimize", PAPER)
    assert result.exit_code == 0, result.output
    assert calls and calls[0][1] == 1
    assert "feasible: yes" in result.stdout


def test_choices_match_the_library():
    assert cli_options.SOLVER_CHOICES == opt.SOLVERS
    assert cli_options.OBJECTIVE_CHOICES == opt.OBJECTIVES


def test_optimize_help_has_examples(runner):
    result = run(runner, "optimize", "--help")
    assert result.exit_code == 0
    assert "cellplace optimize jobs/paper-5x6.yaml --out out/paper" in result.output
    assert "--config" in result.output and "auto" in result.output


BAD_SECTIONS = {
    "variable": ("optimize: {variables: [x, w]}", ["optimize.variables[1]", "unknown variable 'w'"]),
    "solver": ("optimize: {solver: newton}", ["optimize.solver", "unknown solver 'newton'"]),
    "objective": ("optimize: {objective: fastest}", ["optimize.objective", "unknown objective"]),
    "typo": ("optimize: {boundz: {}}", ["optimize.boundz", "did you mean 'bounds'"]),
    "bounds": ("optimize: {variables: [x], bounds: {y: [0, 1]}}", ["optimize.bounds.y", "not among the variables"]),
    "max_seconds zero": ("optimize: {max_seconds: 0}", ["optimize.max_seconds", "expected a number > 0, got 0"]),
    "max_seconds text": ("optimize: {max_seconds: soon}", ["optimize.max_seconds", "expected a number"]),
    "max_seconds inf": ("optimize: {max_seconds: .inf}", ["optimize.max_seconds", "finite"]),
}


@pytest.mark.parametrize("case", sorted(BAD_SECTIONS))
def test_bad_optimize_section_exits_2(runner, write_file, case):
    section, fragments = BAD_SECTIONS[case]
    text = PAPER.read_text().split("optimize:")[0] + section + "\n"
    path = write_file(f"{case.replace(' ', '-')}.yaml", text)
    assert_one_line_error(run(runner, "optimize", path), f"Error: {path}", *fragments)


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["optimize", PAPER, "--solver", "newton"], ["--solver", "'newton' is not one of"]),
        (["optimize", PAPER, "--objective", "speed"], ["--objective"]),
        (["optimize", PAPER, "--config", "9"], ["--config", "outside 0..7"]),
        (["optimize", JOBS / "nope.yaml"], ["nope.yaml", "file not found"]),
        (["optimize"], ["Missing argument 'JOB'"]),
    ],
)
def test_bad_command_lines_exit_2(runner, args, fragments):
    assert_one_line_error(run(runner, *args), *fragments)


def test_no_timing_two_runs_print_the_same_bytes(runner, tmp_path):
    """Timings only under 'timing'; --no-timing drops them from the JSON, report.md and the
    summary, so two runs of one job give identical bytes."""
    import cellplace

    out = tmp_path / "out"
    args = ["optimize", str(PAPER), "--json", "--no-timing", "--out", str(out)]
    first = runner.invoke(cli_mod.cli, args)
    assert first.exit_code == 0, first.output
    report1 = (out / "report.md").read_bytes()
    second = runner.invoke(cli_mod.cli, args)
    assert second.exit_code == 0, second.output
    assert second.stdout_bytes == first.stdout_bytes
    assert (out / "report.md").read_bytes() == report1
    doc = json.loads(first.stdout)
    assert "timing" not in doc and "seconds" not in first.stdout and doc["version"] == cellplace.__version__
    assert b"timing" not in report1 and b" s |" not in report1

    timed = runner.invoke(cli_mod.cli, ["optimize", str(PAPER), "--json", "--out", str(out)])
    tdoc = json.loads(timed.stdout)
    assert list(tdoc)[-1] == "timing" and tdoc["timing"]["seconds"] >= 0
    assert tdoc["timing"]["tolerance_seconds"] >= 0 and "seconds" not in tdoc["tolerance"]  # timed apart
    assert {k: v for k, v in tdoc.items() if k != "timing"} == doc  # nothing else differs
    assert b"| timing (whole search) |" in (out / "report.md").read_bytes()

    text = runner.invoke(cli_mod.cli, ["optimize", str(PAPER), "--no-timing"])
    again = runner.invoke(cli_mod.cli, ["optimize", str(PAPER), "--no-timing"])
    assert text.exit_code == 0 and text.stdout == again.stdout and not re.search(r"runs, [\d.]+ s$", text.stdout, re.M)
    assert re.search(
        r"whole search: \d+ runs, [\d.]+ s$", runner.invoke(cli_mod.cli, ["optimize", str(PAPER)]).stdout, re.M
    )


def test_check_json_has_version(runner):
    import cellplace

    doc = json.loads(runner.invoke(cli_mod.cli, ["check", str(JOBS / "hex-19.yaml"), "--json"]).stdout)
    assert doc["version"] == cellplace.__version__


def test_time_budget_from_the_job_file(runner, write_file):
    """optimize.max_seconds stops trust-constr on the plate (10-40 s without it) with a status saying so."""
    text = (JOBS / "plate-96-kr6.yaml").read_text(encoding="utf-8") + "  max_seconds: 0.5\n"
    path = write_file("plate-budget.yaml", text)
    result = run(runner, "optimize", path, "--solver", "trust-constr", "--json")
    assert result.exit_code in (0, 1), result.output
    doc = json.loads(result.stdout)
    assert "time budget (optimize.max_seconds) ran out" in doc["message"]
    # loose on purpose: the budget is checked between iterations, and a loaded machine (helpers,
    # CI neighbours) stretches the stages around it; without the budget the run takes 10-40 s
    assert doc["timing"]["seconds"] < 0.5 + 9.0
    assert result.exit_code == (0 if doc["feasible"] else 1)
