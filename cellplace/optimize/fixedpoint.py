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
    """Run the criterion phase in the fixed-point loop from ``x`` (``q_ref`` its joints)."""
    angles = getattr(problem.layout, "angles", None) is not None
    if angles and (problem.tolerance is not None or objective.name == "robust"):  # job.py refuses the keys
        from ..errors import InputError

        raise InputError(
            "<optimize>",
            "objective",
            f"the {objective.name} objective and a tolerance are not supported together with a"
            " tool_axis whose TCP is off the flange axis",
        )
    out = TolerantOutcome()
    delta = problem.tolerance
    robust = objective.name == "robust"
    factor = 1.0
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
    for attempt in range(TIGHTEN):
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
