"""The optimiser package's units: variable blocks and layouts, constraints and objectives
(gradients against central differences), phases' records, status codes, and a new
variable block written here only (the extensibility the package is shaped for).

SI units inside (m, rad). No timing.
"""

import dataclasses

import numpy as np
import pytest

from cellplace import transforms as tf
from cellplace.check import check
from cellplace.job import load_job
from cellplace.optimize import (
    STATUS,
    SUCCESS,
    Block,
    BoxPose,
    Feasibility,
    Layout,
    LimitMargins,
    Manipulability,
    ManipulabilityFloor,
    Margin,
    Nearest,
    PhaseResult,
    Problem,
    ReachMargins,
    exact_status,
    optimize,
    optimize_job,
    problem_from_job,
)
from cellplace.optimize import result as rs
from cellplace.optimize.objectives import VirtualDistance
from cellplace.optimize.phases import Recorder, _Cache

JOBS = ["hex-19", "impossible", "pallet-8x10-m20ia-edge", "paper-5x6", "plate-96-kr6", "tray-7x9-kr6-edge"]


class ZShift(Block):
    """A new freedom, defined in this test only: every pose shifted by t (m) along world z."""

    def __init__(self, start=0.0, bounds=(-0.5, 0.5)):
        self.size = 1
        self.names = ("t",)
        self.bounds = np.array([bounds], dtype=float)
        self.reference = np.array([start], dtype=float)
        self.start = np.clip(self.reference, self.bounds[:, 0], self.bounds[:, 1])
        self.weights = np.array([1.0])

    def frame(self, values):
        return tf.frame_from_xyzabc(np.array([0.0, 0.0, values[0]]), np.zeros(3))

    def frames(self, V):
        xyz = np.zeros((V.shape[0], 3))
        xyz[:, 2] = V[:, 0]
        return tf.frame_from_xyzabc(xyz, np.zeros_like(xyz))

    def tangents(self, values, frame, points, rot):
        return np.broadcast_to(rot[:, 2], points.shape)[None], np.zeros((1, 3))


@pytest.fixture(scope="module")
def paper():
    return load_job("jobs/paper-5x6.yaml")


@pytest.fixture(scope="module")
def solved():
    """The tray's problem (KR 6, datasheet limits) and its optimum, a feasible point."""
    problem = problem_from_job(load_job("jobs/tray-7x9-kr6-edge.yaml"))
    return problem, optimize(problem)


def shifted_problem(job):
    """The paper's job with the box free in x, y, a and the new ZShift block in front."""
    base = problem_from_job(job)
    var = (0, 1, 3)
    rows = [base.var.index(i) for i in var]
    box = BoxPose(base.p0, var, base.bounds[rows], base.angle_scale)
    layout = Layout([ZShift(0.0, (-0.3, 0.3)), box])
    return Problem(
        robot=job.robot,
        tool=job.tool,
        base2world=job.base2world,
        slot2box=job.slot2box,
        configuration=job.configuration,
        p0=base.p0,
        var=var,
        bounds=base.bounds[rows],
        angle_scale=base.angle_scale,
        min_margin=base.min_margin,
        smoothing=base.smoothing,
        layout=layout,
    )


# ---- layouts ----------------------------------------------------------------------------


def test_layout_stacks_blocks_and_reads_them_back():
    p0 = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    box = BoxPose(p0, (0, 3, 5), [[-1, 1], [-np.inf, np.inf], [0.0, 0.2]], angle_scale=0.25)
    z = ZShift(0.05, (0.0, 0.1))
    lay = Layout([z, box])
    assert lay.size == 4 and lay.names == ("t", "x", "a", "c")
    np.testing.assert_array_equal(lay.bounds, [[0.0, 0.1], [-1, 1], [-np.inf, np.inf], [0.0, 0.2]])
    np.testing.assert_array_equal(lay.reference, [0.05, 0.1, 0.4, 0.6])
    np.testing.assert_array_equal(lay.start, [0.05, 0.1, 0.4, 0.2])  # c clipped into its bounds
    np.testing.assert_array_equal(lay.weights, [1.0, 1.0, 0.25, 0.25])
    x = np.array([0.07, -0.3, 1.0, 0.1])
    t, b = lay.split(x)
    np.testing.assert_array_equal(t, [0.07])
    np.testing.assert_array_equal(b, [-0.3, 1.0, 0.1])
    assert lay.read(x) == {"t": 0.07, "x": -0.3, "a": 1.0, "c": 0.1}
    # fixed components stay at p0, the free ones take x
    np.testing.assert_array_equal(box.params(b), [-0.3, 0.2, 0.3, 1.0, 0.5, 0.1])
    # the chain world <- z shift <- box, one frame and many
    want = tf.frame_from_xyzabc(np.array([0, 0, 0.07]), np.zeros(3)) @ tf.frame_from_xyzabc(
        np.array([-0.3, 0.2, 0.3]), np.array([1.0, 0.5, 0.1])
    )
    np.testing.assert_allclose(lay.frame(x), want, atol=1e-15)
    X = np.array([x, x + 0.01, x - 0.02])
    np.testing.assert_allclose(lay.frames(X), np.stack([lay.frame(r) for r in X]), atol=1e-15)
    # wrap: a free angle goes by whole turns toward the reference where its bounds allow
    w = lay.wrap([0.07, -0.3, 1.0 + 4 * np.pi, 0.1])
    np.testing.assert_allclose(w, [0.07, -0.3, 1.0, 0.1], atol=1e-12)
    assert lay.wrap([0.07, -0.3, 1.0, 0.1 + 2 * np.pi])[3] == pytest.approx(0.1, abs=1e-12)
    assert lay.wrap([0.07, -0.3, 1.0, 0.25 + 2 * np.pi])[3] == 0.25 + 2 * np.pi  # 0.25 is outside c's bounds: kept


def test_problem_flange2base_matches_frame_by_frame(paper):
    problem = problem_from_job(paper)
    X = problem.start() + np.array([[0.0, 0, 0, 0], [0.01, -0.02, 0.03, 0.2]])
    F = problem.flange2base(X)
    assert F.shape == (2, paper.n_poses, 4, 4)
    for i in range(2):
        want = problem.world2base @ problem.box2world(X[i]) @ problem.flange2box
        np.testing.assert_allclose(F[i], want, atol=1e-14)
    np.testing.assert_allclose(problem.flange2box, paper.slot2box @ tf.invert(paper.tool), atol=1e-15)


def _wcp_and_rotation(problem, x):
    F = problem.world2base @ problem.box2world(x) @ problem.flange2box
    return (F @ problem.robot.geometry.B6_inv)[:, :3, 3], F[:, :3, :3]


def turntable_problem(job):
    """The paper's box on a turntable (a BoxPose turning about z at (0.4, 0.1, 0) m) behind a ZShift."""
    base = problem_from_job(job)
    table = BoxPose([0.4, 0.1, 0.0, 0.3, 0.0, 0.0], (3,), [[-np.pi, np.pi]])
    box = BoxPose(base.p0 - [0.4, 0.1, 0, 0.3, 0, 0], base.var, base.bounds, base.angle_scale)
    return dataclasses.replace(shifted_problem(job), layout=Layout([ZShift(), table, box]))


@pytest.mark.parametrize("which", ["box", "zshift+box", "zshift+turntable+box"])
def test_block_tangents_match_central_differences(paper, which):
    make = {"box": problem_from_job, "zshift+box": shifted_problem, "zshift+turntable+box": turntable_problem}
    problem = make[which](paper)
    x = problem.start() + 0.05 * np.linspace(-1, 1, problem.n_vars)
    dwcp, domega = problem.layout.tangents(x, problem._wcp_in_box, problem.world2base[:3, :3])
    assert dwcp.shape == (problem.n_vars, problem.n_poses, 3) and domega.shape == (problem.n_vars, 1, 3)
    h = 1e-6
    _, R = _wcp_and_rotation(problem, x)
    for i in range(problem.n_vars):
        e = np.zeros(problem.n_vars)
        e[i] = h
        wp, Rp = _wcp_and_rotation(problem, x + e)
        wm, Rm = _wcp_and_rotation(problem, x - e)
        np.testing.assert_allclose(dwcp[i], (wp - wm) / (2 * h), atol=1e-8)
        S = ((Rp - Rm) / (2 * h)) @ np.swapaxes(R, 1, 2)  # skew(omega) per pose
        omega = np.stack([S[:, 2, 1], S[:, 0, 2], S[:, 1, 0]], axis=1)
        np.testing.assert_allclose(np.broadcast_to(domega[i], omega.shape), omega, atol=1e-8)


# ---- constraints and objectives: gradients against central differences --------------------


def _fd(fun, xx, h=1e-6):
    cols = []
    for i in range(len(xx)):
        e = np.zeros(len(xx))
        e[i] = h
        cols.append((fun(xx + e) - fun(xx - e)) / (2 * h))
    return np.stack(cols, axis=-1)


CONSTRAINTS = {
    "limits": (LimitMargins(), False),
    "limits-margin-epigraph": (LimitMargins(None, all_joints=True, minus_t=True), True),
    "reach": (ReachMargins(), False),
    "reach-epigraph": (ReachMargins(), True),
    "manipulability-floor": (ManipulabilityFloor(), True),
}


@pytest.mark.parametrize("name", list(CONSTRAINTS))
def test_constraint_jacobians_match_central_differences(solved, name):
    problem, result = solved
    con, epigraph = CONSTRAINTS[name]
    k = problem.n_vars
    q_ref = exact_status(problem, result.x)[3]
    x = result.x + 1e-3  # off the optimum: active and inactive rows alike
    xx = np.concatenate([x, [0.01]]) if epigraph else x

    def g(xv):
        res = problem.evaluate(xv[:k], reference=q_ref)[0]
        return con.values(problem, res, xv, epigraph)[0]

    g0, J = con.values(problem, problem.evaluate(x, reference=q_ref)[0], xx, epigraph)
    assert g0.size >= problem.n_poses and J.shape == (g0.size, xx.size)
    Jfd = _fd(g, xx)
    np.testing.assert_allclose(J, Jfd, rtol=1e-4, atol=1e-6 * np.abs(Jfd).max())


@pytest.mark.parametrize("objective", [Nearest(), Feasibility(), Margin(), Manipulability()])
def test_objective_gradients_match_central_differences(solved, objective):
    problem, result = solved
    k = problem.n_vars
    fun, jac = objective.functions(problem, result.x - 0.02)
    xx = result.x + np.linspace(0.01, 0.04, k)
    if objective.epigraph:
        xx = np.concatenate([xx, [0.3]])
    np.testing.assert_allclose(jac(xx), _fd(lambda v: np.array(fun(v)), xx), rtol=1e-6, atol=1e-9)
    assert objective.epigraph == (objective.name in ("margin", "manipulability"))


def test_nearest_and_feasibility_centres(solved):
    problem, result = solved
    fun, _ = Nearest().functions(problem, result.x)
    assert fun(problem.layout.reference) == 0.0  # nearest: distance to C0
    assert np.isclose(fun(result.x), problem.distance(result.x) ** 2)
    fun, _ = Feasibility().functions(problem, result.x)
    assert fun(result.x) == 0.0  # the projection: distance to phase 1's point


def test_feasibility_phase_objective_gradient(paper):
    problem = problem_from_job(paper)
    counter = {"nfev": 0, "njev": 0, "nit": 0}
    obj = VirtualDistance(problem, _Cache(problem, problem.smoothing, counter, None), counter)
    x = problem.start()  # C0 is infeasible: v > 0 on some poses
    assert obj.fun(x) > 0
    np.testing.assert_allclose(obj.jac(x), _fd(lambda v: np.array(obj.fun(v)), x), rtol=1e-5)
    assert np.isclose(
        obj.raw(x),
        np.sum(problem.evaluate(x, smoothing=problem.smoothing)[0].v ** 2)
        + np.sum(problem.evaluate(x, smoothing=problem.smoothing)[0].lateral ** 2),
    )


# ---- status, success, phases ---------------------------------------------------------------


def test_status_codes_are_fixed_and_distinct():
    assert sorted(STATUS) == list(range(12))  # 8: ON_LINE_TO_C0 (issue 9), 9-11: the time budget (issue 15)
    assert len(set(STATUS.values())) == len(STATUS)
    assert SUCCESS == {rs.CONVERGED, rs.START_FEASIBLE, rs.FEASIBILITY_PHASE}


@pytest.mark.parametrize("name", JOBS)
def test_result_status_message_success_and_phase_counts(name):
    job = load_job(f"jobs/{name}.yaml")
    r = optimize_job(job)
    assert r.status in STATUS and r.message == STATUS[r.status]
    assert r.success == (r.status in SUCCESS)
    assert not (r.success and not r.feasible)
    if r.feasible:  # the eight-branch check agrees
        assert check(job, r.frame, r.configuration).feasible.all()
    # every iteration and evaluation belongs to one phase, screening re-solves included
    assert all(isinstance(p, PhaseResult) for p in r.phase_results)
    assert sum(p.nit for p in r.phase_results) == r.nit
    assert sum(p.nfev for p in r.phase_results) == r.nfev
    assert [d["nit"] for d in r.phases] == [p.nit for p in r.phase_results]
    if r.status == rs.START_FEASIBLE:
        assert r.nit == 0 and not r.phases


def test_infeasible_job_is_no_success():
    r = optimize_job(load_job("jobs/impossible.yaml"))
    assert not r.feasible and not r.success
    assert r.status == rs.INFEASIBLE and r.message == STATUS[rs.INFEASIBLE]
    assert r.phase_results and all(p.name == "feasibility" for p in r.phase_results)


def test_feasibility_objective_reports_success(paper):
    # with continuity (optimize: continuity: true) phase 1's frame has a wrap of joint 3: the
    # objective projects it onto the continuous frames in a criterion phase
    strict = dataclasses.replace(paper, optimize=dataclasses.replace(paper.optimize, continuity=True))
    r_motion = optimize_job(strict, objective="feasibility")
    assert r_motion.feasible and r_motion.success and r_motion.status == rs.CONVERGED
    assert check(strict, r_motion.frame, r_motion.configuration).ok
    loose = dataclasses.replace(paper, optimize=dataclasses.replace(paper.optimize, continuity=False))
    r = optimize_job(loose, objective="feasibility")  # per pose: phase 1's frame is the answer
    assert r.feasible and r.success and r.status == rs.FEASIBILITY_PHASE
    assert "StopIteration" not in r.message
    assert check(loose, r.frame, r.configuration).feasible.all()
    # the solver's own words stay with the phase
    assert "StopIteration" in r.phase_results[-1].message


def test_paper_job_converges_and_c0_feasible_job_keeps_c0(paper):
    r = optimize_job(paper)
    assert r.status == rs.CONVERGED and r.success and r.feasible
    # continuity on (the default): the chosen run starts from a global-stage start feasible per
    # pose (no feasibility phase); its per-pose optimum is not one motion, the constrained phase follows
    assert [p.name for p in r.phase_results] == ["nearest per pose", "nearest"]
    assert check(paper, r.frame, r.configuration).ok
    plate = load_job("jobs/plate-96-kr6.yaml")
    r = optimize_job(plate, objective="nearest")
    assert r.status == rs.START_FEASIBLE and r.success and r.feasible and r.distance == 0.0


def test_recorder_stops_at_the_budget():
    seen = []
    rec = Recorder(2, progress=lambda *a: seen.append(a))
    rec("p", 1.0, [], None)
    rec("p", 0.5, [], None)
    assert not rec.exhausted and [h["objective"] for h in rec.history] == [1.0, 0.5] and len(seen) == 2
    with pytest.raises(StopIteration):
        rec("p", 0.1, [], None)
    assert rec.exhausted and rec.counter["nit"] == 3 and len(rec.history) == 2


def test_recorder_stops_at_the_time_budget(monkeypatch):
    from cellplace.optimize import phases

    clock = [100.0]
    monkeypatch.setattr(phases.time, "perf_counter", lambda: clock[0])
    rec = Recorder(1000, max_seconds=2.0)
    rec("p", 1.0, [], None)
    clock[0] = 101.9
    rec("p", 0.5, [], None)
    assert not rec.exhausted and not rec.timed_out
    clock[0] = 102.1
    with pytest.raises(StopIteration):
        rec("p", 0.1, [], None)
    assert rec.exhausted and rec.timed_out and len(rec.history) == 2
    assert not Recorder(1000).timed_out  # no budget: no clock
    assert rs.timed_out_status(rs.BUDGET) == rs.TIME_BUDGET
    assert rs.timed_out_status(rs.KEPT_PHASE1) == rs.TIME_KEPT_PHASE1
    assert rs.timed_out_status(rs.CONVERGED) == rs.CONVERGED


def test_time_budget_stops_trust_constr_on_the_plate():
    """trust-constr takes 10-40 s on the 96-well plate (SLSQP: milliseconds); max_seconds bounds it."""
    job = load_job("jobs/plate-96-kr6.yaml")
    problem = problem_from_job(job)
    r = optimize(
        problem, solver="trust-constr", objective="margin", maxiter=job.optimize.max_iterations, max_seconds=0.5
    )
    assert r.status in (rs.TIME_BUDGET, rs.TIME_INFEASIBLE, rs.TIME_KEPT_PHASE1), r.message
    assert "max_seconds" in r.message and not r.success
    # stops at the first iteration after the budget (plus the final check); loose: a loaded machine
    # stretches that, and without the budget the run takes 10-40 s
    assert r.seconds < 0.5 + 9.0
    assert r.feasible == (r.status != rs.TIME_INFEASIBLE)
    assert sum(p.nit for p in r.phase_results) == r.nit


@pytest.mark.parametrize("maxiter", [20, 40])
def test_iteration_budget_status(maxiter):
    # trust-constr needs ~70 + ~270 iterations on the tray: 5 x maxiter runs out
    problem = problem_from_job(load_job("jobs/tray-7x9-kr6-edge.yaml"))
    r = optimize(problem, solver="trust-constr", maxiter=maxiter)
    assert r.status in (rs.BUDGET, rs.BUDGET_INFEASIBLE) and not r.success
    assert (r.status == rs.BUDGET) == r.feasible
    assert r.nit > 5 * maxiter
    assert sum(p.nit for p in r.phase_results) == r.nit
    assert r.message == STATUS[r.status] and "StopIteration" not in r.message


# ---- a new variable block, end to end ------------------------------------------------------


def test_new_block_gradients_and_optimize(paper):
    problem = shifted_problem(paper)
    assert problem.layout.names == ("t", "x", "y", "a")
    x = problem.start() + np.array([0.02, 0.01, -0.01, 0.1])
    # the poses' joint derivatives through the new block: analytic vs the batch by differences
    res = problem.evaluate(x, smoothing=problem.smoothing)[0]
    fd_problem = shifted_problem(paper)
    fd_problem.gradients = "fd"
    res_fd = fd_problem.evaluate(x, smoothing=problem.smoothing)[0]
    np.testing.assert_allclose(res.dq, res_fd.dq, atol=1e-6)
    np.testing.assert_allclose(res.dv, res_fd.dv, atol=1e-7)

    r = optimize(problem)
    assert r.feasible and r.success and r.x.size == 4
    values = problem.layout.read(r.x)
    box = problem.layout.blocks[1]
    want = tf.frame_from_xyzabc(np.array([0, 0, values["t"]]), np.zeros(3)) @ box.frame(r.x[1:])
    np.testing.assert_allclose(r.frame, want, atol=1e-15)
    np.testing.assert_allclose(r.params[[0, 1, 3]], r.x[1:])
    assert r.params[2] == problem.p0[2]  # the box's own z is fixed: only t moves it vertically
    assert check(paper, r.frame, r.configuration).feasible.all()  # the eight-branch check agrees


def test_replacing_p0_rebuilds_the_default_layout(paper):
    """dataclasses.replace(problem, p0=...) moves C0: the default layout is derived, never stale."""
    problem = problem_from_job(paper)
    moved = dataclasses.replace(problem, p0=problem.p0 + np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert np.allclose(moved.layout.reference - problem.layout.reference, [0.1, 0.0, 0.0, 0.0])
    assert moved.distance(problem.layout.reference) == pytest.approx(0.1)
