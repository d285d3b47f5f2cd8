"""Cells: one backward transform per configuration (the stations stacked), and an off-axis
``tool_axis`` in a cell (one angle per pose of such a station, optimiser variables).

SI units inside (m, rad). No timing (benchmarks/bench_cell.py measures).
"""

import numpy as np
import pytest

from cellplace.job import load_job
from cellplace.optimize.cell import CellProblem, StationSpec
from cellplace.virtual import solve_branch

TRAY = "jobs/tray-7x9-kr6-edge.yaml"


@pytest.fixture(scope="module")
def tray():
    return load_job(TRAY)


def _p(xyz, abc):
    return np.array([*xyz, *abc], dtype=float)


def _cell(job, configs=(0, 0, 0), base_free=(0, 1, 3), tool=None, tool_angles=None):
    s = job.slot2box
    stations = [
        StationSpec("input", s, configs[0], _p([0.25, 0.15, 0.0], [0.1, 0, 0]), (0, 1, 3)),
        StationSpec("output", s[:20], configs[1], _p([0.2, -0.45, 0.05], [-0.3, 0, 0]), (0, 1, 2, 3, 4, 5)),
        StationSpec("fixture", s[:6], configs[2], _p([0.0, 0.1, 0.0], [0.0, 0.0, 0.0]), (), parent=0),
    ]
    if tool_angles is not None:
        stations = [
            StationSpec(**{**st.__dict__, "tool_axis": ta}) if ta is not None else st
            for st, ta in zip(stations, tool_angles)
        ]
    nb = len(base_free)
    return CellProblem(
        job.robot,
        job.tool if tool is None else tool,
        _p([0.05, -0.03, 0.0], [0.2, 0, 0]),
        base_free,
        np.tile([-1.0, 1.0], (nb, 1)),
        stations,
        angle_scale=0.5,
    )


FIELDS = ("q", "v", "lateral", "cos_elbow", "axis1_gap", "sin_q5", "status", "singular", "theta")
DFIELDS = ("dq", "dv", "dlateral", "dcos_elbow", "daxis1_gap")


def _per_station(problem, x, smoothing, reference=None):
    """The former evaluation: one solve_branch per station (the reference the grouped one must match)."""
    from cellplace import transforms as tf

    frames = problem.layout.block_frames(x)
    w2b = tf.invert(frames[0])
    tans = problem.tangents(x, frames)
    out = []
    for i, st in enumerate(problem.stations):
        F = w2b @ problem.layout.station_frame(frames, i) @ problem._flange2station[i]
        ref = None if reference is None else reference[problem.slices[i]]
        out.append(
            solve_branch(
                problem.robot,
                F,
                st.configuration,
                smoothing=smoothing,
                reference=ref,
                dwcp=tans[i][0],
                domega=tans[i][1],
            )
        )
    return out


@pytest.mark.parametrize("configs", [(0, 0, 0), (0, 2, 0), (5, 3, 5), (7, 6, 1)])
def test_grouped_evaluation_is_bit_identical_to_one_solve_per_station(tray, configs):
    problem = _cell(tray, configs)
    assert len(problem.config_groups) == len(set(configs))
    rng = np.random.default_rng(3)
    for t in range(4):
        x = problem.start() + 0.05 * rng.normal(size=problem.n_vars)
        ref = None if t % 2 else np.zeros((problem.n_poses, 6))
        res, _ = problem.evaluate(x, smoothing=1e-3, reference=ref)
        parts = _per_station(problem, x, 1e-3, ref)
        for f in FIELDS:
            assert np.array_equal(getattr(res, f), np.concatenate([getattr(p, f) for p in parts])), f
        for f in DFIELDS:
            assert np.array_equal(getattr(res, f), np.concatenate([getattr(p, f) for p in parts], axis=1)), f
        # the exact checks' batched transform too (M candidates x each station's poses)
        X = np.stack([x, problem.start()])
        _, (results, _) = problem._exact_many(X)
        for i, st in enumerate(problem.stations):
            F = problem.flange2base(X)[:, problem.slices[i]].reshape(-1, 4, 4)
            alone = solve_branch(problem.robot, F, st.configuration)
            assert np.array_equal(results[i].q, alone.q) and np.array_equal(results[i].v, alone.v)


def test_segments_give_the_bits_of_each_run_solved_alone(tray):
    """solve_branch(segments=...): one angular velocity per run of poses, as separate calls."""
    rng = np.random.default_rng(5)
    problem = _cell(tray)
    F = problem.flange2base(problem.start())[0]
    n = F.shape[0]
    sizes = [7, 1, n - 8 - 11, 11]
    dwcp = rng.normal(size=(4, n, 3))
    dom = rng.normal(size=(4, len(sizes), 3))
    for s in range(8):
        one = solve_branch(problem.robot, F, s, smoothing=1e-3, dwcp=dwcp, domega=dom, segments=sizes)
        a = 0
        for j, k in enumerate(sizes):
            alone = solve_branch(
                problem.robot, F[a : a + k], s, smoothing=1e-3, dwcp=dwcp[:, a : a + k], domega=dom[:, j : j + 1]
            )
            assert np.array_equal(one.dq[:, a : a + k], alone.dq)
            assert np.array_equal(one.q[a : a + k], alone.q)
            a += k
        # and the same derivatives (to rounding) as the explicit per-pose angular velocities
        full = solve_branch(problem.robot, F, s, smoothing=1e-3, dwcp=dwcp, domega=np.repeat(dom, sizes, axis=1))
        np.testing.assert_allclose(one.dq, full.dq, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="segments"):
        solve_branch(problem.robot, F, 0, dwcp=dwcp, domega=dom, segments=[1, 2, 3, 4])
