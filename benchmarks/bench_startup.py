"""Start-up of the command line as a CI step: whole processes, median of N (issue 12, item 6).

    python benchmarks/bench_startup.py [--repeat 15] [--no-bytecode]

Times ``cellplace check jobs/paper-5x6.yaml`` (and ``--help``, ``robots``, ``fk``,
``optimize --no-plots``) as whole processes beside ``python -c pass``, ``python -c
"import numpy"`` and ``python -c "import numpy, click, yaml"`` (the three packages
``check`` cannot do without: the floor of any cellplace command that reads a job),
median and best of ``--repeat`` runs each, the runs of all commands interleaved (so a
change of the machine's load hits them alike), and lists the heavy packages each command
imports (scipy, matplotlib, rich). The target: ``check`` <= 80 ms. Prints figures and
the ratios to ``python -c pass`` and to ``import numpy``; asserts nothing (the machine
may be shared: the load average is printed before and after).

By default with .pyc files (as after ``pip install``), in a temporary cache
(PYTHONPYCACHEPREFIX), whatever PYTHONDONTWRITEBYTECODE says in the calling shell;
``--no-bytecode`` times the other case, every module compiled on every run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    import resource
except ImportError:  # not on Windows: wall times only
    resource = None

ROOT = Path(__file__).resolve().parent.parent
JOB = str(ROOT / "jobs" / "paper-5x6.yaml")
TARGET_MS = 80.0
HEAVY = ("scipy", "matplotlib", "rich")

PROBE = """
import sys
from cellplace.cli import main
try:
    main(sys.argv[2:])
except SystemExit:
    pass
heavy = sorted({m.split('.')[0] for m in sys.modules} & set(sys.argv[1].split(',')))
print('IMPORTED', ' '.join(heavy) or '-', file=sys.stderr)
"""


def run_ms(argv, env):
    """``(wall ms, CPU ms)`` of one whole process (CPU: user + system of the child, from getrusage;
    steadier than the wall time on a shared machine, where the wall time waits for a core)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN) if resource else None
    t0 = time.perf_counter()
    subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    wall = 1000.0 * (time.perf_counter() - t0)
    if resource is None:
        return wall, float("nan")
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, 1000.0 * (r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)


def time_cases(cases, repeat, env):
    """``{label: [(wall ms, CPU ms), ...]}``: ``repeat`` rounds, each running every case once (interleaved)."""
    for _label, cmd, _probe in cases:
        run_ms(cmd, env)  # warm-up: writes the .pyc files, fills the page cache
    times = {label: [] for label, _cmd, _probe in cases}
    for n in range(repeat):
        for label, cmd, _probe in cases:
            if "optimize" in label and n >= max(3, repeat // 3):
                continue  # the slow ones fewer times
            times[label].append(run_ms(cmd, env))
    return times


def heavy_imports(args, env):
    r = subprocess.run(
        [sys.executable, "-c", PROBE, ",".join(HEAVY), *args], env=env, capture_output=True, text=True, cwd=ROOT
    )
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("IMPORTED")]
    return line[-1].split(" ", 1)[1] if line else "?"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--no-bytecode", action="store_true", help="time without .pyc files (compile every run)")
    args = ap.parse_args(argv)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    out = tempfile.mkdtemp(prefix="cellplace-startup-")
    if args.no_bytecode:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        mode = "without .pyc files (PYTHONDONTWRITEBYTECODE: every module compiled on every run)"
    else:
        # as after 'pip install .' (which compiles the .pyc files): a cache outside the checkout
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = os.path.join(out, "pycache")
        mode = "with .pyc files (as installed by pip), cache in a temporary folder"
    py = sys.executable
    cases = [
        ("python -c pass", [py, "-c", "pass"], None),
        ("python -c 'import numpy'", [py, "-c", "import numpy"], None),
        ("python -c 'import numpy, click, yaml'", [py, "-c", "import numpy, click, yaml"], None),
        ("cellplace --help", [py, "-m", "cellplace", "--help"], ["--help"]),
        ("cellplace robots", [py, "-m", "cellplace", "robots"], ["robots"]),
        (
            "cellplace fk weiss-6r 0 0 0 0 0 0",
            [py, "-m", "cellplace", "fk", "weiss-6r", *"000000"],
            ["fk", "weiss-6r", *"000000"],
        ),
        ("cellplace check jobs/paper-5x6.yaml", [py, "-m", "cellplace", "check", JOB], ["check", JOB]),
        *(
            [("  the same by the console script 'cellplace'", [script, "check", JOB], None)]
            if os.path.isfile(script := os.path.join(os.path.dirname(py), "cellplace"))
            else []
        ),
        (
            "cellplace optimize jobs/paper-5x6.yaml --out DIR --no-plots",
            [py, "-m", "cellplace", "optimize", JOB, "--out", out, "--no-plots"],
            ["optimize", JOB, "--out", out, "--no-plots"],
        ),
        (
            "cellplace optimize jobs/paper-5x6.yaml --out DIR (plots)",
            [py, "-m", "cellplace", "optimize", JOB, "--out", out],
            ["optimize", JOB, "--out", out],
        ),
    ]
    load0 = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    times = time_cases(cases, args.repeat, env)
    load1 = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(
        f"python {sys.version.split()[0]}, {os.cpu_count()} cores, load average {load0[0]:.1f} before, "
        f"{load1[0]:.1f} after; median and best of {args.repeat} interleaved runs (optimize: fewer)"
    )
    print(mode)
    med = {label: statistics.median(w for w, _c in t) for label, t in times.items()}
    cpu = {label: statistics.median(c for _w, c in t) for label, t in times.items()}
    base, numpy_ms = med["python -c pass"], med["python -c 'import numpy'"]
    cpu_numpy, cpu_floor = cpu["python -c 'import numpy'"], cpu["python -c 'import numpy, click, yaml'"]
    print(
        f"{'command':58s} {'median':>7s} {'best':>7s} {'/pass':>6s} {'/numpy':>7s} {'CPU ms':>7s} {'/pass':>6s}"
        f" {'/numpy':>7s}  heavy imports"
    )
    for label, _cmd, probe in cases:
        t = times[label]
        c = cpu[label]
        print(
            f"{label:58s} {med[label]:7.1f} {min(w for w, _c in t):7.1f} {med[label] / base:6.2f}"
            f" {med[label] / numpy_ms:7.2f} {c:7.1f} {c / cpu['python -c pass']:6.2f}"
            f" {c / cpu_numpy:7.2f}  {heavy_imports(probe, env) if probe else ''}"
        )
    print("(median and best: wall ms; CPU ms: the median user + system time of the process)")
    chk = med["cellplace check jobs/paper-5x6.yaml"]
    chk_cpu = cpu["cellplace check jobs/paper-5x6.yaml"]
    floor = med["python -c 'import numpy, click, yaml'"]
    verdict = "PASS" if chk <= TARGET_MS else "MISS"
    print(
        f"check: {chk:.1f} ms median, {chk - base:.1f} ms above python -c pass, {chk - numpy_ms:.1f} ms above "
        f"import numpy, {chk - floor:.1f} ms above import numpy, click, yaml; target <= {TARGET_MS:.0f} ms: {verdict}"
    )
    print(
        f"check CPU: {chk_cpu:.1f} ms, {chk_cpu - cpu['python -c pass']:.1f} above python -c pass, "
        f"{chk_cpu - cpu_numpy:.1f} above import numpy, "
        f"{chk_cpu - cpu_floor:.1f} above import numpy, click, yaml"
    )
    if numpy_ms > TARGET_MS:
        print(f"(the target is below 'python -c import numpy' itself here: {numpy_ms:.1f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
