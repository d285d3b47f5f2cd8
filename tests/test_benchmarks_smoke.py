"""Smoke run of the benchmark suite (the suite itself is not part of the test suite: it takes
minutes and its figures depend on the machine). Checks only that ``--quick`` runs to the end,
prints the table and the target list, and that the new benchmark jobs load and behave as
their comments say (C0 infeasible, the optimum feasible and about where documented)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cellplace.check import check
from cellplace.job import load_job
from cellplace.optimize import optimize_job

ROOT = Path(__file__).resolve().parent.parent


def test_suite_quick_runs():
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "suite.py"), "--quick"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,  # a hang guard, not a speed test (speed is the suite's to print)
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "benchmark" in text and "value" in text and "unit" in text  # the table header
    assert text.splitlines()[1].split()[:3] == ["benchmark", "value", "unit"]
    for part in ("1. transforms", "2. scale", "3. gradients", "4. the paper's job", "5. sampling"):
        assert part in text
    assert "targets" in text and ("PASS" in text or "MISS" in text)
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize(
    "name, distance_mm",
    # with continuity on (the default) the tray costs its 7 wrist flips: 164.0 mm per pose, 179.6 mm
    # one motion (benchmarks/reference_search.py with continuity: 180.4 mm; docs/search-and-continuity.md)
    [("tray-7x9-kr6-edge.yaml", 179.6), ("pallet-8x10-m20ia-edge.yaml", 145.5)],
)
def test_hard_jobs(name, distance_mm):
    job = load_job(ROOT / "jobs" / name)
    assert not check(job).all_feasible  # C0 near the edge: some poses fail
    r = optimize_job(job)
    assert r.feasible and check(job, r.frame).all_feasible and check(job, r.frame).ok  # ok: one motion too
    assert abs(1e3 * r.distance - distance_mm) < 2.0
