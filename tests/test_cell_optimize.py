"""Several stations and a movable base (cellplace.optimize.cell): tangents through the base
and station blocks against central differences, the stacked evaluation against the
single-station problem, tied stations, and a cell that needs the base moved.

SI units inside (m, rad). No timing.
"""

from dataclasses import replace

import numpy as np
import pytest

from cellplace import transforms as tf
from cellplace.job import load_job
from cellplace.optimize import exact_status, feasible_many, optimize, problem_from_job
from cellplace.optimize.cell import CellProblem, StationSpec, optimize_cell

TRAY = "jobs/tray-7x9-kr6-edge.yaml"


@pytest.fixture(scope="module")
def tray():
    return load_job(TRAY)


def _p(xyz, abc):
    return np.array([*xyz, *abc], dtype=float)


def cell(job, base=(0.05, -0.03, 0.0, 0.2, 0.0, 0.0), base_free=(0, 1, 3), tied=True, configs=(0, 0, 0)):
    """Three stations of the tray's grid: two free (x, y, a), one tied to the first."""
    s = job.slot2box
    stations = [
        StationSpec("input", s, configs[0], _p([0.25, 0.15, 0.0], [0.1, 0, 0]), (0, 1, 3)),
        StationSpec("output", s[:20], configs[1], _p([0.2, -0.45, 0.05], [-0.3, 0, 0]), (0, 1, 2, 3, 4, 5)),
        StationSpec("fixture", s[:6], configs[2], _p([0.0, 0.1, 0.0], [0.0, 0.0, 0.0]), (), parent=0 if tied else None),
    ]
    nb = len(base_free)
    return CellProblem(
        job.robot, job.tool, np.array(base), base_free, np.tile([-1.0, 1.0], (nb, 1)), stations, angle_scale=0.5
    )


def _wcp_rot(problem, x):
    F = problem.flange2base(x)[0]
    return (F @ problem.robot.geometry.B6_inv)[:, :3, 3], F[:, :3, :3]


@pytest.mark.parametrize("base_free", [(0, 1, 3), (0, 1, 2, 3, 4, 5), ()])
def test_cell_tangents_match_central_differences(tray, base_free):
    problem = cell(tray, base_free=base_free)
    k = problem.n_vars
    x = problem.start() + 0.04 * np.sin(np.arange(k) + 1.0)
    tans = problem.tangents(x)
    dwcp = np.concatenate([t[0] for t in tans], axis=1)
    h = 1e-6
    _, R = _wcp_rot(problem, x)
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        wp, Rp = _wcp_rot(problem, x + e)
        wm, Rm = _wcp_rot(problem, x - e)
        np.testing.assert_allclose(dwcp[i], (wp - wm) / (2 * h), atol=1e-8)
        S = ((Rp - Rm) / (2 * h)) @ np.swapaxes(R, 1, 2)
        omega = np.stack([S[:, 2, 1], S[:, 0, 2], S[:, 1, 0]], axis=1)
        dom = np.concatenate([np.broadcast_to(t[1][i], (sl.stop - sl.start, 3)) for t, sl in zip(tans, problem.slices)])
        np.testing.assert_allclose(dom, omega, atol=1e-8)


def test_cell_joint_derivatives_match_central_differences(tray):
    problem = cell(tray, configs=(0, 2, 0))
    x = problem.start() + 0.03 * np.cos(np.arange(problem.n_vars))
    res, _ = problem.evaluate(x, smoothing=1e-3)
    h = 1e-6
    for i in range(problem.n_vars):
        e = np.zeros(problem.n_vars)
        e[i] = h
        p = problem.evaluate(x + e, smoothing=1e-3, derivatives=False, reference=res.q)[0]
        m = problem.evaluate(x - e, smoothing=1e-3, derivatives=False, reference=res.q)[0]
        np.testing.assert_allclose(res.dq[i], (p.q - m.q) / (2 * h), atol=2e-5)
        np.testing.assert_allclose(res.dv[i], (p.v - m.v) / (2 * h), atol=2e-5)
        np.testing.assert_allclose(res.dcos_elbow[i], (p.cos_elbow - m.cos_elbow) / (2 * h), atol=2e-5)


def test_base_moves_poses_by_the_inverse_motion(tray):
    """Moving the base by T is moving every station by inv(T) (about the world origin)."""
    problem = cell(tray, base=(0, 0, 0, 0, 0, 0), base_free=(0, 1, 2, 3, 4, 5), tied=False)
    x = problem.start()
    T = tf.frame_from_xyzabc(np.array([0.1, -0.2, 0.03]), np.array([0.4, 0.1, -0.2]))
    xb = x.copy()
    xb[:6] = np.concatenate(tf.xyzabc_from_frame(T))
    moved = problem.flange2base(xb)[0]
    base, stations = problem.frames_at(x)
    want = np.concatenate([tf.invert(T) @ C @ f for C, f in zip(stations, problem._flange2station)])
    np.testing.assert_allclose(moved, want, atol=1e-12)


def test_one_station_cell_equals_the_single_station_problem(tray):
    # a CellProblem built without continuity=True is per pose (no motion): the single-station
    # problem it equals is the job's with continuity: false (the tray job's default is on; the
    # one-motion case: tests/test_cell_motion.py)
    assert tray.optimize.continuity
    classic = problem_from_job(replace(tray, optimize=replace(tray.optimize, continuity=False)))
    xyz, abc = tf.xyzabc_from_frame(tray.box2world)
    st = StationSpec("tray", tray.slot2box, tray.configuration, np.concatenate([xyz, abc]), classic.var, classic.bounds)
    one = CellProblem(tray.robot, tray.tool, np.zeros(6), (), np.zeros((0, 2)), [st], classic.angle_scale)
    x = classic.start()
    np.testing.assert_array_equal(one.start(), x)
    assert one.layout.names == tuple(f"tray.{n}" for n in classic.layout.names)
    a, _ = classic.evaluate(x, smoothing=1e-3)
    b, _ = one.evaluate(x, smoothing=1e-3)
    np.testing.assert_allclose(b.q, a.q, atol=1e-13)
    np.testing.assert_allclose(b.dq, a.dq, atol=1e-12)
    ra, rb = optimize(classic, report_tolerance=False), optimize_cell(one).result
    assert ra.feasible and rb.feasible
    np.testing.assert_allclose(rb.x, ra.x, atol=1e-9)
    assert rb.distance == pytest.approx(ra.distance, abs=1e-9)


def test_tied_station_moves_with_its_parent(tray):
    problem = cell(tray)
    x = problem.start()
    _, before = problem.frames_at(x)
    y = x.copy()
    sl = problem.layout.slices[1]  # the input station's block
    y[sl] += [0.1, -0.05, 0.3]
    _, after = problem.frames_at(y)
    np.testing.assert_allclose(tf.invert(before[0]) @ before[2], tf.invert(after[0]) @ after[2], atol=1e-12)
    assert not np.allclose(before[2], after[2])
    np.testing.assert_allclose(after[1], before[1], atol=1e-15)  # the output station stays


def test_cell_that_needs_the_base_moved(tray):
    """Two fixed stations, columns of 9 positions along world x: 0.6 .. 1.0 m and 0.3 .. 0.7 m
    from the start base, beyond the KR 6 R700's reach (~0.71 m to the wrist) from there; from a
    base moved towards them every pose is feasible."""
    s = tray.slot2box[:9]  # one 50 mm column of 9 positions along the station's y
    stations = [
        StationSpec("far", s, 0, _p([0.6, 0.0, 0.0], [-np.pi / 2, 0, 0]), ()),
        StationSpec("near", s, 0, _p([0.3, 0.2, 0.0], [-np.pi / 2, 0, 0]), ()),
    ]
    bounds = np.array([[-0.5, 0.8], [-0.5, 0.8], [-np.pi, np.pi]])
    problem = CellProblem(tray.robot, tray.tool, np.zeros(6), (0, 1, 3), bounds, stations)
    feasible, _, v, _ = exact_status(problem, problem.start())
    assert not feasible and (v[:9] > 0).sum() >= 3  # the far station is out of reach
    out = optimize_cell(problem)
    assert out.feasible and out.result.feasible
    assert out.base2world[0, 3] > 0.2
    # the exact check of the result, station by station, with the eight-branch transform
    from cellplace import kinematics as kin

    for C, st in zip(out.station2world, stations):
        T = tf.invert(out.base2world) @ C @ st.slot2station
        q = kin.ik(tray.robot, T, tray.tool)
        assert (q.status[:, st.configuration] != kin.OUT_OF_REACH).all()
        assert tray.robot.within_limits(q.q[:, st.configuration]).all()
    assert feasible_many(problem, out.result.x[None])[0]
    assert not feasible_many(problem, problem.start()[None])[0]


def test_cell_fd_gradients_agree_with_the_analytic_ones(tray):
    """The problem's own finite-difference mode (``gradients="fd"``) against the analytic chain."""
    analytic = cell(tray, configs=(0, 2, 0))
    fd = cell(tray, configs=(0, 2, 0))
    fd.gradients = "fd"
    x = analytic.start() + 0.02 * np.sin(np.arange(analytic.n_vars) + 0.5)
    a, _ = analytic.evaluate(x, smoothing=1e-3)
    b, _ = fd.evaluate(x, smoothing=1e-3, reference=a.q)
    np.testing.assert_allclose(b.dq, a.dq, atol=2e-5)
    np.testing.assert_allclose(b.dv, a.dv, atol=2e-5)
    assert "input, output, fixture" in repr(analytic)
