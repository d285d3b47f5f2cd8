"""nearest's ball around C0 (issue 9): the proof that no frame nearer than the run from C0 is
feasible (cellplace/optimize/ballproof.py) and the early exit it justifies, the nearest
phase's ball bounds and its further rounds (core.NEAREST_ROUNDS)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from cellplace.job import SearchSpec, load_job
from cellplace.optimize import ballproof, optimize_job, problem_from_job
from cellplace.optimize import multistart as ms
from cellplace.optimize import objectives as objs
from cellplace.optimize.ballproof import BALL_GAP, nothing_within, two_ball_distance
from cellplace.optimize.problem import exact_status

JOBS = Path(__file__).resolve().parent.parent / "jobs"


def per_pose(job):
    """The job with ``optimize: continuity: false``: the ball proof is per pose, so it can only
    settle the run from C0 when that run's frame is the per-pose nearest (with one motion the
    paper job's per-pose frames at 1024 mm lie inside the ball of its 1160 mm one-motion frame)."""
    return dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=False))


def _two_ball_numeric(p, c1, r1, c2, r2):
    """min |x - p| over B1 ∩ B2 by SLSQP from several starts (independent of the closed form)."""
    cons = [
        {"type": "ineq", "fun": lambda x: r1 * r1 - np.sum((x - c1) ** 2)},
        {"type": "ineq", "fun": lambda x: r2 * r2 - np.sum((x - c2) ** 2)},
    ]
    d = np.linalg.norm(c2 - c1)
    u = (c2 - c1) / d
    inner = c1 + u * 0.5 * (max(0.0, d - r2) + min(r1, d))  # a point of the intersection
    best = np.inf
    for x0 in (inner, c1, c2, p):
        out = minimize(lambda x: np.sum((x - p) ** 2), x0, constraints=cons, method="SLSQP", options={"ftol": 1e-14})
        if all(c["fun"](out.x) > -1e-9 for c in cons):
            best = min(best, float(np.sqrt(out.fun)))
    return best


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_two_ball_distance_matches_a_numerical_minimum(dim):
    rng = np.random.default_rng(dim)
    checked = 0
    for _ in range(60):
        p = 1.5 * rng.normal(size=dim)
        c1, c2 = 0.6 * rng.normal(size=(2, dim))
        r1, r2 = rng.uniform(0.2, 1.5, size=2)
        exact = float(two_ball_distance(p, c1, r1, c2, r2))
        if np.linalg.norm(c1 - c2) > r1 + r2:
            assert exact == np.inf
            continue
        numeric = _two_ball_numeric(p, c1, r1, c2, r2)
        assert exact == pytest.approx(numeric, abs=1e-6)
        checked += 1
    assert checked > 30


def test_two_ball_distance_is_a_lower_bound_of_sampled_points():
    # every point of the intersection is at least that far from p (vectorised over cases)
    rng = np.random.default_rng(7)
    p, c1, c2 = rng.normal(size=(3, 200, 3))
    r1, r2 = rng.uniform(0.5, 2.0, size=(2, 200))
    lb = two_ball_distance(p, c1, r1, c2, r2)
    x = c1[:, None] + rng.normal(size=(200, 4000, 3)) * r1[:, None, None]
    inside = (np.linalg.norm(x - c1[:, None], axis=-1) <= r1[:, None]) & (
        np.linalg.norm(x - c2[:, None], axis=-1) <= r2[:, None]
    )
    d = np.where(inside, np.linalg.norm(x - p[:, None], axis=-1), np.inf).min(axis=1)
    assert np.all(lb <= d + 1e-12)
    assert np.isfinite(d).sum() > 100  # most cases had sampled points inside


def _nearest_jobs():
    return ["paper-5x6", "pallet-8x10-m20ia-behind", "pallet-8x10-m20ia-edge", "tray-7x9-kr6-edge", "hex-19"]


@pytest.mark.parametrize("name", _nearest_jobs())
def test_never_proved_when_a_feasible_frame_is_inside(name):
    # soundness: a feasible frame at distance d -> no proof for any radius above d
    job = load_job(JOBS / f"{name}.yaml")
    problem = problem_from_job(job)
    r = optimize_job(job, objective="nearest", report_tolerance=False)
    assert r.feasible and exact_status(problem, r.x)[0]
    for factor in (1.0 + 1e-9, 1.01, 1.5):
        assert nothing_within(problem, r.distance * factor + 1e-9) is None


def test_never_proved_around_the_other_starts_feasible_frames():
    # the global stage's feasible frames of the pallet (C0's run ends at 846 mm, a start at 483 mm)
    job = per_pose(load_job(JOBS / "pallet-8x10-m20ia-behind.yaml"))
    problem = problem_from_job(job)
    r = optimize_job(job, report_tolerance=False)
    assert r.search["ball_proof"] is not None and r.search["ball_proof"]["proved"] is False
    assert r.search["skipped"] is None and r.starts > 1
    for run in r.search["runs"]:
        if run["feasible"]:
            assert nothing_within(problem, run["distance"] * (1 + 1e-9)) is None
    assert r.distance < 0.6 * r.search["runs"][0]["distance"]  # the start that it must not drop


def test_paper_job_skips_the_stage_with_the_proof_and_it_holds():
    motion = optimize_job(load_job(JOBS / "paper-5x6.yaml"), report_tolerance=False)  # continuity on
    assert motion.search["ball_proof"]["proved"] is False and motion.starts > 1  # per-pose frames inside
    job = per_pose(load_job(JOBS / "paper-5x6.yaml"))
    r = optimize_job(job, report_tolerance=False)
    ball = r.search["ball_proof"]
    assert ball["proved"] and r.starts == 1 and "proved" in r.search["skipped"]
    assert ball["radius"] == pytest.approx(r.distance * (1 - BALL_GAP))
    local = optimize_job(job, search=SearchSpec(starts=0), report_tolerance=False)
    assert np.array_equal(local.x, r.x)


def test_the_stage_without_the_proof_finds_nothing_nearer(monkeypatch):
    # what the proof claims, checked by running the skipped global stage
    job = per_pose(load_job(JOBS / "paper-5x6.yaml"))
    proved = optimize_job(job, report_tolerance=False)
    monkeypatch.setattr(ms, "nothing_within", lambda *a, **k: None)
    full = optimize_job(job, report_tolerance=False)
    assert full.starts > 1 and full.search["ball_proof"]["proved"] is False
    assert full.distance >= proved.search["ball_proof"]["radius"]
    # and a moved C0 that the proof cannot settle is not skipped (the run from it ends far out)
    assert ballproof.nothing_within(problem_from_job(job), 2.0 * proved.distance) is None


def test_proof_with_a_translation_only_job_and_fixed_angles():
    # no free angle: one cell; the bound is the two-ball distance itself
    job = per_pose(load_job(JOBS / "paper-5x6.yaml"))
    problem = problem_from_job(job)
    fixed = dataclasses.replace(problem, var=(0, 1, 2), bounds=problem.bounds[:3], layout=None)
    r = optimize_job(job, report_tolerance=False)
    # with a fixed at C0's yaw (0), a frame at least as far as the free-yaw optimum (translation part) is needed
    proof = nothing_within(fixed, 0.9 * r.distance)
    assert proof is not None and proof["cells"] == 1
    assert nothing_within(fixed, 3.0) is None


def test_nearest_phase_bounds_hold_the_ball():
    job = load_job(JOBS / "pallet-8x10-m20ia-behind.yaml")
    problem = problem_from_job(job)
    rng = np.random.default_rng(3)
    nearest = objs.get("nearest")
    for _ in range(10):
        lo, hi = problem.layout.bounds[:, 0], problem.layout.bounds[:, 1]
        x = np.clip(problem.start() + rng.normal(size=problem.n_vars) * 0.5, lo, hi)
        b = nearest.phase_bounds(problem, x)
        assert np.all(b[:, 0] <= x) and np.all(x <= b[:, 1])
        u = rng.normal(size=(500, problem.n_vars))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        pts = problem.layout.reference + u * problem.distance(x) / problem.weights  # the sphere through x
        pts = np.clip(pts, problem.layout.bounds[:, 0], problem.layout.bounds[:, 1])
        assert np.all(b[:, 0] <= pts) and np.all(pts <= b[:, 1])
    # trust-constr keeps the plain bounds; other objectives too
    assert np.array_equal(nearest.phase_bounds(problem, x, "trust-constr"), problem.layout.bounds)
    assert np.array_equal(objs.get("margin").phase_bounds(problem, x), problem.layout.bounds)


def test_hex19_nearest_is_no_farther_than_the_continuous_frame():
    # the 446 mm of hex-19 is its manipulability optimum's distance (a plateau: starts at
    # 237-282 mm have the same value); nearest finds C0 itself feasible, and a continuous
    # frame is per-pose feasible too, so nearest is never farther than it
    job = load_job(JOBS / "hex-19.yaml")
    off = optimize_job(job, objective="nearest", report_tolerance=False)
    cont_job = dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=True))
    on = optimize_job(cont_job, objective="nearest", report_tolerance=False)
    assert off.feasible and on.feasible
    assert off.distance <= on.distance


def test_nearest_rounds_go_on_after_a_phase_that_ends_infeasible(monkeypatch):
    # plate-96-kr6-behind from C0 alone: the first nearest phase ends infeasible (SLSQP's last
    # steps), the second, from the frame salvaged on the lines to its iterates, converges
    from cellplace.optimize import core
    from cellplace.optimize import result as rs

    job = per_pose(load_job(JOBS / "plate-96-kr6-behind.yaml"))
    r = optimize_job(job, search=SearchSpec(starts=0), report_tolerance=False)
    nearest = [p for p in r.phases if p["phase"] == "nearest"]
    assert len(nearest) >= 2 and not nearest[0]["feasible"] and nearest[-1]["feasible"]
    assert r.status == rs.CONVERGED and r.feasible
    monkeypatch.setattr(core, "NEAREST_ROUNDS", 1)
    one = optimize_job(job, search=SearchSpec(starts=0), report_tolerance=False)
    assert len([p for p in one.phases if p["phase"] == "nearest"]) == 1
    assert one.feasible and one.distance > 1.2 * r.distance


def test_salvage_over_several_end_points_is_feasible_and_no_farther():
    from cellplace.optimize.segment import salvage

    job = load_job(JOBS / "plate-96-kr6-behind.yaml")
    problem = problem_from_job(job)
    r = optimize_job(job, report_tolerance=False)
    x_feas = r.x
    rng = np.random.default_rng(11)
    ends = x_feas + rng.normal(size=(4, problem.n_vars)) * 0.2
    many = salvage(problem, x_feas, ends)
    assert exact_status(problem, many)[0]
    assert problem.distance(many) <= problem.distance(x_feas)
    # no farther than the feasible frame nearest C0 on any one of the lines
    from cellplace.optimize.segment import nearest_on_segment

    for end in ends:
        x, found = nearest_on_segment(problem, x_feas, end, include_a=False)
        if found:
            assert problem.distance(many) <= problem.distance(x) + 1e-12


def test_criterion_phase_bounds_plain_only_without_extra_rows(monkeypatch):
    # with a tolerance's or the design keys' rows, or from a start not known feasible, the
    # optimum may lie farther from C0 than the start: the ball bounds need a feasible start
    # and the plain problem (a cell's design keys, as rows of the plain phase, once lost theirs)
    from types import SimpleNamespace

    from cellplace.optimize import phases
    from cellplace.optimize.phases import Recorder, criterion_phase
    from cellplace.optimize.tolerance import TolerantMargins

    seen = []

    def fake(fun, jac, x0, families, bounds, solver, maxiter, callback, rounds=6, limit_ends=False):
        seen.append(np.array(bounds))
        return SimpleNamespace(x=np.array(x0), message="", status=0, success=True)

    job = load_job(JOBS / "pallet-8x10-m20ia-behind.yaml")
    problem = problem_from_job(job)
    r = optimize_job(job, report_tolerance=False)
    q = exact_status(problem, r.x)[3]
    monkeypatch.setattr(phases, "_solve_screened", fake)
    nearest = objs.get("nearest")
    assert r.feasible  # the ball through a feasible start holds every nearer feasible frame
    criterion_phase(problem, nearest, r.x, q, "slsqp", 10, Recorder(50), ball=True)
    criterion_phase(problem, nearest, r.x, q, "slsqp", 10, Recorder(50), extra=[TolerantMargins(None)], ball=True)
    criterion_phase(problem, nearest, r.x, q, "slsqp", 10, Recorder(50))  # start not known feasible
    assert np.array_equal(seen[0], nearest.phase_bounds(problem, r.x))
    assert not np.array_equal(seen[0], problem.layout.bounds)
    assert np.array_equal(seen[1], problem.layout.bounds)
    assert np.array_equal(seen[2], problem.layout.bounds)


def test_rounds_choose_by_the_wrapped_distance():
    # a frame a whole turn off in yaw is far in plain differences but the same frame: the
    # rounds' choice compares what the result reports (trust job 71 ended 2.5 % farther)
    from cellplace.optimize.core import _nearest_wrapped

    job = load_job(JOBS / "paper-5x6.yaml")
    problem = problem_from_job(job)
    r = optimize_job(job, report_tolerance=False)
    turned = r.x.copy()
    turned[3] += 2 * np.pi
    nearer_plain = r.x + np.array([-0.05, 0.0, 0.0, 0.0])  # C0 is at x = 1.5 m: farther
    assert problem.distance(nearer_plain) < problem.distance(turned)
    assert problem.distance(problem.wrap_angles(turned)) < problem.distance(problem.wrap_angles(nearer_plain))
    assert _nearest_wrapped(problem, [nearer_plain, turned]) is turned
    assert _nearest_wrapped(problem, [r.x, turned]) is r.x  # ties to the earlier
