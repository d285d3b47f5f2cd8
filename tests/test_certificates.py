"""Proofs of infeasibility (cellplace.certificates).

Every certificate kind is made to fire on a small job built here, and the same test
samples thousands of seeded frames within the allowed set and checks with the exact
eight-branch transform (kinematics.solve) that none is feasible. Near-miss jobs,
changed only slightly, must not fire, and there the sampling finds feasible frames:
a proof that fired there would be wrong.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cellplace import kinematics as kin
from cellplace import transforms as tf
from cellplace.certificates import (
    PARAMS,
    Shell,
    allowed_r,
    enclosing_ball_lower_bound,
    exact_feasible,
    prove_infeasible,
    prove_job,
    prove_problem,
    variable_box,
    wcp_in_box,
)
from cellplace.job import load_job, parse_job
from cellplace.robot import load_robot
from cellplace.units import DEG, MM

JOBS = Path(__file__).resolve().parent.parent / "jobs"


def make_job(
    robot, counts, spacing, bounds, variables="[x, y, z, a]", configuration=0, frame="[0, 0, 0]", tcp="[0, 180, 0]"
):
    b = ", ".join(f"{k}: [{lo}, {hi}]" for k, (lo, hi) in bounds.items())
    return parse_job(
        f"""
robot: {robot}
box: {{layout: grid, counts: {counts}, spacing: {spacing}}}
tcp2slot: {{abc: {tcp}}}
configuration: {configuration}
frame: {{xyz: {frame}}}
optimize: {{variables: {variables}, bounds: {{{b}}}}}
"""
    )


def sampled_feasible(job, n=3000, seed=0):
    """How many of ``n`` seeded frames, uniform in the variables' box (bounds; full turns for free
    angles; the implied translation range), are feasible by the exact eight-branch check."""
    spec = job.optimize
    var = [PARAMS.index(v) for v in spec.variables]
    margins = np.full(6, spec.min_margin)
    shell = Shell(job.robot, job.configuration, margins)
    W = wcp_in_box(job.robot, job.slot2box, job.tool)
    xyz, abc = tf.xyzabc_from_frame(job.box2world)
    p0 = np.concatenate([xyz, abc])
    lo, hi = variable_box(shell, W, tf.invert(job.base2world), p0, var, spec.bounds_array())
    X = np.random.default_rng(seed).uniform(lo, hi, size=(n, len(var)))
    P = np.tile(p0, (n, 1))
    P[:, var] = X
    C = tf.frame_from_xyzabc(P[:, :3], P[:, 3:])
    F = (tf.invert(job.base2world) @ C)[:, None] @ (job.slot2box @ tf.invert(job.tool))[None]
    return int(exact_feasible(job.robot, job.configuration, F, margins).sum())


# --------------------------------------------------------------------------------------
# the building blocks


@pytest.mark.parametrize("name", ["kuka-kr6-r700-sixx", "puma560", "abb-irb1200-5-0.9", "staubli-tx2-140"])
@pytest.mark.parametrize("margin_deg", [0.0, 5.0])
def test_joint3_shell_agrees_with_the_exact_transform(name, margin_deg):
    """r in allowed_r <=> joint 3 within its limits less the margin, for reachable WCPs (the
    exact solver decides), in all four arm configurations: sound and tight."""
    robot = load_robot(name)
    margins = np.full(6, margin_deg * DEG)
    rng = np.random.default_rng(3)
    q = rng.uniform(robot.lower, robot.upper, size=(20_000, 6))
    T = kin.fk(robot, q)
    res = kin.solve(robot, T)
    W = (T @ robot.geometry.B6_inv)[:, :3, 3]
    for s in range(4):
        shell = Shell(robot, s, margins)
        R = np.hypot(W[:, 0], W[:, 1])
        rho = np.sqrt(np.maximum(R**2 - shell.e**2, 0.0))
        r = np.hypot(shell.sigma * rho - shell.a1, W[:, 2] - shell.d1)
        inside = np.zeros(r.shape, dtype=bool)
        for lo, hi in allowed_r(robot, s, margins):
            inside |= (r >= lo) & (r <= hi)
        reach = res.status[:, s] != kin.OUT_OF_REACH
        q3 = res.q[:, s, 2]
        q3_ok = (q3 >= robot.lower[2] + margins[2]) & (q3 <= robot.upper[2] - margins[2])
        # away from the interval ends by 1e-6 m the two must agree exactly
        ends = np.array([e for iv in allowed_r(robot, s, margins) for e in iv])
        clear = np.min(np.abs(r[:, None] - ends[None]), axis=1) > 1e-6
        assert np.all(inside[reach & q3_ok]), "a pose with joint 3 in range outside the allowed r"
        assert not np.any(reach & inside & ~q3_ok & clear), "allowed r too wide"
        assert reach.sum() > 1000


def test_coupled_joint3_keeps_the_whole_shell():
    robot = load_robot("fanuc-m20ia")
    (lo, hi), *rest = allowed_r(robot, 0, np.zeros(6))
    g = robot.geometry
    assert not rest
    assert lo < abs(abs(g.a2) - g.L3) and hi > abs(g.a2) + g.L3


@pytest.mark.parametrize("name", ["kuka-kr6-r700-sixx", "puma560", "weiss-6r", "fanuc-m20ia"])
def test_workspace_radius_holds_and_is_nearly_attained(name):
    robot = load_robot(name)
    rng = np.random.default_rng(5)
    q = rng.uniform(robot.lower, robot.upper, size=(40_000, 6))
    T = kin.fk(robot, q)
    res = kin.solve(robot, T)
    W = (T @ robot.geometry.B6_inv)[:, :3, 3]
    o1 = np.array([0.0, 0.0, robot.geometry.d1])
    for s in range(8):
        shell = Shell(robot, s, np.zeros(6))
        ok = (res.status[:, s] != kin.OUT_OF_REACH) & robot.within_limits(res.q[:, s])
        dist = np.linalg.norm(W[ok] - o1, axis=1)
        assert dist.max() <= shell.R_s
        assert dist.max() > 0.9 * shell.R_s


def test_enclosing_ball_lower_bound():
    rng = np.random.default_rng(0)
    for _ in range(20):
        P = rng.normal(size=(200, 3)) * rng.uniform(0.1, 2.0, size=3)
        radius, subset = enclosing_ball_lower_bound(P)
        # never above the radius of a ball that does enclose them (centred at the centroid, or
        # at the midpoint of the bounding box)
        for c in (P.mean(axis=0), 0.5 * (P.min(axis=0) + P.max(axis=0))):
            assert radius <= np.linalg.norm(P - c, axis=1).max() + 1e-12
        diameter = max(np.linalg.norm(P[:, None] - P[None], axis=-1).max(), 0.0)
        assert radius >= 0.5 * diameter * 0.98
        assert 2 <= len(subset) <= 4
    # a regular tetrahedron: the circumradius, more than half its edge
    T = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    assert enclosing_ball_lower_bound(T)[0] == pytest.approx(np.sqrt(3))
    # an equilateral triangle of side 1: 1/sqrt(3)
    E = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    assert enclosing_ball_lower_bound(E)[0] == pytest.approx(1 / np.sqrt(3))


# --------------------------------------------------------------------------------------
# each kind fires where it must, and not where it must not


def test_impossible_job_is_proved_by_the_enclosing_ball():
    job = load_job(JOBS / "impossible.yaml")
    cert = prove_job(job)
    assert cert is not None and cert.kind == "enclosing-ball"
    assert cert.numbers["enclosing_radius"] > 3 * cert.numbers["workspace_radius"]
    assert "(0,0)" in cert.text and "(29,29)" in cert.text
    assert cert.text.startswith("the wrist centres of ")  # lower case after "no feasible frame exists: "
    # the two named poses alone are farther apart than any two WCPs of the workspace
    W = wcp_in_box(job.robot, job.slot2box, job.tool)
    i, j = cert.poses[:2]
    assert np.linalg.norm(W[i] - W[j]) > 2 * cert.numbers["workspace_radius"]


@pytest.mark.parametrize("gap_mm, fires", [(+3.0, True), (-3.0, False)])
def test_enclosing_ball_two_poses(gap_mm, fires):
    """Two poses of weiss-6r (every joint +-180 deg, workspace radius 680 mm around the
    shoulder) at 2 x 680 mm +- 3 mm, all six variables free and unbounded."""
    robot = load_robot("weiss-6r")
    shell = Shell(robot, 0, np.zeros(6))
    pitch = (2 * shell.R_s + gap_mm * MM) / MM
    job = make_job("weiss-6r", "[2, 1]", f"[{pitch}, 10]", {}, variables="[x, y, z, a, b, c]")
    cert = prove_job(job, time_limit=2.0)
    assert (cert is not None) == fires
    if fires:
        assert cert.kind == "enclosing-ball" and set(cert.poses) == {0, 1}
        # seeded frames: the pair centred on the shoulder (the only place it could fit), any
        # orientation; none is feasible
        rng = np.random.default_rng(1)
        n = 4000
        R = tf.frame_from_xyzabc(np.zeros((n, 3)), rng.uniform(-np.pi, np.pi, size=(n, 3)))
        mid = np.array([pitch * MM / 2, 0, 0, 1.0])
        C = R.copy()
        C[:, :3, 3] = -(R @ mid)[:, :3] + rng.normal(scale=0.002, size=(n, 3))
        F = C[:, None] @ (job.slot2box @ tf.invert(job.tool))[None]
        assert not exact_feasible(robot, 0, F, np.zeros(6)).any()
    else:
        # a frame that works: the WCPs on the y axis at +-(680 - 1.5) mm (q1 = +-90 deg)
        W = wcp_in_box(robot, job.slot2box, job.tool)
        C = tf.make_frame(tf.rot_z(np.pi / 2)) @ tf.trans(-(W[0, 0] + W[1, 0]) / 2, -W[0, 1], -W[0, 2])
        F = (C @ job.slot2box @ tf.invert(job.tool))[None]
        assert exact_feasible(robot, 0, F, np.zeros(6)).all()


def test_configuration_kind_fires_when_joint3_excludes_the_elbow():
    base = load_robot("kuka-kr6-r700-sixx")
    # q3 limits of a few degrees around a bent elbow-up arm (s = 0): elbow down (s = 2) cannot
    # hold joint 3 within them anywhere in its workspace
    q = np.array([0.0, -60.0, 60.0, 0.0, 45.0, 0.0]) * DEG
    res = kin.solve(base, kin.fk(base, q[None]))
    s_up = int(np.argmin(np.abs(res.q[0, :, 2] - q[2]) + 10 * (res.status[0] == kin.OUT_OF_REACH)))
    lower, upper = base.lower.copy(), base.upper.copy()
    lower[2], upper[2] = q[2] - 5 * DEG, q[2] + 5 * DEG
    robot = dataclasses.replace(base, lower=lower, upper=upper)
    other = s_up ^ 2
    targets = tf.trans(np.linspace(0.3, 0.5, 5), 0.0, 0.3) @ tf.make_frame(tf.rot_y(np.pi))
    args = (targets, robot.tool, np.eye(4), np.zeros(6), [0, 1, 2, 3], np.full((4, 2), [-np.inf, np.inf]), 0.0)
    cert = prove_infeasible(robot, other, *args)
    assert cert is not None and cert.kind == "configuration"
    assert cert.text.startswith(f"in {kin.CONFIG_NAMES[other]} joint 3 cannot be within its limits")
    # sampling: 20000 joint vectors within the limits, no pose of configuration `other` is feasible
    qs = np.random.default_rng(2).uniform(robot.lower, robot.upper, size=(20_000, 6))
    res = kin.solve(robot, kin.fk(robot, qs))
    ok = (res.status[:, other] != kin.OUT_OF_REACH) & robot.within_limits(res.q[:, other])
    assert not ok.any()
    ok_up = (res.status[:, s_up] != kin.OUT_OF_REACH) & robot.within_limits(res.q[:, s_up])
    assert ok_up.sum() > 100  # the configuration it was built for is alive


BOUND_BOX_CASES = [
    # (robot, counts, spacing, bounds that make it infeasible, near-miss bounds, reason, job options)
    (
        "kuka-kr6-r700-sixx",
        "[3, 3]",
        "[50, 50]",
        {"x": (750, 1000), "y": (-100, 100), "z": (200, 600)},
        {"x": (550, 1000), "y": (-100, 100), "z": (200, 600)},
        "reach",
        {},
    ),
    (  # behind the robot in a front configuration: joint 1 would need +-180 deg (limits +-170)
        "kuka-kr6-r700-sixx",
        "[2, 2]",
        "[100, 100]",
        {"x": (-600, -400), "y": (-50, 50), "z": (0, 300)},
        {"x": (-600, -400), "y": (-50, 250), "z": (0, 300)},
        "joint1",
        {},
    ),
    (  # inside the Puma's lateral-offset cylinder (150 mm)
        "puma560",
        "[2, 1]",
        "[20, 20]",
        {"x": (-30, 30), "y": (-30, 30), "z": (0, 300)},
        {"x": (-300, 300), "y": (-300, 300), "z": (0, 300)},
        "lateral",
        {},
    ),
    (  # low and close in, elbow down: joint 2 beyond its limit (and reach) over a large box
        "kuka-kr6-r700-sixx",
        "[2, 2]",
        "[20, 20]",
        {"x": (50, 450), "y": (-30, 30), "z": (-120, 250)},
        {"x": (50, 600), "y": (-30, 30), "z": (-120, 400)},
        "joint2",
        {"configuration": 2},
    ),
    (  # the tool tilted 60 deg back toward the robot, orientation fixed: joint 5 beyond +-120 deg
        "kuka-kr6-r700-sixx",
        "[2, 2]",
        "[50, 50]",
        {"x": (350, 500), "y": (-100, 100), "z": (200, 500)},
        {"x": (350, 500), "y": (-100, 100), "z": (200, 500), "a": (-180, 180)},
        "joint5",
        {"tcp": "[0, -60, 0]", "variables": "[x, y, z]", "frame": "[400, 0, 300]"},
    ),
]


@pytest.mark.parametrize("robot, counts, spacing, bad, near, reason, options", BOUND_BOX_CASES)
def test_bound_box_kind(robot, counts, spacing, bad, near, reason, options):
    job = make_job(robot, counts, spacing, bad, **options)
    cert = prove_job(job, time_limit=5.0)
    assert cert is not None and cert.kind == "bound-box"
    assert cert.numbers[reason] > 0
    assert cert.text.startswith("every frame with ")  # lower case after "no feasible frame exists: "
    assert sampled_feasible(job, 4000) == 0
    near_options = dict(options, variables="[x, y, z, a]") if "a" in near else options
    near_job = make_job(robot, counts, spacing, near, **near_options)
    assert prove_job(near_job, time_limit=5.0) is None
    assert sampled_feasible(near_job, 4000) > 0


def test_unbounded_translation_uses_the_implied_range():
    """z free without bounds, x and y bounded far out: the implied range of z is finite and
    the branch and bound proves the job."""
    job = make_job("kuka-kr6-r700-sixx", "[2, 2]", "[50, 50]", {"x": (760, 1000), "y": (-50, 50)})
    cert = prove_job(job, time_limit=5.0)
    assert cert is not None and cert.kind == "bound-box"
    lo, hi = cert.numbers["lo"], cert.numbers["hi"]
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    assert sampled_feasible(job, 3000) == 0


def test_feasible_bundled_jobs_are_never_proved():
    for name in ("paper-5x6.yaml", "tray-7x9-kr6-edge.yaml", "hex-19.yaml", "plate-96-kr6.yaml"):
        assert prove_job(load_job(JOBS / name), time_limit=3.0) is None, name


def test_budget_exhausted_means_not_proved():
    job = make_job("kuka-kr6-r700-sixx", "[3, 3]", "[50, 50]", {"x": (750, 1000), "y": (-100, 100), "z": (200, 600)})
    assert prove_job(job, max_cells=1) is None


@pytest.mark.parametrize(
    "name", ["kuka-kr6-r700-sixx", "puma560", "abb-irb1200-5-0.9", "fanuc-m20ia", "staubli-tx2-140"]
)
def test_ball_tests_are_sound(name):
    """Shell.misses never rejects a ball that holds a feasible WCP: feasible wrist positions
    from random joint vectors (exact transform), balls of random radius around points near
    them, axis 6 turned by up to the given angle; every code (reach, lateral, joints 1, 2
    and 5) must leave those balls alone. And the tests do fire (on infeasible poses)."""
    robot = load_robot(name)
    rng = np.random.default_rng(11)
    q = rng.uniform(robot.lower - 0.3, robot.upper + 0.3, size=(30_000, 6))
    T = kin.fk(robot, q)
    res = kin.solve(robot, T)
    Wf = T @ robot.geometry.B6_inv
    W, Z = Wf[:, :3, 3], Wf[:, :3, 2]
    fired = np.zeros(9, dtype=int)
    for s in range(8):
        shell = Shell(robot, s, np.zeros(6))
        ok = (res.status[:, s] != kin.OUT_OF_REACH) & robot.within_limits(res.q[:, s])
        delta = rng.uniform(0, 0.2, size=W.shape[0]) * rng.uniform(size=W.shape[0]) ** 2
        shift = rng.normal(size=W.shape)
        shift *= (delta * rng.uniform(size=W.shape[0]))[:, None] / np.linalg.norm(shift, axis=1, keepdims=True)
        # axis 6 at the "centre" turned by up to `rot` from the pose's own
        rot = rng.uniform(0, 0.3, size=W.shape[0]) * rng.uniform(size=W.shape[0]) ** 2
        n = np.cross(Z, rng.normal(size=W.shape))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        turn = rot * rng.uniform(size=W.shape[0])
        Zc = np.cos(turn)[:, None] * Z + np.sin(turn)[:, None] * n
        code = shell.misses(W + shift, delta, Zc, rot)  # each ball holds its own WCP and axis 6
        assert not np.any(code[ok] > 0), np.bincount(code[ok])
        fired += np.bincount(code[~ok], minlength=9)
    assert fired[1] > 0 and fired[4] > 0 and fired[5] > 0
    assert fired[3] > 0 or not shell.joint1_limited


def test_prove_problem_matches_prove_job():
    from cellplace.optimize import problem_from_job

    for job in (
        load_job(JOBS / "impossible.yaml"),
        make_job("puma560", "[2, 1]", "[20, 20]", {"x": (-30, 30), "y": (-30, 30), "z": (0, 300)}),
        load_job(JOBS / "paper-5x6.yaml"),
    ):
        a, b = prove_job(job, time_limit=3.0), prove_problem(problem_from_job(job), time_limit=3.0)
        assert (a is None) == (b is None)
        if a is not None:
            assert (a.kind, a.poses) == (b.kind, b.poses)
            assert b.as_dict()["configuration"] == "front-up-noflip"


@pytest.mark.parametrize("factor, fires", [(1.005, True), (0.995, False)])
def test_enclosing_ball_needs_three_poses(factor, fires):
    """An equilateral triangle of poses whose circumradius is 0.5 % above (below) weiss-6r's
    workspace radius: every pair fits (side / 2 = 0.87 R_s), the triple does not (does)."""
    robot = load_robot("weiss-6r")
    R_s = Shell(robot, 0, np.zeros(6)).R_s
    rc = factor * R_s / MM  # circumradius (mm)
    pts = [[rc * np.cos(t), rc * np.sin(t)] for t in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)]
    job = parse_job(
        f"""
robot: weiss-6r
box: {{layout: list, positions: {[[round(float(x), 6), round(float(y), 6)] for x, y in pts]}}}
tcp2slot: {{abc: [0, 180, 0]}}
frame: {{xyz: [0, 0, 0]}}
optimize: {{variables: [x, y, z, a, b, c]}}
"""
    )
    W = wcp_in_box(robot, job.slot2box, job.tool)
    assert np.linalg.norm(W[0] - W[1]) < 2 * R_s  # no pair suffices
    cert = prove_job(job, time_limit=1.0)
    if fires:
        assert cert is not None and cert.kind == "enclosing-ball" and sorted(cert.poses) == [0, 1, 2]
        # seeded frames with the triangle's centre near O1 (the best place), any orientation
        rng = np.random.default_rng(4)
        n = 4000
        C = tf.frame_from_xyzabc(np.zeros((n, 3)), rng.uniform(-np.pi, np.pi, size=(n, 3)))
        centre = np.append(W.mean(axis=0), 1.0)
        C[:, :3, 3] = -(C @ centre)[:, :3] + rng.normal(scale=0.003, size=(n, 3))
        F = C[:, None] @ (job.slot2box @ tf.invert(job.tool))[None]
        assert not exact_feasible(robot, 0, F, np.zeros(6)).any()
    else:
        assert cert is None
        # the WCPs' triangle centred on the shoulder, level: every pose reachable
        C = tf.trans(*(-W.mean(axis=0)))
        F = (C @ job.slot2box @ tf.invert(job.tool))[None]
        assert exact_feasible(robot, 0, F, np.zeros(6)).all()
