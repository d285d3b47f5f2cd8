"""Cost of the placement tolerance (issue 9): the held-tolerance report of every result, a
tolerance-constrained optimize and the robust objective, on the paper's job and on the
3,000-pose scale job of benchmarks/suite.py (KR 6, 300 x 400 mm box near the edge).

    python benchmarks/bench_tolerance.py            # paper job and 3,000 poses
    python benchmarks/bench_tolerance.py --quick    # paper job and 300 poses, one run

One thread, best of ``--repeat`` runs. Prints per case: the optimize time without the
report (``report_tolerance=False``), the report's time (bisection with the exact check,
129 frames per check), the held tolerance, and the distance to C0; with continuity on, the
tolerant optimize also without the wrist and wide-joint motion rows (and the ratio). Asserts nothing.
"""

import _common  # noqa: F401, I001  (first: one thread, before numpy)

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from suite import scale_job, timed  # noqa: E402

from cellplace.check import check  # noqa: E402
from cellplace.job import load_job  # noqa: E402
from cellplace.optimize import optimize_job, problem_from_job  # noqa: E402
from cellplace.optimize import tolerance as tl  # noqa: E402
from cellplace.optimize.tolerance import check_tolerance, held_tolerance  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TOL = np.array([2e-3] * 3 + [np.radians(0.2)] * 3)  # +-2 mm, +-0.2 deg


def row(label, value, unit="", note=""):
    print(f"{label:<58} {value:>12} {unit:<6} {note}")


def bench(name, job, repeat):
    print(f"\n{name}: {job.n_poses} poses")
    optimize_job(job, report_tolerance=False)  # warm-up
    t_opt, _, r = timed(lambda: optimize_job(job, report_tolerance=False), repeat)
    problem = problem_from_job(job)
    t_rep, _, h = timed(lambda: held_tolerance(problem, r.x), repeat)
    row("optimize (nearest), without the report", f"{t_opt:.3f}", "s", f"distance {1e3 * r.distance:.1f} mm")
    row(
        "held-tolerance report (bisection, exact check)",
        f"{t_rep:.3f}",
        "s",
        f"{h.checks} checks x {h.n_frames} frames",
    )
    row("  held by the nearest optimum", f"{1e3 * h.held:.4f}", "mm", "(with 0.1 deg per mm)")

    jt = dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, tolerance=TOL))
    optimize_job(jt, report_tolerance=False)
    t_tol, _, rt = timed(lambda: optimize_job(jt, report_tolerance=False), repeat)
    pt = problem_from_job(jt)
    ht = held_tolerance(pt, rt.x)
    ok = rt.tolerant and check(jt, rt.frame, rt.configuration).all_feasible
    row("optimize with tolerance +-2 mm / +-0.2 deg", f"{t_tol:.3f}", "s", f"tolerant: {ok}, {rt.nit} iterations")
    if jt.optimize.continuity:  # the wrist and wide-joint rows of the motion (tolerance.py) off
        saved = tl.WRIST_ALLOWANCES, tl.WIDE_ROWS
        try:
            tl.WRIST_ALLOWANCES = tl.WIDE_ROWS = False
            t_old, _, ro = timed(lambda: optimize_job(jt, report_tolerance=False), repeat)
        finally:
            tl.WRIST_ALLOWANCES, tl.WIDE_ROWS = saved
        row(
            "  the same without the wrist/wide-joint rows",
            f"{t_old:.3f}",
            "s",
            f"ratio with/without {t_tol / t_old:.2f}, tolerant: {ro.tolerant}, {1e3 * ro.distance:.1f} mm",
        )
    row("  distance to C0", f"{1e3 * rt.distance:.1f}", "mm", f"(+{1e3 * (rt.distance - r.distance):.1f} mm)")
    row("  held tolerance", f"{1e3 * ht.held:.3f}", "mm")
    t_chk, _, _ = timed(lambda: check_tolerance(pt, rt.x, TOL), repeat)
    row("  verification (64 corners + 64 samples, exact)", f"{t_chk:.3f}", "s")

    t_rob, _, rr = timed(lambda: optimize_job(job, objective="robust", report_tolerance=False), repeat)
    hr = held_tolerance(problem, rr.x)
    row("optimize robust", f"{t_rob:.3f}", "s", f"feasible: {rr.feasible}, {rr.nit} iterations")
    row("  held tolerance", f"{1e3 * hr.held:.3f}", "mm", f"distance {1e3 * rr.distance:.1f} mm")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    repeat = 1 if args.quick else args.repeat
    print(f"{'benchmark':<58} {'value':>12} {'unit':<6} note")
    bench("paper job (jobs/paper-5x6.yaml)", load_job(ROOT / "jobs" / "paper-5x6.yaml"), repeat)
    bench("scale job (benchmarks/suite.py)", scale_job(300 if args.quick else 3000), repeat)


if __name__ == "__main__":
    main()
