"""The optimiser's result record and its fixed status codes (scipy style)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Result",
    "STATUS",
    "CELL_STATUS",
    "SUCCESS",
    "CONVERGED",
    "START_FEASIBLE",
    "FEASIBILITY_PHASE",
    "NOT_CONVERGED",
    "BUDGET",
    "KEPT_PHASE1",
    "INFEASIBLE",
    "BUDGET_INFEASIBLE",
    "ON_LINE_TO_C0",
    "VERDICTS",
    "TIME_BUDGET",
    "TIME_INFEASIBLE",
    "TIME_KEPT_PHASE1",
    "timed_out_status",
]

CONVERGED = 0
START_FEASIBLE = 1
FEASIBILITY_PHASE = 2
NOT_CONVERGED = 3
BUDGET = 4
KEPT_PHASE1 = 5
INFEASIBLE = 6
BUDGET_INFEASIBLE = 7
ON_LINE_TO_C0 = 8
TIME_BUDGET = 9
TIME_INFEASIBLE = 10
TIME_KEPT_PHASE1 = 11

#: status code -> the result's message (the solvers' own messages are in ``phases``)
STATUS = {
    CONVERGED: "converged: feasible frame, objective optimised",
    START_FEASIBLE: "feasible at C0 (within the bounds): kept it",
    FEASIBILITY_PHASE: "feasible frame found by the feasibility phase",
    NOT_CONVERGED: "feasible frame; the objective's phase stopped before converging",
    BUDGET: "feasible frame; the iteration budget ran out before the objective's phase converged",
    KEPT_PHASE1: "the objective's phase ended infeasible: kept the feasibility phase's feasible frame",
    INFEASIBLE: "no feasible frame found",
    BUDGET_INFEASIBLE: "no feasible frame found before the iteration budget ran out",
    ON_LINE_TO_C0: "the objective's phase ended infeasible: kept the feasible frame nearest C0 on its way",
    TIME_BUDGET: "feasible frame; the time budget (optimize.max_seconds) ran out before the objective's phase converged",
    TIME_INFEASIBLE: "no feasible frame found before the time budget (optimize.max_seconds) ran out",
    TIME_KEPT_PHASE1: "the time budget (optimize.max_seconds) ran out in the objective's phase: kept the "
    "feasibility phase's feasible frame",
}
#: status code -> a cell's message: its start is the stations' start frames, not a C0
CELL_STATUS = {
    **STATUS,
    START_FEASIBLE: "feasible at the start frames (within the bounds): kept them",
    ON_LINE_TO_C0: "the objective's phase ended infeasible: kept the feasible layout nearest the start frames on its way",
}
#: what a result says about the job: a verified feasible frame; a proof that none exists;
#: or none found from ``Result.starts`` starts (which proves nothing)
VERDICTS = ("feasible", "proved_infeasible", "not_found")
#: the statuses that count as success (all of them feasible)
SUCCESS = frozenset({CONVERGED, START_FEASIBLE, FEASIBILITY_PHASE})


def timed_out_status(status):
    """The status when the time budget (``optimize.max_seconds``) stopped the solver."""
    return {
        BUDGET: TIME_BUDGET,
        BUDGET_INFEASIBLE: TIME_INFEASIBLE,
        INFEASIBLE: TIME_INFEASIBLE,
        KEPT_PHASE1: TIME_KEPT_PHASE1,
    }.get(status, status)


@dataclass
class Result:
    """What the optimiser found, as scipy.optimize reports it, plus the placement.

    ``x`` the layout's variables, ``params`` the box's six (m, rad), ``frame`` box2world
    (4, 4); ``feasible`` after the exact check; ``status`` one of :data:`STATUS`,
    ``message`` its text, ``success`` true for a converged feasible result only.
    ``phases`` one dict per phase (:meth:`PhaseResult.as_dict`), ``phase_results`` the
    :class:`~cellplace.optimize.phases.PhaseResult` records; their ``nit`` add up to ``nit``.

    ``verdict`` one of :data:`VERDICTS`: ``"feasible"`` only after the exact check,
    ``"proved_infeasible"`` only with a ``proof`` (text), else ``"not_found"``;
    ``starts`` how many local runs were made (C0, the global stage's starts, the ball round's runs
    and the wide re-solves: ``search["runs"]`` says which is which, documents.runs_text counts them);
    ``failing`` poses failing the exact check at ``x``; ``search`` the global stage's
    record (budget, one entry per start, which start won) or None for a single start.
    With several runs ``nit``/``nfev``/``phases``/``history``/``message`` are the chosen run's and
    ``seconds`` the whole call's (the summary's solver line says so: "chosen run", "whole search").
    """

    x: np.ndarray
    params: np.ndarray
    frame: np.ndarray
    feasible: bool
    success: bool
    message: str
    nit: int
    nfev: int
    njev: int
    objective: str
    fun: float
    distance: float
    min_margin: float
    seconds: float
    solver: str
    configuration: int
    history: list = field(default_factory=list)
    phases: list = field(default_factory=list)
    status: int = INFEASIBLE
    phase_results: list = field(default_factory=list)
    verdict: str = "not_found"
    starts: int = 1
    proof: str | None = None
    failing: int = 0
    search: dict | None = None
    #: the uniform tolerance held (:class:`~cellplace.optimize.tolerance.HeldTolerance`) or None
    tolerance: object = None
    #: the requested frame error ``(6,)`` (m, rad) or None, and its exact verification
    tolerance_requested: np.ndarray | None = None
    tolerance_check: object = None

    @property
    def tolerant(self) -> bool | None:
        """With a requested tolerance: whether the exact check at its corners and samples
        passed (a feasible result may still fail it: then False); None without one."""
        if self.tolerance_requested is None:
            return None
        return bool(self.feasible and self.tolerance_check is not None and self.tolerance_check.held)
