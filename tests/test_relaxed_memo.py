"""The per-pose phase kept and replayed within one optimize_global call (continuity.relaxed_memo):
the wide pass's re-solve from a run's phase-1 frame asks for that run's per-pose phase again, and
the replay must be what solving again gives (the phase result, the exact status, and every effect
on the Recorder: counts, history, iterates, progress calls), and must not happen where it differs."""

import json
from pathlib import Path

import numpy as np
import pytest

from cellplace.job import load_job
from cellplace.optimize import continuity as oc
from cellplace.optimize import multistart as ms
from cellplace.optimize import objectives as objs
from cellplace.optimize import optimize_job, problem_from_job
from cellplace.optimize.core import _Iterates
from cellplace.optimize.problem import exact_status

ROOT = Path(__file__).resolve().parent.parent
MAXITER = 200


@pytest.fixture(scope="module")
def paper():
    problem = problem_from_job(load_job(ROOT / "jobs" / "paper-5x6.yaml"))
    x = problem.start() + np.array([-0.2, 0.1, 0.05, 0.1])[: problem.n_vars]
    return problem, x, exact_status(problem, x)[3]


def _run(problem, x, q, rec, calls=None):
    if calls is not None:
        calls.append(1)
    return oc.relaxed_criterion(problem, objs.get("nearest"), x, q, "slsqp", MAXITER, rec)


def _effects(rec, seen):
    return (dict(rec.counter), rec.history, [(f, v, x.tolist()) for f, v, x in rec.iterates], seen)


def _recorder():
    seen = []
    return _Iterates(5 * MAXITER, lambda *a: seen.append(a), None), seen


def _same_out(a, b):
    (pa, ea), (pb, eb) = a, b
    assert pa.as_dict() == pb.as_dict() and np.array_equal(pa.x, pb.x) and pa.narrowed == pb.narrowed
    assert (ea is None) == (eb is None)
    if ea is not None:
        assert ea[0] == eb[0] and ea[1] == eb[1] and np.array_equal(ea[2], eb[2]) and np.array_equal(ea[3], eb[3])


def _counting(monkeypatch):
    solved = []
    real = oc._relaxed_criterion

    def counted(*a):
        solved.append(1)
        return real(*a)

    monkeypatch.setattr(oc, "_relaxed_criterion", counted)
    return solved


def test_replay_is_solving_again(paper, monkeypatch):
    problem, x, q = paper
    rec0, seen0 = _recorder()
    plain = _run(problem, x, q, rec0)  # no memo: solved
    assert rec0.counter["nit"] > 3 and rec0.iterates
    solved = _counting(monkeypatch)
    with oc.relaxed_memo():
        rec1, seen1 = _recorder()
        first = _run(problem, x, q, rec1)
        rec2, seen2 = _recorder()
        again = _run(ms.wide_problem(problem), x, q, rec2)  # the wide copy shares the relaxation
    assert len(solved) == 1  # the second was replayed
    for out, rec, seen in ((first, rec1, seen1), (again, rec2, seen2)):
        _same_out(out, plain)
        assert _effects(rec, seen) == _effects(rec0, seen0)
    again[0].x[:] = 0.0  # a replay is a copy: the kept phase is not changed through it
    with oc.relaxed_memo():
        _run(problem, x, q, _recorder()[0])
        _same_out(_run(problem, x, q, _recorder()[0]), plain)


def test_replay_adds_to_a_recorder_that_counted_before(paper, monkeypatch):
    problem, x, q = paper
    rec0, seen0 = _recorder()
    rec0.counter.update(nit=7, nfev=11, njev=5)
    plain = _run(problem, x, q, rec0)
    solved = _counting(monkeypatch)
    with oc.relaxed_memo():
        _run(problem, x, q, _recorder()[0])
        rec, seen = _recorder()
        rec.counter.update(nit=7, nfev=11, njev=5)
        _same_out(_run(problem, x, q, rec), plain)
    assert len(solved) == 1
    assert _effects(rec, seen) == _effects(rec0, seen0)  # progress sees the running count 8, 9, ...
    assert seen[0][1] == 8


def test_no_replay_where_the_phase_would_differ(paper, monkeypatch):
    problem, x, q = paper
    solved = _counting(monkeypatch)
    with oc.relaxed_memo():
        rec, _ = _recorder()
        _run(problem, x, q, rec)
        n = rec.counter["nit"]
        assert len(solved) == 1
        _run(problem, x + np.r_[1e-9, np.zeros(x.size - 1)], q, _recorder()[0])  # another start
        assert len(solved) == 2
        _run(problem, x, q + 1e-6, _recorder()[0])  # another branch reference
        assert len(solved) == 3
        tight, _ = _recorder()
        tight.counter["nit"] = tight.budget - n + 1  # the budget would stop it: solved, and it stops
        _run(problem, x, q, tight)
        assert len(solved) == 4 and tight.exhausted
        out = oc.relaxed_criterion(problem, objs.get("nearest"), x, q, "slsqp", MAXITER - 1, _recorder()[0])
        assert len(solved) == 5 and out is not None  # another maxiter
        other = problem_from_job(load_job(ROOT / "jobs" / "paper-5x6.yaml"))  # another problem object
        _run(other, x, q, _recorder()[0])
        assert len(solved) == 6
        _run(problem, x + np.r_[0.5e-12, np.zeros(x.size - 1)], q, _recorder()[0])  # a wrap's last bits
        assert len(solved) == 6
    _run(problem, x, q, _recorder()[0])  # outside the block: nothing kept
    assert len(solved) == 7


def test_a_stopped_phase_is_not_kept(paper, monkeypatch):
    problem, x, q = paper
    solved = _counting(monkeypatch)
    with oc.relaxed_memo():
        rec, _ = _recorder()
        rec.counter["nit"] = rec.budget - 2  # stopped by the budget after two iterations
        _run(problem, x, q, rec)
        assert rec.exhausted
        _run(problem, x, q, _recorder()[0])
        assert len(solved) == 2  # solved again: the kept one would have been the stopped one


def test_grid_job_the_same_with_and_without_the_memo(monkeypatch):
    """The job whose wide run starts from run 2's phase-1 frame: replayed, the same record. (Its best
    end is free, so the wide pass runs only with the gate off: multistart.WIDE_ONLY_IF_BEST_BOUND.)"""
    job = load_job(ROOT / "jobs" / "grid-20x20-kr6-front.yaml")
    monkeypatch.setattr(ms, "WIDE_ONLY_IF_BEST_BOUND", False)
    solved = _counting(monkeypatch)
    with_memo = optimize_job(job, report_tolerance=False)
    n_memo = len(solved)
    monkeypatch.setattr(ms, "relaxed_memo", oc.contextlib.nullcontext)
    without = optimize_job(job, report_tolerance=False)
    assert len(solved) == 2 * n_memo + 1  # one per-pose phase fewer with the memo
    assert np.array_equal(with_memo.x, without.x) and with_memo.search["chosen"] == without.search["chosen"]
    keys = ("x", "feasible", "failing", "distance", "fun", "status", "message", "nit", "nfev")
    assert json.dumps([[r[k] for k in keys] for r in with_memo.search["runs"]]) == json.dumps(
        [[r[k] for k in keys] for r in without.search["runs"]]
    )
    assert with_memo.search["runs"][-1]["wide_from"] == 2
