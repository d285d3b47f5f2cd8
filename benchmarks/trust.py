"""Trust benchmark: cellplace's optimiser, an independent reference search and the proofs,
on the seeded family of hard jobs (benchmarks/hard_jobs.py).

Per job: ``optimize_job`` (the job's configuration, solver and objective ``nearest``),
:func:`reference_search.reference_search`, and :func:`cellplace.certificates.prove_job`.
Printed:

* jobs the reference finds feasible that optimize calls infeasible (target 0);
* optimize's distance to C0 against the reference's best, where both are feasible
  (target: never more than 1 % worse), with the worst jobs listed;
* every proved verdict, checked by the reference and by optimize (a feasible frame
  found for a proved job would be a wrong proof: must be 0).

Usage: ``python benchmarks/trust.py [--quick] [--count N] [--only I,J,...] [--jobs N] [--json FILE] [--continuity]``.
``--continuity``: every job with ``optimize: continuity: true``, the reference accepting one
motion only (:func:`reference_search.reference_search` ``continuity=True``); the proofs are
per pose (a frame proved infeasible per pose is infeasible as a motion too).

``--proofs-only`` runs only the proofs, with the optimiser's deterministic budget
(``PROOF_CELLS`` cells, no time limit), and prints per job the verdict, the cells, the
reasons and the seconds; with ``--check-proved`` the reference search then runs on every
proved job (a feasible frame there would be a wrong proof: the exit code is 1).
The figures depend on the seed of the family and the reference's sampling budget,
not on the machine; the seconds do.
"""

from __future__ import annotations

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import _common  # noqa: F401 - one thread per process, checkout on sys.path (first)
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import hard_jobs  # noqa: E402
from reference_search import reference_search  # noqa: E402

from cellplace.certificates import prove_job  # noqa: E402
from cellplace.optimize import optimize_job  # noqa: E402
from cellplace.optimize.multistart import PROOF_CELLS  # noqa: E402

#: optimize may be this much farther from C0 than the reference (relative) ...
TOLERANCE = 0.01
#: ... or this much (m), whichever is larger (a reference at C0 itself has distance 0)
ABS_TOLERANCE = 1e-4


def run_one(i, seed=0, samples=20_000, prove_seconds=5.0, continuity=False):
    """All three on job ``i``: a dict of plain values (picklable, JSON-able)."""
    job = hard_jobs.make_job(i, seed)
    # explicit either way (the default is continuity on): the reference judges the same question
    job = dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=bool(continuity)))
    t0 = time.perf_counter()
    try:
        res = optimize_job(job, objective="nearest")
        opt = {"feasible": bool(res.feasible), "distance": float(res.distance), "x": [float(v) for v in res.x]}
    except Exception as err:  # a crash is a result too
        opt = {"feasible": False, "distance": float("inf"), "x": None, "error": repr(err)}
    opt["seconds"] = time.perf_counter() - t0
    ref = reference_search(job, samples=samples, seed=seed + 1000 * i + 1, continuity=continuity)
    ref = {k: (None if v is None else (v.tolist() if isinstance(v, np.ndarray) else v)) for k, v in ref.items()}
    t0 = time.perf_counter()
    cert = prove_job(job, time_limit=prove_seconds)
    proof = None if cert is None else {"kind": cert.kind, "text": cert.text}
    return {
        "job": i,
        "name": job.name,
        "robot": job.robot.name,
        "poses": job.n_poses,
        "variables": "".join(job.optimize.variables),
        "bounded": bool(job.optimize.bounds),
        "configuration": job.configuration,
        "optimize": opt,
        "reference": ref,
        "proof": proof,
        "proof_seconds": time.perf_counter() - t0,
    }


def run_proof(i, seed=0, check_samples=0):
    """The proof alone on job ``i`` (budget: the optimiser's PROOF_CELLS cells, no time limit):
    a dict of plain values; with ``check_samples`` > 0 the reference search checks a proof."""
    job = hard_jobs.make_job(i, seed)
    t0 = time.perf_counter()
    cert = prove_job(job, max_cells=PROOF_CELLS, time_limit=float("inf"))
    row = {
        "job": i,
        "robot": job.robot.name,
        "poses": job.n_poses,
        "variables": "".join(job.optimize.variables),
        "proof": None if cert is None else {"kind": cert.kind, "text": cert.text, "numbers": cert.numbers},
        "proof_seconds": time.perf_counter() - t0,
    }
    if cert is not None and check_samples > 0:
        ref = reference_search(job, samples=check_samples, seed=seed + 1000 * i + 1)
        row["reference_feasible"] = bool(ref["feasible"])
        row["reference_seconds"] = float(ref["seconds"])
    return row


def summarise_proofs(rows, wall):
    """The report's lines of ``--proofs-only`` and the number of contradicted proofs."""
    proved = [r for r in rows if r["proof"] is not None]
    checked = [r for r in proved if "reference_feasible" in r]
    wrong = [r for r in checked if r["reference_feasible"]]
    reasons = {}
    for r in proved:
        for key, v in r["proof"]["numbers"].items():
            if key not in ("cells", "seconds", "lo", "hi", "workspace_radius") and isinstance(v, int) and v > 0:
                reasons[key] = reasons.get(key, 0) + 1
    secs = np.array([r["proof_seconds"] for r in rows])
    lines = [f"proofs only: {len(rows)} jobs, budget {PROOF_CELLS} cells, no time limit, wall {wall:.0f} s"]
    for r in rows:
        p = r["proof"]
        what = "not proved" if p is None else f"proved ({p['kind']}, {p['numbers'].get('cells', 0)} cells)"
        lines.append(
            f"  job {r['job']:3d}  {r['robot']:20s} {r['poses']:5d} {r['variables']:6s}  {what:40s} {r['proof_seconds']:6.2f} s"
        )
    lines += [
        f"  proved                       {len(proved):4d}",
        f"  jobs using each reason       {dict(sorted(reasons.items()))}",
        f"  proofs checked by reference  {len(checked):4d}",
        f"  proofs contradicted (must 0) {len(wrong):4d}" + ("" if not wrong else "  jobs " + ", ".join(str(r["job"]) for r in wrong)),
        f"  proof seconds: total {secs.sum():.1f}, median {np.median(secs):.2f}, max {secs.max():.2f}",
    ]  # fmt: skip
    return lines, len(wrong)


def summarise(rows, wall):
    """The report's lines (list of str) and its key figures (dict)."""
    n = len(rows)
    of = [r["optimize"]["feasible"] for r in rows]
    rf = [r["reference"]["feasible"] for r in rows]
    missed = [r for r in rows if r["reference"]["feasible"] and not r["optimize"]["feasible"]]
    extra = [r for r in rows if r["optimize"]["feasible"] and not r["reference"]["feasible"]]
    both = [r for r in rows if r["reference"]["feasible"] and r["optimize"]["feasible"]]
    proved = [r for r in rows if r["proof"] is not None]
    wrong = [r for r in proved if r["reference"]["feasible"] or r["optimize"]["feasible"]]
    ratios = []
    for r in both:
        do, dr = r["optimize"]["distance"], r["reference"]["distance"]
        worse = do > dr * (1 + TOLERANCE) + ABS_TOLERANCE
        ratios.append((do / dr if dr > 0 else (1.0 if do <= ABS_TOLERANCE else np.inf), worse, r))
    ratios.sort(key=lambda t: -t[0])
    worse = [t for t in ratios if t[1]]
    t_opt = sum(r["optimize"]["seconds"] for r in rows)
    t_ref = sum(r["reference"]["seconds"] for r in rows)
    t_proof = sum(r["proof_seconds"] for r in rows)
    kinds = {}
    for r in proved:
        kinds[r["proof"]["kind"]] = kinds.get(r["proof"]["kind"], 0) + 1
    lines = [
        f"trust benchmark: {n} jobs (benchmarks/hard_jobs.py), wall {wall:.0f} s",
        f"  optimize feasible            {sum(of):4d}",
        f"  reference feasible           {sum(rf):4d}",
        f"  both feasible                {len(both):4d}",
        f"  reference only (target 0)    {len(missed):4d}" + ("" if not missed else "  jobs " + ", ".join(str(r["job"]) for r in missed)),
        f"  optimize only                {len(extra):4d}",
        f"  proved infeasible            {len(proved):4d}  {kinds}",
        f"  proofs contradicted (must 0) {len(wrong):4d}" + ("" if not wrong else "  jobs " + ", ".join(str(r["job"]) for r in wrong)),
        f"  neither feasible nor proved  {sum(1 for r in rows if not r['reference']['feasible'] and not r['optimize']['feasible'] and r['proof'] is None):4d}",
        f"  optimize > 1 % farther than the reference (target 0): {len(worse)} of {len(both)}",
    ]  # fmt: skip
    if ratios:
        finite = [t[0] for t in ratios if np.isfinite(t[0])]
        lines.append(f"  distance ratio optimize / reference: worst {ratios[0][0]:.4f}, median {np.median(finite):.4f}")
        lines.append("  worst jobs (ratio, optimize mm, reference mm, robot, poses, variables, bounded):")
        for ratio, _, r in ratios[:8]:
            lines.append(
                f"    job {r['job']:3d}  {ratio:8.4f}  {r['optimize']['distance'] * 1e3:9.1f}  "
                f"{r['reference']['distance'] * 1e3:9.1f}  {r['robot']:20s} {r['poses']:5d}  {r['variables']:6s} {r['bounded']}"
            )
    if missed:
        lines.append("  reference-only jobs (reference mm, robot, poses, variables, bounded):")
        for r in missed[:12]:
            lines.append(
                f"    job {r['job']:3d}  {r['reference']['distance'] * 1e3:9.1f}  {r['robot']:20s} {r['poses']:5d}  "
                f"{r['variables']:6s} {r['bounded']}"
            )
    lines.append(f"  seconds: optimize {t_opt:.1f}, reference {t_ref:.1f}, proofs {t_proof:.1f} (summed over jobs)")
    figures = {
        "jobs": n,
        "optimize_feasible": int(sum(of)),
        "reference_feasible": int(sum(rf)),
        "reference_only": [r["job"] for r in missed],
        "optimize_only": [r["job"] for r in extra],
        "proved": len(proved),
        "proof_kinds": kinds,
        "proofs_contradicted": [r["job"] for r in wrong],
        "worse_than_1pct": [r["job"] for _, _, r in worse],
        "worst_ratio": float(ratios[0][0]) if ratios else None,
        "seconds_optimize": t_opt,
        "seconds_reference": t_ref,
        "seconds_proofs": t_proof,
        "wall": wall,
    }
    return lines, figures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="the first 20 jobs")
    parser.add_argument("--count", type=int, default=hard_jobs.COUNT, help="jobs (default 200)")
    parser.add_argument("--only", nargs="*", help="these job numbers (e.g. --only 41 162 or --only 41,162)")
    parser.add_argument("--seed", type=int, default=0, help="family seed (default 0)")
    parser.add_argument("--samples", type=int, default=20_000, help="reference samples per job (default 20000)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--prove-seconds", type=float, default=5.0, help="proof budget per job (default 5 s)")
    parser.add_argument("--json", type=Path, help="write every row and the figures here")
    parser.add_argument("--continuity", action="store_true", help="optimize: continuity: true in every job")
    parser.add_argument("--proofs-only", action="store_true", help="only the proofs (PROOF_CELLS cells, no time limit)")
    parser.add_argument("--check-proved", action="store_true", help="with --proofs-only: the reference on proved jobs")
    args = parser.parse_args(argv)
    try:
        only = [int(v) for part in (args.only or []) for v in part.split(",") if v.strip()]
    except ValueError:
        parser.error(f"--only: expected job numbers (e.g. 41,162), got {' '.join(args.only)}")
    ids = only if only else list(range(20 if args.quick else args.count))
    t0 = time.perf_counter()
    if args.proofs_only:
        check = args.samples if args.check_proved else 0
        rows = [run_proof(i, args.seed, check) for i in ids]
        lines, wrong = summarise_proofs(rows, time.perf_counter() - t0)
        print("\n".join(lines))
        if args.json:
            args.json.write_text(json.dumps({"rows": rows}, indent=1, default=float), encoding="utf-8")
        return 1 if wrong else 0
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            n = len(ids)
            rows = list(
                pool.map(
                    run_one, ids, [args.seed] * n, [args.samples] * n, [args.prove_seconds] * n, [args.continuity] * n
                )
            )
    else:
        rows = [run_one(i, args.seed, args.samples, args.prove_seconds, args.continuity) for i in ids]
    lines, figures = summarise(rows, time.perf_counter() - t0)
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps({"figures": figures, "rows": rows}, indent=1, default=float), encoding="utf-8")
    return 1 if figures["proofs_contradicted"] else 0


if __name__ == "__main__":
    sys.exit(main())
