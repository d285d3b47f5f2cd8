"""The close pairs' wrist rows next to a straight wrist (cellplace/optimize/continuity.py
``_bend_weights``, ``MotionPairs.wrist_reg``, ``WRIST_REG``, ``WRIST_EPS``; issue 9 section 3).

The plain row of a close pair is ``u_a . u_b / sin^2 10 deg`` with the bend vector
``u = sin theta5 (cos theta4, sin theta4)``: ``sin theta5_a sin theta5_b / sin^2 10 deg`` times the
cosine of q4's swing. Next to a straight wrist it is nearly 0 whatever q4 swings, so a phase may end
with it violated by a sliver that is a 92 deg swing: tests/test_wrist_open.py's two-row wall with
both row kinds always on (``WRIST_Q6``, ``OPEN_WRIST``) and no lazy rows ends "no feasible frame
found" on a close-pair flip of q4 and q6 at q5 = 0.04 deg (the row -4e-5). The regularised row
``(u_a . u_b) w_a w_b``, ``w = 1 / sqrt(sin^2 theta5 + eps^2)``, has the same sign (the same feasible
set), is about the cosine of the swing wherever the wrist is bent by more than ``eps`` and about the
plain row below it. It comes on lazily (``missing_wrist_rows(..., reg=True)``, ``core._motion_phase``)
when a phase ends broken by a close-pair flip of a joint whose rows the problem has. No timing.

At q5 exactly 0 q4 and q6 are not functions of the frame (only their sum is): the check's verdict
of a pair changes across that point, so no row that is a continuous function of the frame can
tell it there; the regularised row is as smooth as ``u`` (a smooth function of ``u``), its
derivatives are tested by central differences at frames with q5 within 1e-6 of 0.
"""

import numpy as np
import pytest
from conftest import patched
from test_wrist_open import OPEN_WALL

from cellplace import continuity as ct
from cellplace.check import check
from cellplace.job import load_job
from cellplace.optimize import continuity as oc
from cellplace.optimize import optimize_job, problem_from_job
from cellplace.optimize.continuity import (
    KAPPA,
    WRIST_EPS,
    WRIST_SCALE,
    _chart_at,
    continuity_rows,
    missing_wrist_rows,
    with_wrist_rows,
)
from cellplace.units import MM

#: (WRIST_Q6, OPEN_WRIST, LAZY_WRIST, WRIST_REG): both row kinds always, the plain rows (the defect);
#: the same with the lazy rows (the regularised rows come on); the regularised rows always
RUNS = {
    "plain": (True, True, False, False),
    "lazy": (True, True, True, False),
    "reg": (True, True, False, True),
    "default": (False, False, True, False),
}


def with_flags(flags, fn):
    return patched(oc, dict(zip(("WRIST_Q6", "OPEN_WRIST", "LAZY_WRIST", "WRIST_REG"), flags)), fn)


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    path = tmp_path_factory.mktemp("wristreg") / "wall.yaml"
    path.write_text(OPEN_WALL, encoding="utf-8")
    return load_job(path)


@pytest.fixture(scope="module")
def results(wall):
    return {k: with_flags(f, lambda: optimize_job(wall, report_tolerance=False)) for k, f in RUNS.items()}


def test_defaults():
    assert (oc.WRIST_Q6, oc.OPEN_WRIST, oc.LAZY_WRIST, oc.WRIST_REG) == RUNS["default"]
    assert WRIST_EPS == pytest.approx(np.sin(ct.FLIP_Q5), rel=1e-15)


def _wrist_block(problem, res):
    """The slice of the close pairs' wrist rows in :func:`continuity_rows` (after chart and travel)."""
    nj = len(_chart_at(problem, res.q)[0])
    e = problem.motion.close.shape[0]
    nw = 2 if (oc.WRIST_Q6 or problem.motion.wrist_q6) else 1
    start = problem.n_poses * nj + e * nj
    return slice(start, start + nw * e)


def test_plain_rows_end_a_sliver_off_a_flip(wall, results):
    """The defect: every pose feasible, one break, a flip of q4 and q6 on a close pair next to a
    straight wrist, where the plain rows are violated by less than 1e-4."""
    r = results["plain"]
    assert not r.feasible
    v = check(wall, box2world=r.frame)
    assert v.all_feasible and not v.continuous
    (event,) = v.motion.events
    assert event.kind == "flip" and event.joints == (3, 5) and min(event.travel) > ct.FLIP_SWING
    problem = with_wrist_rows(problem_from_job(wall), q6=True, open=True)
    assert (event.a, event.b) in {tuple(p) for p in problem.motion.close.tolist()}  # a close pair
    res = problem.evaluate(r.x)[0]
    th5 = problem.robot.theta_from_q(res.q)[:, 4]
    assert min(abs(th5[event.a]), abs(th5[event.b])) < 0.1 * ct.DEG
    g = continuity_rows(problem, res, derivatives=False)[0][_wrist_block(problem, res)]
    assert -1e-4 < g.min() < 0  # a sliver
    # the regularised rows at the same point: the same signs, and the pair's rows still small (the
    # wrist straight at one end: nothing continuous can say more there), so the gain is elsewhere
    reg = with_wrist_rows(problem, reg=True)
    gr = continuity_rows(reg, res, derivatives=False)[0][_wrist_block(reg, res)]
    np.testing.assert_array_equal(np.sign(gr), np.sign(g))
    # with the lazy rows on the check asks for the regularised rows there, and for nothing without ``reg``
    want = with_flags(RUNS["lazy"], lambda: missing_wrist_rows(problem_from_job(wall), r.x, reg=True))
    assert want == (False, False, True)
    assert with_flags(RUNS["lazy"], lambda: missing_wrist_rows(problem_from_job(wall), r.x)) == (False, False)
    assert with_flags(RUNS["plain"], lambda: missing_wrist_rows(problem_from_job(wall), r.x, reg=True)) == (False,) * 3


def test_lazy_regularised_rows_give_one_motion(wall, results):
    """With the lazy rows the phase runs once more from the same start with the regularised rows:
    one motion, confirmed by ``check``; the same frame, bit for bit, as with them always on."""
    r = results["lazy"]
    assert r.feasible and r.success
    assert check(wall, box2world=r.frame).ok
    names = [p["phase"] for p in r.phases]
    assert names[-2:] == ["nearest", "nearest (regularised wrist rows)"]
    np.testing.assert_array_equal(r.x, results["reg"].x)
    assert check(wall, box2world=results["reg"].frame).ok
    # the defaults never reach it here (q4's rows, the open-step rows lazily): as before
    d = results["default"]
    assert d.feasible and check(wall, box2world=d.frame).ok
    assert d.distance == pytest.approx(69.8 * MM, abs=0.05 * MM)
    assert not any("regularised" in p["phase"] for p in d.phases)
    assert r.distance < d.distance + 10 * MM


def test_regularised_rows_by_hand():
    """``(u_a . u_b - KAPPA) w_a w_b`` per close pair (q4's, then q6's), at seeded random joints
    (some wrists within 1e-6 of straight): the sign of the plain row, at most 1, the cosine of the
    swing once both wrists are bent by 60 deg or more (within 5 %), the plain row next to straight
    (within 1 %)."""
    from cellplace.optimize.continuity import _bend_vectors, _bend_weights

    rng = np.random.default_rng(7)
    n = 40
    theta = rng.uniform(-np.pi, np.pi, (n, 6))
    theta[:, 4] = rng.uniform(-np.pi, np.pi, n)
    theta[:8, 4] = rng.uniform(-1e-6, 1e-6, 8)
    theta[8:16, 4] = rng.uniform(np.radians(60), np.radians(120), 8)
    theta[16:24, 4] = rng.uniform(-np.radians(0.5), np.radians(0.5), 8)
    u, s5, c5, cj, sj = _bend_vectors(theta, np.array([3, 5]))
    w = _bend_weights(s5[:, 0], c5[:, 0], WRIST_EPS)
    np.testing.assert_allclose(w, 1 / np.sqrt(np.sin(theta[:, 4]) ** 2 + np.sin(ct.FLIP_Q5) ** 2), rtol=1e-14)
    a, b = rng.integers(0, n, 200), rng.integers(0, n, 200)
    plain = np.einsum("eji,eji->je", u[a], u[b])
    reg = plain * (w[a] * w[b])
    assert np.all(np.abs(reg) <= 1.0)
    nz = np.abs(plain) > 1e-300
    assert np.array_equal(np.sign(reg[nz]), np.sign(plain[nz]))
    both_bent = (np.arange(n) >= 8) & (np.arange(n) < 16)
    sel = both_bent[a] & both_bent[b]
    assert sel.sum() >= 5
    swing = theta[b][:, [3, 5]] - theta[a][:, [3, 5]]
    np.testing.assert_allclose(reg[:, sel], np.cos(swing[sel]).T, atol=0.05)
    near = (np.arange(n) >= 16) & (np.arange(n) < 24)
    sel = near[a] & near[b]
    assert sel.sum() >= 1
    np.testing.assert_allclose(reg[:, sel], plain[:, sel] / WRIST_SCALE, rtol=0.01)


def _straighten(problem, x, pose, tol=1e-7):
    """A frame near ``x`` where ``pose``'s wrist is straight within ``tol`` (``|sin theta5|``):
    Newton's least-norm steps on the bend vector ``u`` (a smooth function of the frame)."""
    r = problem.robot

    def bend(xx):
        th = r.theta_from_q(problem.evaluate(xx, derivatives=False)[0].q)[pose]
        return np.sin(th[4]) * np.array([np.cos(th[3]), np.sin(th[3])])

    for _ in range(20):
        u = bend(x)
        if np.hypot(*u) < tol:
            return x
        h = 1e-7
        J = np.stack([(bend(x + h * e) - bend(x - h * e)) / (2 * h) for e in np.eye(x.size)], -1)
        x = x - np.linalg.lstsq(J, u, rcond=None)[0]
    raise AssertionError("no straight wrist found")


@pytest.mark.parametrize("q6", [False, True])
def test_regularised_rows_jacobian_against_central_differences_next_to_straight(wall, results, q6):
    """The regularised rows' Jacobian in the frame by central differences, at seeded random frames
    around the defect's end and at frames where pose 4's wrist is within 1e-6 of straight (the
    wrist rows only: q4 and q6 themselves jump there, so do the open-step rows of the row change,
    and q5's chart row has the branch's kink); the screened rows' Jacobian the same bits."""
    from test_optimize_continuity import central_rows

    problem = with_wrist_rows(problem_from_job(wall), q6=q6, reg=True)
    x0 = results["plain"].x
    rng = np.random.default_rng(19)
    xs = [x0 + rng.uniform(-0.5, 0.5, 3) * MM for _ in range(3)]
    straight = _straighten(problem, x0, 4)
    xs += [straight, straight + rng.uniform(-1, 1, 3) * 1e-8]
    seen = []
    for x in xs:
        res = problem.evaluate(x)[0]
        s5 = abs(np.sin(problem.robot.theta_from_q(res.q)[4, 4]))
        seen.append(s5)
        g, J = continuity_rows(problem, res)
        blk = _wrist_block(problem, res)
        fd = central_rows(problem, x, res, h=1e-8)[blk]
        np.testing.assert_allclose(J[blk], fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max()))
        assert np.abs(J[blk]).max() > 1.0  # the rows move with the frame
        for rows in (np.arange(blk.start, blk.stop), rng.permutation(g.size)[:9]):
            g2, J2 = continuity_rows(problem, res, rows=rows)
            assert np.array_equal(g, g2) and np.array_equal(J[rows], J2)
    assert min(seen) < 1e-6 and max(seen) > 1e-4  # straight within 1e-6 and not


def test_regularised_rows_derivatives_in_the_joints_through_straight(wall):
    """Central differences in the joints (``dq`` the identity), wrists within 1e-6 of straight on
    both sides of 0 (the rows are smooth through theta5 = 0: functions of the bend vectors)."""
    problem = with_wrist_rows(problem_from_job(wall), q6=True, reg=True)
    r = problem.robot
    n = problem.n_poses
    rng = np.random.default_rng(23)
    q = 0.5 * (r.lower + r.upper) + rng.uniform(-0.3, 0.3, (n, 6))
    q[:, 4] = rng.uniform(-0.3, 0.3, n)
    q[[1, 4, 6], 4] = (4e-7, -7e-7, 2e-9)

    class Res:
        pass

    def at(qq, derivatives):
        res = Res()
        res.q, res.dq = qq, (np.eye(n * 6).reshape(n * 6, n, 6) if derivatives else None)
        return res

    res = at(q, True)
    g, J = continuity_rows(problem, res)
    blk = _wrist_block(problem, res)
    h = 1e-8
    fd = np.empty((blk.stop - blk.start, n * 6))
    for i in range(n * 6):
        e = np.zeros(n * 6)
        e[i] = h
        gp = continuity_rows(problem, at(q + e.reshape(n, 6), False), derivatives=False)[0][blk]
        gm = continuity_rows(problem, at(q - e.reshape(n, 6), False), derivatives=False)[0][blk]
        fd[:, i] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(J[blk], fd, rtol=1e-6, atol=1e-7)
    # the q5 columns of a straight wrist's rows are not 0: the row sees the bend coming on
    cols = np.arange(n) * 6 + 4
    assert np.abs(J[blk][:, cols[[1, 4, 6]]]).max() > 0.1


def test_regularised_rows_with_a_tolerance(wall, results):
    """Under a requested tolerance the rows keep the allowances ``A_a B_b + B_a A_b + A_a A_b`` off
    ``u_a . u_b`` (held fixed) before the weights; the Jacobian is that of the row with the allowances
    held fixed (central differences; as the plain rows' is), not the row's without them: the weights
    move with the frame, so ``d((dot - allow) w_a w_b)`` has the allowances' share ``-allow d(w_a w_b)``."""
    problem = with_wrist_rows(problem_from_job(wall), reg=True)
    res = problem.evaluate(results["plain"].x)[0]
    n = problem.n_poses
    rng = np.random.default_rng(29)
    A, B = rng.uniform(0, 0.01, n), np.abs(np.sin(problem.robot.theta_from_q(res.q)[:, 4]))
    g0, J0 = continuity_rows(problem, res)
    g1, J1 = continuity_rows(problem, res, wrist_allow=(A, B))
    blk = _wrist_block(problem, res)
    a, b = problem.motion.close.T
    w = 1 / np.sqrt(B**2 + WRIST_EPS**2)
    want = g0[blk] - (A[a] * B[b] + B[a] * A[b] + A[a] * A[b]) * w[a] * w[b]
    np.testing.assert_allclose(g1[blk], want, rtol=1e-12, atol=1e-15)
    x = results["plain"].x
    h = 1e-7
    fd = np.empty((blk.stop - blk.start, x.size))
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        rp, rm = (problem.evaluate(x + s * e, derivatives=False, reference=res.q)[0] for s in (1, -1))
        gp = continuity_rows(problem, rp, derivatives=False, wrist_allow=(A, B))[0][blk]
        gm = continuity_rows(problem, rm, derivatives=False, wrist_allow=(A, B))[0][blk]
        fd[:, i] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(J1[blk], fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max()))
    assert np.abs(J1[blk] - J0[blk]).max() > 1e-3  # the allowances' share of the weights' derivative
    rest = np.ones(J0.shape[0], dtype=bool)
    rest[blk] = False
    np.testing.assert_array_equal(J1[rest], J0[rest])  # the other blocks as without the tolerance
    assert KAPPA == 0.0


def test_regularised_rows_with_per_pose_tool_angles(write_file):
    """Per-pose tool angles (an off-axis ``tool_axis: free``): the regularised rows' frame and angle
    columns (sparse) against central differences."""
    from conftest import weiss_with_limits
    from test_toolaxis_motion import JOB, OFFSET_TOOL, _fd_jacobian

    write_file("tight.yaml", weiss_with_limits([-180] * 5 + [-20], [180] * 5 + [20]))
    text = JOB.format(axis="free", tool=OFFSET_TOOL, x=350, y=-125, z=0, a=70, k=3, m=4, extra="")
    base = problem_from_job(load_job(write_file("job.yaml", text)))
    problem = with_wrist_rows(base, q6=True, open=True, reg=True)
    rng = np.random.default_rng(5)
    x = problem.start().copy()
    x[:3] = (0.6, -0.1, 0.02)
    sl = problem.layout.angle_slice
    x[sl] = x[sl] + rng.uniform(-0.3, 0.3, x[sl].shape)
    res, _ = problem.evaluate(x)
    g, J = continuity_rows(problem, res)
    assert not isinstance(J, np.ndarray)

    def rows(xx):
        r = problem.evaluate(xx, derivatives=False, reference=res.q)[0]
        return continuity_rows(problem, r, derivatives=False)[0]

    dense = J.toarray()
    np.testing.assert_allclose(dense, _fd_jacobian(rows, x), atol=2e-5)
    blk = _wrist_block(problem, res)
    assert np.abs(dense[blk][:, sl]).max() > 1e-3  # the angles move the rows
    # the plain rows differ (another scale), the other blocks are the same bits
    plain = with_wrist_rows(base, q6=True, open=True)
    g0 = continuity_rows(plain, res, derivatives=False)[0]
    np.testing.assert_array_equal(
        np.delete(g, np.arange(blk.start, blk.stop)), np.delete(g0, np.arange(blk.start, blk.stop))
    )
    assert not np.allclose(g[blk], g0[blk])


def test_the_regularised_rows_come_on_for_a_sliver_only(wall):
    """``_sliver``: a close-pair flip whose plain rows hold but for at most ``WRIST_SLIVER`` (the
    defect: a 92 deg swing next to a straight wrist) gets the regularised rows; one that breaks them
    plainly (a phase that stopped short: a 120 deg swing with the wrist bent by 3 deg) does not; q6's
    swing counts only with its rows on."""
    from cellplace.optimize.continuity import WRIST_SLIVER, _sliver

    r = problem_from_job(wall).robot
    assert WRIST_SLIVER == 1e-2

    def at(s5_deg, swing4, swing6):
        q = np.zeros((2, 6))
        q[:, 4] = np.radians(s5_deg)
        q[1, 3], q[1, 5] = np.radians(swing4), np.radians(swing6)
        return q

    def event(joints):
        return ct.Event("flip", 0, 1, joints, (0.0,) * len(joints), "")

    row = np.sin(np.radians(3.0)) ** 2 * np.cos(np.radians(92.0)) / WRIST_SCALE
    assert -WRIST_SLIVER < row < 0
    assert _sliver(r, at(3.0, 92.0, -92.0), event((3, 5)), has_q6=True)
    assert not _sliver(r, at(3.0, 120.0, -92.0), event((3, 5)), has_q6=True)
    assert _sliver(r, at(3.0, 92.0, -150.0), event((3, 5)), has_q6=False)  # q6 without its rows: not counted
    assert not _sliver(r, at(3.0, 92.0, -150.0), event((3, 5)), has_q6=True)
    assert not _sliver(r, at(3.0, 0.0, -150.0), event((5,)), has_q6=False)  # no rows of that joint
