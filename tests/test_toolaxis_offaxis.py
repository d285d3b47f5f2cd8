"""tool_axis with the TCP off the flange axis: one optimiser variable per pose (ToolAngles)."""

import dataclasses
import json

import numpy as np
import pytest
from conftest import hand_frame, weiss_with_limits

from cellplace import kinematics as kin
from cellplace.check import check, csv_columns, csv_rows, verify
from cellplace.cli import cli
from cellplace.documents import check_document
from cellplace.job import load_job
from cellplace.optimize import exact_status, optimize, optimize_job, problem_from_job
from cellplace.optimize.constraints import manipulability_and_gradient
from cellplace.optimize.objectives import VirtualDistance
from cellplace.optimize.toolaxis import ToolAngleFreedom, ToolAxis, rz, wrap_pi
from cellplace.optimize.variables import BoxPose, Layout, ToolAngles

Q6 = 20  # deg: joint 6 limited to +-20
#: an L-shaped gripper: the TCP 120 mm beside the flange axis
OFFSET_TOOL = "{xyz: [0, 120, 100], abc: [0, 0, 0]}"
#: the TCP on a tilted tool: z 30 deg from the flange z
TILTED_TOOL = "{xyz: [0, 0, 150], abc: [0, 30, 0]}"

JOB = """\
robot: tight.yaml
box: {{layout: grid, counts: [3, 4], spacing: [50, 50]}}
tcp2slot: {{xyz: [0, 0, 0], abc: [0, 180, 0]}}
{operations}
tool: {tool}
frame: {{xyz: [{x}, -125, 0], abc: [70, 0, 0]}}
optimize:
  variables: [x, y, z]
  bounds: {{x: [200, 1300], y: [-400, 400], z: [-100, 100]}}
{extra}
"""


@pytest.fixture
def make_job(write_file):
    write_file("tight.yaml", weiss_with_limits([-180] * 5 + [-Q6], [180] * 5 + [Q6]))

    def make(axis=None, tool=OFFSET_TOOL, x=350, extra="", name="job.yaml", ops=None):
        if ops is None:
            ops = "" if axis is None else f"operations:\n  - {{name: grasp, tool_axis: {axis}}}"
        text = JOB.format(operations=ops, tool=tool, x=x, extra=extra)
        return load_job(write_file(name, text))

    return make


# ---- the block --------------------------------------------------------------------------


def test_tool_angles_block_and_layout():
    box = BoxPose(np.zeros(6), (0, 1), [[-1, 1], [-1, 1]])
    blk = ToolAngles([1, 3], [[-np.inf, np.inf], [-0.5, 0.5]], n_poses=4)
    lay = Layout([box, blk])
    assert lay.size == 4 and lay.frame_size == 2 and lay.angles is blk
    assert lay.names == ("x", "y", "psi1", "psi3")
    np.testing.assert_array_equal(lay.weights[2:], 0.0)  # the distance to C0 ignores the angles
    np.testing.assert_array_equal(blk.column, [-1, 0, -1, 1])
    np.testing.assert_array_equal(blk.angles([0.3, -0.2]), [0.0, 0.3, 0.0, -0.2])
    np.testing.assert_array_equal(blk.angles(np.array([[0.3, -0.2], [1, 2]]))[1], [0, 1, 0, 2])
    # the chain ignores the per-pose block
    x = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(lay.frame(x), box.frame(x[:2]))
    dw, do = lay.tangents(x, np.zeros((4, 3)), np.eye(3))
    assert dw.shape == (2, 4, 3) and do.shape == (2, 1, 3)
    # wrap: the free angle into [-pi, pi), the bounded one kept
    np.testing.assert_allclose(blk.wrap([3 * np.pi / 2, 0.4]), [-np.pi / 2, 0.4])
    with pytest.raises(ValueError, match="come last"):
        Layout([blk, box])
    with pytest.raises(ValueError, match="frame block"):
        Layout([blk])


def test_rz_is_the_hand_written_rotation():
    for a in (-2.0, 0.0, 0.7, 3.0):
        np.testing.assert_allclose(rz(a), hand_frame(abc_deg=(np.degrees(a), 0, 0)), atol=1e-15)


def test_off_axis_tools_get_the_variable_block(make_job):
    for tool in (OFFSET_TOOL, TILTED_TOOL):
        job = make_job("free", tool=tool)
        assert isinstance(ToolAxis.for_job(job), ToolAngleFreedom)
        problem = problem_from_job(job)
        assert problem.tool_axis is None and problem.layout.angles is not None
        assert problem.n_vars == 3 + job.slot2box.shape[0]


# ---- derivatives ------------------------------------------------------------------------


def _point(problem, seed, x_box):
    rng = np.random.default_rng(seed)
    x = problem.start().copy()
    x[:3] = x_box
    sl = problem.layout.angle_slice
    x[sl] = np.clip(x[sl] + rng.uniform(-0.6, 0.6, x[sl].shape), *problem.layout.bounds[sl].T)
    return x


@pytest.mark.parametrize("tool", [OFFSET_TOOL, TILTED_TOOL])
@pytest.mark.parametrize("smoothing", [1e-3, None])
@pytest.mark.parametrize("x_box", [(0.6, -0.1, 0.02), (1.25, 0.1, 0.0)])  # in reach / partly out of it
def test_angle_derivatives_against_central_differences(make_job, tool, smoothing, x_box):
    problem = problem_from_job(make_job("free", tool=tool))
    x = _point(problem, 3, x_box)
    res, _ = problem.evaluate(x, smoothing=smoothing)
    fd = dataclasses.replace(problem, gradients="fd")
    res_fd, _ = fd.evaluate(x, smoothing=smoothing)
    assert np.allclose(res.q, res_fd.q)
    for name in ("dq", "dv", "dlateral", "dcos_elbow", "daxis1_gap"):
        np.testing.assert_allclose(getattr(res, name), getattr(res_fd, name), atol=2e-6, err_msg=name)
        np.testing.assert_allclose(getattr(res.diag, name), getattr(res_fd.diag, name), atol=2e-6, err_msg=name)
    assert np.abs(res.diag.dq).max() > 0.1  # the angles move the joints
    if x_box[0] > 1.0:
        assert np.abs(res.diag.dv).max() > 1e-3  # and the virtual axis where a pose is out of reach


def _fd_jacobian(fun, x, h=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("axis", ["free", "[-60, 60]"])
def test_constraint_jacobians_and_gradients_against_central_differences(make_job, axis):
    """Every row the optimiser sees, with the angle columns, against differences of its values."""
    problem = problem_from_job(make_job(axis, extra="  min_margin: 2"))
    x = _point(problem, 5, (0.9, -0.05, 0.01))
    res, _ = problem.evaluate(x, smoothing=1e-3)
    ref = res.q

    def at(xx):
        return problem.evaluate(xx, smoothing=1e-3, derivatives=False, reference=ref)[0]

    g, J = problem.limit_margins(res, all_joints=True)
    np.testing.assert_allclose(
        J.toarray(),
        _fd_jacobian(lambda xx: problem.limit_margins(at(xx), all_joints=True, derivatives=False)[0], x),
        atol=1e-5,
    )
    g, J = problem.reach_margins(res)
    np.testing.assert_allclose(
        J.toarray(), _fd_jacobian(lambda xx: problem.reach_margins(at(xx), derivatives=False)[0], x), atol=1e-5
    )
    m, dm = manipulability_and_gradient(problem, res)
    np.testing.assert_allclose(
        dm.toarray(),
        _fd_jacobian(lambda xx: manipulability_and_gradient(problem, at(xx), derivative=False), x),
        atol=1e-5,
    )

    class Cache:
        def __init__(self):
            self.problem = problem

        def get(self, xx):
            return problem.evaluate(xx, smoothing=1e-3)[0]

    obj = VirtualDistance(problem, Cache(), {"njev": 0})
    np.testing.assert_allclose(obj.jac(x), _fd_jacobian(lambda xx: np.array(obj.fun(xx)), x), rtol=1e-5, atol=1e-8)
    # sparse: each row touches its own pose's angle only
    nnz = (J.toarray()[:, problem.layout.angle_slice] != 0).sum(axis=1)
    assert nnz.max() == 1


def test_jacobians_stay_sparse_for_1000_poses(make_job):
    job = make_job("free", ops=None)
    problem = problem_from_job(job)
    big = dataclasses.replace(
        problem,
        slot2box=np.tile(problem.slot2box, (84, 1, 1))[:1000],
        tool_angles=ToolAngleFreedom.of(["free"] * 1000),
        motion=None,  # the limit rows only (the 12 poses' motion pairs do not fit 1000 poses)
    )
    assert big.n_vars == 1003
    x = big.start()
    res, _ = big.evaluate(x, smoothing=1e-3)
    g, J = big.limit_margins(res, all_joints=True)
    assert J.shape == (6000, 1003) and J.nnz <= 6000 * 4  # three frame columns and one angle per row
    assert res.dq.shape == (3, 1000, 6) and res.diag.dq.shape == (1000, 6)


# ---- the reported angles -----------------------------------------------------------------


@pytest.mark.parametrize("tool", [OFFSET_TOOL, TILTED_TOOL])
def test_reported_angles_reproduce_every_pose_through_the_forward_transform(make_job, tool):
    res = check(make_job("free", tool=tool))
    job = res.job
    assert res.tool_axis is not None and not np.allclose(res.tool_axis, 0.0)
    reached = kin.fk_tcp(job.robot, res.q, job.tool)
    for i in range(res.n):
        want = res.tcp2base[i] @ hand_frame(abc_deg=(np.degrees(res.tool_axis[i]), 0, 0))
        np.testing.assert_allclose(reached[i], want, atol=1e-9)


def test_the_angle_rule_is_the_best_margin_on_a_fine_scan(make_job):
    """best_angles against a brute-force scan of 3600 angles per pose: no worse worst margin."""
    job = make_job("[-150, 60]")
    res = check(job)
    spec = ToolAxis.for_job(job)
    psi = np.linspace(np.radians(-150), np.radians(60), 3600)
    tool_inv = np.linalg.inv(job.tool)
    best_scan = []
    for i in range(res.n):
        F = res.tcp2base[i] @ rz(psi) @ tool_inv
        q = kin.ik(job.robot, F @ job.tool, job.tool).q[:, job.configuration]
        ok = kin.ik(job.robot, F @ job.tool, job.tool).status[:, job.configuration] != kin.OUT_OF_REACH
        m = np.where(ok, job.robot.worst_margin(q)[0], -np.inf)
        best_scan.append(m.max())
    assert np.all(res.margin_min >= np.array(best_scan) - 1e-9)
    assert np.all((res.tool_axis >= spec.lo - 1e-12) & (res.tool_axis <= spec.hi + 1e-12))


def test_free_angles_make_c0_feasible_and_outputs_report_them(make_job, runner):
    nominal = check(make_job())
    assert not nominal.feasible.any()  # joint 6 beyond +-20 deg at every pose
    res = check(make_job("free"))
    assert res.all_feasible and verify(res.job, res)
    doc = check_document(res)
    assert [p["tool_axis_deg"] for p in doc["poses"]] == pytest.approx(np.degrees(res.tool_axis), abs=1e-8)
    assert csv_columns(res)[-1] == "tool_axis_deg"
    assert [float(r[-1]) for r in csv_rows(res)] == pytest.approx(np.degrees(res.tool_axis), abs=1e-5)
    out = runner.invoke(cli, ["check", str(res.job.file)])
    assert out.exit_code == 0 and "tool axis" in out.output


def test_only_the_operations_with_the_key_turn(make_job):
    ops = (
        "operations:\n  - {name: grasp, tool_axis: free}\n  - {name: place, offset: {xyz: [0, 0, 30], abc: [0, 0, 0]}}"
    )
    job = make_job(ops=ops)
    problem = problem_from_job(job)
    assert problem.layout.angles.size == job.slot2box.shape[0] // 2
    res = check(job)
    np.testing.assert_array_equal(res.tool_axis[job.operation == 1], 0.0)
    assert not np.allclose(res.tool_axis[job.operation == 0], 0.0)


# ---- the optimiser -----------------------------------------------------------------------


@pytest.mark.parametrize("solver", ["slsqp", "trust-constr"])
def test_a_job_infeasible_without_the_freedom_becomes_feasible_with_it(make_job, solver):
    extra = f"  solver: {solver}"
    job0 = make_job(x=1000, extra=extra, name="fixed.yaml")
    r0 = optimize(problem_from_job(job0), solver="slsqp")
    assert not r0.feasible and not verify(job0, check(job0, r0.frame))
    job = make_job("free", x=1000, extra=extra)
    assert not check(job).all_feasible  # C0 out of reach: the optimiser has to move the box
    r = optimize_job(job)
    after = check(job, r.frame)
    assert r.feasible and r.verdict == "feasible"
    assert verify(job, after), after.summary()
    assert r.distance > 0.1
    # the result's angles are the reported ones, and the exact check agrees on every joint
    problem = problem_from_job(job)
    np.testing.assert_allclose(problem.pose_angles(r.x), after.tool_axis, atol=1e-12)
    feasible, _, _, q = exact_status(problem, r.x)
    assert feasible and np.allclose(q, after.q, atol=1e-9)
    assert r.tolerance is not None and r.tolerance.held >= 0  # reported, with the angles fixed


def test_an_interval_is_kept_by_the_optimiser(make_job):
    job = make_job("[-60, 60]", x=1000)
    r = optimize_job(job)
    after = check(job, r.frame)
    assert r.feasible and verify(job, after)
    assert np.all(np.abs(after.tool_axis) <= np.radians(60) + 1e-12)


@pytest.mark.parametrize("objective", ["feasibility", "margin", "manipulability"])
def test_the_other_objectives_run_with_the_block(make_job, objective):
    job = make_job("free", x=1000)
    r = optimize(problem_from_job(job), objective=objective, maxiter=60)
    assert r.feasible
    assert verify(job, check(job, r.frame))
    if objective == "margin":
        # one motion (the default): q4 sits on its +-180 stop at every pose (the tool points
        # down), so the smallest frame error splits it across the stop: the held tolerance is 0
        assert r.tolerance.held == 0.0 and r.tolerance.failure["what"] == "motion"
        # per pose (continuity: false), away from the boundary the held tolerance (angles fixed) is positive
        loose = make_job("free", x=1000, extra="  continuity: false", name="loose.yaml")
        r = optimize(problem_from_job(loose), objective=objective, maxiter=60)
        assert r.feasible and r.tolerance.held > 0


def test_no_optimize_key_is_refused_with_the_angles(make_job):
    """Since issue 11 every optimize key combines with per-pose tool angles (an empty refusal list)."""
    from cellplace.job import _OFF_AXIS_REFUSED

    assert _OFF_AXIS_REFUSED == ()
    for extra in (
        "  continuity: true",
        "  tolerance: {xyz: [1, 1, 1], abc: [0.1, 0.1, 0.1]}",
        "  reach_margin: 10",
        "  min_wrist: 5",
        "  objective: robust",
        "  floor: {z: -400, clearance: 0}",
    ):
        job = make_job("free", extra=extra)
        assert problem_from_job(job).layout.angles is not None


def test_the_global_stage_runs_with_the_angles_settled_per_start(make_job):
    from cellplace.job import SearchSpec
    from cellplace.optimize import search_starts

    job = make_job("free", x=1000)
    problem = problem_from_job(job)
    budget = SearchSpec(starts=4, candidates=256)
    X, scores = search_starts(problem, budget)
    assert X.shape[0] >= 1 and X.shape[1] == problem.n_vars
    for x in X:  # each start's angles are the reported ones at its frame
        np.testing.assert_allclose(x, problem.settle_angles(x), atol=1e-12)
    r = optimize_job(job, search=budget)
    usual = [x for x in r.search["runs"] if "ball_round" not in x and "wide_from" not in x]
    assert r.search["skipped"] is None and len(usual) == 1 + X.shape[0] and r.starts == len(r.search["runs"])


def test_wrap_of_free_angles():
    assert wrap_pi(np.pi) == pytest.approx(-np.pi)


def test_json_of_optimize_reports_the_angles(make_job, runner, tmp_path):
    job = make_job("free", x=1000)
    out = runner.invoke(cli, ["optimize", str(job.file), "--json", "--no-timing", "--starts", "0"])
    assert out.exit_code == 0, out.output
    doc = json.loads(out.output)
    assert doc["feasible"] is True
    text = json.dumps(doc)
    assert "tool_axis_deg" in text


@pytest.mark.parametrize("tool", [OFFSET_TOOL, "{xyz: [0, 0, 100], abc: [0, 0, 0]}"])
def test_export_writes_the_turned_targets_the_joints_reach(make_job, tool):
    """Off the axis and on it (closed form): the exported Cartesian target of every pose is
    the one its exported joints reach, ``target @ Rz(psi)``."""
    from cellplace.export import prepare

    job = make_job("free", tool=tool)
    data = prepare(job, generated="2000-01-01T00:00:00Z")
    reached = kin.fk_tcp(job.robot, data.q, job.tool)
    np.testing.assert_allclose(reached, data.tcp2base, atol=1e-6)  # joints printed to 1e-6 deg
    np.testing.assert_allclose(data.box2base @ data.tcp2box, data.tcp2base, atol=1e-12)


def test_min_margin_counts_in_the_angle_rule_and_check_agrees(write_file):
    """With optimize.min_margin the rule ranks the joints' slack beyond it: the optimiser's
    verdict and check's (verify) agree, and every joint keeps the margin."""
    write_file("wide4.yaml", weiss_with_limits([-180, -180, -180, -200, -180, -Q6], [180, 180, 180, 200, 180, Q6]))
    text = JOB.format(
        operations="operations:\n  - {name: grasp, tool_axis: free}", tool=OFFSET_TOOL, x=1000, extra="  min_margin: 3"
    ).replace("robot: tight.yaml", "robot: wide4.yaml")
    job = load_job(write_file("margin.yaml", text))
    r = optimize_job(job)
    after = check(job, r.frame)
    assert r.feasible and verify(job, after)
    assert after.margin_min.min() >= np.radians(3) - 1e-9
    problem = problem_from_job(job)
    np.testing.assert_allclose(problem.pose_angles(r.x), after.tool_axis, atol=1e-12)


def test_the_angle_rule_ranks_the_slack_beyond_min_margin(make_job):
    """Near the reach edge the joint margin trades against the reach margin: without
    min_margin the rule balances the two (q6 keeps about 1 deg at pose (1,0)); with
    min_margin 1.5 deg it keeps q6 1.5 deg inside wherever the pose allows it."""
    job = make_job("free", x=1000)
    problem = problem_from_job(job)
    x = np.r_[0.6918, -0.1158, -0.031, np.zeros(problem.layout.angles.size)]
    T = problem.world2base @ problem.box2world(x) @ problem.slot2box
    spec = ToolAxis.for_job(job)

    def q6_margin(min_margin):
        psi = spec.best_angles(job.robot, 0, T, job.tool, min_margin)
        q = kin.ik(job.robot, T @ rz(psi), job.tool).q[:, 0]
        return np.degrees(np.minimum(q - job.robot.lower, job.robot.upper - q)[:, 5])

    plain, strict = q6_margin(0.0), q6_margin(np.radians(1.5))
    assert plain[4] < 1.5 <= strict[4]
    assert np.all(strict >= np.minimum(plain, 1.5) - 1e-6)  # never worse where 1.5 deg was out of reach


# ---- the design keys and the cell constraints with the angles ----------------------------------

DESIGN = "  reach_margin: 20\n  min_elbow: 10\n  min_wrist: 15"
CELL = "  table: {rectangle: [[0, -600], [1300, 600]]}\n  keepout: {radius: 150}\n  floor: {z: -400, clearance: 50}"


@pytest.mark.parametrize("tool", [OFFSET_TOOL, TILTED_TOOL])
def test_design_key_rows_with_the_angle_columns_against_central_differences(make_job, tool):
    """reach_margin, min_elbow, min_wrist (TolerantMargins without a tolerance): every row,
    frame and angle columns, against differences of its values; one angle entry per row."""
    from cellplace.optimize.tolerance import TolerantMargins

    problem = problem_from_job(make_job("free", tool=tool, extra=DESIGN))
    assert problem.has_design_keys
    x = _point(problem, 11, (0.6, -0.1, 0.02))
    res, _ = problem.evaluate(x, smoothing=1e-3)
    ref = res.q
    rows = TolerantMargins(None)

    def at(xx):  # the rows' values need a result with derivatives (their Jacobian comes along)
        return problem.evaluate(xx, smoothing=1e-3, reference=ref)[0]

    g, J = rows.values(problem, res, x)
    assert J.shape == (g.size, problem.n_vars)
    dense = J.toarray()
    fd = _fd_jacobian(lambda xx: rows.values(problem, at(xx), xx)[0], x)
    np.testing.assert_allclose(dense, fd, atol=1e-5)
    angles = dense[:, problem.layout.angle_slice]
    assert np.abs(angles).max() > 0.05 and (angles != 0).sum(axis=1).max() == 1
    # with the epigraph column (the margin objective's t): one more, zero column
    g2, J2 = rows.values(problem, res, np.r_[x, 0.0], epigraph=True)
    assert J2.shape == (g.size, problem.n_vars + 1) and abs(J2[:, -1]).max() == 0


@pytest.mark.parametrize("tool", [OFFSET_TOOL, TILTED_TOOL])
def test_cell_rows_with_the_angle_columns_against_central_differences(make_job, tool):
    """table, keepout, floor: the box's rows have no angle entries, the floor's (elbow and
    wrist centre) one per row; all against differences of the values."""
    problem = problem_from_job(make_job("free", tool=tool, extra=CELL))
    x = _point(problem, 12, (0.6, -0.1, 0.02))
    res, _ = problem.evaluate(x, smoothing=1e-3)
    ref = res.q

    def at(xx):
        return problem.evaluate(xx, smoothing=1e-3, derivatives=False, reference=ref)[0]

    g, J = problem.cell.rows(problem, res, x)
    dense = J.toarray()
    fd = _fd_jacobian(lambda xx: problem.cell.rows(problem, at(xx), xx)[0], x)
    np.testing.assert_allclose(dense, fd, atol=1e-6)
    n = problem.n_poses
    angles = dense[:, problem.layout.angle_slice]
    box_rows = g.size - 2 * n  # table (8 corners x 4 edges) and keep-out first, then 2 floor rows per pose
    assert box_rows == 8 * 4 + 1
    assert not angles[:box_rows].any()
    assert np.abs(angles[box_rows:]).max() > 1e-3 and (angles[box_rows:] != 0).sum(axis=1).max() == 1


def test_floor_clearance_of_the_turned_wrist_centres_is_exact(make_job, write_file):
    """The floor's exact check (optimiser and check) measures the wrist centre of the turned
    target. The grasp tilted 30 deg from vertical (about the box's y): turning about the TCP
    z then moves the centre of the L-shaped tool (TCP 120 mm off the flange axis) up and down."""
    from cellplace.optimize.problem import _wcp_z

    make_job()  # writes the robot file
    text = JOB.format(
        operations="operations:\n  - {name: grasp, tool_axis: free}", tool=OFFSET_TOOL, x=450, extra=CELL
    ).replace("abc: [0, 180, 0]}", "abc: [0, 150, 0]}")
    job = load_job(write_file("tilted.yaml", text))
    problem = problem_from_job(job)
    x = problem.start()
    C = problem.box2world(x)[None]
    res = check(job)
    turned = _wcp_z(problem, C, x[None])[0]
    nominal = _wcp_z(problem, C)[0]
    # the wrist centre of the reported joints (the forward transform) is the turned one
    flange = kin.fk_tcp(job.robot, res.q, np.eye(4))
    wcp = (flange @ job.robot.geometry.B6_inv)[:, :3, 3] @ job.base2world[2, :3] + job.base2world[2, 3]
    np.testing.assert_allclose(turned, wcp, atol=1e-9)
    assert np.abs(nominal - turned).max() > 1e-3  # the nominal (unturned) centre is elsewhere
    floor, clearance = job.optimize.floor
    np.testing.assert_allclose(res.cell["wcp"], wcp - floor - clearance, atol=1e-9)  # check measures the turned one
    # and the optimiser's floor rows have angle entries here
    r, _ = problem.evaluate(x, smoothing=1e-3)
    J = problem.cell.rows(problem, r, x)[1].toarray()
    assert np.abs(J[-problem.n_poses :, problem.layout.angle_slice]).max() > 1e-3


@pytest.mark.parametrize("extra", [DESIGN, CELL])
def test_design_keys_and_cell_limits_are_optimised_with_the_angles(make_job, extra):
    """From C0 out of reach the optimiser finds a frame that holds the keys with the reported
    angles, one motion; check agrees (verify) and its exact slacks hold."""
    job = make_job("free", x=1000, extra=extra)
    r = optimize_job(job)
    assert r.feasible and r.verdict == "feasible", r.message
    after = check(job, r.frame)
    assert verify(job, after) and after.motion.continuous
    problem = problem_from_job(job)
    np.testing.assert_allclose(problem.pose_angles(r.x), after.tool_axis, atol=1e-12)
    assert exact_status(problem, r.x)[0]
    if extra is DESIGN:
        assert after.wrist.min() >= np.sin(np.radians(15)) - 1e-9
        assert np.degrees(after.elbow_bend).min() >= 10 - 1e-6
    else:
        assert all(np.min(v) >= -1e-9 for v in after.cell.values())


def test_the_angle_rule_ranks_the_design_keys(make_job):
    """min_wrist 54 deg at x = 450 mm: the best joint-margin angles leave the wrist at 53.9 deg
    at two poses (q4 sits on its stop at every angle, so the joints tie and the reach margin
    decides); ranked with the wrist's slack, the rule keeps every pose's wrist above 54 deg
    with the joints in their limits, and check (and the exact verdict) pass."""
    job = make_job("free", x=450, extra="  min_wrist: 54")
    spec = ToolAxis.for_job(job)
    assert spec.design == (0.0, 0.0, pytest.approx(np.radians(54)))
    plain = dataclasses.replace(spec, design=(0.0, 0.0, 0.0))
    T = check(job).tcp2base

    def wrist_and_limits(s):
        psi = s.best_angles(job.robot, job.configuration, T, job.tool)
        q = kin.ik(job.robot, T @ rz(psi), job.tool).q[:, job.configuration]
        wrist = np.degrees(np.arcsin(np.abs(np.sin(job.robot.theta_from_q(q)[:, 4]))))
        return wrist, job.robot.within_limits(q)

    w0, in0 = wrist_and_limits(plain)
    w1, in1 = wrist_and_limits(spec)
    assert in0.all() and (w0 < 54).sum() >= 2  # the premise: joint margins alone break min_wrist
    assert in1.all() and w1.min() >= 54
    res = check(job)
    assert res.all_feasible and verify(job, res)
    problem = problem_from_job(job)
    assert exact_status(problem, problem.start())[0]


# ---- a placement tolerance and the robust objective with the angles -----------------------------

#: joint 4 over +-200 deg: on the tight robot q4 sits on its +-180 stop at every pose (the
#: tool points down), so with one motion no frame error at all is held there
WIDE4 = ([-180, -180, -180, -200, -180, -Q6], [180, 180, 180, 200, 180, Q6])


@pytest.fixture
def wide_job(write_file):
    write_file("wide4.yaml", weiss_with_limits(*WIDE4))

    def make(extra="", x=1000, name="wide.yaml"):
        text = JOB.format(
            operations="operations:\n  - {name: grasp, tool_axis: free}", tool=OFFSET_TOOL, x=x, extra=extra
        ).replace("robot: tight.yaml", "robot: wide4.yaml")
        return load_job(write_file(name, text))

    return make


def test_allowances_hold_the_angles_and_the_tolerant_rows_get_their_columns(wide_job):
    """The allowances of a problem with angles are those of its frozen copy (the angles held,
    the turned targets); the tolerant rows (tolerance and robust) against central differences
    with the allowances fixed, frame and angle columns, and the robust t column."""
    from cellplace.optimize.tolerance import TolerantMargins, allowances, uniform_delta

    problem = problem_from_job(wide_job(extra="  reach_margin: 5\n  min_wrist: 5", x=450))
    x = _point(problem, 13, (0.6, -0.1, 0.02))
    delta = uniform_delta(2e-3)
    a = allowances(problem, x, delta)
    frozen, xf = problem.frozen(x)
    b = allowances(frozen, xf, delta)
    for name in ("q", "r", "gap", "sin5", "q2", "r2", "gap2", "sin52"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-12, err_msg=name)
    # not the allowances of the unturned targets (the angles matter)
    plain = dataclasses.replace(problem, tool_angles=None, motion=None)
    assert np.abs(allowances(plain, x[:3], delta).q - a.q).max() > 1e-4
    res, _ = problem.evaluate(x, smoothing=1e-3)
    ref = res.q

    def at(xx):
        return problem.evaluate(xx, smoothing=1e-3, reference=ref)[0]

    for rows, xx in ((TolerantMargins(a, 1.0), x), (TolerantMargins(a, 1.0, robust=True), np.r_[x, 1e-3])):
        g, J = rows.values(problem, res, xx, epigraph=rows.robust)
        fd = _fd_jacobian(lambda v: rows.values(problem, at(v[: problem.n_vars]), v, epigraph=rows.robust)[0], xx)
        np.testing.assert_allclose(J.toarray(), fd, atol=1e-5)
        per_row = (J.toarray()[:, problem.layout.angle_slice] != 0).sum(axis=1)
        # per-pose rows move with their own pose's angle; the motion rows with the allowances
        # (tolerance, continuity on: last) with the angles of both poses of a pair
        m = 0
        if rows.covers_motion and problem.motion is not None:
            from cellplace.optimize.continuity import continuity_rows

            m = continuity_rows(problem, res, derivatives=False)[0].size
        assert per_row[: per_row.size - m].max() == 1 and per_row.max() <= 2


def test_a_requested_tolerance_is_held_with_the_angles(wide_job):
    """optimize with a tolerance (+-1 mm, +-0.1 deg) and one motion: the result holds it by the
    exact check at the corners and samples (the angles held at the result's), check agrees."""
    from cellplace.optimize.tolerance import check_tolerance

    job = wide_job(extra="  tolerance: {xyz: [1, 1, 1], abc: [0.1, 0.1, 0.1]}")
    r = optimize_job(job)
    assert r.feasible and r.tolerant, r.message
    problem = problem_from_job(job)
    assert check_tolerance(problem, r.x, job.optimize.tolerance, samples=256, seed=3).held
    after = check(job, r.frame)
    assert verify(job, after) and after.motion.continuous
    np.testing.assert_allclose(problem.pose_angles(r.x), after.tool_axis, atol=1e-12)
    # without the angles held the tolerance would not even be defined per pose: the frozen copy is checked
    assert r.tolerance.held >= 1e-3 - 1e-6


def test_the_robust_objective_runs_with_the_angles(wide_job, runner):
    """objective robust: a feasible, one-motion result whose value is the held tolerance (exact
    check, angles held), larger than the nearest result's; the CLI option too."""
    job = wide_job()
    near = optimize_job(job)
    rob = optimize_job(job, objective="robust")
    assert near.feasible and rob.feasible
    assert rob.fun == pytest.approx(rob.tolerance.held) and rob.fun > near.tolerance.held
    after = check(job, rob.frame)
    assert verify(job, after) and after.motion.continuous
    out = runner.invoke(cli, ["optimize", str(job.file), "--objective", "robust", "--no-timing", "--starts", "0"])
    assert out.exit_code == 0, out.output
