"""Objectives as value objects: value, gradient, constraints, and whether they use an
epigraph variable t (max-min objectives maximise t under ``criterion_i >= t``).

The criterion phase (:func:`cellplace.optimize.phases.criterion_phase`) asks an objective
for its function of the full solver vector ``xx`` (the layout's ``k`` variables, plus t),
its gradient, its constraints and its start; :data:`REGISTRY` maps the job's objective
names to them. :class:`VirtualDistance` is the feasibility phase's objective (the paper's).
"""

from __future__ import annotations

import numpy as np

from .constants import LIMIT_SCREEN, VSCALE
from .constraints import LimitMargins, ManipulabilityFloor, ReachMargins, manipulability_and_gradient
from .problem import exact_status
from .tolerance import T_MAX, held_tolerance

#: relative (and absolute, m) slack of the nearest phase's ball bounds: the start stays inside
BALL_SLACK = 1e-9

__all__ = [
    "Objective",
    "Nearest",
    "Feasibility",
    "Margin",
    "Manipulability",
    "Robust",
    "VirtualDistance",
    "REGISTRY",
    "get",
]


class Objective:
    """Base: a distance-type objective (no epigraph) with the smooth limit and reach constraints."""

    name = ""
    epigraph = False

    def skip(self, feasible: bool, at_c0: bool) -> bool:
        """True if the criterion phase has nothing to do."""
        return False

    def warm_start(self, problem, x, feasible, q_ref):
        """``(x, q_ref)`` the criterion phase starts from."""
        return x, q_ref

    def constraints(self, margin) -> list:
        return [LimitMargins(margin), ReachMargins()]

    def phase_bounds(self, problem, x, solver="slsqp"):
        """The variables' bounds ``(k, 2)`` of the criterion phase started at ``x``."""
        return problem.layout.bounds

    def functions(self, problem, x_phase1):
        """``(fun, jac)`` of the solver vector."""
        raise NotImplementedError

    def epigraph_start(self, problem, res, margin):
        """``(t0, (lo, hi))`` for an epigraph objective."""
        raise NotImplementedError

    def value(self, problem, x, worst, v) -> float:
        """The reported value at the final point (``worst`` margin, ``v`` per pose)."""
        raise NotImplementedError


class _Distance(Objective):
    """``sum(w^2 (x - xc)^2)``: the weighted squared distance to a centre ``xc``."""

    def center(self, problem, x_phase1):
        raise NotImplementedError

    def functions(self, problem, x_phase1):
        k = problem.n_vars
        w2 = problem.weights**2
        xc = self.center(problem, x_phase1)

        def fun(xx):
            d = xx[:k] - xc
            return float(np.sum(d * (w2 * d)))

        def jac(xx):
            return 2 * w2 * (xx[:k] - xc)

        return fun, jac


class Nearest(_Distance):
    """The feasible frame nearest to C0."""

    name = "nearest"

    def skip(self, feasible, at_c0):
        return at_c0

    def center(self, problem, x_phase1):
        return problem.layout.reference

    def warm_start(self, problem, x, feasible, q_ref):
        if feasible:
            # the feasible point nearest C0 on the line towards it: phase 2 starts near its optimum
            from .segment import nearest_on_segment

            b = problem.layout.bounds
            x = nearest_on_segment(problem, x, np.clip(problem.layout.reference, b[:, 0], b[:, 1]), 1e-4)[0]
            q_ref = exact_status(problem, x)[3]
        return x, q_ref

    def phase_bounds(self, problem, x, solver="slsqp"):
        """For SLSQP the bounds narrowed to the box around C0 that holds the ball of radius
        ``distance(x)`` (weighted): every frame nearer C0 than the start lies in it, so the
        phase loses nothing, and a step of the solver can no longer fly off (an SLSQP line
        search through a screened family's unseen rows otherwise jumps metres away).
        trust-constr keeps the plain bounds (its barrier would feel the box's faces)."""
        b = problem.layout.bounds
        if solver != "slsqp":
            return b
        ref = problem.layout.reference
        w = problem.weights
        r = problem.distance(x) * (1 + BALL_SLACK) + BALL_SLACK
        half = np.where(w > 0, r / np.where(w > 0, w, 1.0), np.inf)
        return np.stack([np.maximum(b[:, 0], ref - half), np.minimum(b[:, 1], ref + half)], axis=1)

    def value(self, problem, x, worst, v):
        return problem.distance(x)


class Feasibility(_Distance):
    """Any feasible frame: phase 1's if feasible, else the feasible point nearest to it (a projection)."""

    name = "feasibility"

    def skip(self, feasible, at_c0):
        return feasible

    def center(self, problem, x_phase1):
        return np.array(x_phase1, dtype=float)

    def value(self, problem, x, worst, v):
        return float(np.sum(v**2))


class _MaxMin(Objective):
    epigraph = True

    def functions(self, problem, x_phase1):
        k = problem.n_vars

        def fun(xx):
            return -float(xx[k])

        def jac(xx):
            out = np.zeros(k + 1)
            out[k] = -1.0
            return out

        return fun, jac


class Margin(_MaxMin):
    """Maximise the smallest joint-limit margin over all poses and joints."""

    name = "margin"

    def constraints(self, margin):
        # every joint: raising t makes wide joints matter too
        return [LimitMargins(margin, all_joints=True, minus_t=True, screen=LIMIT_SCREEN / 3), ReachMargins()]

    def epigraph_start(self, problem, res, margin):
        t0 = problem.limit_margins(res, margin, derivatives=False, all_joints=True)[0].min()
        return t0, (-np.pi, np.pi)

    def value(self, problem, x, worst, v):
        return worst


class Manipulability(_MaxMin):
    """Maximise the smallest Yoshikawa manipulability over all poses."""

    name = "manipulability"

    def constraints(self, margin):
        return [LimitMargins(margin), ReachMargins(), ManipulabilityFloor()]

    def epigraph_start(self, problem, res, margin):
        return manipulability_and_gradient(problem, res)[0].min(), (0.0, np.inf)

    def value(self, problem, x, worst, v):
        res = problem.evaluate(x, derivatives=False)[0]
        return float(manipulability_and_gradient(problem, res, derivative=False).min())


class Robust(_MaxMin):
    """Maximise the uniform placement tolerance t (m; angles ``t`` times
    :data:`~cellplace.optimize.tolerance.RATIO`): every pose's linearised worst-case
    margins >= 0 at +-t. The t-dependent rows are a
    :class:`~cellplace.optimize.tolerance.TolerantMargins` with ``robust=True`` that the
    fixed-point loop (:mod:`cellplace.optimize.fixedpoint`) hands to the phase; the
    reported value is the tolerance the exact check confirms
    (:func:`~cellplace.optimize.tolerance.held_tolerance`, m)."""

    name = "robust"

    def epigraph_start(self, problem, res, margin):
        return 0.0, (0.0, T_MAX)

    def value(self, problem, x, worst, v):
        return held_tolerance(problem, x).held


class VirtualDistance:
    """The feasibility phase's objective (the paper): ``sum(v^2 + lateral^2) / (N VSCALE^2)``
    with the smoothed virtual transform; ``raw`` is the unscaled sum (m^2)."""

    def __init__(self, problem, cache, counter):
        self.cache = cache
        self.counter = counter
        self.scale = 1.0 / (problem.n_poses * VSCALE**2)  # conditions the objective: mean (v / 10 mm)^2

    def fun(self, xx):
        lazy = getattr(self.cache, "lazy", False)  # phases._Cache: the values only (the same bits)
        r = self.cache.get(xx, derivatives=False) if lazy else self.cache.get(xx)
        return float(np.sum(r.v**2 + r.lateral**2)) * self.scale

    def jac(self, xx):
        r = self.cache.get(xx)
        self.counter["njev"] += 1
        # sums of products over the poses in a fixed order (np.einsum without optimize, never
        # BLAS): the gradient, hence SLSQP's path, is the same whatever the BLAS thread count
        g = np.einsum("kn,n->k", r.dv, r.v) + np.einsum("kn,n->k", r.dlateral, r.lateral)
        if getattr(r, "diag", None) is not None:  # per-pose tool angles: each its own pose's term
            g = self.cache.problem.gradient(g, r.diag.dv * r.v + r.diag.dlateral * r.lateral)
        return 2 * g * self.scale

    def raw(self, xx):
        return self.fun(xx) / self.scale


REGISTRY = {cls.name: cls for cls in (Nearest, Margin, Manipulability, Feasibility, Robust)}


def get(name: str) -> Objective:
    """The objective called ``name`` (one of OBJECTIVES)."""
    return REGISTRY[name]()
