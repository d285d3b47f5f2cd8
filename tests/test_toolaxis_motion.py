"""Off-axis tool_axis (per-pose tool angles) with one motion (continuity on, the default)."""

import dataclasses

import numpy as np
import pytest
from conftest import hand_frame, weiss_with_limits

from cellplace import continuity as ct
from cellplace import kinematics as kin
from cellplace.check import check, verify
from cellplace.cli import cli
from cellplace.job import load_job
from cellplace.optimize import exact_status, optimize_job, problem_from_job
from cellplace.optimize.continuity import continuity_rows
from cellplace.optimize.toolaxis import Motion, ToolAngleFreedom, ToolAxis, _better, _climb

Q6 = 20  # deg: joint 6 limited to +-20
OFFSET_TOOL = "{xyz: [0, 120, 100], abc: [0, 0, 0]}"
TILTED_TOOL = "{xyz: [0, 0, 150], abc: [0, 30, 0]}"

JOB = """\
robot: tight.yaml
box: {{layout: grid, counts: [{k}, {m}], spacing: [50, 50]}}
tcp2slot: {{xyz: [0, 0, 0], abc: [0, 180, 0]}}
operations:
  - {{name: grasp, tool_axis: {axis}}}
tool: {tool}
frame: {{xyz: [{x}, {y}, {z}], abc: [{a}, 0, 0]}}
optimize:
  variables: [x, y, z]
  bounds: {{x: [200, 1300], y: [-400, 400], z: [-100, 100]}}
{extra}
"""

#: a box frame (mm) where the per-pose best angles put joint 3 on both sides of its +-180 stop
#: (the optimiser's feasibility result from x = 1000 mm, rounded): a one-motion choice exists
SPLIT = (231.0, 400.0, -100.0)


@pytest.fixture
def make_job(write_file):
    write_file("tight.yaml", weiss_with_limits([-180] * 5 + [-Q6], [180] * 5 + [Q6]))

    def make(axis="free", tool=OFFSET_TOOL, xyz=(350, -125, 0), extra="", name="job.yaml", counts=(3, 4), a=70):
        text = JOB.format(
            axis=axis, tool=tool, x=xyz[0], y=xyz[1], z=xyz[2], a=a, k=counts[0], m=counts[1], extra=extra
        )
        return load_job(write_file(name, text))

    return make


def _frame(xyz_mm):
    return hand_frame(xyz_mm, (70, 0, 0))


def _one_motion(job, q):
    wrist = np.abs(np.sin(job.robot.theta_from_q(q)[:, 4]))
    return ct.continuity(q, job.robot.lower, job.robot.upper, job.index, job.operation, None, wrist).continuous


def _joints(job, psi, frame):
    targets = np.linalg.inv(job.base2world) @ frame @ job.slot2box
    F = targets @ np.stack([hand_frame(abc_deg=(np.degrees(a), 0, 0)) for a in psi])
    res = kin.ik(job.robot, F, job.tool)
    return res.q[:, job.configuration], res.status[:, job.configuration], targets


# ---- the rows' Jacobian -------------------------------------------------------------------


def _fd_jacobian(fun, x, h=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("tool", [OFFSET_TOOL, TILTED_TOOL])
@pytest.mark.parametrize("smoothing", [1e-3, None])
def test_continuity_rows_jacobian_with_the_angle_columns_against_central_differences(make_job, tool, smoothing):
    """Chart, travel and wrist rows: the frame columns and the per-pose angle columns (a
    pair's rows touch both poses' angles) against central differences of the row values."""
    problem = problem_from_job(make_job(tool=tool))
    assert problem.motion is not None  # continuity on by default with the angles too
    rng = np.random.default_rng(7)
    x = problem.start().copy()
    x[:3] = (0.6, -0.1, 0.02)
    sl = problem.layout.angle_slice
    x[sl] = x[sl] + rng.uniform(-0.3, 0.3, x[sl].shape)
    res, _ = problem.evaluate(x, smoothing=smoothing)
    g, J = continuity_rows(problem, res)
    assert J.shape == (g.size, problem.n_vars) and not isinstance(J, np.ndarray)  # sparse (CSR)

    def rows(xx):
        r = problem.evaluate(xx, smoothing=smoothing, derivatives=False, reference=res.q)[0]
        return continuity_rows(problem, r, derivatives=False)[0]

    dense = J.toarray()
    np.testing.assert_allclose(dense, _fd_jacobian(rows, x), atol=2e-5)
    angles = dense[:, sl]
    assert np.abs(angles).max() > 0.1  # the angles move the rows
    per_row = (angles != 0).sum(axis=1)
    assert per_row.max() == 2 and per_row.min() >= 0  # sparse: a pair's row has its two poses' angles
    # the frame columns are those of the same rows with the angles built into the targets
    frozen, xf = problem.frozen(x)
    res_f, _ = frozen.evaluate(xf, smoothing=smoothing)
    g_f, J_f = continuity_rows(frozen, res_f)
    np.testing.assert_allclose(g_f, g, atol=1e-12)
    np.testing.assert_allclose(J_f, dense[:, : problem.layout.frame_size], atol=1e-9)


# ---- the helpers of the one-motion rule --------------------------------------------------


def test_leximin_comparison_and_the_grid_climb_by_hand():
    a = np.array([0.1, 0.5, 0.9])
    assert _better(a, np.array([0.1, 0.4, 2.0]))  # equal worst, larger second-worst
    assert not _better(np.array([0.1, 0.4, 2.0]), a)
    assert not _better(a, a + 1e-12)  # within TIE: equal, neither is better
    assert _better(np.array([0.2, 0.3, 0.4]), a)  # the worst decides first
    # one pose, a grid of 8 with two local maxima, at 2 and 6; on a free grid 0's neighbours are
    # 7 (-1.0) and 1 (1.0): it climbs right to 2; 7's are 6 (3.0) and 0 (0.0): it climbs to 6
    f = np.array([0.0, 1.0, 2.0, 1.0, 0.5, 1.5, 3.0, -1.0])
    margins = f[None, :, None] * np.ones(3)[None, None]
    start = np.array([[0], [3], [4], [7]])
    np.testing.assert_array_equal(_climb(margins, start, np.array([True]))[:, 0], [2, 2, 6, 6])
    # bounded (no wrap): from 7 the climb goes left to 6, from 0 right to 2
    np.testing.assert_array_equal(_climb(margins, np.array([[0], [7]]), np.array([False]))[:, 0], [2, 6])


def test_sided_margins_count_the_far_side_of_the_stop_as_beyond(make_job):
    """The margins charted around mid + 90 deg: q3 = -170 deg is taken as +190 deg, 10 deg
    beyond +180 (the per-pose margin says 10 deg inside)."""
    job = make_job()
    spec = ToolAxis.for_job(job)
    q = np.radians([30.0, 20.0, -170.0, 0.0, 40.0, 0.0])
    psi0 = np.zeros((1, 1))
    target = kin.fk_tcp(job.robot, q[None], job.tool)  # the TCP frame these joints reach
    centre = 0.5 * (job.robot.lower + job.robot.upper)
    plain = spec._margins(job.robot, job.configuration, target, job.tool, psi0)
    shifted = centre.copy()
    shifted[2] += np.pi / 2
    sided = spec._margins(job.robot, job.configuration, target, job.tool, psi0, centre=shifted)
    qs = kin.ik(job.robot, target, job.tool).q[0, job.configuration]
    assert np.degrees(qs[2]) == pytest.approx(-170.0, abs=1e-6)
    assert np.degrees(plain[0, 0, 0]) == pytest.approx(min(10.0, 20.0 - 0.0), abs=1e-6)  # q6 0 -> 20, q3 10
    assert np.degrees(sided[0, 0, 0]) == pytest.approx(-10.0, abs=1e-6)


# ---- the reported angles are of one motion -------------------------------------------------


def test_per_pose_best_angles_break_the_motion_and_one_motion_angles_are_reported(make_job, runner):
    """At SPLIT the per-pose best angles put joint 3 at -172.6 deg at (0,0) and +172.1 deg at
    (0,1) (a wrap through its stop); the rule finds angles of one motion with every pose
    feasible, check reports those (exit 0) and the optimiser's exact check agrees."""
    job = make_job()
    frame = _frame(SPLIT)
    spec = ToolAxis.for_job(job)
    assert isinstance(spec, ToolAngleFreedom)
    targets = np.linalg.inv(job.base2world) @ frame @ job.slot2box
    per_pose = spec.best_angles(job.robot, job.configuration, targets, job.tool)
    q0, status0, _ = _joints(job, per_pose, frame)
    assert np.all(status0 != kin.OUT_OF_REACH) and np.all(job.robot.within_limits(q0))
    assert not _one_motion(job, q0)  # the per-pose rule breaks the motion: joint 3 wraps
    np.testing.assert_array_less(0.0, np.abs(np.degrees(q0[:, 2])) - 150.0)  # q3 near +-180 at every pose

    res = check(job, frame)
    assert res.all_feasible and res.motion.continuous, res.motion.reasons
    assert verify(job, res)
    assert not np.allclose(res.tool_axis, per_pose)
    # the reported joints reach the turned targets, and they are one motion by the check's own test
    q1, status1, _ = _joints(job, res.tool_axis, frame)
    np.testing.assert_allclose(kin.fk_tcp(job.robot, res.q, job.tool), targets @ _rz_all(res.tool_axis), atol=1e-9)
    assert _one_motion(job, q1) and np.all(status1 != kin.OUT_OF_REACH)
    # the optimiser settles to the same angles at this frame, and its exact check agrees
    problem = problem_from_job(job)
    x = problem.settle_angles(np.r_[np.array(SPLIT) / 1000, np.zeros(problem.layout.angles.size)])
    np.testing.assert_allclose(problem.pose_angles(x), res.tool_axis, atol=1e-12)
    assert exact_status(problem, x)[0]
    # the per-pose premise (continuity: false) keeps the per-pose angles and warns of the wrap
    loose = make_job(extra="  continuity: false", name="loose.yaml")
    res_loose = check(loose, frame)
    np.testing.assert_allclose(res_loose.tool_axis, per_pose, atol=1e-12)
    assert res_loose.all_feasible and not res_loose.motion.continuous
    # CLI: check of the one-motion job at SPLIT exits 0
    out = runner.invoke(cli, ["check", str(job.file), "--frame", f"{SPLIT[0]} {SPLIT[1]} {SPLIT[2]} 70 0 0"])
    assert out.exit_code == 0, out.output


def _rz_all(psi):
    return np.stack([hand_frame(abc_deg=(np.degrees(a), 0, 0)) for a in psi])


def test_where_no_one_motion_angles_are_found_the_per_pose_ones_are_reported(make_job, runner):
    """A 4 x 5 box at (300, 200, -100) mm, yaw 0: the per-pose angles put joint 3 on both sides
    of its stop and none of the rule's candidates is one motion. check reports the per-pose
    angles, every pose feasible, and exits 1 naming the wrap: not found, which does not mean
    that no one-motion choice exists."""
    job = make_job(xyz=(300, 200, -100), a=0, counts=(4, 5))
    spec = ToolAxis.for_job(job)
    targets = np.linalg.inv(job.base2world) @ job.box2world @ job.slot2box
    plain = spec.best_angles(job.robot, job.configuration, targets, job.tool)
    motion = Motion(job.index, job.operation)
    assert spec.motion_angles(job.robot, job.configuration, targets, job.tool, 0.0, motion, plain) is None
    res = check(job)
    np.testing.assert_array_equal(res.tool_axis, plain)
    assert res.all_feasible and not res.motion.continuous and not verify(job, res)
    assert any("wrap of joint 3" in r for r in res.motion.reasons)
    out = runner.invoke(cli, ["check", str(job.file)])
    assert out.exit_code == 1 and "wrap of joint 3" in out.output


def test_the_per_pose_angles_stay_where_they_are_one_motion(make_job):
    """At C0 (x = 350 mm) the per-pose best angles are one motion: the rule returns them unchanged."""
    job = make_job()
    spec = ToolAxis.for_job(job)
    targets = np.linalg.inv(job.base2world) @ job.box2world @ job.slot2box
    plain = spec.best_angles(job.robot, job.configuration, targets, job.tool)
    q, _, _ = _joints(job, plain, job.box2world)
    assert _one_motion(job, q)
    motion = Motion(job.index, job.operation)
    np.testing.assert_array_equal(spec.best_angles(job.robot, job.configuration, targets, job.tool, 0.0, motion), plain)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_rule_reports_one_motion_or_keeps_the_per_pose_angles(make_job, seed):
    """Seeded random frames: the reported angles are one motion with every pose feasible
    (Motion.ok, the check's own test) whenever they differ from the per-pose ones; where
    they do not, the per-pose ones are reported (and check says what breaks)."""
    job = make_job(tool="{xyz: [0, 200, 50], abc: [0, 0, 0]}")
    spec = ToolAxis.for_job(job)
    motion = Motion(job.index, job.operation)
    rng = np.random.default_rng(seed)
    changed = 0
    for _ in range(4):
        xyz = rng.uniform([300, -200, -100], [600, 200, 100])
        targets = np.linalg.inv(job.base2world) @ _frame(xyz) @ job.slot2box
        plain = spec.best_angles(job.robot, job.configuration, targets, job.tool)
        rule = spec.best_angles(job.robot, job.configuration, targets, job.tool, 0.0, motion)
        q, status, _ = _joints(job, rule, _frame(xyz))
        if not np.allclose(rule, plain):
            changed += 1
            assert motion.ok(job.robot, q, status)
        res = check(job, _frame(xyz))
        np.testing.assert_allclose(res.tool_axis, rule, atol=1e-12)
        assert verify(job, res) == motion.ok(job.robot, q, status)
    assert changed >= 1  # the case arises on this tool (the premise of the test)


# ---- the optimiser and the default ----------------------------------------------------------


def test_off_axis_jobs_default_to_one_motion(make_job):
    job = make_job()
    assert job.optimize.continuity is True
    assert problem_from_job(job).motion is not None
    assert make_job(extra="  continuity: false", name="off.yaml").optimize.continuity is False
    assert make_job(extra="  continuity: true", name="on.yaml").optimize.continuity is True


@pytest.mark.parametrize("solver", ["slsqp", "trust-constr"])
def test_the_optimiser_finds_a_one_motion_frame_and_check_agrees(make_job, solver):
    """From C0 out of reach (x = 1000 mm): the result is one motion, check at its frame
    passes with the same angles (verify: one motion required), and the exact check agrees."""
    job = make_job(xyz=(1000, -125, 0), extra=f"  solver: {solver}")
    r = optimize_job(job)
    assert r.feasible and r.verdict == "feasible", r.message
    after = check(job, r.frame)
    assert after.motion.continuous and verify(job, after), after.motion.reasons
    problem = problem_from_job(job)
    np.testing.assert_allclose(problem.pose_angles(r.x), after.tool_axis, atol=1e-12)
    feasible, _, _, q = exact_status(problem, r.x)
    assert feasible and np.allclose(q, after.q_solver, atol=1e-9)


def test_the_per_pose_optimum_is_not_taken_when_it_breaks_the_motion(make_job):
    """Per pose (continuity: false) and one motion on the same job from x = 1000 mm: each
    result checks under its own premise; the one-motion result is one motion."""
    loose = make_job(xyz=(1000, -125, 0), extra="  continuity: false", name="loose.yaml")
    strict = make_job(xyz=(1000, -125, 0), name="strict.yaml")
    r0, r1 = optimize_job(loose), optimize_job(strict)
    assert r0.feasible and r1.feasible
    assert verify(loose, check(loose, r0.frame))
    c1 = check(strict, r1.frame)
    assert c1.motion.continuous and verify(strict, c1)
    assert r1.distance >= r0.distance - 1e-6  # one motion only removes frames


def test_a_large_box_keeps_the_rows_sparse(make_job):
    """300 poses: the continuity rows carry at most two angle entries each (CSR)."""
    job = make_job()
    problem = problem_from_job(job)
    from cellplace.optimize.continuity import MotionPairs

    n = 300
    index = np.stack([np.arange(n) // 20, np.arange(n) % 20], axis=1)
    slot = np.tile(problem.slot2box[:1], (n, 1, 1))
    slot[:, 0, 3] += 0.01 * index[:, 0]
    slot[:, 1, 3] += 0.01 * index[:, 1]
    big = dataclasses.replace(
        problem, slot2box=slot, tool_angles=ToolAngleFreedom.of(["free"] * n), motion=MotionPairs.from_grid(index)
    )
    res, _ = big.evaluate(big.start(), smoothing=1e-3)
    g, J = continuity_rows(big, res)
    angle_part = J[:, big.layout.frame_size :]
    assert angle_part.getnnz(axis=1).max() <= 2
    assert J.nnz <= g.size * (big.layout.frame_size + 2)
