"""Proofs of infeasibility by joints 4 and 6 and by a coupled joint 3 (cellplace.certificates).

The enclosures of q3 (coupled), q4 and q6 that the branch and bound uses are checked against
the exact eight-branch transform: at a point they are the exact values; over random cells of
frames every exactly reachable pose has its joint value inside the cell's enclosure. Each new
reason proves a small job built here (and a slightly changed job, with the joint inside its
range, is not proved, and sampling finds feasible frames there); dense seeded sampling of the
proved box finds no feasible frame.
"""

import dataclasses

import numpy as np
import pytest

from cellplace import kinematics as kin
from cellplace import transforms as tf
from cellplace.certificates import (
    REASONS,
    Shell,
    cell_balls,
    exact_feasible,
    prove_infeasible,
)
from cellplace.robot import load_robot
from cellplace.units import DEG, MM

ROBOTS = ["kuka-kr6-r700-sixx", "puma560", "abb-irb1200-5-0.9", "fanuc-m20ia", "staubli-tx2-140", "abb-irb2400-10"]


def _wrap(x):
    return np.remainder(x + np.pi, 2 * np.pi) - np.pi


def narrowed(name, joint, lo_deg, hi_deg):
    """The robot ``name`` with joint ``joint`` (1-based) limited to ``[lo_deg, hi_deg]``."""
    base = load_robot(name)
    lower, upper = base.lower.copy(), base.upper.copy()
    lower[joint - 1], upper[joint - 1] = lo_deg * DEG, hi_deg * DEG
    return dataclasses.replace(base, lower=lower, upper=upper)


@pytest.mark.parametrize("name", ROBOTS + ["weiss-6r"])
def test_enclosures_at_a_point_are_the_exact_values(name):
    """delta = 0, no turn: the enclosures' centres are q3 (coupled robots), q4 and q6 of solve,
    modulo 2 pi, in all eight configurations, wherever they are valid (off the straight wrist)."""
    robot = load_robot(name)
    rng = np.random.default_rng(21)
    q = rng.uniform(robot.lower, robot.upper, size=(4000, 6))
    T = kin.fk(robot, q)
    res = kin.solve(robot, T)
    Wf = T @ robot.geometry.B6_inv
    checked = 0
    for s in range(8):
        enc = Shell(robot, s, np.zeros(6)).enclosures(Wf[:, :3, 3], np.zeros(len(q)), rw=Wf[:, :3, :3])
        assert ("q3" in enc) == bool(robot.couplings)
        reach = res.status[:, s] != kin.OUT_OF_REACH
        for key, j in (("q3", 2), ("q4", 3), ("q6", 5)):
            if key not in enc:
                continue
            centre, half, ok = enc[key]
            m = reach & ok
            assert m.sum() > 0.5 * reach.sum()
            # only the conceded rounding (ANGLE_TOL, more near the straight wrist)
            assert np.quantile(half[m], 0.99) < 1e-5
            assert np.abs(_wrap(res.q[m, s, j] - centre[m])).max() < 1e-6
            checked += int(m.sum())
    assert checked > 20_000


@pytest.mark.parametrize("name", ROBOTS)
def test_enclosures_hold_over_random_cells(name):
    """Random cells of frames (some of x y z a b c free, half widths up to 40 mm and 4 deg)
    around poses from random joint vectors: for random frames inside a cell, every pose that
    the exact transform reaches in the configuration has q3 (coupled), q4 and q6 inside the
    enclosure computed for the cell (modulo 2 pi)."""
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    n_poses, n_cells, n_frames = 40, 30, 60
    q = rng.uniform(robot.lower, robot.upper, size=(n_poses, 6))
    Wf = kin.fk(robot, q) @ robot.geometry.B6_inv  # wrist frames = the targets, box at identity
    W, Z = Wf[:, :3, 3], Wf[:, :3, :3]
    stats = {"q3": [0, 0], "q4": [0, 0], "q6": [0, 0]}  # [valid and reached, tight (< 30 deg)]
    for s in range(8):
        shell = Shell(robot, s, np.zeros(6))
        for _ in range(n_cells // 8 + 1):
            var = sorted(rng.choice(6, size=int(rng.integers(1, 7)), replace=False).tolist())
            is_t = np.array([k < 3 for k in var])
            H = np.where(is_t, rng.uniform(0, 0.04, len(var)), rng.uniform(0, 4 * DEG, len(var)))
            C = rng.uniform(-1, 1, len(var)) * np.where(is_t, 0.02, 2 * DEG)
            balls = cell_balls(shell, W, np.asarray(Z), np.eye(4), np.zeros(6), var, C[None], H[None])
            balls["rw"] = np.einsum("mij,njk->mnik", _rot(C, var)[None], Z)  # every joint's enclosure
            balls.pop("zw", None)
            enc = shell.enclosures(**balls)
            # frames inside the cell: the corners' neighbourhoods as well as the interior
            X = C + H * rng.choice([-1.0, 1.0], size=(n_frames, len(var))) * rng.uniform(0.8, 1, (n_frames, len(var)))
            X[: n_frames // 2] = C + H * rng.uniform(-1, 1, (n_frames // 2, len(var)))
            P = np.zeros((n_frames, 6))
            P[:, var] = X
            F = tf.frame_from_xyzabc(P[:, :3], P[:, 3:])[:, None] @ (Wf @ robot.geometry.B6)[None]
            res = kin.solve(robot, F)
            reach = res.status[:, :, s] != kin.OUT_OF_REACH  # (frames, poses)
            for key, j in (("q3", 2), ("q4", 3), ("q6", 5)):
                if key not in enc:
                    continue
                centre, half, ok = (a[0] for a in enc[key])
                m = reach & ok[None]
                d = np.abs(_wrap(res.q[:, :, s, j] - centre[None]))
                assert np.all(d[m] <= np.broadcast_to(half[None], d.shape)[m]), (key, s, var)
                stats[key][0] += int(m.sum())
                stats[key][1] += int((m & (half[None] < 30 * DEG)).sum())
    for key in ("q4", "q6") + (("q3",) if robot.couplings else ()):
        assert stats[key][0] > 5000, (key, stats)
        assert stats[key][1] > 0.25 * stats[key][0], (key, stats)


def _rot(C, var):
    P = np.zeros(6)
    P[var] = C
    return tf.frame_from_xyzabc(P[:3], P[3:])[:3, :3]


@pytest.mark.parametrize("name", ["puma560", "abb-irb2400-10"])
def test_wrist_and_coupled_tests_are_sound_on_balls(name):
    """Shell.misses never rejects a ball holding a feasible WCP whose wrist frame is within the
    given turn of the centre's (random balls around feasible wrist frames of random joint
    vectors, the frame turned about a random axis): joints 3 (coupled), 4 and 6 included, with
    joint 6 narrowed to +-100 deg so that its test runs; and the new tests do fire."""
    robot = narrowed(name, 6, -100, 100)
    rng = np.random.default_rng(12)
    q = rng.uniform(robot.lower - 0.4, robot.upper + 0.4, size=(30_000, 6))
    T = kin.fk(robot, q)
    res = kin.solve(robot, T)
    Wf = T @ robot.geometry.B6_inv
    W, Rw = Wf[:, :3, 3], Wf[:, :3, :3]
    n = len(q)
    fired = np.zeros(len(REASONS), dtype=int)
    for s in range(8):
        shell = Shell(robot, s, np.zeros(6))
        ok = (res.status[:, s] != kin.OUT_OF_REACH) & robot.within_limits(res.q[:, s])
        delta = rng.uniform(0, 0.1, n) * rng.uniform(size=n) ** 2
        shift = rng.normal(size=W.shape)
        shift *= (delta * rng.uniform(size=n))[:, None] / np.linalg.norm(shift, axis=1, keepdims=True)
        rot = rng.uniform(0, 0.2, n) * rng.uniform(size=n) ** 2
        axis = rng.normal(size=W.shape)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        turn = rot * rng.uniform(size=n)
        Rc = _axis_angle(axis, turn) @ Rw  # the centre's wrist frame, within `rot` of the pose's
        code = shell.misses(W + shift, delta, rot=rot, rw=Rc)
        assert not np.any(code[ok] > 0), np.bincount(code[ok])
        fired += np.bincount(code[~ok], minlength=len(REASONS))
    assert fired[8] > 0
    assert fired[7] > 0 or not shell.joint4_limited
    assert fired[6] > 0 or not robot.couplings


def _axis_angle(axis, angle):
    """Rotations ``(n, 3, 3)`` about unit axes ``(n, 3)`` by ``angle`` ``(n,)`` (Rodrigues)."""
    K = np.zeros(axis.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


# --------------------------------------------------------------------------------------
# each new reason proves a small job; the same job with the joint inside its range does not

# (robot, its joint limits changed (joint, lo, hi) or None, joint vector (deg) of the first pose
#  with the tested joint outside its range, the same with it inside, reason, joint index)
CASES = [
    ("puma560", None, [20, 60, -150, 200, 40, 30], [20, 60, -150, 150, 40, 30], "joint4", 3),
    ("kuka-kr6-r700-sixx", (6, -90, 90), [10, -80, 100, 30, 50, 120], [10, -80, 100, 30, 50, 60], "joint6", 5),
    ("abb-irb2400-10", None, [10, 20, 80, 30, 50, 0], [10, 20, 50, 30, 50, 0], "joint3", 2),
]


def case_job(robot, q_deg):
    """A 2 x 2 grid of TCP targets (20 mm apart, the orientation of ``q_deg``) in the box frame;
    the box at the base, free x y z a within +-15 mm and +-3 deg. Returns the prove_infeasible
    arguments after the configuration, and the configuration of ``q_deg``."""
    q = np.asarray(q_deg, dtype=float) * DEG
    T = kin.fk(robot, q)
    res = kin.solve(robot, T[None])
    s = int(np.argmin(np.abs(_wrap(res.q[0] - q)).sum(axis=1)))
    assert np.abs(_wrap(res.q[0, s] - q)).max() < 1e-9
    grid = [tf.trans(dx, dy, 0.0) for dx in (-0.01, 0.01) for dy in (-0.01, 0.01)]
    targets = np.array([g @ T for g in grid])  # flange = TCP (tool: identity)
    var = [0, 1, 2, 3]
    bounds = np.array([[-15 * MM, 15 * MM]] * 3 + [[-3 * DEG, 3 * DEG]])
    return (targets, np.eye(4), np.eye(4), np.zeros(6), var, bounds, np.zeros(6)), s


def sample_box(robot, s, args, lo, hi, n, seed):
    """How many of ``n`` seeded frames uniform in ``[lo, hi]`` (the free variables) are feasible."""
    targets, tool, world2base, p0, var, _, margins = args
    X = np.random.default_rng(seed).uniform(lo, hi, size=(n, len(var)))
    P = np.tile(p0, (n, 1))
    P[:, var] = X
    F = (world2base @ tf.frame_from_xyzabc(P[:, :3], P[:, 3:]))[:, None] @ (targets @ tf.invert(tool))[None]
    return int(exact_feasible(robot, s, F, margins).sum())


@pytest.mark.parametrize("name, limits, q_bad, q_near, reason, joint", CASES)
def test_new_reason_proves_a_small_job(name, limits, q_bad, q_near, reason, joint):
    robot = narrowed(name, *limits) if limits else load_robot(name)
    args, s = case_job(robot, q_bad)
    labels = ["(0,0)", "(0,1)", "(1,0)", "(1,1)"]
    cert = prove_infeasible(robot, s, *args, labels=labels, max_cells=20_000, time_limit=np.inf)
    assert cert is not None and cert.kind == "bound-box"
    assert cert.numbers[reason] > 0
    assert cert.numbers[reason] >= 0.5 * cert.numbers["cells"]
    words = dict(REASONS)[reason]
    assert words in cert.text and "most often (" in cert.text
    # only the tested joint is out of range at C0: every other joint of the first pose is inside
    q = np.asarray(q_bad) * DEG
    others = [i for i in range(6) if i != joint]
    assert robot.within_limits(q[others], joints=others)
    assert not robot.within_limits(q[[joint]], joints=[joint])
    # dense seeded exact check of the proved box: no frame is feasible
    lo, hi = np.array(cert.numbers["lo"]), np.array(cert.numbers["hi"])
    assert sample_box(robot, s, args, lo, hi, 20_000, seed=1) == 0
    # near miss: the joint inside its range; not proved, and sampling finds feasible frames
    args_near, s_near = case_job(robot, q_near)
    assert s_near == s
    assert prove_infeasible(robot, s, *args_near, max_cells=20_000, time_limit=np.inf) is None
    assert sample_box(robot, s, args_near, lo, hi, 2000, seed=2) > 100


@pytest.mark.parametrize("name, limits, q_bad, q_near, reason, joint", CASES)
def test_proved_boxes_hold_no_feasible_frame(name, limits, q_bad, q_near, reason, joint):
    """Soundness property: jobs proved by a new reason, the targets moved and turned at random
    (seeded) while the tested joint stays out of range at C0; for each proved one, 5,000 seeded
    frames inside the proved box, and 5,000 more in its tenth nearest C0, are all infeasible by
    the exact check."""
    robot = narrowed(name, *limits) if limits else load_robot(name)
    rng = np.random.default_rng(31)
    proved = 0
    for trial in range(6):
        q = np.asarray(q_bad, dtype=float) + rng.uniform(-8, 8, 6)
        q[joint] = q_bad[joint] + rng.uniform(-5, 5)
        args, s = case_job(robot, q)
        cert = prove_infeasible(robot, s, *args, max_cells=20_000, time_limit=np.inf)
        if cert is None:
            continue
        proved += 1
        lo, hi = np.array(cert.numbers["lo"]), np.array(cert.numbers["hi"])
        assert sample_box(robot, s, args, lo, hi, 5000, seed=trial) == 0
        mid, half = 0.5 * (lo + hi), 0.05 * (hi - lo)
        assert sample_box(robot, s, args, mid - half, mid + half, 5000, seed=100 + trial) == 0
    assert proved >= 3
