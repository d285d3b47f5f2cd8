"""The feasible point nearest a target on a straight segment, checked cheaply.

:func:`nearest_on_segment` samples the segment from ``a`` to ``b`` and returns the sample
nearest ``b`` that passes the exact check of every pose. It first checks every sample on a
spread subset of the poses (:func:`cellplace.search.spread_subset` of the WCPs: the
corners of a grid box first): a sample failing there fails, so only the samples that pass
the subset are checked on every pose, nearest ``b`` first, a few at a time, until one
passes. On a feasible start with a box near its optimum that is one or two full checks
instead of ``samples`` (the plain :func:`cellplace.optimize.problem.toward` checks all of
them on every pose: 58 % of ``optimize`` at 3,000 poses).

Used by the ``nearest`` objective twice: as phase 2's warm start (from phase 1's feasible
point towards C0), and after a phase 2 that did not converge or ended infeasible (on the
line from the last feasible frame towards C0 and to the phase's end point), so a run cut
off by its iteration cap still ends at the feasible frame nearest C0 on its way there.
"""

from __future__ import annotations

import numpy as np

from .. import kinematics as kin
from .. import search as gs
from ..virtual import solve_branch
from .problem import Problem, feasible_many
from .tolerance import design_ok

__all__ = ["nearest_on_segment", "salvage", "SEGMENT_SAMPLES", "SCREEN_POSES"]

#: samples on the segment (its ends included)
SEGMENT_SAMPLES = 33
#: poses of the screening subset
SCREEN_POSES = 24


def _subset(problem: Problem):
    key = "_segment_subset"
    sub = problem.__dict__.get(key)
    if sub is None:
        sub = gs.spread_subset(problem._wcp_in_box, SCREEN_POSES)
        problem.__dict__[key] = sub
    return sub


def _feasible_on(problem, X, extra, poses):
    """feasible_many on the poses ``poses`` only (a sub-problem sharing everything else)."""
    if poses.size >= problem.n_poses or getattr(problem.layout, "angles", None) is not None:
        return feasible_many(problem, X, extra)  # (per-pose tool angles: every pose, no sub-problem)
    import copy

    sub = copy.copy(problem)
    sub.flange2box = problem.flange2box[poses]
    sub.slot2box = problem.slot2box[poses]
    sub.motion = None  # a subset has no motion: per pose only (a necessary condition)
    return feasible_many(sub, X, extra)


def _pose_ok(problem, x, extra):
    """Per pose ``(N,)``: feasible with the margins of :func:`feasible_many` (the same test);
    and whether the poses are one motion (``problem.motion``; True without one)."""
    r = problem.robot
    m = problem.joint_margins(extra)
    res = problem.post(solve_branch(r, problem.flange2base(np.atleast_2d(x))[0], problem.configuration))
    ok = (res.status != kin.OUT_OF_REACH) & r.within_limits(res.q)
    ok &= (np.minimum(res.q - r.lower, r.upper - res.q) >= m).all(axis=-1)
    ok &= design_ok(problem, res)
    if problem.motion is None or not ok.all():
        return ok, True
    from .continuity import motion_ok

    return ok, motion_ok(problem, res.q)


def nearest_on_segment(problem: Problem, a, b, extra=0.0, samples=SEGMENT_SAMPLES, include_a=True):
    """``(x, found)``: the sample of the segment ``a -> b`` nearest ``b`` that is feasible on
    every pose (margins :meth:`Problem.joint_margins` plus ``extra``, as :func:`feasible_many`;
    with ``problem.motion`` also one motion),
    or ``(a, False)`` if none is (``a`` itself is a sample only with ``include_a``).

    Screening: every sample on a spread subset of poses; then the survivors nearest ``b``
    first, each checked on every pose; the poses a survivor fails on join the subset and
    the remaining survivors are screened on them (so each full check either ends the
    search or removes the samples that fail where it failed).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    t = np.linspace(0.0, 1.0, samples)
    if not include_a:
        t = t[1:]
    X = a + t[:, None] * (b - a)
    X = X[np.argsort(-t, kind="stable")]  # nearest b first
    if hasattr(problem, "feasible_many"):  # a cell (CellProblem): its own exact test, no pose screening
        ok = np.flatnonzero(feasible_many(problem, X, extra))
        return (X[ok[0]], True) if ok.size else (a, False)
    alive = _feasible_on(problem, X, extra, _subset(problem))
    while alive.any():
        i = int(np.argmax(alive))
        ok, motion = _pose_ok(problem, X[i], extra)
        if ok.all() and motion:
            return X[i], True
        alive[i] = False
        if ok.all():  # every pose feasible, not one motion (optimize: continuity): no pose to screen on
            continue
        rest = np.flatnonzero(alive)
        if rest.size:
            alive[rest] = _feasible_on(problem, X[rest], extra, np.flatnonzero(~ok))
    return a, False


def salvage(problem: Problem, x_feasible, x_end=None):
    """After a phase 2 that stopped early: the feasible frame nearest C0 found on the line from
    the feasible ``x_feasible`` to the phase's end ``x_end`` (if given; or to each row of
    ``x_end`` ``(m, k)``: the phase's end and some of its iterates) and from there to C0
    (clipped into the bounds). Returns ``x_feasible`` when nothing on those lines is nearer C0."""
    bnd = problem.layout.bounds
    c0 = np.clip(problem.layout.reference, bnd[:, 0], bnd[:, 1])
    best = np.asarray(x_feasible, dtype=float)
    start = best
    ends = () if x_end is None else np.atleast_2d(np.asarray(x_end, dtype=float))
    for end in ends:
        x, found = nearest_on_segment(problem, start, end, include_a=False)
        if found and problem.distance(x) < problem.distance(best):
            best = x
    x, found = nearest_on_segment(problem, best, c0, include_a=False)
    if found and problem.distance(x) < problem.distance(best):
        best = x
    return best
