"""Peak memory per pose of ``cellplace optimize --json`` and ``cellplace check --json``
(docs/reliability.md, "The pose limit"; ``cellplace.plausible.BYTES_PER_POSE_OPTIMIZE``).

The KR 6 R700's 300 x 400 mm box of ``benchmarks/suite.py``'s scale rows (``suite.scale_data``) at
two sizes, with the defaults (one motion, the default search) and ``max_iterations: 3`` (the memory
is that of the largest arrays, not of the iteration count); each command in its own process, its
peak RSS (``ru_maxrss`` of the waited child, measured by a fresh wrapper process so that sizes do
not mix). The figure per pose is the growth between the two sizes, ``(peak_2 - peak_1) / (N_2 -
N_1)``: the interpreter's and the imports' fixed part cancels. Prints the figures and the message's
constant against them. Memory does not depend on the machine's load (time does: not measured here).

    python benchmarks/bench_memory.py            # optimize 5,000 / 15,000 poses, check 10,000 / 30,000
    python benchmarks/bench_memory.py --quick    # optimize 1,000 / 3,000 poses only
    python benchmarks/bench_memory.py --optimize-only
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import yaml  # noqa: E402
from suite import SCALE_GRIDS, scale_data  # noqa: E402

from cellplace import plausible  # noqa: E402

#: N -> (nx, ny) of the sizes measured (the scale rows' box, other grids)
GRIDS = {1000: (25, 40), 3000: (50, 60), 5000: (50, 100), 10000: (100, 100), 15000: (100, 150), 30000: (150, 200)}

WRAPPER = (
    "import resource, subprocess, sys; subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, check=False);"
    " print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
)


def job_file(folder, n, max_iterations=3):
    """The scale job at ``n`` poses with the defaults (continuity on) and ``max_iterations``."""
    nx, ny = GRIDS[n]
    SCALE_GRIDS.setdefault(n, (nx, ny))
    data = scale_data(n, continuity=True)
    data["box"]["counts"] = [nx, ny]
    data["box"]["spacing"] = [300 / (nx - 1), 400 / (ny - 1)]
    data["optimize"]["max_iterations"] = max_iterations
    data["robot"] = str(ROOT / "robots" / f"{data['robot']}.yaml")
    path = Path(folder) / f"scale-{n}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def peak_mb(command, path):
    """Peak RSS (MB) of ``python -m cellplace <command> <path> --json`` in its own process."""
    cmd = [sys.executable, "-c", WRAPPER, sys.executable, "-m", "cellplace", command, str(path), "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1]) / 1024  # ru_maxrss: kB on Linux


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="optimize at 1,000 and 3,000 poses only")
    ap.add_argument("--optimize-only", action="store_true", help="optimize at 5,000 and 15,000 poses only")
    args = ap.parse_args(argv)
    runs = [("optimize", (5000, 15000)), ("check", (10000, 30000))]
    if args.quick:
        runs = [("optimize", (1000, 3000))]
    elif args.optimize_only:
        runs = runs[:1]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for command, sizes in runs:
            peaks = [peak_mb(command, job_file(tmp, n)) for n in sizes]
            per_pose = (peaks[1] - peaks[0]) * 2**20 / (sizes[1] - sizes[0])
            out[command] = {"poses": list(sizes), "peak_mb": peaks, "bytes_per_pose": per_pose}
            print(
                f"{command}: peak RSS {peaks[0]:.0f} MB at {sizes[0]:,} poses, {peaks[1]:.0f} MB at {sizes[1]:,}: "
                f"{per_pose / 1000:.2f} kB per pose"
            )
    if "optimize" in out:
        measured = out["optimize"]["bytes_per_pose"]
        const = plausible.BYTES_PER_POSE_OPTIMIZE
        print(
            f"plausible.BYTES_PER_POSE_OPTIMIZE = {const / 1000:g} kB: {const / measured:.2f} x the measured "
            f"{measured / 1000:.2f} kB (the stated factor {plausible.MEMORY_SAFETY:g})"
        )
        ref = plausible.DEFAULT_MAX_POSES
        print(f"at the default limit ({ref:,} poses): about {ref * measured / 1e9:.2f} GB measured growth")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
