"""One motion (``optimize: continuity``, the default): times, runs and distances.

    python benchmarks/bench_motion.py                 # paper, grid 20x20, 3,000-pose box
    python benchmarks/bench_motion.py --jobs          # also every bundled job's distance
    python benchmarks/bench_motion.py --repeat 3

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


def _one(label, job, repeat, end_to_end=None):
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
    return t, cpu, r


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--jobs", action="store_true", help="also every bundled job (jobs/*.yaml, no cells)")
    parser.add_argument("--only", default="pgs", help="p paper, g grid 20x20, s 3,000-pose box (default pgs)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    print(f"cellplace from {Path(cellplace.__file__).parent}; load average {os.getloadavg()[0]:.1f}")
    if "p" in args.only:
        paper = ROOT / "jobs" / "paper-5x6.yaml"
        _one("paper-5x6", load_job(paper), args.repeat, end_to_end=paper)
    if "g" in args.only:
        _one("grid-20x20-kr6-front", load_job(ROOT / "jobs" / "grid-20x20-kr6-front.yaml"), args.repeat)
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
