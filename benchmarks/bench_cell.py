"""Benchmark: the 3-station cell with the base free, optimize against base placement by sampling.

``optimize`` (the virtual-axis method over every station's poses at once, base free in x, y,
yaw and the fixture table free in x, y, from the start frames and the global stage's starts;
``local only`` the same from the start frames alone, ``--starts 0``) beside what KOI/Reuleaux users do: sample the base
pose (x, y, yaw uniform within the job's bounds, stations at their start frames) and keep
the feasible sample nearest to the start, every sample checked exactly (batched), until one
is within 1 % of optimize's distance to the start or the budget is spent ("not reached").
The sampler gets the easier problem (three variables; the table stays), so its distance
can only be >= the nearest base-only placement.

Target (issue 11): optimize <= 0.2 s on one core. Prints figures; asserts nothing.

    python3 benchmarks/bench_cell.py [--budget 200000] [--repeats 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import _common  # noqa: F401  (before numpy: one thread, the checkout on sys.path)
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
JOB = ROOT / "jobs" / "cell-3-stations.yaml"
TARGET_S = 0.2


def run_optimize(cell, repeats, search=None, tolerance=True):
    """``optimize_cell_job`` (the global stage with the cell's budget, or ``search``, e.g.
    ``{"starts": 0}`` for the local method from the start frames alone; ``tolerance`` the
    per-station tolerance report), best and median time."""
    from cellplace.cell import check_cell, optimize_cell_job

    kw = {"search": search, "tolerance": tolerance}
    times, out = [], optimize_cell_job(cell, **kw)  # warm-up: imports (scipy) and first-call caches
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = optimize_cell_job(cell, **kw)
        times.append(time.perf_counter() - t0)
    verified = check_cell(cell, out.base2world, out.station2world).feasible
    return out, verified, min(times), statistics.median(times)


def run_sampling(cell, problem, goal, budget, seed, batch=2000):
    """Uniform base samples (x, y, a) checked exactly; returns (best distance or None,
    samples used, seconds, reached)."""
    rng = np.random.default_rng(seed)
    base = problem.layout.blocks[0]
    lo, hi = base.bounds[:, 0], base.bounds[:, 1]
    sl = problem.layout.slices[0]
    x0 = problem.start()
    best, used = None, 0
    t0 = time.perf_counter()
    while used < budget:
        n = min(batch, budget - used)
        X = np.tile(x0, (n, 1))
        X[:, sl] = lo + rng.random((n, len(lo))) * (hi - lo)
        used += n
        ok = problem.feasible_many(X)
        if ok.any():
            d = np.sqrt((((X[ok] - problem.layout.reference) * problem.weights) ** 2).sum(axis=1)).min()
            best = d if best is None else min(best, d)
            if best <= goal:
                return best, used, time.perf_counter() - t0, True
    return best, used, time.perf_counter() - t0, False


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", type=int, default=200_000, help="base samples for the sampler (default 200000)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from cellplace.cell import cell_problem, load_cell

    cell = load_cell(JOB)
    problem = cell_problem(cell)
    print(f"job: {JOB.name}: {len(cell.stations)} stations, {cell.n_poses} poses, robot {cell.robot.name}")
    print(f"variables: {', '.join(problem.layout.names)} ({problem.n_vars}); start feasible: "
          f"{problem.exact(problem.start())[0]}")  # fmt: skip
    out, verified, best_s, med_s = run_optimize(cell, args.repeats)
    r = out.result
    d = r.distance
    print(
        f"optimize   : best {best_s * 1e3:7.1f} ms, median {med_s * 1e3:7.1f} ms (global stage, {r.starts} starts, "
        f"stage {r.search['global_seconds'] * 1e3:.1f} ms); {r.nit} iterations, {r.nfev} evaluations (the chosen run); "
        f"distance to the start {d * 1e3:.2f} mm; exact check: "
        f"{'feasible' if verified else 'NOT feasible'} [{'PASS' if best_s <= TARGET_S else 'MISS'} <= {TARGET_S} s]"
    )
    lo, lo_ok, lo_best, lo_med = run_optimize(cell, args.repeats, search={"starts": 0})
    print(
        f"local only : best {lo_best * 1e3:7.1f} ms, median {lo_med * 1e3:7.1f} ms (--starts 0: from the start "
        f"frames alone); distance to the start {lo.result.distance * 1e3:.2f} mm; exact check: "
        f"{'feasible' if lo_ok else 'NOT feasible'}; the global stage costs {best_s / lo_best:.1f}x its time"
    )
    g_best = run_optimize(cell, args.repeats, tolerance=False)[2]
    l_best = run_optimize(cell, args.repeats, search={"starts": 0}, tolerance=False)[2]
    print(
        f"no tol.    : best {g_best * 1e3:7.1f} ms with the global stage, {l_best * 1e3:7.1f} ms local only "
        f"({g_best / l_best:.1f}x), without the per-station tolerance report (both rows above include it)"
    )
    goal = 1.01 * d
    best, used, secs, reached = run_sampling(cell, problem, goal, args.budget, args.seed)
    rate = used / secs if secs > 0 else float("inf")
    found = "none feasible" if best is None else f"best {best * 1e3:.2f} mm"
    verdict = f"reached 1 % of optimize's distance after {used:,} samples" if reached else "not reached"
    print(
        f"sampling   : {secs:7.2f} s, {used:,} samples ({rate:,.0f}/s, each {cell.n_poses} poses checked exactly); "
        f"{found}; goal {goal * 1e3:.2f} mm: {verdict}"
    )
    if reached:
        print(f"speed-up   : {secs / best_s:,.0f}x (optimize's best time against the sampler's time to the goal)")


if __name__ == "__main__":
    main()
