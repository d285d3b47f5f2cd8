"""Wrist rows on a job's steps that are not close pairs (a change of row; cellplace/optimize/
continuity.py ``MotionPairs.open_steps``, ``OPEN_WRIST``, ``LAZY_WRIST``; issue 9 section 3).

The exact check counts a wrist flip on every step of the visiting order (q4 or q6 swinging more
than 90 deg with the wrist within 10 deg of straight at either end), also where the step is not a
close pair: the jump from the end of one row to the start of the next. The close pairs' rows do
not see those steps, so an optimum may flip the wrist there. The job below (tests/test_wrist_q6.py's
wall, two rows of four positions 60 mm apart) does: q4's close-pair rows only, its optimum swings q4
and q6 by about 116 and 122 deg across the row change next to a straight wrist (q5 2.8 deg) --
"no feasible frame found". The open-step rows (the transfer wrist rows' rule of a cell:
``m(s, p) >= 0``, a smooth max of the swing's room ``s`` and the wrist-bend room ``p`` at each end)
make it one motion; by default they come on lazily, for the problem whose phase needs them. No
timing.
"""

import numpy as np
import pytest
from conftest import patched
from test_optimize_continuity import central_rows
from test_wrist_q6 import Q6_WALL

from cellplace import continuity as ct
from cellplace.check import check
from cellplace.job import load_job
from cellplace.optimize import continuity as oc
from cellplace.optimize import exact_status, optimize_job, problem_from_job
from cellplace.optimize.continuity import (
    FLIP_BEND,
    FLIP_EPS,
    FLIP_TRAVEL,
    MotionPairs,
    continuity_rows,
    missing_wrist_rows,
    with_wrist_rows,
)
from cellplace.units import MM

#: the wall of tests/test_wrist_q6.py as two rows of four positions (60 mm apart), the box 30 mm
#: along the row: the wrist is near straight at the first position of the second row
OPEN_WALL = (
    Q6_WALL.replace("name: wrist-q6-wall", "name: wrist-open-wall")
    .replace("counts: [1, 6]", "counts: [2, 4]")
    .replace("spacing: [30, 30]", "spacing: [60, 30]")
    .replace("xyz: [619.6, -75.0, 351.8]", "xyz: [619.6, -45.0, 351.8]")
)
assert OPEN_WALL.count("[2, 4]") == 1 and "-45.0" in OPEN_WALL

#: (WRIST_Q6, OPEN_WRIST, LAZY_WRIST): q4's close-pair rows only; the open-step rows always; the defaults
RUNS = {"q4": (False, False, False), "open": (False, True, False), "default": (False, False, True)}


def with_flags(q6, open_, lazy, fn):
    return patched(oc, {"WRIST_Q6": q6, "OPEN_WRIST": open_, "LAZY_WRIST": lazy}, fn)


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    path = tmp_path_factory.mktemp("wristopen") / "wall.yaml"
    path.write_text(OPEN_WALL, encoding="utf-8")
    return load_job(path)


@pytest.fixture(scope="module")
def results(wall):
    return {k: with_flags(*f, lambda: optimize_job(wall, report_tolerance=False)) for k, f in RUNS.items()}


def test_defaults_are_lazy():
    assert (oc.WRIST_Q6, oc.OPEN_WRIST, oc.LAZY_WRIST) == RUNS["default"]


def test_open_steps_are_the_row_changes():
    """The positions where a step of the visiting order that is not a close pair ends."""
    grid = MotionPairs.from_grid([(k, m) for k in range(2) for m in range(4)])
    assert grid.open_steps.tolist() == [4]  # (0,3) -> (1,0)
    three = MotionPairs.from_grid([(k, m) for k in range(3) for m in range(3)])
    assert three.open_steps.tolist() == [3, 6]
    assert MotionPairs.from_grid([(0, m) for m in range(6)]).open_steps.size == 0  # one row
    # two operations per position: the steps at one position are close; a step to the next
    # position changes the operation too (op 1 -> op 0: not grid neighbours of one operation),
    # as in the exact check
    idx = [(k, m) for k in range(2) for m in range(2) for _ in range(2)]
    ops = [0, 1] * 4
    assert MotionPairs.from_grid(idx, ops).open_steps.tolist() == [2, 4, 6]
    a, b, close = ct.analysis_pairs(np.array(idx), np.array(ops))
    assert sorted(b[~close].tolist()) == [2, 4, 6] and np.all(b[~close] - a[~close] == 1)
    # a cell (a visiting order of its own): none (its transfers have their own rows)
    cell = MotionPairs(grid.index, grid.operation, grid.close, order=np.arange(8), transfers=np.array([4]))
    assert cell.open_steps.size == 0
    # the same as the global stage's open steps (cellplace.search.open_steps)
    from cellplace import search as gs

    assert gs.open_steps(three.close, 9)[:, 1].tolist() == three.open_steps.tolist()


def test_with_q4_rows_only_the_optimum_flips_at_the_row_change(wall, results):
    r = results["q4"]
    assert not r.feasible
    v = check(wall, box2world=r.frame)
    assert v.all_feasible  # every pose feasible: only the motion fails
    (event,) = v.motion.events
    assert event.kind == "flip" and (event.a, event.b) == (3, 4)  # (0,3) -> (1,0): the row change
    problem = problem_from_job(wall)
    assert tuple(problem.motion.close.tolist()).count([3, 4]) == 0
    assert missing_wrist_rows(problem, r.x) == (False, True)  # the open-step rows are wanted


def test_with_the_open_step_rows_the_optimum_is_one_motion(wall, results):
    r = results["open"]
    assert r.feasible and r.success
    v = check(wall, box2world=r.frame)
    assert v.all_feasible and v.continuous and v.ok
    assert results["q4"].distance < r.distance < results["q4"].distance + 20 * MM
    # the step is no flip: at an end with the wrist near straight both swings are within 90 deg
    q = exact_status(problem_from_job(wall), r.x)[3]
    swing = np.abs(np.remainder(q[4, [3, 5]] - q[3, [3, 5]] + np.pi, 2 * np.pi) - np.pi)
    bent = np.abs(np.sin(q[[3, 4], 4])) >= np.sin(ct.FLIP_Q5)
    assert bent.all() or (swing <= ct.FLIP_SWING).all()


def test_with_the_defaults_the_open_step_rows_come_on(wall, results):
    """The defaults: the phase ends broken at the row change, runs once more from the same start
    with the open-step rows -- the same frame, bit for bit, as with them always on."""
    r = results["default"]
    assert r.feasible and r.success
    assert check(wall, box2world=r.frame).ok
    names = [p["phase"] for p in r.phases]
    assert names[-2:] == ["nearest", "nearest (open-step wrist rows)"]
    np.testing.assert_array_equal(r.x, results["open"].x)
    assert problem_from_job(wall).motion.open_wrist is False


def _smax(s, p, eps):
    return 0.5 * (s + p) + np.sqrt((0.5 * (s - p)) ** 2 + eps**2) - eps


def test_open_step_rows_by_hand(wall, results):
    """The last block of the rows: per open step, (q4 end a, q4 end b, q6 end a, q6 end b) of
    ``m(s, p)``, ``s = (W^2 - d^2) / (2 W)`` (``d`` the short-way swing: q4 and q6 of this robot are
    more than a turn), ``p = (sin^2 theta5 - P^2) / (2 P)`` at that end; without the rows the block
    is not there and the rows before are the same."""
    problem = problem_from_job(wall)
    on = with_wrist_rows(problem, open=True)
    res = problem.evaluate(results["q4"].x)[0]
    g = continuity_rows(on, res, derivatives=False)[0]
    g0 = continuity_rows(problem, res, derivatives=False)[0]
    assert g.size == g0.size + 4
    np.testing.assert_array_equal(g[: g0.size], g0)
    q = res.q
    th5 = problem.robot.theta_from_q(q)[:, 4]
    P = np.sin(FLIP_BEND)
    p = (np.sin(th5[[3, 4]]) ** 2 - P * P) / (2 * P)
    want = []
    for j in (3, 5):
        d = (q[4, j] - q[3, j] + np.pi) % (2 * np.pi) - np.pi
        s = (FLIP_TRAVEL**2 - d**2) / (2 * FLIP_TRAVEL)
        want += [_smax(s, p[0], FLIP_EPS), _smax(s, p[1], FLIP_EPS)]
    np.testing.assert_allclose(g[g0.size :], want, rtol=1e-12, atol=1e-12)
    assert min(want) < -0.05  # the flip of q4's optimum violates them


@pytest.mark.parametrize("which", ["q4", "open"])
def test_rows_jacobian_matches_central_differences(wall, results, which):
    """Every block's Jacobian, the open-step rows (and the q6 rows) included, by central
    differences in the frame; the screened rows' Jacobian the same bits as the full one's rows."""
    problem = with_wrist_rows(problem_from_job(wall), q6=True, open=True)
    x = results[which].x + np.array([0.2, -0.1, 0.3]) * MM
    res = problem.evaluate(x)[0]
    g, J = continuity_rows(problem, res)
    fd = central_rows(problem, x, res, h=1e-7)
    opened = slice(g.size - 4, g.size)
    assert np.abs(fd[opened]).max() > 1.0  # the open-step rows move with the frame
    np.testing.assert_allclose(J, fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())
    rng = np.random.default_rng(3)
    for rows in (np.arange(g.size), rng.permutation(g.size)[:7], np.arange(opened.start, opened.stop)):
        g2, J2 = continuity_rows(problem, res, rows=rows)
        assert np.array_equal(g, g2) and np.array_equal(J[rows], J2)


def test_open_step_row_derivative_through_the_smooth_max(wall):
    """Central differences in the joints themselves (``dq`` the identity) where each row's two
    arguments nearly meet (the swing's room about the wrist's, within the smoothing)."""
    from cellplace.optimize.continuity import _transfer_wrist

    problem = with_wrist_rows(problem_from_job(wall), open=True)
    r = problem.robot
    n = problem.n_poses
    rng = np.random.default_rng(11)
    q = 0.5 * (r.lower + r.upper) + rng.uniform(-0.3, 0.3, (n, 6))
    q[:, 4] = np.radians(rng.uniform(14.0, 22.0, n))
    P = np.sin(FLIP_BEND)
    p = (np.sin(r.theta_from_q(q)[[3, 4], 4]) ** 2 - P * P) / (2 * P)
    for j, pj in ((3, p[0] + 0.002), (5, p[1] - 0.003)):
        q[4, j] = q[3, j] + np.sqrt(FLIP_TRAVEL**2 - 2 * FLIP_TRAVEL * pj)
    steps = problem.motion.open_steps
    dq = np.eye(n * 6).reshape(n * 6, n, 6)
    g, J = _transfer_wrist(problem, q, dq, steps)
    h = 1e-7
    fd = np.empty_like(J)
    for i in range(n * 6):
        e = np.zeros(n * 6)
        e[i] = h
        fd[:, i] = (
            _transfer_wrist(problem, q + e.reshape(n, 6), None, steps)[0]
            - _transfer_wrist(problem, q - e.reshape(n, 6), None, steps)[0]
        ) / (2 * h)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)
    assert np.count_nonzero(np.abs(J) > 1e-9) >= 8  # both ends and both arguments contribute


def test_rows_jacobian_with_per_pose_tool_angles(write_file):
    """A job with per-pose tool angles (an off-axis ``tool_axis: free``): the open-step rows' (and
    the q6 rows') frame and angle columns against central differences; an open step's row has
    the angle columns of its two poses only."""
    from conftest import weiss_with_limits
    from test_toolaxis_motion import JOB, OFFSET_TOOL, _fd_jacobian

    write_file("tight.yaml", weiss_with_limits([-180] * 5 + [-20], [180] * 5 + [20]))
    text = JOB.format(axis="free", tool=OFFSET_TOOL, x=350, y=-125, z=0, a=70, k=3, m=4, extra="")
    problem = with_wrist_rows(problem_from_job(load_job(write_file("job.yaml", text))), q6=True, open=True)
    assert problem.motion.open_steps.tolist() == [4, 8]
    rng = np.random.default_rng(5)
    x = problem.start().copy()
    x[:3] = (0.6, -0.1, 0.02)
    sl = problem.layout.angle_slice
    x[sl] = x[sl] + rng.uniform(-0.3, 0.3, x[sl].shape)
    res, _ = problem.evaluate(x)
    g, J = continuity_rows(problem, res)
    assert not isinstance(J, np.ndarray)  # sparse (CSR), as the other rows with the angles

    def rows(xx):
        r = problem.evaluate(xx, derivatives=False, reference=res.q)[0]
        return continuity_rows(problem, r, derivatives=False)[0]

    dense = J.toarray()
    np.testing.assert_allclose(dense, _fd_jacobian(rows, x), atol=2e-5)
    opened = dense[g.size - 8 :]  # two open steps x (q4, q6) x (end a, end b)
    angles = opened[:, sl]
    assert np.abs(angles).max() > 1e-3
    for k, step in enumerate([4, 8]):
        cols = np.flatnonzero(np.abs(angles[4 * k : 4 * k + 4]).sum(axis=0))
        assert set(cols.tolist()) <= {step - 1, step}  # the angles of the step's two poses
