"""The placement optimiser: gradients, verified feasibility, nearness, failure, objectives.

Feasibility is always re-checked here with the exact eight-branch backward transform
(kinematics.ik), independently of the optimiser's own single-branch solver.
"""

import dataclasses

import numpy as np
import pytest

from cellplace import kinematics as kin
from cellplace import transforms as tf
from cellplace.check import check
from cellplace.job import SearchSpec, load_job, parse_job
from cellplace.optimize import (
    Problem,
    manipulability_and_gradient,
    optimize,
    optimize_all_configurations,
    optimize_job,
    problem_from_job,
)

TRAY = """
name: tray-7x9-kr6-edge
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120], abc: [0, 0, 0]}
box: {layout: grid, counts: [7, 9], spacing: [50, 50]}
tcp2slot: {xyz: [0, 0, 0], abc: [0, 180, 0]}
configuration: front-up-noflip
frame: {xyz: [300, 200, 0], abc: [0, 0, 0]}
optimize:
  variables: [x, y, z, a]
  bounds: {x: [-1000, 1000], y: [-1000, 1000], z: [-500, 500]}
  objective: nearest
  solver: slsqp
"""


@pytest.fixture(scope="module")
def paper():
    return load_job("jobs/paper-5x6.yaml")


@pytest.fixture(scope="module")
def tray():
    return parse_job(TRAY, file="tray.yaml")


def exact_feasible(job, frames, configuration):
    """(M,) bool: every pose feasible for each of M box frames, by kinematics.ik (8 branches)."""
    frames = np.asarray(frames).reshape(-1, 4, 4)
    targets = (tf.invert(job.base2world) @ frames)[:, None] @ job.slot2box[None]
    res = kin.ik(job.robot, targets.reshape(-1, 4, 4), job.tool)
    q = res.q[:, configuration]
    r = job.robot
    ok = (res.status[:, configuration] != kin.OUT_OF_REACH) & np.all((q >= r.lower) & (q <= r.upper), axis=1)
    return ok.reshape(frames.shape[0], -1).all(axis=1)


# ---- gradients -----------------------------------------------------------------------


def _points(problem, rng, count=4):
    """Variable vectors around the problem: C0, random moves, and a move into the workspace."""
    x0 = problem.p0[list(problem.var)]
    out = [x0]
    for _ in range(count):
        step = rng.normal(size=x0.size) * np.where(np.array(problem.var) < 3, 0.3, 0.5)
        out.append(x0 + step)
    return out


@pytest.mark.parametrize("smoothing", [None, 1e-3])
@pytest.mark.parametrize("which", ["paper", "tray"])
def test_analytic_derivatives_match_finite_differences(which, smoothing, paper, tray):
    job = paper if which == "paper" else tray
    analytic = problem_from_job(job)
    fd = dataclasses.replace(analytic, gradients="fd", fd_step=1e-6)
    rng = np.random.default_rng(7)
    compared = 0
    for x in _points(analytic, rng):
        ra, _ = analytic.evaluate(x, smoothing=smoothing)
        rf, _ = fd.evaluate(x, smoothing=smoothing)
        # poses near kinks (wrist singularity, elbow boundary, smoothing seam) are excluded
        ok = np.abs(ra.sin_q5) > 1e-2
        ok &= np.abs(np.abs(ra.cos_elbow) - 1) > 1e-3
        if smoothing:
            ok &= np.abs(np.abs(ra.cos_elbow) - (1 - smoothing)) > 1e-3
        for key in ("dq", "dv", "dlateral", "dcos_elbow", "daxis1_gap"):
            a = getattr(ra, key)[:, ok]
            f = getattr(rf, key)[:, ok]
            scale = 1 + np.abs(f)
            assert np.all(np.abs(a - f) <= 2e-5 * scale), (key, np.abs(a - f).max())
        compared += ok.sum()
    assert compared > 50


def test_assembled_objective_and_constraint_jacobians(tray):
    """Limit and reach constraint Jacobians against differences of the assembled functions."""
    problem = problem_from_job(tray)
    x = problem.p0[list(problem.var)] + np.array([-0.1, -0.05, 0.02, 0.05])
    res, _ = problem.evaluate(x)
    h = 1e-6
    for name in ("limit_margins", "reach_margins"):
        f = getattr(problem, name)
        args = (1e-6,) if name == "limit_margins" else ()
        g0, J = f(res, *args)
        fd = np.empty_like(J)
        for i in range(x.size):
            e = np.zeros(x.size)
            e[i] = h
            gp = f(problem.evaluate(x + e, reference=res.q)[0], *args, derivatives=False)[0]
            gm = f(problem.evaluate(x - e, reference=res.q)[0], *args, derivatives=False)[0]
            fd[:, i] = (gp - gm) / (2 * h)
        assert np.allclose(J, fd, rtol=1e-5, atol=1e-6), (name, np.abs(J - fd).max())


def test_manipulability_gradient(tray):
    problem = problem_from_job(tray)
    x = problem.p0[list(problem.var)] + np.array([-0.15, -0.1, 0.05, 0.1])
    res, _ = problem.evaluate(x)
    m0, dm = manipulability_and_gradient(problem, res)
    h = 1e-5
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        mp = manipulability_and_gradient(problem, problem.evaluate(x + e, reference=res.q)[0], derivative=False)
        mm = manipulability_and_gradient(problem, problem.evaluate(x - e, reference=res.q)[0], derivative=False)
        assert np.allclose(dm[:, i], (mp - mm) / (2 * h), rtol=1e-4, atol=1e-7)


def test_limit_constraint_is_continuous_across_the_wrap(tray):
    """The wrap point (opposite the middle of a range) gives no jump in the constraint."""
    problem = problem_from_job(tray)
    res, _ = problem.evaluate(problem.p0[list(problem.var)], derivatives=False)
    r = problem.robot
    j = int(np.argmin(r.upper - r.lower))  # a joint with a range under 2*pi
    mid = 0.5 * (r.lower[j] + r.upper[j])
    q = np.tile(res.q[:1], (401, 1))
    q[:, j] = mid + np.pi + np.linspace(-0.2, 0.2, 401)  # across the wrap
    fake = dataclasses.replace(res, q=q)
    g = problem.limit_margins(fake, 0.0, derivatives=False)[0].reshape(401, -1)
    col = list(np.flatnonzero(problem._half < np.pi)).index(j)
    assert np.abs(np.diff(g[:, col])).max() < 2e-3
    assert np.all(g[:, col] < 0)  # and it is infeasible there, as it must be


# ---- feasibility, verified --------------------------------------------------------------


@pytest.mark.parametrize("solver", ["slsqp", "trust-constr"])
def test_paper_job_both_solvers_reach_a_verified_feasible_frame(solver, paper):
    assert not exact_feasible(paper, paper.box2world, paper.configuration)[0]  # C0 fails
    result = optimize_job(paper, solver=solver)
    assert result.feasible
    assert exact_feasible(paper, result.frame, result.configuration)[0]
    assert check(paper, result.frame, result.configuration).ok  # every pose feasible, one motion
    # the paper: about 10 SQP iterations for the feasibility problem (in the run from C0: with
    # continuity the chosen run may start from a global-stage start that is feasible per pose)
    local = optimize_job(paper, solver=solver, search=SearchSpec(starts=0))
    feas = [p for p in local.phases if p["phase"] == "feasibility"]
    assert feas and feas[0]["nit"] <= (15 if solver == "slsqp" else 40)


def test_infeasible_job_fails_with_reasons():
    job = load_job("jobs/impossible.yaml")
    result = optimize_job(job)
    assert not result.feasible
    after = check(job, result.frame, result.configuration)
    assert not after.feasible.all()
    failing = np.nonzero(~after.feasible)[0]
    assert all(after.reasons[i] for i in failing)


# ---- nearest means nearest --------------------------------------------------------------


def _ball(problem, center, radius, count, rng):
    """Uniform samples in the weighted ball around ``center`` inside the bounds."""
    k = len(problem.var)
    u = rng.normal(size=(count, k))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = radius * rng.uniform(0, 1, count) ** (1 / k)
    X = center + u * r[:, None] / problem.weights
    inside = np.all((X >= problem.bounds[:, 0]) & (X <= problem.bounds[:, 1]), axis=1)
    return X[inside]


def _frames(problem, X):
    P = np.tile(problem.p0, (len(X), 1))
    P[:, list(problem.var)] = X
    return tf.frame_from_xyzabc(P[:, :3], P[:, 3:])


@pytest.mark.parametrize("which", ["paper", "tray"])
def test_no_feasible_frame_is_more_than_one_percent_closer(which, paper, tray):
    job = paper if which == "paper" else tray
    # the per-pose problem (the sampled frames are checked per pose, not for continuity)
    problem = dataclasses.replace(problem_from_job(job), motion=None)
    result = optimize(problem)
    assert result.feasible
    d = result.distance
    rng = np.random.default_rng(11)
    x0 = problem.p0[list(problem.var)]
    X = _ball(problem, x0, 0.99 * d, 12000, rng)
    assert len(X) > 2000
    assert not exact_feasible(job, _frames(problem, X), problem.configuration).any()
    # the sampler is not blind: just outside d it finds feasible frames
    u = rng.normal(size=(20000, len(x0)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    shell = x0 + u * (d * rng.uniform(1.0, 1.06, len(u)))[:, None] / problem.weights
    shell = shell[np.all((shell >= problem.bounds[:, 0]) & (shell <= problem.bounds[:, 1]), axis=1)]
    assert exact_feasible(job, _frames(problem, shell), problem.configuration).any()


# ---- objectives and configurations ---------------------------------------------------------


def test_margin_and_manipulability_objectives_improve_their_criteria():
    job = load_job("jobs/plate-96-kr6.yaml")
    nearest = optimize_job(job, objective="nearest")
    margin = optimize_job(job, objective="margin")
    manip = optimize_job(job, objective="manipulability")
    for r in (nearest, margin, manip):
        assert r.feasible and exact_feasible(job, r.frame, r.configuration)[0]
    assert margin.min_margin > nearest.min_margin + np.radians(5)
    y_near = check(job, nearest.frame).yoshikawa.min()
    y_man = check(job, manip.frame).yoshikawa.min()
    assert y_man > 1.5 * y_near


def test_auto_configuration_picks_a_feasible_one_and_breaks_ties_by_margin(paper):
    best, results = optimize_all_configurations(paper)
    assert len(results) == 8 and best.feasible
    feasible = [r for r in results if r.feasible]
    closest = min(r.distance for r in feasible)
    ties = [r for r in feasible if r.distance - closest < 1e-6]
    assert best.min_margin >= max(r.min_margin for r in ties) - 1e-9


def test_seeded_random_jobs_every_feasible_claim_holds():
    """Random C0 within a few metres, random box sizes that fit, several robots."""
    rng = np.random.default_rng(2026)
    robots = ["kuka-kr6-r700-sixx", "abb-irb1200-5-0.9", "fanuc-m20ia", "staubli-tx2-140"]
    claimed = 0
    for i in range(8):
        robot = robots[i % len(robots)]
        bx, by = rng.integers(2, 6, size=2)
        pitch = rng.uniform(20, 60)
        x, y = rng.uniform(-2000, 2000, size=2)
        text = f"""
name: random-{i}
robot: {robot}
box: {{counts: [{bx}, {by}], spacing: [{pitch:.1f}, {pitch:.1f}]}}
tcp2slot: {{abc: [0, 180, 0]}}
configuration: 0
frame: {{xyz: [{x:.1f}, {y:.1f}, 0], abc: [{rng.uniform(-180, 180):.1f}, 0, 0]}}
optimize: {{variables: [x, y, z, a], bounds: {{x: [-3000, 3000], y: [-3000, 3000], z: [-1000, 1500]}}}}
"""
        job = parse_job(text, file=f"random-{i}.yaml")
        result = optimize_job(job)
        if result.feasible:
            claimed += 1
            assert exact_feasible(job, result.frame, result.configuration)[0]
    assert claimed >= 5  # most random jobs that fit end feasible


def test_problem_rejects_unknown_solver_and_objective(paper):
    problem = problem_from_job(paper)
    with pytest.raises(ValueError):
        optimize(problem, solver="nelder-mead")
    with pytest.raises(ValueError):
        optimize(problem, objective="prettiest")
    assert isinstance(problem, Problem)
