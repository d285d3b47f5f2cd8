"""A new cell designer's first two hours (s7): the rough edges found and fixed.

Each test reproduces what a designer did from the README and docs alone and checks the
message or output that used to mislead: a URDF named as a job's robot, a tolerance line
that read "+-0.000 mm" for a frame that does not check at all, a held tolerance at the
bisection's ceiling that read as a measured figure, a JSON Schema whose errors blamed the
wrong keys, and export files that differed between two runs.
"""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from click.testing import CliRunner
from conftest import JOBS

from cellplace.cli import cli

PLATE = JOBS / "plate-96-kr6.yaml"  # its frame holds the bisection's ceiling, 100 mm


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


#: a 2 x 3 rack well inside a KR 6's reach, C0 feasible (the frame checks as it stands)
SMALL_RACK = """\
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 150]}
box: {layout: grid, counts: [2, 3], spacing: [20, 20]}
tcp2slot: {abc: [0, 180, 0]}
frame: {xyz: [400, -100, 0]}
"""


def write(tmp_path, text, name="job.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def one_line_error(result, *fragments):
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "Traceback" not in result.output
    return lines[0]


# ---------------------------------------------------------------------------- a URDF as the robot


@pytest.mark.parametrize("name", ["arm.urdf", "robots/arm.URDF", "arm.xacro", "arm.urdf.xacro"])
def test_a_urdf_named_as_the_robot_says_to_import_it(tmp_path, name):
    """The docs say robots/ has URDF support; a designer writes ``robot: arm.urdf``. The
    message used to be "unknown robot; did you mean 'abb-irb120-3-0.58'?" (the URDF's name
    is close to a built-in one): it now says how to make a robot file from it."""
    (tmp_path / "robots").mkdir()
    job = write(
        tmp_path,
        f"""\
        robot: {name}
        box: {{layout: grid, counts: [2, 2], spacing: [30, 30]}}
        tcp2slot: {{abc: [0, 180, 0]}}
        frame: "350 -50 100 0 0 0"
        """,
    )
    line = one_line_error(run("check", job), "job.yaml:1: robot:", f"cellplace robot import {name} --out")
    assert "did you mean" not in line and "unknown robot" not in line


def test_a_cell_with_a_urdf_robot_gets_the_same_message(tmp_path):
    job = write(
        tmp_path,
        """\
        robot: irb120_3_58.urdf
        stations:
          - {name: a, box: {layout: grid, counts: [2, 2], spacing: [30, 30]}, tcp2slot: {abc: [0, 180, 0]},
             frame: "350 -50 100 0 0 0"}
        """,
    )
    one_line_error(run("check", job), "robot:", "cellplace robot import irb120_3_58.urdf --out")


#: a rack far out of reach: the bounds keep it 2 m from axis 1 (proved infeasible at once)
FAR = """\
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 150]}
box: {layout: grid, counts: [2, 3], spacing: [20, 20]}
tcp2slot: {abc: [0, 180, 0]}
frame: {xyz: [3000, 0, 0]}
optimize:
  variables: [x, y]
  bounds: {x: [2000, 3000], y: [-400, 400]}
  search: {starts: 0}
"""


# ---------------------------------------------------------------------------- the tolerance line


def test_optimize_says_no_tolerance_when_its_best_frame_does_not_check(tmp_path):
    """``check`` says "tolerance held: none (the frame itself does not check)" at such a
    frame; ``optimize`` printed "+-0.000 mm ...; first failure beyond it: (1,2) reach", a
    figure that reads as measured. Both now say the same, with the pose that fails."""
    job = write(tmp_path, FAR)
    r = run("optimize", job, "--no-timing", "--out", tmp_path / "out", "--no-plots")
    assert r.exit_code == 1, r.output
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("tolerance held"))
    assert line.startswith("tolerance held: none (the frame itself does not check: ")
    assert "+-0.000" not in line and "reach" in line
    doc = json.loads(run("optimize", job, "--json", "--no-timing").stdout)
    assert doc["tolerance"]["held_mm"] == 0.0 and doc["tolerance"]["beyond_mm"] == 0.0  # the JSON is unchanged
    report = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "| uniform tolerance held | none: the frame itself does not check |" in report
    assert "±0.000 mm" not in report


def test_batch_table_says_none_for_frames_that_do_not_check(tmp_path):
    """The batch table's column showed "±0.000 mm / ±0.0000 deg" for every infeasible job."""
    far = write(tmp_path, FAR, "far.yaml")
    r = run("check", far, JOBS / "paper-5x6.yaml", PLATE, "--jobs", "1")
    assert r.exit_code == 1, r.output
    rows = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ".yaml " in ln}
    for name in ("far.yaml", "paper-5x6.yaml"):
        row = next(v for k, v in rows.items() if k.endswith(name))
        assert "±0.000" not in row and " NO " in row and " none " in row, row


def test_a_tolerance_at_the_ceiling_says_it_may_hold_more():
    """The bisection looks no further than ±100 mm: "+-100.000 mm" read as a measurement."""
    r = run("check", PLATE, "--max-rows", "1")
    assert r.exit_code == 0, r.output
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("tolerance held"))
    assert line.startswith("tolerance held: +-100.000 mm")
    assert "the most looked for" in line
    doc = json.loads(run("check", PLATE, "--json").stdout)
    assert doc["tolerance"]["beyond_mm"] is None and doc["tolerance"]["held_mm"] == 100.0
    batch = run("check", PLATE, JOBS / "paper-5x6.yaml", "--jobs", "1")
    row = next(ln for ln in batch.stdout.splitlines() if "plate-96-kr6.yaml" in ln)
    assert "≥ ±100.000 mm" in row, row


def test_a_measured_tolerance_keeps_its_plain_line(tmp_path):
    """Not at the ceiling, not failing at zero error: the line is as before."""
    job = write(tmp_path, SMALL_RACK)
    r = run("check", job)
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("tolerance held"))
    assert line.startswith("tolerance held: +-") and "first failure beyond it: (" in line
    assert "most looked for" not in line and "does not check" not in line


# ---------------------------------------------------------------------------- export's date


@pytest.mark.parametrize("source", ["plate-96-kr6.yaml", "cell-2-stations-fixed-base.yaml"])
def test_export_writes_the_same_bytes_twice_and_dates_them_with_stamp(tmp_path, source):
    """``optimize --export`` writes "generated: not stamped" unless --stamp (two runs, the
    same bytes, as the README promises for CI); ``cellplace export`` always wrote the time
    of the run, so every export of an unchanged job differed. It now takes --stamp too."""
    job = JOBS / source
    if source.startswith("cell"):  # its start frames do not check: export its optimum
        out = tmp_path / "opt"
        assert run("optimize", job, "--out", out, "--no-plots", "--no-timing").exit_code == 0
        job = out
    first, second, stamped = (tmp_path / n for n in ("a", "b", "c"))
    for folder in (first, second):
        r = run("export", job, "--format", "krl", "--out", folder)
        assert r.exit_code == 0, r.output
    names = sorted(p.name for p in first.iterdir())
    assert names and names == sorted(p.name for p in second.iterdir())
    for name in names:
        text = (first / name).read_text(encoding="utf-8")
        assert text == (second / name).read_text(encoding="utf-8")
        assert "; generated: not stamped (export --stamp adds the date)" in text
    assert run("export", job, "--format", "krl", "--out", stamped, "--stamp").exit_code == 0
    for name in names:
        text = (stamped / name).read_text(encoding="utf-8")
        assert re.search(r"^; generated: \d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ$", text, re.M), name


# ---------------------------------------------------------------------------- the JSON Schema


@pytest.mark.parametrize(
    "edit, path, fragment",
    [
        (("tcp2slot", "tcp2slots"), [], "'tcp2slots' was unexpected"),
        (("variables", "varables"), ["optimize"], "'varables' was unexpected"),
        (("frame", "frme"), [], "'frme' was unexpected"),
    ],
)
def test_schema_errors_name_the_misspelt_key_of_a_job(edit, path, fragment):
    """An editor shows the schema's best error. With a oneOf of job and cell, a misspelt
    ``tcp2slots`` was reported as "'bounds', 'variables' were unexpected" in ``optimize``
    (the cell branch's complaint); the job's own branch now decides."""
    jsonschema = pytest.importorskip("jsonschema")
    import yaml

    from cellplace.fileschema import job_schema

    data = yaml.safe_load((JOBS / "plate-96-kr6.yaml").read_text(encoding="utf-8"))
    old, new = edit
    holder = data["optimize"] if path == ["optimize"] else data
    holder[new] = holder.pop(old)
    best = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(job_schema()).iter_errors(data))
    assert list(best.absolute_path) == path and fragment in best.message, (list(best.absolute_path), best.message)


def test_schema_errors_name_the_misspelt_key_of_a_cell():
    jsonschema = pytest.importorskip("jsonschema")
    import yaml

    from cellplace.fileschema import job_schema

    data = yaml.safe_load((JOBS / "cell-3-stations.yaml").read_text(encoding="utf-8"))
    data["stations"][1]["tcp2slots"] = data["stations"][1].pop("tcp2slot")
    validator = jsonschema.Draft202012Validator(job_schema())
    best = jsonschema.exceptions.best_match(validator.iter_errors(data))
    assert list(best.absolute_path) == ["stations", 1] and "'tcp2slots' was unexpected" in best.message
    assert not validator.is_valid([]) and not validator.is_valid("robot: x")  # not a mapping: refused


# ---------------------------------------------------------------------------- report.md wording


def test_report_of_a_feasible_c0_says_the_search_was_skipped_not_scored(tmp_path):
    """C0 feasible with ``nearest``: nothing can be nearer, so the global stage is skipped.
    report.md said "2048 candidate frames scored ... Global stage skipped" and "feasible
    (1 starts)"."""
    job = write(tmp_path, SMALL_RACK + "optimize: {variables: [x, y]}\n")
    out = tmp_path / "out"
    r = run("optimize", job, "--out", out, "--no-plots", "--no-timing")
    assert r.exit_code == 0, r.output
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "| verdict | feasible (from 1 run (C0)) |" in report
    assert "candidate frames scored" not in report
    assert "Global stage skipped: C0 is feasible" in report and "its budget: 2048 candidate frames" in report
    other = run("optimize", JOBS / "paper-5x6.yaml", "--out", tmp_path / "paper", "--no-plots", "--no-timing")
    assert other.exit_code == 0
    paper = (tmp_path / "paper" / "report.md").read_text(encoding="utf-8")
    assert "2048 candidate frames scored (seed 0)" in paper and "Global stage skipped" not in paper
    # the paper job runs C0, the global stage's starts and the ball round's: a plural count
    assert re.search(r"\| verdict \| feasible \(from (\d+) runs \(C0, \d+ starts, \d+ in the ball round\)\) \|", paper)
    assert int(re.search(r"feasible \(from (\d+) runs", paper).group(1)) > 1


# ---------------------------------------------------------------------------- an optimum on the edge


EDGE = """\
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 150]}
box: {layout: grid, counts: [2, 3], spacing: [20, 20]}
tcp2slot: {abc: [0, 180, 0]}
frame: {xyz: [900, -100, 0]}
optimize: {variables: [x, y], search: {starts: 0}}
"""


def test_an_optimum_holding_under_a_millimetre_says_how_to_ask_for_room(tmp_path):
    """``nearest`` puts the box on the edge of the feasible region: the designer read
    "feasible: yes" and "+-0.011 mm" without seeing that placing the box by hand breaks
    it. A note now names the cure (a requested tolerance or the robust objective)."""
    job = write(tmp_path, EDGE)
    r = run("optimize", job, "--no-timing")
    assert r.exit_code == 0, r.output
    doc = json.loads(run("optimize", job, "--json", "--no-timing").stdout)
    held = doc["tolerance"]["held_mm"]
    assert 0 <= held < 1 and doc["verdict"] == "feasible"  # the job is on the edge, as intended
    note = next(ln for ln in r.stdout.splitlines() if ln.startswith("note: the optimum holds"))
    assert f"+-{held:.3f} mm" in note and "optimize: tolerance" in note and "--objective robust" in note


def test_no_edge_note_with_room_a_request_or_robust(tmp_path):
    roomy = write(tmp_path, EDGE.replace("[900, -100, 0]", "[400, -100, 0]"), "roomy.yaml")
    asked = write(
        tmp_path,
        EDGE.replace("search: {starts: 0}}", "search: {starts: 0}, tolerance: {xyz: [1, 1, 1]}}"),
        "asked.yaml",
    )
    for path in (roomy, asked):
        r = run("optimize", path, "--no-timing")
        assert r.exit_code == 0, r.output
        assert "note: the optimum holds" not in r.stdout
    r = run("optimize", write(tmp_path, EDGE, "edge.yaml"), "--no-timing", "--objective", "robust")
    assert "note: the optimum holds" not in r.stdout


# ---------------------------------------------------------------------------- the batch table's "NO 0/38"


def test_batch_table_says_why_a_job_with_every_pose_feasible_fails():
    """``check jobs/*.yaml`` showed ``hex-19.yaml  NO  0/38`` and nothing else: every pose is
    feasible, the job fails on its motion. The reason (JUnit's message) now follows the table."""
    r = run("check", JOBS / "hex-19.yaml", JOBS / "plate-96-kr6.yaml", "--jobs", "1")
    assert r.exit_code == 1, r.output
    lines = r.stdout.splitlines()
    row = next(i for i, ln in enumerate(lines) if ln.startswith(str(JOBS / "hex-19.yaml")))
    assert " NO " in lines[row] and "0/38" in lines[row]
    why = [ln for ln in lines if ln.startswith(f"  {JOBS / 'hex-19.yaml'}: ")]
    assert len(why) == 1 and "motion break" in why[0] and "wrap of joint 3" in why[0], lines
    assert not any(ln.startswith(f"  {JOBS / 'plate-96-kr6.yaml'}") for ln in lines)  # feasible: no line
    assert lines[-1].startswith("2 jobs (check): 1 feasible, 1 infeasible")


# ---------------------------------------------------------------------------- check an optimize --out folder


def test_check_of_an_optimize_out_folder_names_the_result_to_check(tmp_path):
    """``cellplace export out/paper`` takes the folder; ``cellplace check out/paper`` said only
    "expected job files or folders holding *.yaml job files, found none" (its result.yaml is
    skipped in a folder, by design). The message now names the file to give."""
    job = write(tmp_path, SMALL_RACK)
    out = tmp_path / "out" / "rack"
    assert run("optimize", job, "--out", out, "--no-plots", "--no-timing").exit_code == 0
    for command in ("check", "optimize"):
        line = one_line_error(run(command, tmp_path / "out"), "found none")
        assert f"cellplace {command} {out / 'result.yaml'}" in line, line
    empty = tmp_path / "empty"
    empty.mkdir()
    line = one_line_error(run("check", empty), "found none")
    assert "result.yaml" not in line


def test_configuration_auto_in_a_job_says_where_auto_goes(tmp_path):
    """The README shows ``--config auto``; a designer writes ``configuration: auto`` in the job
    and got "unknown configuration 'auto'" with the eight names."""
    text = (JOBS / "plate-96-kr6.yaml").read_text(encoding="utf-8")
    job = write(tmp_path, text.replace("configuration: front-up-noflip", "configuration: auto"))
    line = one_line_error(run("check", job), "configuration:", "--config auto", "0..7")
    assert "unknown configuration" not in line


def test_check_does_not_call_a_box_out_of_reach_one_motion():
    """At the paper job's C0 no pose is in reach; the table said "one motion: largest move
    between neighbours ..." of the virtual robot's joints, a verdict on nothing."""
    r = run("check", JOBS / "paper-5x6.yaml", "--max-rows", "1")
    assert r.exit_code == 1
    assert "motion: not judged (no pose in reach)" in r.stdout
    assert "one motion" not in r.stdout
    near = run("check", JOBS / "plate-96-kr6.yaml", "--max-rows", "1")
    assert "one motion: largest move between neighbours" in near.stdout


def test_a_grasp_without_its_turn_gets_a_hint(tmp_path):
    """``tcp2slot: {xyz: [0, 180, 0]}`` (the angle in the xyz slot) leaves the tool pointing up:
    every pose "out of reach by ..." and nothing said why. A hint names the grasp."""
    text = """\
    robot: kuka-kr6-r700-sixx
    tool: {xyz: [0, 0, 150]}
    box: {layout: grid, counts: [2, 3], spacing: [20, 20]}
    tcp2slot: GRASP
    frame: {xyz: [400, -100, 0]}
    optimize: {variables: [x, y], bounds: {x: [200, 600], y: [-400, 400]}, search: {starts: 0}}
    """
    bad = write(tmp_path, text.replace("GRASP", "{xyz: [0, 180, 0]}"), "bad.yaml")
    good = write(tmp_path, text.replace("GRASP", "{abc: [0, 180, 0]}"), "good.yaml")
    r = run("check", bad, "--max-rows", "1")
    assert r.exit_code == 1
    lines = r.stdout.splitlines()
    assert lines[-2].startswith("hint: every TCP target's z points up") and "tcp2slot: {abc: [0, 180, 0]}" in lines[-2]
    assert lines[-1].startswith("0/6 poses feasible")  # the summary stays the last line
    o = run("optimize", bad, "--no-timing")
    assert o.exit_code == 1 and "hint: every TCP target's z points up" in o.stdout
    for args in (("check", good), ("optimize", good, "--no-timing")):
        assert "hint:" not in run(*args).stdout


CELL_EDGE = """\
robot: kuka-kr10-r1100-sixx
tool: {xyz: [0, 0, 120]}
base: {frame: {xyz: [0, 0, 0]}, variables: [x, y], bounds: {x: [-300, 300], y: [-300, 300]}}
optimize: {search: {starts: 0}}
stations:
  - {name: infeed, box: {layout: grid, counts: [2, 3], spacing: [60, 60]}, tcp2slot: {abc: [0, 180, 0]},
     frame: {xyz: [FAR, -700, 0]}}
  - {name: outfeed, box: {layout: grid, counts: [2, 3], spacing: [60, 60]}, tcp2slot: {abc: [0, 180, 0]},
     frame: {xyz: [700, 400, 100]}}
"""


def test_a_cell_whose_layout_holds_under_a_millimetre_says_so(tmp_path):
    """A movable base (a pedestal, an AGV) placed to 0.01 mm: the cell's summary said
    "robot base tolerance ...: holds ±0.011 mm" among the station lines and "feasible: yes";
    a note now names the frames and how to ask for room."""
    edge = write(tmp_path, CELL_EDGE.replace("FAR", "850"), "edge.yaml")
    r = run("optimize", edge, "--no-timing")
    assert r.exit_code == 0, r.output
    doc = json.loads(run("optimize", edge, "--json", "--no-timing").stdout)
    held = doc["base_tolerance"]["held_mm"]
    assert held < 1, held  # the start is out of reach: the base ends on the edge
    note = next(ln for ln in r.stdout.splitlines() if ln.startswith("note: the layout holds"))
    assert f"robot base +-{held:.3f} mm" in note and "base: tolerance" in note and "optimize: tolerance" in note
    roomy = write(tmp_path, CELL_EDGE.replace("FAR", "600").replace("-700", "-500"), "roomy.yaml")
    r = run("optimize", roomy, "--no-timing")
    assert r.exit_code == 0 and "note: the layout holds" not in r.stdout


# ---------------------------------------------------------------------------- Ctrl-C in a batch on a pool

SLOW = """\
robot: kuka-kr6-r900-sixx
tool: {xyz: [0, 0, 100]}
box: {layout: grid, counts: [30, 30], spacing: [8, 8]}  # ~30 s alone: stopped after ~5-10 s
tcp2slot: {abc: [0, 180, 0]}
frame: {xyz: [700, -100, 0]}
optimize: {variables: [x, y, z], objective: robust, max_seconds: 120}
"""


@pytest.mark.skipif(sys.platform == "win32", reason="process groups and SIGINT are POSIX")
def test_ctrl_c_of_a_batch_on_a_pool_exits_130_without_a_traceback_or_late_files(tmp_path):
    """Ctrl-C (SIGINT to the whole process group) while ``optimize DIR -j 2`` ran: the idle
    worker printed its KeyboardInterrupt traceback; SIGINT to the parent alone (a CI runner's
    cancel) left the workers running: they wrote their folders after the command had exited
    with 130. Now the workers ignore SIGINT and the parent ends them."""
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    (jobs / "a_fast.yaml").write_text(EDGE.replace("[900, -100, 0]", "[400, -100, 0]"), encoding="utf-8")
    (jobs / "b_slow.yaml").write_text(SLOW, encoding="utf-8")
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    for whole_group in (True, False):
        out = tmp_path / f"out-{whole_group}"
        cmd = [sys.executable, "-m", "cellplace", "optimize", str(jobs), "--out", str(out), "-j", "2", "--no-plots"]
        p = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True, text=True
        )
        seen = []
        for line in p.stderr:  # progress lines every 5 s: wait until the fast job is done
            seen.append(line)
            if "1 of 2 jobs done" in line:
                break
        assert not (out / "b_slow").exists(), "the slow job finished before the interrupt: the test proves nothing"
        if whole_group:
            os.killpg(p.pid, signal.SIGINT)
        else:
            p.send_signal(signal.SIGINT)
        rest = p.stderr.read()
        assert p.wait(timeout=60) == 130
        text = "".join(seen) + rest
        assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
        time.sleep(3)  # a worker left running would write its folder now
        assert not (out / "b_slow").exists()
