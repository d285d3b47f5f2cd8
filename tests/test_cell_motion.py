"""One motion for cells (issue 11): the whole cell's poses in the visiting order (station by
station in ``order``, each station's poses in its own order), one chart per joint over all
of them, close pairs within each station only.

* the optimiser: ``CellProblem.motion`` (continuity rows in the shared phases, the exact check
  demanding one motion), its rows' analytic Jacobian against central differences through
  base and station variables (a visiting order that differs from the stacking order);
* the check: a break between two stations found and named (text, JSON, exit code);
* the keys: on by default, ``optimize: continuity: false`` turns it off.

Every verdict is the exact analysis (:func:`cellplace.continuity.continuity`), outside the
solver. SI inside (m, rad); no timing.
"""

import json
import textwrap
from dataclasses import replace

import numpy as np
import pytest
from conftest import JOBS

from cellplace import continuity as ct
from cellplace import transforms as tf
from cellplace.cell import cell_problem, check_cell, check_result, optimize_cell_job, parse_cell
from cellplace.cli import cli
from cellplace.job import load_job
from cellplace.optimize import optimize, problem_from_job
from cellplace.optimize.cell import CellProblem, StationSpec
from cellplace.optimize.continuity import MotionContinuity, continuity_rows, motion_ok
from cellplace.optimize.problem import exact_status

HEAD = """\
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
"""

#: a fixed 2 x 2 station and a 3 x 3 tray free in x, y, z that starts feasible at every pose
#: but straddles the straight-wrist radius (its wrist flips between neighbours)
FLIP = """\
optimize: {{objective: nearest{extra}}}
order: [fixed, tray]
stations:
  - name: fixed
    box: {{layout: grid, counts: [2, 2], spacing: [50, 50]}}
    tcp2slot: {{abc: [0, 180, 0]}}
    frame: {{xyz: [350, -300, 0]}}
  - name: tray
    box: {{layout: grid, counts: [3, 3], spacing: [50, 50]}}
    tcp2slot: {{abc: [0, 180, 0]}}
    frame: {{xyz: [200, 100, 0]}}
    optimize: {{variables: [x, y, z], bounds: {{x: [-1000, 1000], y: [-1000, 1000], z: [-300, 300]}}}}
"""

#: two fixed stations behind the robot on either side of joint 1's stop (+-170 deg): each
#: station alone is one motion, the step from a to b turns joint 1 the long way round
ACROSS = """\
optimize: {{objective: nearest{extra}}}
order: [a, b]
stations:
  - name: a
    box: {{layout: list, positions: [[0, 0], [0, 40]]}}
    tcp2slot: {{abc: [0, 180, 0]}}
    frame: {{xyz: [-423, 154, 0], abc: [0, 0, 0]}}
  - name: b
    box: {{layout: list, positions: [[0, -40], [0, 0]]}}
    tcp2slot: {{abc: [0, 180, 0]}}
    frame: {{xyz: [-423, -154, 0], abc: [0, 0, 0]}}
"""

#: ACROSS with b tied to a (a fixed offset): stacked a then b whatever the visiting order
TIED = ACROSS.replace(
    "frame: {{xyz: [-423, -154, 0], abc: [0, 0, 0]}}", "relative_to: a\n    frame: {{xyz: [0, -308, 0]}}"
)


def _cell(body, extra="", name="c.yaml"):
    return parse_cell(HEAD + textwrap.dedent(body.format(extra=extra)), file=name)


def _json(runner, *args):
    res = runner.invoke(cli, [*args, "--json"])
    return res.exit_code, json.loads(res.output)


def test_default_on_and_the_key_turns_it_off():
    on = _cell(FLIP)
    assert on.optimize.continuity and all(s.job.optimize.continuity for s in on.stations)
    problem = cell_problem(on)
    assert problem.motion is not None and problem.motion.close.shape[1] == 2
    off = _cell(FLIP, extra=", continuity: false")
    assert not off.optimize.continuity and not any(s.job.optimize.continuity for s in off.stations)
    assert cell_problem(off).motion is None
    # the station checks and the cell's record follow the key
    assert all(r.motion_required for r in check_cell(on).results) and check_cell(on).motion_required
    assert not any(r.motion_required for r in check_cell(off).results) and not check_cell(off).motion_required


def test_close_pairs_stay_inside_each_station():
    problem = cell_problem(_cell(FLIP))
    pairs = problem.motion.close
    station = np.concatenate([np.full(s.stop - s.start, i) for i, s in enumerate(problem.slices)])
    assert pairs.size and np.all(station[pairs[:, 0]] == station[pairs[:, 1]])
    # 2 x 2 and 3 x 3 grids, one operation: 4 + 12 neighbour pairs, nothing across
    assert pairs.shape[0] == 4 + 12


def test_per_pose_optimum_breaks_and_the_one_motion_optimum_does_not():
    """The tray starts feasible at every pose but its wrist flips between neighbours: per pose
    (continuity: false) the start is the optimum, with the flips; with the default the
    optimiser moves the tray off the straight-wrist radius, and the exact analysis of the
    whole cell (check) finds one motion there."""
    free_cell = _cell(FLIP, extra=", continuity: false")
    free = optimize_cell_job(free_cell, tolerance=False)
    assert free.feasible and free.result.distance == pytest.approx(0.0, abs=1e-9)  # the start
    strict_cell = _cell(FLIP)
    at_free = check_cell(strict_cell, free.base2world, free.station2world)
    assert at_free.n_feasible == at_free.n and not at_free.continuous and not at_free.feasible
    assert any(e.kind == "flip" for e in at_free.motion.events)
    problem = cell_problem(strict_cell)
    assert not problem.exact(free.result.x)[0] and all(p[0] for p in problem.station_status(free.result.x))

    out = optimize_cell_job(strict_cell, tolerance=False)
    assert out.feasible and out.result.feasible
    after = check_result(strict_cell, out)
    assert after.feasible and after.continuous and all(after.verified)
    assert all(r.continuous for r in after.results)
    assert out.result.distance > free.result.distance + 0.01  # one motion costs distance (82.6 mm)
    # the optimiser's exact check is the check's analysis
    assert problem.exact(out.result.x)[0] and motion_ok(problem, problem.exact(out.result.x)[3])


def test_break_across_stations_is_found_and_named(runner, tmp_path):
    path = tmp_path / "across.yaml"
    path.write_text(HEAD + textwrap.dedent(ACROSS.format(extra="")))
    cell = _cell(ACROSS)
    checked = check_cell(cell)
    # every pose feasible, each station alone one motion: the break is the step from a to b
    assert checked.n_feasible == checked.n and all(checked.verified) and all(r.continuous for r in checked.results)
    assert not checked.continuous and not checked.feasible
    (event,) = checked.motion.events
    assert event.kind == "wrap" and event.joints == (0,) and event.travel[0] > np.pi
    assert checked.motion_poses[event.a] == (0, 1) and checked.motion_poses[event.b] == (1, 0)
    assert "wrap of joint 1 between a (1,0) and b (0,0)" in event.text
    code, doc = _json(runner, "check", str(path))
    assert code == 1 and not doc["feasible"]
    m = doc["motion"]
    assert m["required"] and not m["continuous"] and m["events"][0]["stations"] == ["a", "b"]
    assert m["events"][0]["poses"] == [1, 0] and m["events"][0]["joints"] == [1]
    assert m["between_stations"][0]["from"] == "a" and m["between_stations"][0]["travel"][0] > 180
    assert all(s["feasible"] and s["motion"]["continuous"] and s["motion"]["required"] for s in doc["stations"])
    res = runner.invoke(cli, ["check", str(path)])
    assert res.exit_code == 1 and "motion: 1 motion breaks: wrap of joint 1 between a (1,0) and b (0,0)" in res.output
    # the same with continuity: false: a warning, exit 0
    path.write_text(HEAD + textwrap.dedent(ACROSS.format(extra=", continuity: false")))
    code, doc = _json(runner, "check", str(path))
    assert code == 0 and doc["feasible"] and not doc["motion"]["required"] and not doc["motion"]["continuous"]
    res = runner.invoke(cli, ["check", str(path)])
    assert res.exit_code == 0 and "warning only" in res.output


def test_the_optimisers_exact_check_agrees_with_check_across_stations():
    """A visiting order (b first) other than the stacking order (b is tied to a: a first): the
    optimiser's exact check (CellProblem.exact, along MotionPairs.order) and check's analysis
    of the cell agree."""
    cell = _cell(TIED.replace("order: [a, b]", "order: [b, a]"))
    assert [s.name for s in cell.stations] == ["a", "b"] and cell.visit == [1, 0]
    problem = cell_problem(cell)
    assert problem.motion.order is not None and list(problem.motion.order) == [2, 3, 0, 1]
    x = problem.start()
    checked = check_cell(cell)
    assert problem.exact(x)[0] == checked.feasible
    assert not checked.continuous and "between b (1,0) and a (0,0)" in checked.motion.events[0].text
    # the order matters: in the stacking order the step is a -> b (poses 1 -> 2) instead
    q = problem.exact(x)[3]
    a_first = ct.continuity(q, cell.robot.lower, cell.robot.upper, problem.motion.index, problem.motion.operation)
    assert [(e.a, e.b) for e in a_first.events] == [(1, 2)]


def _tied_cell():
    """Base free in every variable, a station free in every variable, a tied one and a visiting
    order that is not the stacking order."""
    return _cell(
        """\
        base:
          frame: {{xyz: [0, 0, 0]}}
          variables: [x, y, z, a, b, c]
        optimize: {{objective: nearest{extra}}}
        order: [tied, fixed, tray]
        stations:
          - name: fixed
            box: {{layout: grid, counts: [2, 3], spacing: [50, 50]}}
            tcp2slot: {{abc: [0, 180, 0]}}
            operations: [{{name: approach, offset: {{xyz: [0, 0, -40]}}}}, {{name: pick}}]
            frame: {{xyz: [350, -300, 0]}}
          - name: tray
            box: {{layout: grid, counts: [3, 3], spacing: [50, 50]}}
            tcp2slot: {{abc: [0, 180, 0]}}
            frame: {{xyz: [200, 100, 0], abc: [10, 4, -3]}}
            optimize: {{variables: [x, y, z, a, b, c]}}
          - name: tied
            relative_to: tray
            box: {{layout: grid, counts: [2, 2], spacing: [40, 40]}}
            tcp2slot: {{abc: [0, 180, 0]}}
            frame: {{xyz: [0, 250, 20], abc: [30, 0, 0]}}
        """
    )


def test_cell_continuity_rows_match_central_differences():
    cell = _tied_cell()
    problem = cell_problem(cell)
    assert problem.motion.order is not None  # tied first: not the stacking order (tray, tied, fixed)
    k = problem.n_vars
    assert k == 12
    x = problem.start() + 0.02 * np.sin(np.arange(k) + 0.3)
    res, _ = problem.evaluate(x)
    g, J = continuity_rows(problem, res)
    assert J.shape == (g.size, k) and np.all(np.isfinite(J)) and g.size > 0
    h = 1e-6
    fd = np.empty_like(J)
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        gp = continuity_rows(problem, problem.evaluate(x + e, derivatives=False, reference=res.q)[0], False)[0]
        gm = continuity_rows(problem, problem.evaluate(x - e, derivatives=False, reference=res.q)[0], False)[0]
        fd[:, i] = (gp - gm) / (2 * h)
    scale = np.abs(fd).max()
    assert scale > 0
    for i in range(k):  # every base and station variable moves some row
        assert np.abs(fd[:, i]).max() > 1e-3 * scale, problem.layout.names[i]
    np.testing.assert_allclose(J, fd, atol=1e-5 * scale, rtol=1e-4)
    g2, J2 = MotionContinuity().values(problem, res, x)
    assert np.array_equal(g, g2) and np.array_equal(J, J2)


def test_transfer_rows_follow_the_visiting_order():
    """The rows of a step from one station to the next go along the visiting order: the same
    stacked poses (a, then b tied to it) visited a first or b first. Joint 1 sits at about
    +-160 deg (a on one side of its stop, b on the other): the chart of a joint of less than
    a turn goes on across the transfer (every chart row holds: each station is in limits),
    and the transfer row of joint 1, ``(S^2 - d^2) / (2 S)`` with ``d`` the move of its
    in-limit value, is violated either way (the long way round, over 300 deg)."""
    from cellplace.optimize.continuity import TRANSFER

    ab = cell_problem(_cell(TIED))
    ba = cell_problem(_cell(TIED.replace("order: [a, b]", "order: [b, a]")))
    assert ab.motion.order is None and list(ba.motion.order) == [2, 3, 0, 1]
    assert list(ab.motion.transfers) == list(ba.motion.transfers) == [2]
    x = ab.start()
    res_ab, _ = ab.evaluate(x)
    res_ba, _ = ba.evaluate(x)
    np.testing.assert_array_equal(res_ab.q, res_ba.q)  # the same stacked poses
    q1 = res_ab.q[:, 0]
    assert np.all(np.abs(np.degrees(q1)) > 150) and np.sign(q1[0]) == -np.sign(q1[2])
    n = ab.n_poses
    r = ab.robot
    joints = np.flatnonzero(r.upper - r.lower <= 2 * np.pi + 1e-9)
    narrow = joints[(r.upper - r.lower)[joints] < 2 * np.pi - 1e-9]
    assert narrow[0] == 0
    g_ab = continuity_rows(ab, res_ab, derivatives=False)[0]
    g_ba = continuity_rows(ba, res_ba, derivatives=False)[0]
    assert np.all(g_ab[: n * joints.size] > 0) and np.all(g_ba[: n * joints.size] > 0)  # chart rows hold
    # the transfer rows are the last ones, one per narrow joint: hand-worked for joint 1
    for g, (i, j) in ((g_ab, (1, 2)), (g_ba, (3, 0))):
        d = q1[j] - q1[i]  # in-limit values (+-170 deg: q itself)
        assert abs(d) > np.radians(300)
        assert g[-narrow.size] == pytest.approx((TRANSFER**2 - d**2) / (2 * TRANSFER), rel=1e-12)
        assert g[-narrow.size] < 0
    # and the exact check agrees: not one motion in either order
    assert not ab.exact(x)[0] and not ba.exact(x)[0]


def test_one_station_motion_is_the_jobs():
    """A one-station cell with continuity has the job's motion: the same rows (chart, travel,
    wrist; no transfer), the same Jacobian, the same exact verdict."""
    tray = load_job(JOBS / "tray-7x9-kr6-edge.yaml")
    job = problem_from_job(tray)
    assert job.motion is not None
    xyz, abc = tf.xyzabc_from_frame(tray.box2world)
    p0 = np.concatenate([xyz, abc])
    st = StationSpec("tray", tray.slot2box, tray.configuration, p0, job.var, job.bounds, index=tray.index)
    one = CellProblem(tray.robot, tray.tool, np.zeros(6), (), np.zeros((0, 2)), [st], job.angle_scale, continuity=True)
    assert one.motion.transfers.size == 0 and one.motion.order is None
    np.testing.assert_array_equal(one.motion.close, job.motion.close)
    free = problem_from_job(replace(tray, optimize=replace(tray.optimize, continuity=False)))
    x = optimize(free, report_tolerance=False).x  # the per-pose optimum: 7 wrist flips
    a, _ = job.evaluate(x)
    b, _ = one.evaluate(x)
    ga, Ja = continuity_rows(job, a)
    gb, Jb = continuity_rows(one, b)
    np.testing.assert_allclose(gb, ga, atol=1e-12)
    np.testing.assert_allclose(Jb, Ja, atol=1e-10)
    assert exact_status(job, x)[0] == one.exact(x)[0] is False
    assert free.motion is None and exact_status(free, x)[0]  # feasible per pose


def test_batch_and_optimize_name_the_cells_motion(runner, tmp_path):
    """A batch outcome of the ACROSS cell fails on its motion (every pose feasible) and says so
    first; ``optimize`` of the FLIP cell prints the whole cell's motion line and report.md has it."""
    from cellplace.batch import outcome_from_cell_check

    outcome = outcome_from_cell_check("across.yaml", check_cell(_cell(ACROSS)))
    assert outcome.code == 1 and outcome.n_failing == 0
    assert outcome.failing[0].startswith("motion: wrap of joint 1 between a (1,0) and b (0,0)")
    assert outcome.summary.startswith("1 motion breaks: wrap of joint 1")
    off = outcome_from_cell_check("across.yaml", check_cell(_cell(ACROSS, extra=", continuity: false")))
    assert off.code == 0 and not any(f.startswith("motion:") for f in off.failing)
    path = tmp_path / "flip.yaml"
    path.write_text(HEAD + textwrap.dedent(FLIP.format(extra="")))
    res = runner.invoke(cli, ["optimize", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "motion: one motion over 2 stations" in res.output
    report = (tmp_path / "out" / "report.md").read_text()
    assert "Motion (every station in visiting order): one motion over 2 stations" in report
    # the start is feasible per pose but not one motion: check of the file says so (exit 1)
    res = runner.invoke(cli, ["check", str(path)])
    assert res.exit_code == 1 and "motion: 3 motion breaks: wrist flip between tray" in res.output


def test_a_bad_continuity_value_is_one_line_error(runner, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(HEAD + textwrap.dedent(FLIP.format(extra=", continuity: maybe")))
    res = runner.invoke(cli, ["check", str(path)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert str(path) in line and "optimize.continuity" in line


def test_api_report_of_a_cell_names_its_motion():
    import cellplace as cp

    report = cp.check_job(_cell(ACROSS))
    assert not report.feasible and all(st.feasible for st in report.stations)
    assert report.summary.startswith("1 motion breaks: wrap of joint 1 between a (1,0) and b (0,0)")
    assert cp.check_job(_cell(ACROSS, extra=", continuity: false")).feasible
