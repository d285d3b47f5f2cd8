"""The global stage (cellplace/search.py): design, scoring, starts, polish, process pool, and
the hard job on which the local optimiser alone fails."""

import dataclasses
import functools
import os
import subprocess
import sys
import textwrap
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from cellplace import kinematics as kin
from cellplace import search as gs
from cellplace import transforms as tf
from cellplace.job import load_job
from cellplace.optimize import exact_status, feasible_many, optimize, problem_from_job
from cellplace.robot import load_robot
from cellplace.virtual import solve_branch

ROOT = Path(__file__).resolve().parent.parent
HARD = ROOT / "jobs" / "grid-20x20-kr6-front.yaml"
DEG = np.pi / 180


@pytest.fixture(scope="module")
def hard():
    job = load_job(HARD)
    # the per-pose problem: these tests are of the per-pose score (the motion term: tests/test_continuity.py)
    return job, dataclasses.replace(problem_from_job(job), motion=None)


def stage_args(problem):
    """The plain arrays global_starts takes, from a Problem."""
    return dict(
        robot=problem.robot,
        configuration=problem.configuration,
        flange2box=problem.slot2box @ tf.invert(problem.tool),
        world2base=tf.invert(problem.base2world),
        p0=problem.p0,
        var=problem.var,
        bounds=None if not np.isfinite(problem.bounds).any() else problem.bounds,
        angle_scale=problem.angle_scale,
        margins=problem.joint_margins(),
    )


@pytest.fixture(scope="module")
def hard_starts(hard):
    _, problem = hard
    return gs.global_starts(**stage_args(problem))


# ---------------------------------------------------------------------------------------
# limit violation


def test_limit_violation_by_hand():
    lower = np.array([-170, -190, -120, -185, -120, -350]) * DEG
    upper = np.array([170, 45, 156, 185, 120, 350]) * DEG
    margins = np.full(6, 5 * DEG)
    q = (
        np.array(
            [
                [168, 60, 0, 0, 0, 349],  # joint 1 3 deg into the margin; joint 2 15 deg beyond +45
                [-180, -200, 153, 200, -118, 0],  # j1 at 180 = 15 deg past 165; j2 -200: 10 past -190 (+5)
            ]
        )
        * DEG
    )
    v = gs.limit_violation(q, lower, upper, margins) / DEG
    expected = np.array(
        [
            [3, 20, 0, 0, 0, 0],
            [15, 15, 2, 0, 3, 0],  # j4 200 = -160 (inside +-180); j6 +-350 never violated
        ]
    )
    assert np.allclose(v, expected, atol=1e-9)


def test_limit_violation_is_wrap_aware():
    lower, upper = np.full(6, -np.pi), np.full(6, np.pi)
    q = np.full((3, 6), 0.0)
    q[:, 0] = [np.pi - 0.01, -np.pi + 0.01, 3 * np.pi - 0.01]  # 2*pi-equivalents: same violation
    v = gs.limit_violation(q, lower, upper, np.full(6, 0.05))
    assert np.allclose(v[:, 0], 0.04) and np.all(v[:, 1:] == 0)


# ---------------------------------------------------------------------------------------
# scoring


def reference_score(robot, s, flange2box, world2base, P, margins):
    """Independent: the eight-branch transform per candidate, plain beyond-limit distances."""
    out = []
    for p in P:  # a loop over candidates: fine in a test
        C = tf.frame_from_xyzabc(p[:3], p[3:])
        F = world2base @ C @ flange2box
        res = kin.solve(robot, F)
        q = robot.wrap_into_limits(res.q[:, s])
        lo, hi = robot.lower + margins, robot.upper - margins
        beyond = np.maximum(np.maximum(lo - q, q - hi), 0.0) * robot.limited  # full-circle joints: never
        out.append(np.sum(res.v[:, s] ** 2 + res.lateral[:, s] ** 2) + np.sum(beyond**2))
    return np.array(out)


def test_score_matches_an_independent_computation(hard):
    _, problem = hard
    a = stage_args(problem)
    P = gs.candidate_design(a["p0"], a["var"], None, 200, 3, a["robot"], a["flange2box"], a["world2base"])
    S = a["flange2box"][::7]
    got = gs.score_candidates(a["robot"], 0, S, a["world2base"], P, a["margins"])
    want = reference_score(a["robot"], 0, S, a["world2base"], P, a["margins"])
    assert np.allclose(got, want, rtol=1e-9, atol=1e-15)
    assert (got > 0).any() and (got == 0).any()  # the design has feasible and infeasible rows


def test_score_zero_exactly_when_feasible(hard):
    _, problem = hard
    a = stage_args(problem)
    P = gs.candidate_design(a["p0"], a["var"], None, 300, 5, a["robot"], a["flange2box"], a["world2base"])
    score = gs.score_candidates(a["robot"], 0, a["flange2box"], a["world2base"], P, a["margins"])
    ok = feasible_many(problem, P)
    assert ok.sum() >= 5 and (~ok).sum() >= 5
    assert np.array_equal(score == 0, ok)


def test_score_does_not_depend_on_blocking(hard):
    _, problem = hard
    a = stage_args(problem)
    P = gs.candidate_design(a["p0"], a["var"], None, 9, 1, a["robot"], a["flange2box"], a["world2base"])
    args = (a["robot"], 0, a["flange2box"], a["world2base"])
    batch = gs.score_candidates(*args, P, a["margins"])
    alone = np.array([gs.score_candidates(*args, p[None], a["margins"])[0] for p in P])
    assert np.array_equal(batch, alone)  # bit for bit: each candidate summed on its own
    small = gs.score_candidates(*args, P, a["margins"], block_poses=1000)  # 2 candidates a block
    assert np.array_equal(batch, small)
    split = gs.score_candidates(*args, P, a["margins"], block_poses=150)  # poses of one candidate split
    assert np.allclose(batch, split, rtol=1e-12)


def test_score_memory_is_bounded(hard):
    _, problem = hard
    a = stage_args(problem)
    P = np.tile(a["p0"], (600, 1))  # 600 x 400 = 240,000 poses: ~220 MB if solved in one go
    P[:, 0] += np.linspace(-0.5, 0.0, 600)
    tracemalloc.start()
    try:
        gs.score_candidates(a["robot"], 0, a["flange2box"], a["world2base"], P, a["margins"])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100e6, f"peak {peak / 1e6:.0f} MB"


def test_spread_subset_takes_the_corners():
    xyz = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0), indexing="ij"), -1).reshape(-1, 2)
    idx = gs.spread_subset(xyz, 4)
    assert sorted(map(tuple, xyz[idx].astype(int))) == [(0, 0), (0, 9), (9, 0), (9, 9)]
    assert np.array_equal(gs.spread_subset(xyz, 500), np.arange(100))


# ---------------------------------------------------------------------------------------
# the design


def test_design_with_bounds():
    p0 = np.array([0.3, 0.2, 0.0, 0.1, 0.0, 0.0])
    var = (0, 1, 2, 3)
    bounds = np.array([[-1, 1], [-0.5, 0.5], [0, 0.2], [-np.pi, np.pi]])
    P = gs.candidate_design(p0, var, bounds, 256, seed=7)
    assert P.shape == (256, 6) and np.array_equal(P[0], p0)
    X = P[1:, list(var)]
    assert np.all((X >= bounds[:, 0]) & (X <= bounds[:, 1]))
    assert np.all(P[:, 4:] == 0.0)  # fixed tilts keep C0's
    for i in range(4):  # a space-filling design: every quarter of every range is visited
        u = (X[:, i] - bounds[i, 0]) / (bounds[i, 1] - bounds[i, 0])
        assert np.all(np.bincount(np.minimum((u * 4).astype(int), 3), minlength=4) >= 50)
    assert np.array_equal(P, gs.candidate_design(p0, var, bounds, 256, seed=7))  # deterministic
    assert not np.array_equal(P, gs.candidate_design(p0, var, bounds, 256, seed=8))


@pytest.mark.parametrize("config", [0, 1])
def test_shell_design_puts_the_centroid_in_the_workspace(hard, config):
    _, problem = hard
    a = stage_args(problem)
    robot = a["robot"]
    P = gs.candidate_design(
        a["p0"], a["var"], None, 512, 0, robot, a["flange2box"], a["world2base"], configuration=config
    )
    assert np.array_equal(P[0], a["p0"])
    S = a["flange2box"]
    wcp = (S @ robot.geometry.B6_inv)[:, :3, 3]
    centre = S[np.argmin(np.sum((wcp - wcp.mean(0)) ** 2, axis=1))]
    F = a["world2base"] @ tf.frame_from_xyzabc(P[1:, :3], P[1:, 3:]) @ centre
    # the centroid pose's WCP is in the mathematical workspace of every branch with the same
    # shoulder (v = 0); with the other shoulder (WCP 2 a1 = 50 mm nearer or farther) not all
    for s in range(8):
        res = solve_branch(robot, F, s)
        inside = (res.v == 0) & (res.lateral == 0)
        if s & 1 == config:
            assert inside.all()
        else:
            assert not inside.all()
    d = np.remainder(P[1:, 3:] - a["p0"][3:] + np.pi, 2 * np.pi) - np.pi
    assert np.all(np.abs(d[:, 1:]) <= gs.TILT_RANGE + 1e-12)  # tilts near C0's
    # yaw and the azimuth of the box around axis 1 cover the circle
    az = np.arctan2(F[:, 1, 3], F[:, 0, 3])
    assert np.all(np.bincount(((az + np.pi) / (np.pi / 4)).astype(int) % 8, minlength=8) > 30)
    assert np.all(np.bincount(((d[:, 0] + np.pi) / (np.pi / 4)).astype(int) % 8, minlength=8) > 30)


def test_shell_design_needs_the_robot():
    with pytest.raises(ValueError, match="shell"):
        gs.candidate_design(np.zeros(6), (0, 1), None, 10)


# ---------------------------------------------------------------------------------------
# starts and polish


def test_select_starts_distinct_basins():
    X = np.array([[0.0, 0], [0.05, 0], [1.0, 0], [1.02, 0], [2.0, 0]])
    scores = np.array([1.0, 0.5, 2.0, 0.1, 3.0])
    assert gs.select_starts(X, scores, (0, 1), n_starts=5).tolist() == [3, 1, 4]
    assert gs.select_starts(X, scores, (0, 1), n_starts=2).tolist() == [3, 1]
    assert gs.select_starts(X, scores, (0, 1), n_starts=5, min_distance=0.01).tolist() == [3, 1, 0, 2, 4]


def test_select_starts_angles_wrap_and_ties():
    X = np.array([[0.0, np.pi - 0.01], [0.0, -np.pi + 0.01], [0.0, 0.0]])  # (x, a): 0.02 rad apart across +-pi
    assert gs.select_starts(X, np.zeros(3), (0, 3), angle_scale=0.5, n_starts=3).tolist() == [0, 2]
    tie = gs.select_starts(X, np.zeros(3), (0, 3), n_starts=3, tiebreak=np.array([3.0, 1.0, 2.0]))
    assert tie.tolist() == [1, 2]


def test_polish_improves_and_never_worsens():
    target = np.array([0.3, -0.2, 0.5])

    def score(X):
        return np.sum((X - target) ** 2, axis=1)

    X0 = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [1.0, 1.0, -1.0]])
    X, s = gs.polish(score, X0, score(X0), (0, 1, 3), steps=60, step=0.1, angle_scale=1.0)
    assert np.all(s <= score(X0)) and np.allclose(s, score(X))
    assert np.allclose(X, target, atol=1e-3)
    assert np.array_equal(X[1], X0[1])  # already at the minimum: stays


def test_polish_slides_towards_c0_inside_the_feasible_set():
    def score(X):  # zero (feasible) for x >= 1, growing below
        return np.maximum(1.0 - X[:, 0], 0.0) ** 2

    X0 = np.array([[3.0, 0.5]])
    X, s = gs.polish(score, X0, score(X0), (0, 1), steps=80, step=0.2, toward=np.zeros(2))
    assert s[0] == 0 and abs(X[0, 0] - 1.0) < 1e-3 and abs(X[0, 1]) < 1e-3
    X2, _ = gs.polish(score, X0, score(X0), (0, 1), steps=80, step=0.2)  # without C0: nothing to gain
    assert np.array_equal(X2, X0)


# ---------------------------------------------------------------------------------------
# the process pool


def test_map_starts_same_results_in_start_order(hard):
    _, problem = hard
    a = stage_args(problem)
    P = gs.candidate_design(a["p0"], a["var"], None, 12, 0, a["robot"], a["flange2box"], a["world2base"])
    fn = functools.partial(
        gs.score_candidates, a["robot"], 0, a["flange2box"][::5], a["world2base"], margins=a["margins"]
    )
    one = gs.map_starts(fn, P)
    many = gs.map_starts(fn, P, workers=2, chunksize=2)
    assert len(many) == len(P)
    assert all(np.array_equal(x, y) for x, y in zip(one, many))
    assert [float(x[0]) for x in one] == [float(fn(p)[0]) for p in P]


# ---------------------------------------------------------------------------------------
# the hard job


def verified(job, problem, x):
    """Every pose feasible at x, by the eight-branch transform and plain limit comparison."""
    C = problem.box2world(x)
    F = tf.invert(job.base2world) @ C @ job.slot2box @ tf.invert(job.tool)
    res = kin.solve(job.robot, F)
    s = problem.configuration
    q = res.q[:, s]
    return bool(np.all(res.status[:, s] != kin.OUT_OF_REACH) and job.robot.within_limits(q).all())


def test_hard_job_local_optimiser_alone_fails(hard):
    _, problem = hard
    r = optimize(problem)
    assert not r.feasible
    assert r.params[0] < 0  # it ends with the box behind the robot


def test_hard_job_a_start_leads_to_a_feasible_frame(hard, hard_starts):
    job, problem = hard
    plain = optimize(problem)
    starts, scores = hard_starts
    assert starts.shape == (gs.DEFAULT_STARTS, 6) and np.all(np.diff(scores) >= 0)
    found = []
    for x in starts:
        # the local method from the start; phase 2 still measures from C0
        r = optimize(problem, x0=x)
        if r.feasible and verified(job, problem, r.x):
            found.append(problem.distance(r.x))
    assert found, "no start led to a verified feasible frame"
    # nearer C0 than where the plain call ends (1.18 m with one BLAS thread, 1.01 m with two: the
    # local optimiser's path still depends on the thread count, which the wiring of the global stage removes)
    assert min(found) < 0.8 * plain.distance
    assert exact_status(problem, starts[0])[0] == (scores[0] == 0)


def test_hard_job_starts_are_distinct(hard, hard_starts):
    _, problem = hard
    starts, _ = hard_starts
    for i in range(len(starts)):
        d = np.sqrt(np.sum(gs.weighted_delta(starts, starts[i], problem.var, problem.angle_scale) ** 2, axis=1))
        assert np.sum(d < 1e-6) == 1


def test_global_starts_deterministic_and_thread_independent():
    code = textwrap.dedent(
        f"""
        import numpy as np
        from cellplace import search as gs, transforms as tf
        from cellplace.job import load_job
        from cellplace.optimize import problem_from_job
        p = problem_from_job(load_job({str(HARD)!r}))
        st, sc = gs.global_starts(p.robot, p.configuration, p.slot2box @ tf.invert(p.tool),
                                  tf.invert(p.base2world), p.p0, p.var, None, p.angle_scale,
                                  p.joint_margins(), n_candidates=512)
        print(st.tobytes().hex(), sc.tobytes().hex())
        """
    )
    outs = []
    for threads in ("1", "2", "1"):
        env = dict(os.environ, OMP_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
        run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        outs.append(run.stdout)
    assert outs[0] == outs[1] == outs[2] and len(outs[0]) > 100


def test_global_starts_with_bounds_stay_inside():
    job = load_job(ROOT / "jobs" / "tray-7x9-kr6-edge.yaml")
    problem = problem_from_job(job)
    a = stage_args(problem)
    a["close"] = problem.motion.close  # continuity on (the default): score 0 means one motion too
    starts, scores = gs.global_starts(**a, n_candidates=256, n_starts=3)
    assert starts.shape == (3, 4)
    b = problem.bounds
    assert np.all((starts >= b[:, 0]) & (starts <= b[:, 1]))
    assert scores[0] == 0 and feasible_many(problem, starts[:1])[0]


def test_global_starts_keep_a_feasible_c0_first():
    job = load_job(ROOT / "jobs" / "paper-5x6.yaml")
    problem = problem_from_job(job)
    # feasible C0 (joint 6 wraps there: without the continuity requirement)
    problem = dataclasses.replace(problem, p0=np.array([0.35, -0.125, 0.0, 0.0, 0.0, 0.0]), motion=None)
    assert exact_status(problem, problem.p0[list(problem.var)])[0]
    starts, scores = gs.global_starts(**stage_args(problem), n_candidates=128, n_starts=3)
    assert scores[0] == 0 and np.array_equal(starts[0], problem.p0[list(problem.var)])
    assert len(starts) == 3  # and other basins after it


def test_global_starts_no_free_variables():
    robot = load_robot("weiss-6r")
    S = tf.trans(np.array([0.0, 0.05]), 0.0, 0.0) @ tf.frame_from_xyzabc(np.zeros(3), np.array([0, np.pi, 0]))
    starts, scores = gs.global_starts(robot, 0, S, np.eye(4), np.array([0.4, 0, 0, 0, 0, 0]), (), None)
    assert starts.shape == (1, 0) and scores.shape == (1,)


def test_infinite_bounds_are_no_bounds(hard):
    _, problem = hard
    a = stage_args(problem)
    assert a.pop("bounds") is None
    none = gs.global_starts(**a, bounds=None, n_candidates=128)
    inf = gs.global_starts(**a, bounds=problem.bounds, n_candidates=128)  # the Problem's (k, 2) of +-inf
    assert np.array_equal(none[0], inf[0]) and np.array_equal(none[1], inf[1])


# ---------------------------------------------------------------------------------------
# one motion: candidates turned about axis 1 into one chart of joint 1


def _behind_staubli(margin_deg=2.0):
    """A Stäubli TX2-140 (joint 1 +-180 deg) with a 3 x 4 box behind it, straddling q1's stop:
    the plain arrays of global_starts and the candidate x (x, y, z, a free)."""
    robot = load_robot("staubli-tx2-140")
    index = np.array([(k, m) for k in range(3) for m in range(4)])
    slot2box = tf.frame_from_xyzabc(
        np.c_[index * 0.06, np.zeros(len(index))], np.tile([0.0, np.pi, 0.0], (len(index), 1))
    )
    tool = tf.frame_from_xyzabc(np.array([0.0, 0.0, 0.1]), np.zeros(3))
    p0 = np.array([-0.9, -0.09, 0.2, 0.3, 0.0, 0.0])  # the box's middle slot on the -x axis: q1 near +-180
    args = dict(
        robot=robot,
        configuration=0,
        flange2box=slot2box @ tf.invert(tool),
        world2base=np.eye(4),
        p0=p0,
        var=(0, 1, 2, 3),
        margins=np.full(6, margin_deg * DEG),
    )
    return args, index, p0[[0, 1, 2, 3]]


def _joints(args, X):
    P = np.tile(args["p0"], (len(X), 1))
    P[:, list(args["var"])] = X
    C = args["world2base"] @ gs.box_frames(P)
    F = C[:, None] @ args["flange2box"][None]
    return solve_branch(args["robot"], F.reshape(-1, 4, 4), args["configuration"]).q.reshape(len(X), -1, 6)


def test_turned_candidates_move_joint_1_only_into_one_chart():
    args, _, x = _behind_staubli()
    q = _joints(args, x[None])[0]
    assert q[:, 0].max() > 170 * DEG and q[:, 0].min() < -170 * DEG  # the poses straddle the stop
    kw = {k: args[k] for k in ("robot", "configuration", "flange2box", "world2base", "p0", "var", "margins")}
    Xt = gs.turned_candidates(X=x[None], **kw)
    assert Xt.shape == (2, 4)
    np.testing.assert_allclose(Xt[:, 2], x[2])  # z unchanged (axis 1 vertical)
    qt = _joints(args, Xt)
    # every joint but q1 unchanged, q1 shifted by one angle for all poses (mod a turn)
    np.testing.assert_allclose(qt[:, :, 1:], np.broadcast_to(q[:, 1:], qt[:, :, 1:].shape), atol=1e-9)
    shift = np.remainder(qt[:, :, 0] - q[None, :, 0] + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(shift, shift[:, :1] * np.ones_like(shift), atol=1e-9)
    # the smallest turns: the arc's end sits TURN_INSET inside the margin, one turn each way
    lo = args["robot"].lower[0] + 2 * DEG + gs.TURN_INSET
    hi = args["robot"].upper[0] - 2 * DEG - gs.TURN_INSET
    q1 = args["robot"].wrap_into_limits(qt)[:, :, 0]
    assert np.isclose(q1[0].min(), lo, atol=1e-9) and q1[0].max() < hi  # turned up: off the lower stop
    assert np.isclose(q1[1].max(), hi, atol=1e-9) and q1[1].min() > lo  # turned down: off the upper stop
    assert shift[0, 0] > 0 > shift[1, 0]
    # hand-worked: q1's arc is [q_min, q_max] across 180 deg (unwrapped q_max' = q_max - 360 < ...)
    arc = np.sort(np.remainder(q[:, 0], 2 * np.pi))  # all near 180 deg: one side of 0..2pi
    assert np.isclose(shift[0, 0], lo - (arc[0] - 2 * np.pi), atol=1e-9)
    assert np.isclose(shift[1, 0], hi - arc[-1], atol=1e-9)


def test_turned_candidates_score_as_one_motion():
    args, index, x = _behind_staubli(margin_deg=0.0)  # no margin: every pose within its limits
    from cellplace import continuity as ct

    close = ct.close_pairs(index)
    kw = {k: args[k] for k in ("robot", "configuration", "flange2box", "world2base", "p0", "var", "margins")}
    Xt = gs.turned_candidates(X=x[None], **kw)
    full = np.tile(args["p0"], (3, 1))
    full[:, :4] = np.vstack([x, Xt])
    per_pose = gs.score_candidates(args["robot"], 0, args["flange2box"], np.eye(4), full, args["margins"])
    motion = gs.score_candidates(args["robot"], 0, args["flange2box"], np.eye(4), full, args["margins"], close=close)
    assert per_pose[0] == 0 and motion[0] > 0  # per pose feasible, but joint 1 passes its stop
    np.testing.assert_array_equal(motion[1:], 0.0)  # turned: one motion (the exact check agrees)
    r = args["robot"]
    for q in _joints(args, Xt):
        assert ct.continuity(q, r.lower, r.upper, index).continuous


def test_turned_candidates_only_where_a_turn_is_possible_and_needed():
    args, _, x = _behind_staubli()
    kw = {k: args[k] for k in ("robot", "configuration", "flange2box", "world2base", "p0", "margins")}
    one = gs.turned_candidates(var=args["var"], X=x[None], **kw)
    # already on one chart: nothing to turn
    assert gs.turned_candidates(var=args["var"], X=one, **kw).shape == (0, 4)
    # the yaw fixed: a turn about axis 1 changes a, so it is not a candidate of these variables
    assert gs.turned_candidates(var=(0, 1, 2), X=x[None, :3], **kw).shape == (0, 3)
    # bounds clip the turned rows
    b = np.array([[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0], [0.2, 0.4]])
    assert np.all(gs.turned_candidates(var=args["var"], X=x[None], bounds=b, **kw)[:, 3] <= 0.4)
    # a joint 1 of less than a turn has no stop to straddle per pose: no turned rows
    kr6 = load_robot("kuka-kr6-r700-sixx")
    assert gs.turned_candidates(var=args["var"], X=x[None], **dict(kw, robot=kr6)).shape == (0, 4)


def _hard_family_job(i):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import hard_jobs

    return hard_jobs.make_job(i)


def test_motion_stage_finds_the_one_motion_side_of_joint_1s_stop():
    """Hard job 2 (benchmarks/hard_jobs.py, Stäubli TX2-140, x y z a bounded, continuity on):
    its nearest frames straddle joint 1's +-180 deg stop. Without turned candidates the
    stage's one-motion starts were 1.83 and 2.17 m from C0 (and optimize ended 1.39 m away);
    turned, the best start is a one-motion frame within 1 m, near the reference search's
    978.7 mm, and the run from it reaches that."""
    job = _hard_family_job(2)
    problem = problem_from_job(job)
    assert problem.motion is not None
    a = stage_args(problem)
    a["close"] = problem.motion.close
    starts, scores = gs.global_starts(**a)
    d = np.sqrt(
        np.sum(gs.weighted_delta(starts, problem.p0[list(problem.var)], problem.var, problem.angle_scale) ** 2, axis=1)
    )
    assert scores[0] == 0 and d[0] < 1.0
    assert feasible_many(problem, starts[:1])[0]  # score 0: one motion by the exact check
    r = optimize(problem, x0=starts[0], maxiter=job.optimize.max_iterations, report_tolerance=False)
    assert r.feasible and r.distance < 0.9787 * 1.01


def test_motion_stage_with_turns_is_thread_independent():
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(ROOT / "benchmarks")!r})
        import hard_jobs
        from cellplace import search as gs, transforms as tf
        from cellplace.optimize import problem_from_job
        p = problem_from_job(hard_jobs.make_job(2))
        st, sc = gs.global_starts(p.robot, p.configuration, p.slot2box @ tf.invert(p.tool),
                                  tf.invert(p.base2world), p.p0, p.var, p.bounds, p.angle_scale,
                                  p.joint_margins(), n_candidates=512, close=p.motion.close)
        print(st.tobytes().hex(), sc.tobytes().hex())
        """
    )
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, OMP_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
        run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        outs.append(run.stdout)
    assert outs[0] == outs[1] and len(outs[0]) > 100


def test_one_motion_run_from_a_start_finds_the_per_pose_optimum_first():
    """Hard job 12 (Stäubli TX2-140, all six free, continuity on): from a one-motion global
    start the per-pose optimum (1572.6 mm, one motion) is also the motion's. The local run's
    per-pose phase must be the per-pose optimiser's (the nearest objective's ball bounds through
    its feasible start); without them SLSQP stepped into another basin (2052 mm) while the
    per-pose run from the same start reached 1572.6 mm."""
    job = _hard_family_job(12)
    problem = problem_from_job(job)
    assert problem.motion is not None
    a = stage_args(problem)
    design = gs.candidate_design(a["p0"], a["var"], None, gs.DEFAULT_CANDIDATES, 0, a["robot"], a["flange2box"],
                                 a["world2base"], configuration=a["configuration"])  # fmt: skip
    start = design[1483]  # one of the stage's starts (a one-motion candidate 2.63 m from C0)
    assert feasible_many(problem, start[None])[0]
    kw = dict(maxiter=job.optimize.max_iterations, report_tolerance=False, x0=start)
    per_pose = optimize(dataclasses.replace(problem, motion=None), **kw)
    motion = optimize(problem, **kw)
    assert per_pose.feasible and feasible_many(problem, per_pose.x[None])[0]  # one motion too
    assert motion.feasible and motion.distance <= per_pose.distance + 1e-6
    assert motion.distance < 1.611  # the reference search's one-motion frame: 1611.0 mm


def test_per_pose_phase_uses_the_ball_then_the_plain_bounds(monkeypatch):
    """relaxed_criterion from a feasible start: the ball-bounded phase first (the per-pose
    optimiser's); its end on the paper job is not one motion (joint 3 and 6 wrap), so the phase
    runs again with the plain bounds, and with neither end one motion the caller is told so."""
    from cellplace.optimize import continuity as oc
    from cellplace.optimize import phases
    from cellplace.optimize.objectives import get
    from cellplace.optimize.phases import Recorder

    job = load_job(ROOT / "jobs" / "paper-5x6.yaml")
    problem = dataclasses.replace(problem_from_job(job), p0=np.array([0.35, -0.125, 0.0, 0.0, 0.0, 0.0]), layout=None)
    x = problem.start()
    assert exact_status(dataclasses.replace(problem, motion=None), x)[0] and not exact_status(problem, x)[0]
    calls = []
    real = phases.criterion_phase

    def spy(*args, **kw):
        calls.append(kw.get("ball"))
        return real(*args, **kw)

    monkeypatch.setattr(phases, "criterion_phase", spy)
    rec = Recorder(1000)
    ph, exact = oc.relaxed_criterion(problem, get("nearest"), x, exact_status(problem, x)[3], "slsqp", 200, rec)
    assert calls == [True, False] and exact is None and ph.name.endswith("per pose")
    # from a start that is not feasible per pose: the plain bounds only (no ball through it)
    calls.clear()
    far = x + np.array([2.0, 0.0, 0.0, 0.0])
    assert not exact_status(dataclasses.replace(problem, motion=None), far)[0]
    oc.relaxed_criterion(problem, get("nearest"), far, None, "slsqp", 200, Recorder(1000))
    assert calls == [False]
