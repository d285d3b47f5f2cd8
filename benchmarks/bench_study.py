"""Study throughput: variants per second on one core, on all cores and on a local Dask cluster.

The study: the 96-well plate (jobs/plate-96-kr6.yaml, 192 poses, objective margin) over 8
robots x 5 base heights x 5 grasp angles (a of tcp2slot) x 5 tool tilts (c of tcp2slot) =
1,000 variants; ``--variants N`` runs a seeded sample of N of them (default 50, a few
minutes of CPU on a shared machine), ``--variants 1000`` all of them, ``--quick`` 12.
Each mode runs the same variants into its own fresh folder:

* one core: ``run_study(jobs=1)``, in this process (the modules preloaded first, as the
  pool workers preload them, so that no mode's first variant pays the imports);
* all cores: the local process pool, ``jobs=<cores>`` (spawned workers, one BLAS thread);
* Dask: a ``distributed.LocalCluster`` of 2 worker processes, 1 thread each.

Printed per mode: seconds, variants per second, the speed-up over one core, the CPU seconds
of the variants and CPU/wall; the split of the speed-up: *busy* (the sum of the variants'
wall seconds / (workers x wall): below 1 = workers idle: start-up, the dispatch, the wait
for the last long variant) and *core share* (CPU seconds / wall seconds inside the
variants: below 1 = the machine's other processes took the core); the peak RSS of the
processes that ran variants (ru_maxrss, recorded per variant by the worker), whether the
three tables are the same bytes, and the time 1,000 variants would take on an idle machine
from the CPU seconds per variant. On a shared machine the wall figures move with the load
(the load average is printed before and after each mode).

    python benchmarks/bench_study.py --quick
    python benchmarks/bench_study.py --variants 200
    python benchmarks/bench_study.py --variants 1000      # the whole study (~3-4 CPU minutes per mode)
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cellplace import study as st  # noqa: E402

ROBOTS = [
    "kuka-kr6-r700-sixx",
    "kuka-kr6-r900-sixx",
    "kuka-kr10-r1100-sixx",
    "abb-irb120-3-0.58",
    "abb-irb1200-5-0.9",
    "fanuc-lrmate200id",
    "yaskawa-gp8",
    "staubli-tx2-140",
]


def study_text(n):
    sample = "" if n >= 1000 else f"sample: {n}\nseed: 1\n"
    return (
        "name: bench-plate-robots\n"
        f"base: {(ROOT / 'jobs' / 'plate-96-kr6.yaml').as_posix()}\n"
        "axes:\n"
        f"  robot: [{', '.join(ROBOTS)}]\n"
        "  base2world.xyz.2: [0, 100, 200, 300, 400]\n"
        "  tcp2slot.abc.0: [0, 45, 90, 135, 180]\n"
        "  tcp2slot.abc.2: [-10, -5, 0, 5, 10]\n" + sample
    )


def autogroup():
    """Whether Linux shares the CPU per session first (sched_autogroup): then a process pool started from
    one terminal gets no more CPU on a busy machine than one process does."""
    try:
        return Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1"
    except OSError:
        return False


def run(study, out, **kwargs):
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    t0 = time.perf_counter()
    records, n_run = st.run_study(study, out, **kwargs)
    seconds = time.perf_counter() - t0
    st.write_tables(out, study, records)
    rss = max((r["timing"]["peak_rss_mb"] or 0) for r in records)
    cpu = sum(r["timing"]["cpu_seconds"] for r in records)
    inside = sum(r["timing"]["seconds"] for r in records)
    tables = (out / "study.csv").read_bytes() + (out / "study.jsonl").read_bytes()
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return {
        "seconds": seconds,
        "n": n_run,
        "rss": rss,
        "tables": tables,
        "records": records,
        "cpu": cpu,
        "inside": inside,
        "load": (load0, load1),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="12 variants (a smoke run)")
    ap.add_argument("--variants", type=int, default=50, help="how many of the 1,000 variants (seeded sample)")
    ap.add_argument("--jobs", type=int, default=st.default_jobs(), help="processes for 'all cores'")
    ap.add_argument("--no-pool", action="store_true")
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args(argv)
    n = 12 if args.quick else args.variants
    tmp = Path(tempfile.mkdtemp(prefix="bench-study-"))
    try:
        path = tmp / "study.yaml"
        path.write_text(study_text(n), encoding="utf-8")
        t0 = time.perf_counter()
        study = st.load_study(path)
        load_s = time.perf_counter() - t0
        print(f"study: {len(study.variants)} variants of {study.n_product}; loading and validating: {load_s:.2f} s")
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"machine: {os.cpu_count()} cores, load average {load:.1f} at the start, Python {sys.version.split()[0]}")
        if autogroup():
            print(
                "kernel autogroup scheduling is on: the CPU is shared out per session first, so on a loaded machine "
                "the pool's workers share the one session's slice (compare CPU/wall between the modes)"
            )
        t0 = time.perf_counter()
        st.worker_init()  # what each pool worker does before its first variant
        print(f"worker start-up (the imports of worker_init, in this process): {time.perf_counter() - t0:.2f} s")
        rows = []
        one = run(study, tmp / "one", jobs=1)
        rows.append(("one core (in-process)", 1, one))
        if not args.no_pool:
            pool = run(study, tmp / "pool", jobs=args.jobs)
            rows.append((f"local pool, {args.jobs} processes", args.jobs, pool))
        if not args.no_dask:
            import distributed

            with (
                distributed.LocalCluster(
                    n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
                ) as cluster,
                distributed.Client(cluster) as client,
            ):
                dask = run(study, tmp / "dask", scheduler=client)
            rows.append(("Dask LocalCluster, 2 workers", 2, dask))
        base = one["seconds"]
        print(
            f"{'mode':30} {'seconds':>8} {'var/s':>6} {'speed-up':>8} {'CPU s':>7} {'CPU/wall':>8} {'busy':>5}"
            f" {'core share':>10} {'RSS MB':>7} {'load':>9}  same table"
        )
        for name, workers, r in rows:
            sec = r["seconds"]
            print(
                f"{name:30} {sec:8.2f} {r['n'] / sec:6.2f} {base / sec:8.2f} {r['cpu']:7.1f} {r['cpu'] / sec:8.2f}"
                f" {r['inside'] / (workers * sec):5.2f} {r['cpu'] / r['inside']:10.2f} {r['rss']:7.0f}"
                f" {r['load'][0]:4.1f}>{r['load'][1]:<4.1f}  {r['tables'] == one['tables']}"
            )
        recs = one["records"]
        feas = sum(bool(r["feasible"]) for r in recs)
        print(
            f"feasible: {feas}/{len(recs)}; verdicts: "
            + ", ".join(
                f"{v} {sum(r['verdict'] == v for r in recs)}" for v in ("feasible", "proved_infeasible", "not_found")
            )
        )
        secs = sorted(r["timing"]["seconds"] for r in recs)
        cpus = sorted(r["timing"]["cpu_seconds"] for r in recs)
        per = one["cpu"] / len(recs)
        print(
            f"per variant (one core): wall median {secs[len(secs) // 2]:.3f} s, max {secs[-1]:.3f} s; "
            f"CPU mean {per:.3f} s, median {cpus[len(cpus) // 2]:.3f} s, max {cpus[-1]:.3f} s"
        )
        print(
            f"projected, 1,000 variants on an idle machine (CPU s per variant of this sample x 1,000): "
            f"{1000 * per:.0f} s on one core, {1000 * per / max(1, args.jobs):.0f} s on {args.jobs} "
            "(a sample's mean; the long variants make it move with the sample)"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
