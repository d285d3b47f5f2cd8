"""The criterion phase with tolerance allowances, the design keys or the ``robust`` objective.

The worst-case allowances (:func:`~cellplace.optimize.tolerance.allowances`) depend on
the placement, but their derivatives would need second derivatives of the backward
transform. So they are held fixed within one solve and recomputed at its end point: a
fixed-point iteration (started from the plain objective's optimum, the nominal
constraints only: a continuation), stopped once a round moves the frame by less than
:data:`FP_STEP` (weighted distance, m; for ``robust``: t changes by less) or after
:data:`FP_ROUNDS` rounds. The first-order part is recomputed every round; the measured
second-order part (one solve of the 64 corner frames) at the first round, once more at
the first convergence (then the loop goes on), and for ``robust`` again whenever t has
moved by more than half since (``robust`` keeps all rows: no screening). With a
requested tolerance the end point is then verified by the exact check at the corners
and seeded samples (:func:`~cellplace.optimize.tolerance.check_tolerance`); if it
fails, the second-order factor is doubled and the loop runs again (at most
:data:`TIGHTEN` times). ``rounds`` records every round for the report and the tests.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .phases import criterion_phase
from .problem import exact_status
from .tolerance import TolerantMargins, allowances, check_tolerance, uniform_delta

__all__ = ["FP_STEP", "FP_ROUNDS", "TIGHTEN", "TolerantOutcome", "tolerant_phase", "needs_tolerant_phase"]

#: a round that moves the frame less than this (m, weighted as the distance to C0) ends the
#: loop; for ``robust`` also a round that changes t by less (the solver's own precision ends
#: at a few um: SLSQP's ftol)
FP_STEP = 1e-5
#: fixed-point rounds per verification attempt
FP_ROUNDS = 16
#: verification attempts (the second-order factor doubles after each failed one)
TIGHTEN = 3


@dataclass
class TolerantOutcome:
    """``phases`` the criterion phases run; ``x``, ``exact`` the last feasible end point and
    its :func:`exact_status` (None if none was feasible); ``rounds`` one dict per round
    ``{attempt, round, step, factor, t}``; ``check`` the verification of the requested
    tolerance (:class:`~cellplace.optimize.tolerance.ToleranceCheck`, None without one);
    ``converged`` whether the last attempt's fixed point converged."""

    phases: list = field(default_factory=list)
    x: np.ndarray | None = None
    exact: tuple | None = None
    rounds: list = field(default_factory=list)
    check: object = None
    converged: bool = False
    solver_converged: bool = False


def needs_tolerant_phase(problem, objective) -> bool:
    return problem.tolerance is not None or problem.has_design_keys or objective.name == "robust"


def tolerant_phase(problem, objective, x, q_ref, solver, maxiter, rec) -> TolerantOutcome:
    """Run the criterion phase in the fixed-point loop from ``x`` (``q_ref`` its joints).

    Per-pose tool angles with a requested tolerance (:func:`_with_angles_held`): the loop runs
    on the frame alone, the angles held at the reported ones (the result reports those)."""
    if getattr(problem.layout, "angles", None) is not None and problem.tolerance is not None:
        return _with_angles_held(problem, objective, x, q_ref, solver, maxiter, rec)
    return _tolerant_phase(problem, objective, x, q_ref, solver, maxiter, rec)


def _with_angles_held(problem, objective, x, q_ref, solver, maxiter, rec) -> TolerantOutcome:
    """The fixed-point loop of a problem with per-pose tool angles and a requested tolerance.

    The result reports the rule's angles at its frame (:meth:`Problem.settle_angles`), not the
    optimiser's, and the tolerance is verified with those. So each attempt holds the angles
    at the reported ones at its start (:meth:`Problem.frozen`: the frame alone is optimised,
    as the allowances already assume), settles them at its end and verifies there; a failure
    doubles the second-order factor and starts the next attempt from the settled point (at
    most :data:`TIGHTEN` attempts). Phase records and ``x`` are in the full variables."""
    out = TolerantOutcome()
    sl = problem.layout.angle_slice
    xs = problem.settle_angles(x)
    factor = 1.0
    for _ in range(TIGHTEN):
        fp, xf = problem.frozen(xs)
        sub = _tolerant_phase(fp, objective, xf, q_ref, solver, maxiter, rec, factor=factor, tighten=1)
        angles = xs[sl]
        for ph in sub.phases:
            ph.x = np.concatenate([np.asarray(ph.x, dtype=float)[: fp.n_vars], angles])
        out.phases += sub.phases
        out.rounds += sub.rounds
        out.converged, out.solver_converged = sub.converged, sub.solver_converged
        if sub.x is None or rec.exhausted:
            if sub.x is not None:
                out.x = problem.settle_angles(np.concatenate([sub.x, angles]))
                out.exact = exact_status(problem, out.x)
            break
        xs = problem.settle_angles(np.concatenate([sub.x, angles]))
        exact = exact_status(problem, xs)
        if not exact[0]:
            break
        out.x, out.exact, q_ref = xs, exact, exact[3]
        out.check = check_tolerance(problem, xs, problem.tolerance)
        if out.check.held:
            break
        factor *= 2.0
    return out


def _tolerant_phase(problem, objective, x, q_ref, solver, maxiter, rec, factor=1.0, tighten=TIGHTEN) -> TolerantOutcome:
    out = TolerantOutcome()
    delta = problem.tolerance
    robust = objective.name == "robust"
    x0, q0 = np.array(x, dtype=float), q_ref
    if not robust:
        # continuation: the plain objective first (nominal feasibility only), then tighten
        # from its optimum; a start far inside the tightened rows' infeasible side can leave
        # SLSQP stuck with inconsistent linearisations
        plain = dataclasses.replace(problem, reach_margin=0.0, min_elbow=0.0, min_wrist=0.0, tolerance=None)
        ph, exact = criterion_phase(plain, objective, x0, q0, solver, maxiter, rec)
        out.phases.append(ph)
        if exact[0]:
            x0, q0 = ph.x, exact[3]
    for attempt in range(tighten):
        x, q_ref, t_ref, t_prev = x0.copy(), q0, 1e-3, None
        out.converged = False
        second, second_r, t_meas = None, None, None  # second-order parts, measured at round 0
        remeasured = False
        for rnd in range(FP_ROUNDS):
            extra = []
            if delta is not None:
                second = allowances(problem, x, delta, q_ref, second)
                extra.append(TolerantMargins(second, factor))
            if robust:
                # per metre of t: first order exact, second order measured at t_meas (per m^2)
                if t_meas is None or not (t_meas / 1.5 <= t_ref <= 1.5 * t_meas):
                    second_r, t_meas = allowances(problem, x, uniform_delta(t_ref), q_ref).scaled(1.0 / t_ref), t_ref
                else:
                    second_r = allowances(problem, x, uniform_delta(1.0), q_ref, second_r)
                extra.append(TolerantMargins(second_r, factor, robust=True, screen=np.inf))
            if not extra:
                extra.append(TolerantMargins(None))  # the design keys only: nothing to iterate
            ph, exact = criterion_phase(problem, objective, x, q_ref, solver, maxiter, rec, extra=extra)
            out.phases.append(ph)
            if not exact[0]:
                out.rounds.append({"attempt": attempt, "round": rnd, "step": None, "factor": factor, "t": ph.t})
                break
            step = float(np.sqrt(np.sum(((ph.x - x) * problem.weights) ** 2)))
            out.rounds.append({"attempt": attempt, "round": rnd, "step": step, "factor": factor, "t": ph.t})
            x, q_ref = ph.x, exact[3]
            out.x, out.exact, out.solver_converged = x.copy(), exact, ph.converged
            done = extra[0].allow is None or step < FP_STEP
            if robust and ph.t is not None:
                # the max-min optimum may have flat directions: robust converges on t
                done = done or (rnd > 0 and abs(ph.t - t_prev) < FP_STEP)
                t_prev, t_ref = ph.t, max(ph.t, 1e-4)
            if done and delta is not None and not remeasured and rnd > 0 and not rec.exhausted:
                # converged with the remainder of the start point: measure it here, go on
                second, remeasured, done = None, True, False
            if done or rec.exhausted:
                out.converged = done
                break
        if delta is None or out.x is None or rec.exhausted:
            break
        out.check = check_tolerance(problem, out.x, delta)
        if out.check.held:
            break
        factor *= 2.0
        x0, q0 = out.x, out.exact[3]
    if out.x is not None and out.exact is None:
        out.exact = exact_status(problem, out.x)
    return out
