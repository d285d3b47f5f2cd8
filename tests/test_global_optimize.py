"""The global stage wired into optimize (issue 9): starts, verdicts, nearest from any C0,
thread and worker independence, the screened segment search."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cellplace import kinematics as kin
from cellplace import search as gs
from cellplace import transforms as tf
from cellplace.errors import InputError
from cellplace.job import DEFAULT_CANDIDATES, DEFAULT_STARTS, SearchSpec, load_job, parse_job
from cellplace.optimize import feasible_many, optimize, optimize_job, problem_from_job
from cellplace.optimize import result as rs
from cellplace.optimize.multistart import optimize_global, search_starts
from cellplace.optimize.segment import nearest_on_segment, salvage

ROOT = Path(__file__).resolve().parent.parent
JOBS = ROOT / "jobs"

#: distance (mm) of a feasible frame found independently of the optimiser for each job
#: (benchmarks/nearest_reference.py: ray_reference, 50,000 uniform samples each walked back
#: towards C0 by bisection, every end point checked exactly); optimize must be within 1 %
REFERENCE_MM = {
    "pallet-8x10-m20ia-behind": 486.1,
    "plate-96-kr6-behind": 338.0,
    "staircase-puma560": 1324.0,
}
#: jobs whose local run from C0 already ends within 1 % of the reference (it ended at 1131 mm
#: on plate-96-kr6-behind before the nearest phase went on from its salvaged frames)
LOCAL_SUFFICES = {"plate-96-kr6-behind"}


def per_pose(job):
    """The job with ``optimize: continuity: false`` (the references above are per pose: with one
    motion the M-20iA pallet behind is 515.2 mm against the one-motion reference's 519.5 mm)."""
    return dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=False))


def verified(job, result):
    """The eight-branch exact check of the result's frame (independent of the optimiser's branch solver)."""
    F = tf.invert(job.base2world) @ result.frame @ job.slot2box @ tf.invert(job.tool)
    res = kin.solve(job.robot, F)
    s = result.configuration
    ok = res.status[:, s] != kin.OUT_OF_REACH
    return bool(ok.all() and job.robot.within_limits(res.q[:, s]).all())


def test_defaults_match_the_search_module():
    assert (DEFAULT_STARTS, DEFAULT_CANDIDATES) == (gs.DEFAULT_STARTS, gs.DEFAULT_CANDIDATES)
    assert SearchSpec() == load_job(JOBS / "paper-5x6.yaml").optimize.search


@pytest.mark.parametrize("name", sorted(REFERENCE_MM))
def test_nearest_from_any_c0(name):
    job = per_pose(load_job(JOBS / f"{name}.yaml"))
    local = optimize_job(job, search=SearchSpec(starts=0))
    result = optimize_job(job)
    ref = REFERENCE_MM[name] / 1000
    assert result.verdict == "feasible" and result.feasible and verified(job, result)
    assert result.distance <= 1.01 * ref
    if name in LOCAL_SUFFICES:
        # the nearest phase's further rounds (core.NEAREST_ROUNDS) reach it from C0 alone
        assert local.feasible and local.distance <= 1.01 * ref
    else:
        # the job is a real test: the local method from C0 alone ends far from it (or without a frame)
        assert not local.feasible or local.distance > 1.5 * ref
    assert result.starts == len(result.search["runs"]) > 1
    assert result.search["runs"][result.search["chosen"]]["distance"] == pytest.approx(result.distance)


def test_hard_grid_job_ends_feasible():
    job = load_job(JOBS / "grid-20x20-kr6-front.yaml")
    result = optimize_job(job)
    assert result.verdict == "feasible" and verified(job, result)
    assert result.search["runs"][0]["feasible"] is False  # C0's run alone finds none


def test_not_found_is_not_called_infeasible():
    # the grid job from C0 alone: no feasible frame, and the certificates cannot prove there is none
    job = load_job(JOBS / "grid-20x20-kr6-front.yaml")
    result = optimize_job(job, search=SearchSpec(starts=0))
    assert result.verdict == "not_found" and result.proof is None and not result.feasible
    assert result.starts == len(result.search["runs"]) == 1 and result.failing > 0
    assert result.search.get("certificate") is None and result.search["proof_seconds"] >= 0
    assert "infeasible" not in result.message


def test_proved_infeasible_carries_the_certificate():
    job = load_job(JOBS / "impossible.yaml")
    result = optimize_job(job, search=SearchSpec(starts=2, candidates=256))
    assert result.verdict == "proved_infeasible" and not result.feasible
    assert result.starts == len(result.search["runs"]) == 3
    assert result.failing == min(r["failing"] for r in result.search["runs"]) > 0
    cert = result.search["certificate"]
    assert result.proof == cert["text"] and "(0,0)" in result.proof  # poses named by their grid index
    # what the certificate rests on holds at the result: the poses it names are not all feasible
    from cellplace.certificates import prove_job

    assert prove_job(job).text == result.proof


def test_starts_zero_is_the_local_method_and_skips_the_stage():
    job = load_job(JOBS / "tray-7x9-kr6-edge.yaml")
    problem = problem_from_job(job)
    plain = optimize(problem, solver=job.optimize.solver, maxiter=job.optimize.max_iterations)
    r0 = optimize_job(job, search=SearchSpec(starts=0))
    assert r0.starts == 1 and r0.search["skipped"].startswith("starts: 0")
    assert np.array_equal(r0.x, plain.x)


def test_feasible_c0_skips_the_stage_for_nearest():
    # C0 at (350, -125, 0) mm is feasible per pose, but joint 6 wraps: one motion it is not
    job = load_job(JOBS / "paper-5x6.yaml")
    c0 = np.array([0.35, -0.125, 0.0, 0.0, 0.0, 0.0])
    problem = dataclasses.replace(problem_from_job(per_pose(job)), p0=c0, layout=None)
    r = optimize_global(problem)
    assert r.status == rs.START_FEASIBLE and r.starts == 1 and r.search["skipped"]
    motion = dataclasses.replace(problem_from_job(job), p0=c0, layout=None)  # continuity on (the default)
    assert motion.motion is not None and optimize_global(motion).status != rs.START_FEASIBLE


def test_x0_starts_phase_one_and_phase_two_measures_from_c0():
    job = load_job(JOBS / "grid-20x20-kr6-front.yaml")
    problem = problem_from_job(job)
    starts, scores = search_starts(problem, SearchSpec())
    assert len(starts) >= 1 and np.all(np.diff(scores) >= 0)
    r = optimize(problem, x0=starts[0])
    assert r.feasible
    assert r.distance == pytest.approx(problem.distance(r.x))
    assert r.distance < problem.distance(starts[0])  # pulled towards C0, not towards the start


def test_deterministic_in_process():
    job = load_job(JOBS / "pallet-8x10-m20ia-behind.yaml")
    a, b = optimize_job(job), optimize_job(job)
    assert a.x.tobytes() == b.x.tobytes() and a.search["chosen"] == b.search["chosen"]


def test_workers_give_the_same_result():
    # the grid job's runs differed in their last bits in spawned workers until the Problem's
    # arrays were made contiguous (numpy's inner loops depend on memory layout)
    job = load_job(JOBS / "grid-20x20-kr6-front.yaml")
    one = optimize_job(job, search=SearchSpec(workers=1))
    two = optimize_job(job, search=SearchSpec(workers=2))
    assert one.x.tobytes() == two.x.tobytes()
    assert [r["x"] for r in one.search["runs"]] == [r["x"] for r in two.search["runs"]]
    assert [r["distance"] for r in one.search["runs"]] == [r["distance"] for r in two.search["runs"]]


def _run_with_threads(threads, code):
    env = dict(os.environ)
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[k] = str(threads)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, cwd=ROOT)
    return out.stdout


def test_same_bytes_with_one_and_two_blas_threads():
    # the grid job's local run from C0 changed with the thread count before issue 9 (1,181 mm
    # with one thread, 1,006 mm with two); the KR 6 tray's and an IRB 2400 tray's frames in
    # their last bits; the IRB 2400 tray and the pallet with the whole global stage
    code = textwrap.dedent(
        """
        import json
        from cellplace.job import load_job, SearchSpec
        from cellplace.optimize import optimize_job
        out = {}
        from cellplace.job import parse_job
        text = open("jobs/tray-7x9-kr6-edge.yaml").read().replace("kuka-kr6-r700-sixx", "abb-irb2400-10")
        jobs = {
            "grid-20x20-kr6-front": (load_job("jobs/grid-20x20-kr6-front.yaml"), SearchSpec(starts=0)),
            "tray-7x9-kr6-edge": (load_job("jobs/tray-7x9-kr6-edge.yaml"), SearchSpec(starts=0)),
            "tray-7x9-irb2400": (parse_job(text, job_dir="jobs"), SearchSpec()),
            "pallet-8x10-m20ia-behind": (load_job("jobs/pallet-8x10-m20ia-behind.yaml"), SearchSpec()),
        }
        for name, (job, budget) in jobs.items():
            r = optimize_job(job, search=budget)
            out[name] = [r.x.tobytes().hex(), r.frame.tobytes().hex(), r.nit]
        print(json.dumps(out))
        """
    )
    one = json.loads(_run_with_threads(1, code))
    two = json.loads(_run_with_threads(2, code))
    assert one == two


def test_search_keys_are_validated():
    import yaml

    base = yaml.safe_load((JOBS / "paper-5x6.yaml").read_text(encoding="utf-8"))

    def job_with(search):
        data = dict(base, optimize=dict(base["optimize"], search=yaml.safe_load(search)))
        return parse_job(yaml.safe_dump(data), job_dir=JOBS)

    spec = job_with("{starts: 0, candidates: 64, seed: 3, workers: 2}").optimize.search
    assert spec == SearchSpec(starts=0, candidates=64, seed=3, workers=2)
    for bad, words in [
        ("{starts: -1}", "search.starts: expected a whole number >= 0"),
        ("{workers: 0}", "search.workers: expected a whole number >= 1"),
        ("{candidates: 0}", "search.candidates: expected a whole number >= 1"),
        ("{candidates: 2.5}", "search.candidates: expected a whole number"),
        ("{start: 3}", "search.start: unknown key"),
        ("[4]", "search: expected"),
    ]:
        with pytest.raises(InputError) as err:
            job_with(bad)
        assert words in str(err.value)


def test_nearest_on_segment_equals_checking_every_sample():
    rng = np.random.default_rng(7)
    for name in ("tray-7x9-kr6-edge", "grid-20x20-kr6-front"):
        problem = problem_from_job(load_job(JOBS / f"{name}.yaml"))
        for _ in range(6):
            a = problem.start() + rng.normal(0, 0.3, problem.n_vars)
            b = problem.start() + rng.normal(0, 0.3, problem.n_vars)
            x, found = nearest_on_segment(problem, a, b, samples=17)
            t = np.linspace(0, 1, 17)
            X = a + t[:, None] * (b - a)
            ok = feasible_many(problem, X)
            assert found == bool(ok.any())
            if found:
                assert np.array_equal(x, X[np.flatnonzero(ok)[-1]])  # the feasible sample nearest b


def test_salvage_never_moves_away_and_stays_feasible():
    job = load_job(JOBS / "staircase-puma560.yaml")
    problem = problem_from_job(job)
    starts, _ = search_starts(problem, SearchSpec())
    for x in starts:
        if not feasible_many(problem, x[None])[0]:
            continue
        y = salvage(problem, x)
        assert problem.distance(y) <= problem.distance(x)
        assert feasible_many(problem, y[None])[0]


def test_cli_verdict_and_options(tmp_path):
    from click.testing import CliRunner

    from cellplace.cli import cli as main

    runner = CliRunner()
    grid = str(JOBS / "grid-20x20-kr6-front.yaml")
    res = runner.invoke(main, ["optimize", grid, "--starts", "0", "--json"])
    assert res.exit_code == 1, res.output
    doc = json.loads(res.output)
    assert doc["verdict"] == "not_found" and doc["starts"] == 1 and doc["proof"] is None
    assert doc["summary"].startswith("no feasible frame found from 1 run (C0); best frame xyz (")
    assert doc["summary"].endswith(f"with {doc['n_poses'] - doc['n_feasible']} poses failing")
    assert doc["search"]["skipped"].startswith("starts: 0") and len(doc["search"]["runs"]) == 1
    res = runner.invoke(main, ["optimize", str(JOBS / "impossible.yaml"), "--starts", "1", "--candidates", "64"])
    assert res.exit_code == 1
    assert "verdict: no feasible frame exists: the wrist centres of" in res.output
    res = runner.invoke(main, ["optimize", str(JOBS / "impossible.yaml"), "--starts", "1", "--json"])
    doc = json.loads(res.output)
    assert doc["verdict"] == "proved_infeasible" and doc["starts"] == 2 and doc["proof"]
    assert doc["search"]["certificate"]["kind"] == "enclosing-ball"
    res = runner.invoke(main, ["optimize", str(JOBS / "paper-5x6.yaml"), "--workers", "0"])
    assert res.exit_code == 2
