"""One motion (``optimize: continuity``, the default): times, runs and distances.

    python benchmarks/bench_motion.py                 # paper, grid 20x20, 3,000-pose box
    python benchmarks/bench_motion.py --jobs          # also every bundled job's distance
    python benchmarks/bench_motion.py --repeat 3
    python benchmarks/bench_motion.py --only pg --split  # also where the CPU time goes (cProfile)

Per job: the best wall time of ``--repeat`` calls of ``optimize_job`` (default budget: C0 and
the global stage's starts, continuity on), the verdict, the distance to C0 (mm) and per run
(C0 first) its iterations, evaluations, seconds, distance and status; for the paper job also
end to end in-process (load_job + optimize_job + check, as benchmarks/suite.py section 4).
One thread; the machine may be shared: compare ratios measured in one session.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import _common  # noqa: F401  (first: one thread, before numpy)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import cellplace  # noqa: E402
from cellplace.check import check  # noqa: E402
from cellplace.job import load_job  # noqa: E402
from cellplace.optimize import optimize_job  # noqa: E402


def _scale_job(n):
    from suite import scale_job

    return scale_job(n, continuity=True)


def _best(fn, repeat):
    """``(wall s, cpu s, result)``: the best of ``repeat`` calls (CPU: this process's time, less
    disturbed than the wall clock by other processes on a shared machine)."""
    best, cpu, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return best, cpu, out


def _runs(r):
    rows = []
    for run in r.search["runs"]:
        rows.append(
            f"    run {run['start']}: nit {run['nit']:>3}, nfev {run['nfev']:>4}, {run['seconds'] * 1e3:7.1f} ms, "
            f"{'feasible' if run['feasible'] else 'infeasible'} {run['distance'] * 1e3:8.1f} mm, status {run['status']}"
            + (f" ({run['message']})" if run.get("message") else "")
        )
    return rows


def _one(label, job, repeat, end_to_end=None, split=False):
    optimize_job(job, report_tolerance=False)  # warm
    t, cpu, r = _best(lambda: optimize_job(job, report_tolerance=False), repeat)
    print(
        f"{label:<34} {t * 1e3:9.1f} ms (cpu {cpu * 1e3:8.1f} ms)  {r.verdict:<9} {r.distance * 1e3:8.1f} mm  runs {r.starts}  "
        f"chosen {r.search['chosen']}  nit {sum(run['nit'] for run in r.search['runs'])}"
    )
    if end_to_end is not None:

        def e2e():
            j = load_job(end_to_end)
            rr = optimize_job(j, report_tolerance=False)
            return rr, check(j, rr.frame)

        te, ce, (_, c) = _best(e2e, repeat)
        print(f"{'  end to end in-process':<34} {te * 1e3:9.1f} ms (cpu {ce * 1e3:8.1f} ms)  check ok: {c.ok}")
    for line in _runs(r):
        print(line)
    if split:
        print("    CPU split (cProfile, own time):")
        _split(lambda: optimize_job(job, report_tolerance=False))
    return t, cpu, r


#: the split's buckets (``--split``): a profiled function's own time goes to the first bucket whose
#: (file part, function names or None for all) matches it; numpy's work is its caller's own time
SPLIT = [
    ("global stage (search.py)", "cellplace/search.py", None),
    ("global stage (search.py)", "cellplace/continuity.py", ("motion_penalty", "_wrapped")),
    ("backward transform: values", "cellplace/virtual.py", ("_solve_values", "solve_branch")),
    ("backward transform: values", "cellplace/ikcore.py", None),
    ("backward transform: values", "cellplace/robot.py", None),
    ("backward transform: derivatives", "cellplace/virtual.py", ("_derive", "branch_derivatives")),
    ("backward transform: derivatives", "cellplace/optimize/variables.py", None),
    ("continuity rows", "cellplace/optimize/continuity.py", ("continuity_rows", "_chart", "_rows_jacobian", "_wrap")),
    ("exact motion check", "cellplace/continuity.py", None),
    ("exact motion check", "cellplace/optimize/continuity.py", ("motion_ok", "motion_ok_many")),
    ("limit and reach rows", "cellplace/optimize/problem.py", ("limit_margins", "reach_margins")),
    ("segment search", "cellplace/optimize/segment.py", None),
    ("SLSQP (QP and scipy's driver)", "scipy/optimize", None),
    ("SLSQP (QP and scipy's driver)", "~", ("slsqp",)),  # the built-in QP step
]


def _label(func):
    path, _line, name = func
    path = path.replace("\\", "/")
    name = name.strip("<>").split(" ")[-1]
    for lab, part, names in SPLIT:
        if part in path and (names is None or any(name == n or name.endswith("." + n) for n in names)):
            return lab
    return None


def _glue(func):
    """numpy's own Python functions and C builtins other than SLSQP's: their time is their callers'."""
    path = func[0].replace("\\", "/")
    return _label(func) is None and ("/numpy/" in path or path == "~")


def _split(fn):
    """Print the CPU split of ``fn()`` (cProfile on the process's CPU clock: each function's own time, numpy's glue given to
    its callers in proportion; the profiler's overhead inflates the many small calls: shares only)."""
    import cProfile
    import pstats

    prof = cProfile.Profile(time.process_time)  # CPU time: a shared machine's waits left out
    prof.enable()
    fn()
    prof.disable()
    stats = pstats.Stats(prof).stats
    buckets, total = {}, 0.0

    def give(func, t, depth=0):
        if _glue(func) and depth < 20:
            callers = stats[func][4]
            share = sum(c[2] for c in callers.values())
            if share > 0:
                for caller, c in callers.items():
                    give(caller, t * c[2] / share, depth + 1)
                return
        label = _label(func) or "other (phases, objectives, records)"
        buckets[label] = buckets.get(label, 0.0) + t

    for func, (_cc, _nc, tt, _ct, _callers) in stats.items():
        total += tt
        give(func, tt)
    print("      by kind of work (a transform counts as one wherever it is called from):")
    for label, t in sorted(buckets.items(), key=lambda kv: -kv[1]):
        print(f"        {label:<46} {100 * t / total:5.1f} %")
    print("      by stage (cumulative, inclusive):")
    stages = {
        "global stage (search_starts)": ("multistart.py", "search_starts"),
        "local solves (SLSQP/trust-constr calls)": ("phases.py", "_minimize"),
        "exact checks (exact_status)": ("problem.py", "exact_status"),
        "segment searches (nearest_on_segment)": ("segment.py", "nearest_on_segment"),
    }
    for label, (part, name) in stages.items():
        ct = sum(v[3] for k, v in stats.items() if k[2] == name and part in k[0])
        print(f"        {label:<46} {100 * ct / total:5.1f} %")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--jobs", action="store_true", help="also every bundled job (jobs/*.yaml, no cells)")
    parser.add_argument("--only", default="pgs", help="p paper, g grid 20x20, s 3,000-pose box (default pgs)")
    parser.add_argument("--split", action="store_true", help="also the CPU split of one call per job (cProfile)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    print(f"cellplace from {Path(cellplace.__file__).parent}; load average {os.getloadavg()[0]:.1f}")
    if "p" in args.only:
        paper = ROOT / "jobs" / "paper-5x6.yaml"
        _one("paper-5x6", load_job(paper), args.repeat, end_to_end=paper, split=args.split)
    if "g" in args.only:
        _one(
            "grid-20x20-kr6-front", load_job(ROOT / "jobs" / "grid-20x20-kr6-front.yaml"), args.repeat, split=args.split
        )
    if "s" in args.only:
        _one("box 3,000 poses (scale_job)", _scale_job(3000), max(1, args.repeat // 2))
    if args.jobs:
        for path in sorted((ROOT / "jobs").glob("*.yaml")):
            if path.name.startswith("cell-") or path.stem in ("paper-5x6", "grid-20x20-kr6-front"):
                continue
            job = load_job(path)
            _one(path.stem, job, 1)
    print(f"finished in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
