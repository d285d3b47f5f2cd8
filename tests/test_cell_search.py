"""A cell is searched the same way as a job (cellplace.optimize.cellsearch, issue 11): the
candidate design over the stacked variables, the exact score against the single-station
scorer, the global stage solving a cell the local method from the start frames fails, the
proofs checked against a seeded sampling search with the exact check, the verdicts in the
text, JSON and report.md, the search options and their determinism.

SI units inside (m, rad). No timing.
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import JOBS, ROOT

from cellplace import search as gs
from cellplace import transforms as tf
from cellplace.cell import cell_problem as cell_problem_of
from cellplace.cell import check_cell, load_cell, parse_cell
from cellplace.cli import cli
from cellplace.job import SearchSpec
from cellplace.optimize.cell import optimize_cell
from cellplace.optimize.cellsearch import (
    _slack_penalty,
    cell_design,
    cell_starts,
    joined_to,
    optimize_cell_global,
    prove_cell,
    score_cells,
)

CELL3 = JOBS / "cell-3-stations.yaml"


def _cell(text, tmp_path=None):
    text = textwrap.dedent(text)
    if tmp_path is None:
        return parse_cell(text)
    path = tmp_path / "cell.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def _box_samples(problem, n, seed, angle_span=np.pi):
    """``n`` seeded layouts uniform over the layout's bounds (unbounded angles: a full turn
    about the start; every test cell bounds its positions)."""
    lo, hi = problem.layout.bounds[:, 0].copy(), problem.layout.bounds[:, 1].copy()
    x0 = problem.start()
    ang = np.array([j >= 3 for b in problem.layout.blocks for j in b.free])
    lo = np.where(~np.isfinite(lo) & ang, x0 - angle_span, lo)
    hi = np.where(~np.isfinite(hi) & ang, x0 + angle_span, hi)
    assert np.isfinite(lo).all() and np.isfinite(hi).all()
    rng = np.random.default_rng(seed)
    return lo + rng.random((n, len(lo))) * (hi - lo)


def _any_feasible(problem, X):
    """The exact check (joint limits, reach, min_margin -- the lenient margin, not the
    optimiser's extra epsilon -- and the cell constraints) of every layout ``X``."""
    oks, _ = problem._exact_many(X, margin=np.full(6, problem.min_margin))
    ok = np.ones(X.shape[0], dtype=bool)
    for o in oks:
        ok &= o.all(axis=1)
    return bool(ok.any()), int(ok.sum())


# -- cells of the tests -------------------------------------------------------------------

#: two small trays 1.6 m apart, both fixed in the world, the base free to go anywhere between
#: them: each alone is easy, together no base reaches both (the KR 6 R700 reaches ~0.7 m)
APART = """\
name: apart
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base:
  frame: {xyz: [0, 0, 0]}
  variables: [x, y, a]
  bounds: {x: [-1200, 1200], y: [-600, 600]}
stations:
  - name: east
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [800, 0, 0]}
  - name: west
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [-850, 0, 0]}
"""

#: one station whose two positions are 1.6 m apart: no frame of it is reachable, wherever
#: the base and the station are
WIDE = """\
name: wide
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base:
  frame: {xyz: [0, 0, 0]}
  variables: [x, y]
  bounds: {x: [-500, 500], y: [-500, 500]}
stations:
  - name: near
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [400, 0, 0]}
  - name: wide
    box: {layout: list, positions: [[0, 0], [1600, 0]]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: CONFIG
    frame: {xyz: [0, 400, 0]}
    optimize:
      variables: [x, y, a]
      bounds: {x: [-1500, 1500], y: [-1500, 1500]}
"""

#: the base free within 100 mm only and a tray 2 m out: infeasible, but nothing the frame-
#: independent certificates prove (the base moves, so no branch and bound): not found
OUT_OF_REACH = """\
name: out-of-reach
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base:
  frame: {xyz: [0, 0, 0]}
  variables: [x, y]
  bounds: {x: [-100, 100], y: [-100, 100]}
stations:
  - name: far
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [2000, 0, 0]}
"""

#: a near tray only, the base free: feasible at the start frames
NEAR_ONLY = OUT_OF_REACH.replace("[2000, 0, 0]", "[400, 0, 0]")

#: the base fixed, a far station free in x within bounds out of reach (tests/test_report_cells.py)
FIXED_BASE_FAR = """\
name: far
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base2world: {xyz: [0, 0, 0]}
stations:
  - name: near
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [400, 0, 0]}
  - name: far
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [3000, 0, 0]}
    optimize:
      variables: [x, y]
      bounds: {x: [1200, 3100], y: [-500, 500]}
"""

#: the staircase of jobs/staircase-puma560.yaml as a cell, the base free in x, y: from the far
#: start the local method runs out of iterations without a feasible layout
STAIRS = """\
name: stairs
robot: puma560
tool: {xyz: [0, 0, 100]}
base:
  frame: {xyz: [0, 0, 0]}
  variables: [x, y]
  bounds: {x: [-300, 300], y: [-300, 300]}
optimize: {objective: nearest, max_iterations: 20}
stations:
  - name: stairs
    box: {layout: list, positions: [[0, 0, 0], [80, 0, 100], [160, 0, 200], [240, 0, 300], [320, 0, 400]]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [1400, 600, -300]}
    optimize: {variables: [x, y, z, a]}
"""


def _run(cell, **kw):
    problem = cell_problem_of(cell)
    auto = [s.auto for s in cell.stations]
    return problem, optimize_cell_global(
        problem, solver=cell.optimize.solver, objective=cell.optimize.objective, maxiter=cell.optimize.max_iterations,
        auto=auto, **kw,
    )  # fmt: skip


# -- the design and the score --------------------------------------------------------------


def test_design_starts_at_the_start_stays_in_bounds_and_is_seeded():
    problem = cell_problem_of(load_cell(CELL3))
    X = cell_design(problem, 300, seed=0)
    assert X.shape == (300, problem.n_vars)
    assert np.array_equal(X[0], problem.start())
    lo, hi = problem.layout.bounds.T
    assert (X >= lo).all() and (X <= hi).all()
    assert np.array_equal(X, cell_design(problem, 300, seed=0))
    assert not np.array_equal(X[1:], cell_design(problem, 300, seed=1)[1:])
    # every bounded variable spread over its range (a Sobol design, not a cluster)
    for j in range(problem.n_vars):
        span = hi[j] - lo[j]
        assert X[1:, j].min() < lo[j] + 0.05 * span and X[1:, j].max() > hi[j] - 0.05 * span


def _shoulder_distance(robot, wcp_base):
    """The arm-plane distance of WCPs ``(M, 3)`` (base frame) from axis 2 in the front
    configuration, written out (e = 0): ``hypot(R - a1, z - d1)``."""
    g = robot.geometry
    assert abs(g.e) < 1e-12
    R = np.hypot(wcp_base[:, 0], wcp_base[:, 1])
    return np.hypot(R - g.a1, wcp_base[:, 2] - g.d1)


def _centroid_wcp(robot, tool, slot2station):
    W = ((slot2station @ np.linalg.inv(tool)) @ robot.geometry.B6_inv)[:, :3, 3]
    return W[int(np.argmin(np.sum((W - W.mean(axis=0)) ** 2, axis=1)))]


def test_unbounded_positions_are_placed_in_the_reach_shell():
    """A station free in x, y, z, a without bounds: its centroid WCP lands in the workspace
    shell of the (fixed) base; a base free in x, y, z, a without bounds: the fixed station's
    centroid WCP lands in the shell of each candidate base."""
    station_free = _cell(
        """\
        robot: kuka-kr6-r700-sixx
        tool: {xyz: [0, 0, 120]}
        base2world: {xyz: [100, -50, 30], abc: [20, 0, 0]}
        stations:
          - name: s
            box: {layout: grid, counts: [3, 3], spacing: [50, 50]}  # one centre pose
            tcp2slot: {abc: [0, 180, 0]}
            frame: {xyz: [3000, 0, 0]}
            optimize: {variables: [x, y, z, a]}
        """
    )
    base_free = _cell(
        """\
        robot: kuka-kr6-r700-sixx
        tool: {xyz: [0, 0, 120]}
        base: {frame: {xyz: [0, 0, 0]}, variables: [x, y, z, a]}
        stations:
          - name: s
            box: {layout: grid, counts: [3, 3], spacing: [50, 50]}  # one centre pose
            tcp2slot: {abc: [0, 180, 0]}
            frame: {xyz: [3000, 1000, 0], abc: [30, 0, 0]}
        """
    )
    for cell in (station_free, base_free):
        problem = cell_problem_of(cell)
        robot = problem.robot
        X = cell_design(problem, 257, seed=4)[1:]
        frames = [problem.frames_at(x) for x in X]
        c = _centroid_wcp(robot, problem.tool, problem.stations[0].slot2station)
        wcp = np.array([(np.linalg.inv(B) @ S[0] @ np.r_[c, 1.0])[:3] for B, S in frames])
        r = _shoulder_distance(robot, wcp)
        r_in, r_out = gs.shell_radii(robot)
        pad = 0.05 * (r_out - r_in)
        assert (r >= r_in + pad - 1e-9).all() and (r <= r_out - pad + 1e-9).all()
        assert r.max() - r.min() > 0.5 * (r_out - r_in - 2 * pad)  # spread over the shell
        assert np.ptp(np.arctan2(wcp[:, 1], wcp[:, 0])) > 5.0  # all round axis 1


def test_score_of_one_station_equals_the_single_job_scorer():
    """With the base fixed a one-station cell's score is search.score_candidates's of the
    station as a box (an independent implementation of the same sum)."""
    job_text = """\
    robot: kuka-kr6-r700-sixx
    tool: {xyz: [0, 0, 120]}
    base2world: {xyz: [50, 20, 10], abc: [15, 0, 0]}
    stations:
      - name: s
        box: {layout: grid, counts: [4, 5], spacing: [50, 50]}
        tcp2slot: {abc: [0, 180, 0]}
        configuration: front-up-noflip
        frame: {xyz: [450, -100, 0]}
        optimize: {variables: [x, y, a], bounds: {x: [-900, 900], y: [-900, 900]}}
    """
    problem = cell_problem_of(_cell(job_text))
    X = _box_samples(problem, 200, seed=3)
    st = problem.stations[0]
    P = np.tile(st.p0, (X.shape[0], 1))
    P[:, list(st.free)] = X
    args = (
        problem.robot,
        st.configuration,
        st.slot2station @ tf.invert(problem.tool),
        tf.invert(problem.frames_at(problem.start())[0]),
        P,
        problem.joint_margins(),
    )
    # one motion (the default): the job's scorer with the station's close pairs
    assert problem.motion is not None and problem.motion.order is None
    # the job's scorer includes the check's wrist flips on the steps that are not close pairs
    # (the row changes; search.open_steps), as the cell's does
    ref = gs.score_candidates(*args, close=problem.motion.close)
    n = problem.n_poses
    seq = np.stack([np.arange(n - 1), np.arange(1, n)], -1)
    close = {tuple(p) for p in problem.motion.close.tolist()}
    steps = np.array([p for p in seq.tolist() if tuple(p) not in close])
    assert len(steps) == 3  # a 4 x 5 grid: the three row changes
    np.testing.assert_array_equal(gs.open_steps(problem.motion.close, n), steps)
    got = score_cells(problem, X)
    assert np.allclose(got, ref, rtol=1e-10, atol=1e-15)
    assert (ref > 0).any() and (ref == 0).any()  # the samples see both kinds
    # per pose
    per_pose = problem._rebuilt(problem.stations, problem.limits, continuity=False)
    ref0 = gs.score_candidates(*args)
    assert np.allclose(score_cells(per_pose, X), ref0, rtol=1e-10, atol=1e-15)
    assert (ref > ref0).any()  # the motion term counts on some samples


def test_score_is_zero_exactly_where_the_exact_check_passes_and_ignores_blocking():
    """Per pose (continuity off) the score is 0 exactly where the exact check passes; with the
    motion (the default) 0 still implies the exact check (motion included), the motion term
    only adds, and it is 0 where the per-pose score is 0 and the pose set is one motion
    with room (the continuity rows' margins: some such samples exist)."""
    problem = cell_problem_of(load_cell(CELL3))
    assert problem.motion is not None
    per_pose = problem._rebuilt(problem.stations, problem.limits, continuity=False)
    X = _box_samples(problem, 600, seed=5)
    s0 = score_cells(per_pose, X)
    assert np.array_equal(s0 == 0, per_pose.feasible_many(X))
    assert 0 < int((s0 == 0).sum()) < len(s0)
    s = score_cells(problem, X)
    assert np.all(s >= s0) and np.all(problem.feasible_many(X)[s == 0])
    assert int((s == 0).sum()) > 0 and int((s > s0).sum()) > 0  # the samples see both kinds
    assert np.array_equal(s, score_cells(problem, X, block_poses=60))  # 1 candidate per block
    assert np.array_equal(s[7:9], score_cells(problem, X[7:9]))


def test_cell_constraints_count_in_the_score():
    """Hand-worked slacks: table -0.1 m, a floor slack -0.2 m at one pose, a pair 0.3 m too
    close: 0.01 + 0.04 + 0.09; positive slacks add nothing."""
    slacks = {
        "table": [np.array([-0.1, 0.5]), None],
        "keepout": [None, np.array([0.2, 0.0])],
        "elbow": [np.array([[0.0, -0.2], [1.0, 1.0]]), None],
        "wcp": [None, None],
        "design": [None, None],
        "separation": {(0, 1): np.array([-0.3, 0.1])},
    }
    assert _slack_penalty(slacks, 2) == pytest.approx([0.01 + 0.04 + 0.09, 0.0], abs=1e-15)
    # and in a real cell: the keep-out job's score is positive where only its constraints fail
    cell = load_cell(JOBS / "cell-auto-keepout.yaml")
    problem = cell_problem_of(cell, configurations=[1, 0, 0])
    X = _box_samples(problem, 400, seed=2)
    _, (_, sl) = problem._exact_many(X)
    pen = _slack_penalty(sl, len(X))
    s = score_cells(problem, X)
    # one motion (the default): 0 implies the exact check; per pose: 0 exactly where it passes
    assert np.all(problem.feasible_many(X)[s == 0])
    per_pose = problem._rebuilt(problem.stations, problem.limits, continuity=False)
    s0 = score_cells(per_pose, X)
    assert np.array_equal(s0 == 0, per_pose.feasible_many(X))
    assert (pen > 0).any() and (s0 >= pen).all() and (s >= s0).all()


def test_starts_are_distinct_in_bounds_deterministic_and_not_the_start():
    problem = cell_problem_of(load_cell(CELL3))
    budget = SearchSpec(starts=4, candidates=512, seed=2)
    X, sc = cell_starts(problem, budget)
    X2, sc2 = cell_starts(problem, budget)
    assert np.array_equal(X, X2) and np.array_equal(sc, sc2)
    assert 1 <= len(X) <= 4 and np.all(np.diff(sc) >= 0)
    lo, hi = problem.layout.bounds.T
    assert (X >= lo).all() and (X <= hi).all()
    assert np.all(np.sqrt(np.sum(((X - problem.start()) * problem.weights) ** 2, axis=1)) > 1e-9)
    assert np.allclose(sc, score_cells(problem, X))
    assert cell_starts(problem, SearchSpec(starts=0))[0].shape == (0, problem.n_vars)


# -- the global stage -------------------------------------------------------------------------


def test_global_stage_solves_a_cell_the_local_method_fails():
    cell = _cell(STAIRS)
    problem = cell_problem_of(cell)
    local = optimize_cell(problem, maxiter=20)
    assert not local.feasible  # from the far start: out of iterations, no feasible layout
    _, out = _run(cell)
    assert out.feasible and out.result.verdict == "feasible" and out.result.starts == 5
    runs = out.result.search["runs"]
    assert runs[0]["from_c0"] and not runs[0]["feasible"] and out.result.search["chosen"] > 0
    assert check_cell(cell, out.base2world, out.station2world).feasible  # the independent exact check


@pytest.mark.parametrize("name", ["cell-3-stations.yaml", "cell-2-stations-fixed-base.yaml"])
def test_bundled_cells_are_no_worse_than_the_local_method(name):
    cell = load_cell(JOBS / name)
    problem = cell_problem_of(cell)
    local = optimize_cell(problem)
    _, out = _run(cell)
    assert out.feasible and local.feasible
    assert out.result.distance <= local.result.distance + 1e-6  # rank() compares distances to 1 um
    rec = out.result.search
    assert rec["skipped"] is None and out.result.starts + len(rec["dropped"]) > 1  # the stage ran
    assert rec["runs"][0]["distance"] == local.result.distance  # run 0 is the local method's run
    for d in rec["dropped"]:  # a dropped start: joined to run 0's result by feasible layouts
        assert d["joined_to_run"] == 0 and joined_to(problem, np.array([d["x"]]), local.result.x)[0]


def test_joined_to_checks_the_whole_segment():
    """A start is joined to a layout only if every sampled layout between them passes the
    exact check: a segment through the infeasible start frames is not; a feasible layout is
    joined to itself; the samples' count is what the check sees."""
    problem = cell_problem_of(load_cell(CELL3))
    out = optimize_cell(problem)
    x = out.result.x
    assert out.feasible and not problem.feasible_many(problem.start()[None])[0]
    far = x + 2.0 * (x - problem.start())  # x lies between far and the (infeasible) start
    assert joined_to(problem, np.array([x]), x)[0]
    assert not joined_to(problem, np.array([problem.start()]), x)[0]
    through = x + (x - problem.start())  # the segment far -> start passes x and the start
    assert not joined_to(problem, np.array([far]), problem.start())[0]
    assert joined_to(problem, np.zeros((0, problem.n_vars)), x).shape == (0,)
    ok = problem.feasible_many(np.array([through]))[0]
    assert joined_to(problem, np.array([through]), x, points=2)[0] == ok


def test_feasible_start_and_starts_zero_skip_the_stage():
    near_only = _cell(NEAR_ONLY)
    problem, out = _run(near_only)
    assert out.feasible and out.result.starts == 1
    assert out.result.search["skipped"] == "the start frames are feasible: no layout is nearer"
    cell = load_cell(CELL3)
    problem, out = _run(cell, budget=SearchSpec(starts=0))
    alone = optimize_cell(problem)
    assert out.result.starts == 1 and out.result.search["skipped"].startswith("starts: 0")
    assert np.array_equal(out.result.x, alone.result.x)


def test_deterministic_in_process():
    cell = load_cell(CELL3)
    _, a = _run(cell, budget=SearchSpec(starts=3, candidates=300, seed=7))
    _, b = _run(cell, budget=SearchSpec(starts=3, candidates=300, seed=7))
    assert np.array_equal(a.result.x, b.result.x)
    drop = ("seconds",)
    ra = [{k: v for k, v in r.items() if k not in drop} for r in a.result.search["runs"]]
    rb = [{k: v for k, v in r.items() if k not in drop} for r in b.result.search["runs"]]
    assert ra == rb


# -- proofs -----------------------------------------------------------------------------------


def test_rigid_group_proof_holds_where_each_station_alone_is_feasible():
    cell = _cell(APART)
    problem, out = _run(cell)
    assert not out.feasible and out.result.verdict == "proved_infeasible"
    cert = out.result.search["certificate"]
    assert cert["kind"] == "enclosing-ball" and sorted(cert["stations"]) == ["east", "west"]
    assert "move rigidly together" in out.result.proof
    assert cert["numbers"]["enclosing_radius"] > cert["numbers"]["workspace_radius"]
    # each station alone: a seeded sampling search finds a feasible base ...
    for i in range(2):
        solo = problem.solo(i, 0)
        assert _any_feasible(solo, _box_samples(solo, 4000, seed=i))[0]
        assert prove_cell(solo) is None
    # ... the two together: none in 20,000 samples (the proof says none exists)
    assert _any_feasible(problem, _box_samples(problem, 20000, seed=11)) == (False, 0)


@pytest.mark.parametrize("config", ["front-up-noflip", "auto"])
def test_station_too_wide_for_the_reach_is_proved_in_every_configuration(config):
    cell = _cell(WIDE.replace("CONFIG", config))
    problem, out = _run(cell)
    assert out.result.verdict == "proved_infeasible"
    cert = out.result.search["certificate"]
    assert cert["kind"] == "enclosing-ball" and cert["stations"] == ["wide"]
    assert ("any configuration" in out.result.proof) == (config == "auto")
    for c in [0] if config != "auto" else range(8):
        p = problem.with_configurations([0, c])
        assert _any_feasible(p, _box_samples(p, 8000, seed=c)) == (False, 0)


def test_auto_screens_every_combination_and_searches_the_best():
    """configuration: auto: every combination is screened by its run from the start frames;
    the global stage runs for the best-ranked one only when the others screen worse (here
    both feasible at the start frames, configuration 0 with the larger margin)."""
    from cellplace.optimize.multistart import rank

    cell = _cell(NEAR_ONLY.replace("configuration: front-up-noflip", "configuration: auto", 1))
    _, out = _run(cell, budget=SearchSpec(starts=1, candidates=64))
    tried = out.choice.tried
    assert out.feasible and len(tried) >= 2 and len({key for _, _, key in tried}) == len(tried)
    assert out.result.search["configurations_searched"] == [out.configurations] == [[0]]
    assert all(rank(out.result) <= key for _, _, key in tried)
    assert out.result.starts == len(tried)  # one screening run each; the searched one's stage skipped


def test_auto_searches_every_combination_tied_at_the_screening(monkeypatch):
    """cell-auto-keepout: both combinations fail from the start frames alike (the screening
    cannot tell them apart), so both get the global stage and the better searched one is
    kept (their ``tried`` entries carry the searched results). The tie is that of the cell's
    rows without the transfer wrist rows (turned off here: with them the two screenings'
    failed ends differ by 0.2 mm, so only the better is searched, and this small budget finds
    it one motion 275.8 mm from the start, where both were found 1355.7 mm away: measured)."""
    from cellplace.optimize import continuity as oc
    from cellplace.optimize.multistart import rank

    monkeypatch.setattr(oc, "TRANSFER_WRIST", False)
    cell = load_cell(JOBS / "cell-auto-keepout.yaml")
    _, out = _run(cell, budget=SearchSpec(starts=1, candidates=128, seed=0))
    tried = out.choice.tried
    assert len(tried) == 2 and out.feasible and all(f for _, f, _ in tried)  # searched: both feasible
    assert sorted(map(tuple, out.result.search["configurations_searched"])) == sorted(c for c, _, _ in tried)
    assert all(rank(out.result) <= key for _, _, key in tried) and tuple(out.configurations) in [c for c, _, _ in tried]


def test_auto_searches_every_combination_when_none_is_feasible():
    """The two trays too far apart, one of them auto (two plausible configurations): no
    combination's search finds a layout, so each got the global stage before the proof."""
    text = APART.replace(
        "    configuration: front-up-noflip\n    frame: {xyz: [800, 0, 0]}",
        "    configuration: auto\n    frame: {xyz: [800, 0, 0]}",
    )
    _, out = _run(_cell(text), budget=SearchSpec(starts=1, candidates=64))
    searched = out.result.search["configurations_searched"]
    tried = [c for c, _, _ in out.choice.tried]
    assert not out.feasible and out.result.verdict == "proved_infeasible" and len(tried) >= 2
    assert sorted(map(tuple, searched)) == sorted(tried) and out.result.starts == 2 * len(tried)


def test_fixed_base_branch_and_bound_proof_agrees_with_sampling():
    cell = _cell(FIXED_BASE_FAR)
    problem, out = _run(cell)
    assert out.result.verdict == "proved_infeasible" and out.result.search["certificate"]["kind"] == "bound-box"
    assert out.result.proof.startswith("station far (the robot base is fixed")
    assert _any_feasible(problem, _box_samples(problem, 20000, seed=1)) == (False, 0)


def test_fixed_station_out_of_reach_of_a_fixed_base_is_proved_at_its_frame():
    text = FIXED_BASE_FAR.replace("[3000, 0, 0]", "[2000, 0, 0]").replace(
        "  - name: near\n", "  - name: near\n    optimize: {variables: [x, y], bounds: {x: [0, 600], y: [-300, 300]}}\n"
    )
    text = text.split("    optimize:\n      variables: [x, y]\n      bounds: {x: [1200, 3100]")[0]
    cell = _cell(text)
    assert [s.job.optimize.variables for s in cell.stations] == [("x", "y"), ()]
    problem, out = _run(cell)
    cert = out.result.search["certificate"]
    assert out.result.verdict == "proved_infeasible" and cert["kind"] == "fixed-frame" and cert["stations"] == ["far"]
    assert "nothing moves it" in out.result.proof and "out of reach" in out.result.proof
    assert "4 of 4 poses fail" in out.result.proof
    assert _any_feasible(problem, _box_samples(problem, 2000, seed=4)) == (False, 0)


def test_a_moving_base_gets_no_frame_dependent_proof():
    """Out of reach, but the base moves: the branch and bound (which assumes a fixed base)
    is not used, the frame-independent arguments do not apply: not found."""
    cell = _cell(OUT_OF_REACH)
    problem, out = _run(cell)
    assert out.result.verdict == "not_found" and out.result.proof is None
    assert "certificate" not in out.result.search and out.result.search["proof_seconds"] >= 0
    assert _any_feasible(problem, _box_samples(problem, 5000, seed=3)) == (False, 0)


@pytest.mark.parametrize("name", ["cell-3-stations.yaml", "cell-2-stations-fixed-base.yaml", "cell-auto-keepout.yaml"])
def test_no_proof_for_the_bundled_feasible_cells(name):
    cell = load_cell(JOBS / name)
    problem = cell_problem_of(cell)
    allowed = [list(range(8)) if s.auto else [s.job.configuration] for s in cell.stations]
    assert prove_cell(problem, allowed) is None  # they are feasible: a proof would be wrong


@pytest.mark.parametrize("gap_mm", [1000, 1300, 1450, 1600, 1900])
def test_proofs_of_two_fixed_trays_never_contradict_sampling(gap_mm):
    """Two world-fixed single-position trays ``gap_mm`` apart, the base free: wherever a proof
    is given, 20,000 seeded base samples find no feasible layout; the wide gaps are proved
    (more than twice the reach), the narrow ones are not."""
    text = APART.replace("[800, 0, 0]", f"[{gap_mm / 2}, 0, 0]").replace("[-850, 0, 0]", f"[{-gap_mm / 2}, 0, 0]")
    text = text.replace("counts: [2, 2]", "counts: [1, 1]").replace("[-1200, 1200]", "[-1500, 1500]")
    problem = cell_problem_of(_cell(text))
    cert = prove_cell(problem)
    feasible, _ = _any_feasible(problem, _box_samples(problem, 20000, seed=gap_mm))
    if cert is not None:
        assert not feasible
    R_s = 0.7067  # the KR 6 R700's reach from the shoulder-height point (front-up-noflip), m
    assert (cert is not None) == (gap_mm / 2e3 > R_s + 1e-3)


# -- the verdict on screen, in JSON and report.md ---------------------------------------------


def test_not_found_cell_says_no_feasible_frame_found_from_n_starts(runner, tmp_path):
    path = _cell(OUT_OF_REACH, tmp_path)
    res = runner.invoke(cli, ["optimize", str(path), "--json", "--out", str(tmp_path / "out"), "--no-plots"])
    assert res.exit_code == 1, res.output
    doc = json.loads(res.stdout)
    n = doc["starts"]
    assert n > 1 and doc["verdict"] == "not_found" and doc["proof"] is None
    assert doc["summary"].startswith(
        f"no feasible frame found from {n} runs (the start frames, {n - 1} start{'s' if n > 2 else ''}); best: robot base "
    )
    assert doc["search"]["certificate"] is None and len(doc["search"]["runs"]) == n
    assert set(doc["search"]["runs"][0]["start_variables"]) == {"base.x", "base.y"}
    report = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert (
        f"**no feasible frame found** from {n} runs (the start frames, {n - 1} start{'s' if n > 2 else ''}) (not a proof that none exists)"
        in report
    )
    assert f"Verdict: {doc['summary']}" in report and "proved" not in report
    text = runner.invoke(cli, ["optimize", str(path)])
    assert (
        f"verdict: no feasible frame found from {n} runs (the start frames, {n - 1} start{'s' if n > 2 else ''}); best: robot base"
        in text.stdout
    )


def test_proved_cell_shows_the_proof_in_text_json_and_report(runner, tmp_path):
    path = _cell(APART, tmp_path)
    res = runner.invoke(cli, ["optimize", str(path), "--json", "--out", str(tmp_path / "out"), "--no-plots"])
    assert res.exit_code == 1, res.output
    doc = json.loads(res.stdout)
    assert doc["verdict"] == "proved_infeasible" and doc["proof"].startswith("stations east, west keep")
    assert doc["summary"] == f"no feasible frame exists: {doc['proof']}"
    assert doc["search"]["certificate"]["kind"] == "enclosing-ball"
    report = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "Result: **no feasible frame exists** (proved)" in report and doc["proof"] in report
    text = runner.invoke(cli, ["optimize", str(path)]).stdout
    assert f"verdict: no feasible frame exists: {doc['proof']}" in text


# -- options ----------------------------------------------------------------------------------


def test_search_options_on_the_command_line_and_in_the_file(runner, tmp_path):
    res = runner.invoke(
        cli, ["optimize", str(CELL3), "--json", "--no-timing", "--starts", "2", "--candidates", "64", "--seed", "3"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert {k: doc["search"][k] for k in ("starts_requested", "candidates", "seed")} == {
        "starts_requested": 2,
        "candidates": 64,
        "seed": 3,
    }
    assert 1 < doc["starts"] + len(doc["search"]["dropped"]) <= 3 and doc["verdict"] == "feasible"
    text = CELL3.read_text(encoding="utf-8").replace("  solver: slsqp\n", "  solver: slsqp\n  search: {starts: 0}\n")
    path = tmp_path / "cell.yaml"
    path.write_text(text, encoding="utf-8")
    doc = json.loads(runner.invoke(cli, ["optimize", str(path), "--json", "--no-timing"]).stdout)
    assert doc["starts"] == 1 and doc["search"]["skipped"].startswith("starts: 0")
    assert "timing" not in doc


def test_workers_give_the_same_runs_as_one_process():
    """``workers: 2`` runs the starts in a spawned pool: the same bytes as one process (the
    chosen layout and every run's record but its seconds)."""
    cell = _cell(STAIRS)  # the run from the start frames fails: every start is run
    _, one = _run(cell, budget=SearchSpec(starts=3, candidates=256, seed=1, workers=1))
    _, two = _run(cell, budget=SearchSpec(starts=3, candidates=256, seed=1, workers=2))
    assert one.result.starts == two.result.starts > 2  # the pool ran (more than one start)
    assert one.result.x.tobytes() == two.result.x.tobytes()
    drop = ("seconds",)
    r1 = [{k: v for k, v in r.items() if k not in drop} for r in one.result.search["runs"]]
    r2 = [{k: v for k, v in r.items() if k not in drop} for r in two.result.search["runs"]]
    assert r1 == r2 and (one.result.search["workers"], two.result.search["workers"]) == (1, 2)


def test_workers_taken_in_the_file_and_on_the_command_line(runner, tmp_path):
    text = CELL3.read_text(encoding="utf-8").replace(
        "  solver: slsqp\n", "  solver: slsqp\n  search: {starts: 2, candidates: 128, workers: 2}\n"
    )
    path = tmp_path / "cell.yaml"
    path.write_text(text, encoding="utf-8")
    res = runner.invoke(cli, ["optimize", str(path), "--json", "--no-timing"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["search"]["workers"] == 2 and doc["verdict"] == "feasible"
    res1 = runner.invoke(cli, ["optimize", str(path), "--json", "--no-timing", "--workers", "1"])
    doc1 = json.loads(res1.stdout)
    assert doc1["search"]["workers"] == 1
    assert doc1["search"]["runs"] == doc["search"]["runs"]
    assert (doc1["base"], doc1["stations"]) == (doc["base"], doc["stations"])
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("workers: 2", "workers: 0"), encoding="utf-8")
    res = runner.invoke(cli, ["optimize", str(bad)])
    assert res.exit_code == 2
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith(f"Error: {bad}:") and "search.workers" in line


def test_same_bytes_with_one_and_two_blas_threads():
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, OMP_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
        res = subprocess.run(
            [sys.executable, "-m", "cellplace", "optimize", str(CELL3), "--json", "--no-timing"],
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
            check=False,
        )
        assert res.returncode == 0, res.stderr
        outs.append(res.stdout)
    assert outs[0] == outs[1]


def test_screening_subset_of_a_one_motion_cell():
    """The screening cuts each station to a pose subset: every per-pose field must be cut alike
    (grid indices, operations, tool-axis freedom), with or without the motion (a one-motion
    cell with 2-D grids crashed here: the grid indices of all poses with the subset's targets)."""
    from cellplace.optimize.cellsearch import _pose_subset

    cell = load_cell(JOBS / "cell-3-stations.yaml")
    problem = cell_problem_of(cell)
    assert problem.motion is not None  # one motion by default
    sub = _pose_subset(problem, 6)
    assert sub.n_poses < problem.n_poses and sub.motion is None
    for st, full in zip(sub.stations, problem.stations):
        n = st.slot2station.shape[0]
        index, op = st.grid()
        assert index.shape == (n, 2) and op.shape == (n,)
        rows = [np.flatnonzero(np.all(np.isclose(full.slot2station, t), axis=(1, 2)))[0] for t in st.slot2station]
        np.testing.assert_array_equal(index, full.grid()[0][rows])
        if full.tool_axis is not None:
            np.testing.assert_array_equal(st.tool_axis.lo, full.tool_axis.lo[rows])
    X, sc = cell_starts(problem, SearchSpec(starts=2, candidates=64))
    assert X.shape[0] >= 1 and np.all(np.isfinite(sc))
