"""Off-axis tool_axis (one angle per pose, an L-shaped gripper) with and without one motion
(issue 11): a 30-pose (5 x 6, 50 mm) and a 300-pose (15 x 20, 15 mm) box on the paper's
robot with joint 6 limited to +-20 deg, C0 out of reach (x = 1000 mm), every pose free.

    python benchmarks/bench_toolaxis.py              # both boxes, best of 2
    python benchmarks/bench_toolaxis.py --quick      # 30 poses only, one run

One thread. Prints per box and setting: the optimize time (nearest, SLSQP, the job's search
budget), its verdict and distance, the check time at the result and the time of the reported
angles alone (best_angles: per pose; with the motion rule where the per-pose ones break it),
and the ratios on/off. Asserts nothing.
"""

import _common  # noqa: F401, I001  (first: one thread, before numpy)

import argparse  # noqa: E402
import re  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from cellplace.check import check, verify  # noqa: E402
from cellplace.job import load_job  # noqa: E402
from cellplace.optimize import optimize_job  # noqa: E402
from cellplace.optimize.toolaxis import Motion, ToolAxis  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

JOB = """\
robot: tight.yaml
box: {{layout: grid, counts: [{k}, {m}], spacing: [{s}, {s}]}}
tcp2slot: {{xyz: [0, 0, 0], abc: [0, 180, 0]}}
operations:
  - {{name: grasp, tool_axis: free}}
tool: {{xyz: [0, 120, 100], abc: [0, 0, 0]}}
frame: {{xyz: [1000, -125, 0], abc: [70, 0, 0]}}
optimize:
  continuity: {continuity}
  variables: [x, y, z]
  bounds: {{x: [200, 1300], y: [-400, 400], z: [-100, 100]}}
"""


def tight_robot():
    text = (ROOT / "robots" / "weiss-6r.yaml").read_text(encoding="utf-8")
    text = re.sub(r"^name: .*$", "name: weiss-tight", text, count=1, flags=re.M)
    text = re.sub(r"^  min: .*$", "  min: [-180, -180, -180, -180, -180, -20]", text, count=1, flags=re.M)
    return re.sub(r"^  max: .*$", "  max: [180, 180, 180, 180, 180, 20]", text, count=1, flags=re.M)


def timed(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    repeat = 1 if args.quick else args.repeat
    boxes = [(5, 6, 50)] if args.quick else [(5, 6, 50), (15, 20, 15)]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "tight.yaml").write_text(tight_robot(), encoding="utf-8")
        print(
            f"{'poses':>5} {'continuity':>10} {'optimize s':>10} {'verdict':>9} {'distance mm':>11} "
            f"{'check s':>8} {'angles s':>8}  one motion"
        )
        for k, m, s in boxes:
            times = {}
            for on in (False, True):
                path = d / f"job-{k}x{m}-{on}.yaml"
                path.write_text(JOB.format(k=k, m=m, s=s, continuity="true" if on else "false"), encoding="utf-8")
                job = load_job(path)
                t_opt, r = timed(lambda job=job: optimize_job(job, report_tolerance=False), repeat)
                t_chk, res = timed(lambda job=job, r=r: check(job, r.frame), repeat)
                spec = ToolAxis.for_job(job)
                motion = Motion(job.index, job.operation) if on else None
                targets = res.tcp2base
                t_ang, _ = timed(
                    lambda spec=spec, job=job, targets=targets, motion=motion: spec.best_angles(
                        job.robot, job.configuration, targets, job.tool, 0.0, motion
                    ),
                    repeat,
                )
                times[on] = (t_opt, t_chk)
                ok = verify(job, res)
                print(
                    f"{job.n_poses:>5} {str(on):>10} {t_opt:>10.2f} {r.verdict:>9} {1e3 * r.distance:>11.1f} "
                    f"{t_chk:>8.3f} {t_ang:>8.3f}  {res.motion.continuous} (verify {ok})"
                )
            (o0, c0), (o1, c1) = times[False], times[True]
            print(f"{'':>5} ratio on/off: optimize x {o1 / o0:.1f}, check x {c1 / c0:.1f}")


if __name__ == "__main__":
    main()
