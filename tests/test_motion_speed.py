"""One motion made cheaper without changing an answer: value-only evaluations at a line
search's trial points (phases._Cache, constraints._Family.g) give the same bits as the full
evaluation, so the solver's path and the result are the same as with derivatives everywhere."""

from pathlib import Path

import numpy as np
import pytest

from cellplace.job import load_job
from cellplace.optimize import optimize, problem_from_job
from cellplace.optimize import phases as ph
from cellplace.optimize.constraints import LimitMargins, ReachMargins
from cellplace.optimize.continuity import MotionContinuity
from cellplace.optimize.problem import exact_status

JOBS = Path(__file__).resolve().parent.parent / "jobs"


@pytest.fixture(scope="module")
def grid():
    return problem_from_job(load_job(JOBS / "tray-7x9-kr6-edge.yaml"))


def _points(problem, n=6, seed=0):
    rng = np.random.default_rng(seed)
    x0 = problem.start()
    return x0 + rng.normal(0.0, 0.05, (n, problem.n_vars))


@pytest.mark.parametrize("con", [LimitMargins(), LimitMargins(all_joints=True), ReachMargins(), MotionContinuity()])
def test_value_only_rows_are_the_same_bits(grid, con):
    q_ref = exact_status(grid, grid.start())[3]
    for x in _points(grid):
        full = grid.evaluate(x, reference=q_ref)[0]
        bare = grid.evaluate(x, reference=q_ref, derivatives=False)[0]
        assert np.array_equal(full.q, bare.q) and np.array_equal(full.v, bare.v)
        g_full, J = con.values(grid, full, x)
        g_bare, none = con.values(grid, bare, x, derivatives=False)
        assert none is None and J.shape == (g_full.size, grid.n_vars)
        assert np.array_equal(g_full, g_bare)


def test_epigraph_rows_value_only(grid):
    con = LimitMargins(all_joints=True, minus_t=True)
    x = np.concatenate([grid.start(), [0.01]])
    res = grid.evaluate(x[:-1])[0]
    g, J = con.values(grid, res, x, epigraph=True)
    g2, _ = con.values(grid, grid.evaluate(x[:-1], derivatives=False)[0], x, epigraph=True, derivatives=False)
    assert np.array_equal(g, g2) and np.all(J[:, -1] == -1.0)


def test_family_values_without_jacobian_until_asked(grid):
    counter = {"nfev": 0, "njev": 0, "nit": 0}
    cache = ph._Cache(grid, None, counter, None)
    fam = MotionContinuity().family(grid, cache)
    calls = []
    evaluate = grid.evaluate

    def spy(x, smoothing=None, derivatives=True, reference=None):
        calls.append(derivatives)
        return evaluate(x, smoothing=smoothing, derivatives=derivatives, reference=reference)

    grid.evaluate = spy
    try:
        x = grid.start()
        fam.screen(x)
        g = fam.fun(x)  # values only: no derivatives
        assert calls == [False] and counter["nfev"] == 1
        J = fam.jac(x)  # now with them: a second evaluation of the same point, not counted
        assert calls == [False, True] and counter["nfev"] == 1
        assert np.array_equal(fam.fun(x), g) and J.shape == (g.size, grid.n_vars)
        fam.fun(x + 1e-3)
        assert calls == [False, True, False] and counter["nfev"] == 2
    finally:
        del grid.evaluate


def test_lazy_evaluations_leave_the_optimum_unchanged(grid, monkeypatch):
    """The whole local method with value-only trial points and with derivatives everywhere:
    the same iterations, the same frame (bits)."""
    lazy = optimize(grid, report_tolerance=False)
    init = ph._Cache.__init__

    def eager(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.lazy = False

    monkeypatch.setattr(ph._Cache, "__init__", eager)
    full = optimize(grid, report_tolerance=False)
    assert lazy.nit == full.nit and lazy.status == full.status
    assert np.array_equal(lazy.x, full.x)
    assert [h["objective"] for h in lazy.history] == [h["objective"] for h in full.history]
    assert lazy.nfev <= full.nfev


@pytest.mark.parametrize("name", ["paper-5x6", "pallet-8x10-m20ia-edge", "plate-96-kr6"])
def test_segment_batches_give_the_one_at_a_time_answer(name, monkeypatch):
    """nearest_on_segment checks its survivors a batch at a time: the same sample as one at a
    time (the first in order that passes the full check), on seeded random segments."""
    from cellplace.optimize import segment as sg

    problem = problem_from_job(load_job(JOBS / f"{name}.yaml"))
    rng = np.random.default_rng(7)
    x_opt = optimize(problem, report_tolerance=False).x
    pairs = [(x_opt + rng.normal(0, 0.02, problem.n_vars), problem.start()) for _ in range(4)]
    pairs += [(x_opt, x_opt + rng.normal(0, 0.2, problem.n_vars)) for _ in range(4)]
    found = []
    for batch in (1, 10**6):
        monkeypatch.setattr(sg, "SEGMENT_BATCH_POSES", batch)
        problem.__dict__.pop("_segment_subset", None)
        found.append([sg.nearest_on_segment(problem, a, b) for a, b in pairs])
    for (x1, f1), (x2, f2) in zip(*found):
        assert f1 == f2 and np.array_equal(x1, x2)
    assert any(f for _, f in found[0])
