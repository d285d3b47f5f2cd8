"""Cell constraints a designer states in a minute: table, keep-out around axis 1, floor clearance.

* **Footprint**: the box's positions' extent in the box frame plus ``margin`` (a rectangle in
  the box's xy, from the lowest to the highest position in z: 8 corners), projected onto the
  world xy plane. Its convex hull must lie **inside the table** (a convex polygon in the
  world xy plane: every corner on the inner side of every edge, ``n_e . P - h_e >= 0``,
  linear in the corners) and **outside the keep-out disc** (radius R around axis 1, in the
  world through ``base2world``): the signed distance of the axis from the hull at least R
  (C^1 outside the hull; inside it minus the distance to the nearest edge line).
* **Floor clearance**: the elbow (the origin of DH frame 2, on axis 3, from the link frames)
  and the wrist centre (from the pose) at least ``clearance`` above the world plane
  ``z = floor`` at every pose.

Every row is ``g >= 0`` in units of the robot's reach, with its analytic Jacobian through
the layout's tangents (the corners and the WCP) and, for the elbow, through ``dq``.
:meth:`CellLimits.slacks` evaluates the same quantities exactly for the checks (m), for
many candidate frames at once.

Cells of several stations (:class:`StationLimits`, for :mod:`cellplace.optimize.cell`): the
same families per station with the base free to move (the keep-out's axis and the elbow
move with it), the design keys, and the stations kept apart: :func:`separation`, the
separating-axis gap of two footprints' convex hulls (a lower bound of their distance, its
gradient by the envelope theorem), checked exactly by :func:`exact_separation`.

Pure math, SI units; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import transforms as tf
from ..robot import link_frames
from .constraints import _Constraint, _with_t

#: the smooth rows ask this much more (m) than the exact check, so a solver's last digits pass it
CELL_EPS = 1e-6

__all__ = [
    "CELL_EPS",
    "CellLimits",
    "CellRows",
    "StationLimits",
    "convex_polygon",
    "exact_separation",
    "footprint_corners",
    "separation",
    "signed_distance",
]


def convex_polygon(points):
    """``(E, 2)`` vertices counter-clockwise, or None if ``points`` are not a convex polygon
    (at least three vertices, no repeated or collinear consecutive ones)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if p.shape[0] < 3:
        return None
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    if area < 0:
        p = p[::-1]
    e = np.roll(p, -1, axis=0) - p
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    scale = np.max(np.linalg.norm(e, axis=1)) ** 2
    if abs(area) <= 0 or np.any(cross <= 1e-12 * scale):
        return None
    return p


def footprint_corners(positions, margin):
    """The 8 corners ``(8, 3)`` (box frame, m) of the positions' extent ``(P, 3)`` plus ``margin``
    in x and y (z from the lowest to the highest position)."""
    lo = positions.min(axis=0) - [margin, margin, 0.0]
    hi = positions.max(axis=0) + [margin, margin, 0.0]
    return np.array(
        [[x, y, z] for z in (lo[2], hi[2]) for x, y in ((lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1]))]
    )


def _hull(p):
    """Indices of the convex hull of ``p`` ``(n, 2)``, counter-clockwise (monotone chain)."""
    order = np.lexsort((p[:, 1], p[:, 0]))

    def cross(o, a, b):
        return (p[a, 0] - p[o, 0]) * (p[b, 1] - p[o, 1]) - (p[a, 1] - p[o, 1]) * (p[b, 0] - p[o, 0])

    lower, upper = [], []
    for i in order:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], i) <= 1e-18:
            lower.pop()
        lower.append(i)
    for i in order[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], i) <= 1e-18:
            upper.pop()
        upper.append(i)
    return lower[:-1] + upper[:-1]


def signed_distance(c, p):
    """Signed distance ``d`` of the point ``c`` (2,) from the convex hull of ``p`` ``(n, 2)``
    (> 0 outside, < 0 inside) and its gradient with respect to the points ``(n, 2)``.

    Outside: the distance to the nearest hull edge (point-segment, parameter t clamped):
    ``dd/dA = -(1 - t) u``, ``dd/dB = -t u`` with u the unit vector from the nearest point to
    c (the envelope theorem). Inside: minus the distance to the nearest edge line."""
    h = _hull(p)
    grad = np.zeros_like(p)
    if len(h) < 2:
        diff = c - p[h[0]]
        d = float(np.hypot(*diff))
        grad[h[0]] = -diff / max(d, 1e-300)
        return d, grad
    A = p[h]
    B = p[np.roll(h, -1)]
    e = B - A
    L2 = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
    w = c - A
    t = np.clip(np.einsum("ij,ij->i", w, e) / L2, 0.0, 1.0)
    near = A + t[:, None] * e
    dist = np.linalg.norm(c - near, axis=1)
    L = np.sqrt(L2)
    s = (e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0]) / L  # > 0: c on the inner (left) side of the edge
    inside = len(h) >= 3 and bool(np.all(s > 0))
    if not inside:
        k = int(np.argmin(dist))
        u = (c - near[k]) / max(dist[k], 1e-300)
        grad[h[k]] += -(1 - t[k]) * u
        grad[h[(k + 1) % len(h)]] += -t[k] * u
        return float(dist[k]), grad
    k = int(np.argmin(s))
    ek, wk, Lk, sk = e[k], w[k], L[k], s[k]
    ds_de = np.array([wk[1], -wk[0]]) / Lk - sk * ek / Lk**2
    ds_dw = np.array([-ek[1], ek[0]]) / Lk
    grad[h[(k + 1) % len(h)]] += -ds_de  # d = -s
    grad[h[k]] += ds_de + ds_dw
    return -float(sk), grad


def _segment_distance(c, A, B):
    """Distances ``(...)`` of ``c`` ``(..., 2)`` from the segments ``A``-``B`` ``(..., 2)``."""
    e = B - A
    L2 = np.maximum(np.sum(e * e, axis=-1), 1e-300)
    t = np.clip(np.sum((c - A) * e, axis=-1) / L2, 0.0, 1.0)
    return np.linalg.norm(c - (A + t[..., None] * e), axis=-1)


def _exact_clearance(c, P):
    """Signed-distance sign test, vectorised over M frames: ``P`` ``(M, n, 2)`` -> distance of c
    from the hull ``(M,)``, 0 where c lies inside (the exact check needs only ``>= R``):
    outside the hull the nearest of all point pairs' segments is the nearest hull edge; c is
    inside iff it lies in one of the triangles of three points (Caratheodory)."""
    n = P.shape[1]
    i, j = np.triu_indices(n, 1)
    d = _segment_distance(c, P[:, i], P[:, j]).min(axis=1)
    a, b, k = np.array([(a, b, k) for a in range(n) for b in range(a + 1, n) for k in range(b + 1, n)]).T
    pa, pb, pk = P[:, a] - c, P[:, b] - c, P[:, k] - c

    def cr(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    s1, s2, s3 = cr(pa, pb), cr(pb, pk), cr(pk, pa)
    inside = (((s1 > 0) & (s2 > 0) & (s3 > 0)) | ((s1 < 0) & (s2 < 0) & (s3 < 0))).any(axis=1)
    return np.where(inside, 0.0, d)


@dataclass(frozen=True, eq=False)
class CellLimits:
    """The cell constraints (m; None = not asked for): ``table`` ``(E, 2)`` a convex polygon in
    the world xy plane (counter-clockwise), ``keepout`` the radius around axis 1, ``floor``
    the world z of the plane and ``clearance`` above it; ``corners`` ``(8, 3)`` the footprint
    in the box frame; ``base2world`` (4, 4)."""

    corners: np.ndarray
    base2world: np.ndarray
    table: np.ndarray | None = None
    keepout: float | None = None
    floor: float | None = None
    clearance: float = 0.0

    @property
    def axis_xy(self):
        """Where axis 1 meets the world xy plane (its direction is the world z, checked on loading)."""
        return self.base2world[:2, 3]

    def _table_normals(self):
        p = self.table
        e = np.roll(p, -1, axis=0) - p
        n = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]  # inward (CCW)
        return n, np.einsum("ij,ij->i", n, p)

    # -- exact (checks) -------------------------------------------------------------------
    def slacks(self, C, theta, wcp_world_z, robot):
        """Exact slacks (m) for box frames ``C`` ``(M, 4, 4)`` and the poses' DH angles ``theta``
        ``(M, N, 6)`` and WCP heights ``(M, N)``: a dict of ``table`` ``(M,)`` (the smallest
        corner-inside-edge distance), ``keepout`` ``(M,)`` (hull distance minus R, the hull
        distance 0 with the axis inside), ``elbow``, ``wcp`` ``(M, N)`` (height above the
        floor minus the clearance); only the keys asked for."""
        C = np.asarray(C, dtype=float).reshape(-1, 4, 4)
        out = {}
        P = np.einsum("mij,nj->mni", C[:, :3, :3], self.corners) + C[:, None, :3, 3]  # (M, 8, 3)
        if self.table is not None:
            n, h = self._table_normals()
            out["table"] = (np.einsum("ej,mnj->mne", n, P[..., :2]) - h).min(axis=(1, 2))
        if self.keepout is not None:
            out["keepout"] = _exact_clearance(self.axis_xy, P[..., :2]) - self.keepout
        if self.floor is not None:
            out["elbow"] = self.elbow_z(robot, theta) - self.floor - self.clearance
            out["wcp"] = np.asarray(wcp_world_z) - self.floor - self.clearance
        return out

    def elbow_z(self, robot, theta):
        """World z (m) of the elbow (origin of DH frame 2, on axis 3) for DH angles ``(..., 6)``."""
        p = link_frames(robot, theta)[..., 2, :3, 3]
        return p @ self.base2world[2, :3] + self.base2world[2, 3]

    def ok(self, C, theta, wcp_world_z, robot, tol=1e-9):
        """``(M,)`` bool: every slack of :meth:`slacks` ``>= -tol``."""
        s = self.slacks(C, theta, wcp_world_z, robot)
        M = np.asarray(C).reshape(-1, 4, 4).shape[0]
        ok = np.ones(M, dtype=bool)
        for v in s.values():
            v = np.asarray(v).reshape(M, -1)
            ok &= (v >= -tol).all(axis=1)
        return ok

    # -- smooth rows (optimiser) ---------------------------------------------------------
    def rows(self, problem, res, x):
        """``g (R,)`` (>= 0 feasible, units of the robot's reach) and the Jacobian ``(R, k)``."""
        reach = max(problem.robot.reach, 1e-3)
        lay = problem.layout
        frames = lay.block_frames(x)
        C = lay.frame(x, frames)
        gs, js = [], []
        angles = lay.angles is not None  # per-pose tool angles: sparse rows with the angles' columns
        per = []  # per block of rows: the pose of each row and its angle derivative, or None (the box's)
        if self.table is not None or self.keepout is not None:
            P = self.corners @ C[:3, :3].T + C[:3, 3]  # (8, 3) world
            dP = lay.tangents(x, self.corners, np.eye(3), frames)[0]  # (k, 8, 3) world
            if self.table is not None:
                n, h = self._table_normals()
                gs.append((P[:, :2] @ n.T - h - CELL_EPS).ravel() / reach)  # (8 * E,)
                js.append(np.einsum("knj,ej->kne", dP[..., :2], n).reshape(dP.shape[0], -1).T / reach)
                per.append(None)
            if self.keepout is not None:
                d, grad = signed_distance(self.axis_xy, P[:, :2])
                gs.append(np.array([(d - self.keepout - CELL_EPS) / reach]))
                js.append(np.einsum("nj,knj->k", grad, dP[..., :2])[None] / reach)
                per.append(None)
        if self.floor is not None:
            frames_dh = link_frames(problem.robot, res.theta)  # (N, 8, 4, 4)
            pe = frames_dh[:, 2, :3, 3]
            z_row = self.base2world[2, :3]
            ze = pe @ z_row + self.base2world[2, 3]
            # d pe = sum over joints 1, 2 of z_j x (pe - o_j) dtheta_j; dtheta = joint_map dq
            dq = res.dq if res.dq is not None else np.zeros((lay.frame_size,) + res.q.shape)  # values only
            dth = dq @ problem.robot.joint_map.T  # (k, N, 6)
            dze, dze_a = 0.0, 0.0
            diag = getattr(res, "diag", None) if angles else None
            dth_a = None if diag is None else diag.dq @ problem.robot.joint_map.T  # (N, 6): each pose's own angle
            for j in (0, 1):
                zj = frames_dh[:, j, :3, 2]
                vj = np.cross(zj, pe - frames_dh[:, j, :3, 3]) @ z_row  # (N,)
                dze = dze + vj[None] * dth[..., j]
                if dth_a is not None:
                    dze_a = dze_a + vj * dth_a[:, j]
            n = res.q.shape[0]
            gs.append((ze - self.floor - self.clearance - CELL_EPS) / reach)
            js.append(np.asarray(dze).T / reach)
            per.append((np.arange(n), np.broadcast_to(np.asarray(dze_a) / reach, (n,))))
            # the wrist centres in the box frame: turned by the pose's tool angle where it has one
            wcp_box = (
                problem._wcp_in_box
                if not angles
                else (problem._flange2box(x) @ problem.robot.geometry.B6_inv)[:, :3, 3]
            )
            wcp = wcp_box @ C[:3, :3].T + C[:3, 3]
            dw = lay.tangents(x, wcp_box, np.eye(3), frames)[0]  # (k, N, 3) world
            gs.append((wcp[:, 2] - self.floor - self.clearance - CELL_EPS) / reach)
            js.append(dw[..., 2].T / reach)
            if angles:  # the centre turns about the TCP z with the pose's angle (ToolAngleFreedom.tangents)
                from .toolaxis import ToolAngleFreedom

                tcp = C @ problem.slot2box @ _rz(problem, x)  # (N, 4, 4) world: the turned TCP frames
                aw, _ = ToolAngleFreedom.tangents(tcp, wcp)
                per.append((np.arange(n), aw[:, 2] / reach))
            else:
                per.append(None)
        if not gs:
            if angles:
                from scipy import sparse

                return np.zeros(0), sparse.csr_matrix((0, lay.size))
            return np.zeros(0), np.zeros((0, lay.size))
        if angles:
            from scipy import sparse

            blocks = [
                problem.jacobian(J, None) if pp is None else problem.jacobian(J, pp[0], pp[1]) for J, pp in zip(js, per)
            ]
            return np.concatenate(gs), sparse.vstack(blocks, format="csr")
        return np.concatenate(gs), np.vstack(js)


def _rz(problem, x):
    """``Rz(psi)`` ``(N, 4, 4)`` of the per-pose tool angles of ``x``."""
    from .toolaxis import rz

    return rz(problem.pose_angles(x))


@dataclass(frozen=True)
class CellRows(_Constraint):
    """The cell constraints (:meth:`CellLimits.rows`) as a constraint object for the phases."""

    screen: float = np.inf

    def values(self, problem, res, x, epigraph=False):
        g, J = problem.cell.rows(problem, res, np.asarray(x, dtype=float)[: problem.n_vars])
        return g, _with_t(J, 0.0, epigraph)


# --------------------------------------------------------------------------------------
# cells of several stations (cellplace.optimize.cell): the same families per station, the
# base free to move, the design keys, and the stations kept apart


def _perp(e):
    """``(..., 2)`` the right-hand normal ``(e_y, -e_x)`` (outward for a counter-clockwise edge)."""
    return np.stack([e[..., 1], -e[..., 0]], axis=-1)


def separation(A, B):
    """The separating-axis gap of the convex hulls of ``A`` ``(n, 2)`` and ``B`` ``(m, 2)`` and
    its gradients ``(n, 2)``, ``(m, 2)``.

    ``gap = max over the hull edges of both (outward unit normal u, at vertex a) of
    min_b u . (b - a)``: > 0 the hulls are disjoint and the gap is a lower bound of their
    distance (equal to it unless the nearest features are two vertices), <= 0 they overlap
    (minus the depth of the overlap). Piecewise smooth: the gradient of the active edge
    and point (the envelope theorem), ``u = perp(e) / |e|`` differentiated through the
    edge's ends."""
    best = None
    for P, Q, flip in ((A, B, False), (B, A, True)):
        h = _hull(P)
        if len(h) < 2:
            continue
        a = P[h]
        e = P[np.roll(h, -1)] - a
        L = np.maximum(np.linalg.norm(e, axis=1), 1e-300)
        u = _perp(e) / L[:, None]
        proj = np.einsum("ej,mj->em", u, Q) - np.einsum("ej,ej->e", u, a)[:, None]  # (E, m)
        jq = np.argmin(proj, axis=1)
        vals = proj[np.arange(len(h)), jq]
        k = int(np.argmax(vals))
        if best is None or vals[k] > best[0]:
            best = (float(vals[k]), flip, h[k], h[(k + 1) % len(h)], int(jq[k]), a[k], e[k], L[k], u[k], Q[jq[k]])
    gA, gB = np.zeros_like(A), np.zeros_like(B)
    if best is None:  # both degenerate (a single point each): the distance of the points
        d = B[0] - A[0]
        n = float(np.hypot(*d))
        gB[0], gA[0] = d / max(n, 1e-300), -d / max(n, 1e-300)
        return n, gA, gB
    gap, flip, i0, i1, jq, a, e, L, u, q = best
    w = q - a
    du_de_w = _perp_T(w) / L - e * float(u @ w) / L**2  # (du/de)^T w
    gP, gQ = (gB, gA) if flip else (gA, gB)
    gQ[jq] += u
    gP[i0] += -u - du_de_w
    gP[i1] += du_de_w
    return gap, gA, gB


def _perp_T(w):
    """The transpose of :func:`_perp`'s matrix applied to ``w``: ``(-w_y, w_x)``."""
    return np.array([-w[1], w[0]])


def exact_separation(A, B):
    """``(M,)`` exact distance of the convex hulls of ``A`` ``(M, n, 2)`` and ``B`` ``(M, m, 2)``,
    <= 0 where they overlap (then minus a lower bound of the overlap depth). Disjoint iff
    some direction separates them: the normals of every pair of points of either set
    include the hull edges'; the distance of disjoint hulls is the smallest vertex-segment
    distance (every pair of points, both ways). Vectorised over the M candidates."""
    gaps = []
    for P, Q in ((A, B), (B, A)):
        n = P.shape[1]
        i, j = np.triu_indices(n, 1)
        e = P[:, j] - P[:, i]  # (M, E, 2)
        L = np.linalg.norm(e, axis=-1)
        u = _perp(e) / np.maximum(L, 1e-300)[..., None]
        for s in (1.0, -1.0):
            us = s * u
            lo_q = np.einsum("mej,mqj->meq", us, Q).min(axis=2)
            hi_p = np.einsum("mej,mpj->mep", us, P).max(axis=2)
            gaps.append(np.where(L > 1e-12, lo_q - hi_p, -np.inf).max(axis=1))
    sat = np.max(gaps, axis=0)
    dist = []
    for P, Q in ((A, B), (B, A)):
        i, j = np.triu_indices(P.shape[1], 1)
        d = _segment_distance(Q[:, :, None, :], P[:, None, i], P[:, None, j])  # (M, q, E)
        dist.append(d.reshape(d.shape[0], -1).min(axis=1))
    return np.where(sat > 0, np.minimum(*dist), sat)


def _base_axes(p):
    """World rotation axes of a, b, c of ``Trans Rz(a) Ry(b) Rx(c)`` with parameters ``p`` (6,)."""
    ca, sa, cb, sb = np.cos(p[3]), np.sin(p[3]), np.cos(p[4]), np.sin(p[4])
    return {3: np.array([0.0, 0.0, 1.0]), 4: np.array([-sa, ca, 0.0]), 5: np.array([ca * cb, sa * cb, -sb])}


@dataclass(frozen=True, eq=False)
class StationLimits:
    """The cell constraints of a :class:`~cellplace.optimize.cell.CellProblem` (m, rad; None or 0
    = not asked for): per station its footprint ``corners`` ``(8, 3)`` (station frame);
    ``table``, ``keepout``, ``floor``/``clearance`` as :class:`CellLimits` (for every station,
    axis 1 through the moving base); ``gap``: every pair in ``pairs`` (station indices) at
    least this far apart (:func:`separation`); the design keys ``reach_margin``,
    ``min_elbow``, ``min_wrist`` (as :class:`~cellplace.optimize.problem.Problem`'s) at every pose."""

    corners: tuple
    table: np.ndarray | None = None
    keepout: float | None = None
    floor: float | None = None
    clearance: float = 0.0
    gap: float | None = None
    pairs: tuple = ()
    reach_margin: float = 0.0
    min_elbow: float = 0.0
    min_wrist: float = 0.0
    min_margin: float = 0.0

    @property
    def has_box(self):
        return self.table is not None or self.keepout is not None

    @property
    def has_design(self):
        return self.reach_margin > 0 or self.min_elbow > 0 or self.min_wrist > 0

    @property
    def active(self):
        return self.has_box or self.floor is not None or self.has_design or (self.gap is not None and bool(self.pairs))

    def subset(self, indices):
        """The limits of the stations ``indices`` alone (no separation)."""
        import dataclasses

        return dataclasses.replace(self, corners=tuple(self.corners[i] for i in indices), pairs=())

    def _design(self, robot):
        from types import SimpleNamespace

        return SimpleNamespace(
            robot=robot,
            min_margin=self.min_margin,
            reach_margin=self.reach_margin,
            min_elbow=self.min_elbow,
            min_wrist=self.min_wrist,
        )

    def _table_normals(self):
        return CellLimits(np.zeros((8, 3)), np.eye(4), table=self.table)._table_normals()

    # -- exact ------------------------------------------------------------------------------
    def exact(self, robot, B, S, wcp, res):
        """Per station ``(M, N_i)`` bool: every constraint holds (to 1e-9) for base frames ``B``
        ``(M, 4, 4)``, station frames ``S[i]`` ``(M, 4, 4)``, the world WCPs ``wcp[i]``
        ``(M, N_i, 3)`` and the stations' exact transforms ``res[i]`` (M x N_i poses); and a
        dict of the slacks (m, rad): ``table``, ``keepout``, ``elbow``, ``wcp``, ``design`` per
        station, ``separation`` per pair ``(M,)``."""
        M = B.shape[0]
        ok = [np.ones((M, w.shape[1]), dtype=bool) for w in wcp]
        slacks = {k: [None] * len(S) for k in ("table", "keepout", "elbow", "wcp", "design")}
        P = [np.einsum("mij,nj->mni", S[i][:, :3, :3], c) + S[i][:, None, :3, 3] for i, c in enumerate(self.corners)]
        for i in range(len(S)):
            n = wcp[i].shape[1]
            if n == 0:
                continue
            if self.table is not None:
                nrm, h = self._table_normals()
                s = (np.einsum("ej,mnj->mne", nrm, P[i][..., :2]) - h).min(axis=(1, 2))
                slacks["table"][i] = s
                ok[i] &= (s >= -1e-9)[:, None]
            if self.keepout is not None:
                s = _exact_clearance(B[:, None, :2, 3], P[i][..., :2]) - self.keepout
                slacks["keepout"][i] = s
                ok[i] &= (s >= -1e-9)[:, None]
            if self.floor is not None:
                theta = res[i].theta.reshape(M, n, 6)
                pe = link_frames(robot, theta)[..., 2, :3, 3]  # (M, n, 3) base frame
                ze = np.einsum("mj,mnj->mn", B[:, 2, :3], pe) + B[:, None, 2, 3]
                se = ze - self.floor - self.clearance
                sw = wcp[i][..., 2] - self.floor - self.clearance
                slacks["elbow"][i], slacks["wcp"][i] = se, sw
                ok[i] &= (se >= -1e-9) & (sw >= -1e-9)
            if self.has_design:
                from .tolerance import pose_slacks

                s = pose_slacks(self._design(robot), res[i])[:, 7:].min(axis=1).reshape(M, n)
                slacks["design"][i] = s
                ok[i] &= s >= 0
        slacks["separation"] = {}
        if self.gap is not None:
            for i, j in self.pairs:
                if ok[i].shape[1] == 0 or ok[j].shape[1] == 0:
                    continue
                d = exact_separation(P[i][..., :2], P[j][..., :2])
                slacks["separation"][(i, j)] = d - self.gap
                bad = (d < self.gap - 1e-9)[:, None]
                ok[i] &= ~bad
                ok[j] &= ~bad
        return ok, slacks

    # -- smooth rows ------------------------------------------------------------------------
    def rows(self, problem, res, x):
        """``g (R,)`` (>= 0 feasible, units of the robot's reach; sines for ``min_wrist``) and
        the Jacobian ``(R, k)`` through the base and station variables (and, with per-pose tool
        angles, a sparse one with their columns: :meth:`~cellplace.optimize.problem.Problem.jacobian`)."""
        robot = problem.robot
        reach = max(robot.reach, 1e-3)
        k = problem.layout.frame_size
        angles = problem.layout.angles is not None
        diag = getattr(res, "diag", None) if angles else None
        per = {}  # row block index -> (poses, derivative w.r.t. each pose's own angle)
        frames = problem.layout.block_frames(x)
        B = frames[0]
        base_block = problem.layout.blocks[0]
        bp = base_block.params(problem.layout.split(x)[0])
        axes = _base_axes(bp)
        bsl = problem.layout.slices[0]
        gs, js = [], []
        P, dP = [], []
        for i, c in enumerate(self.corners):
            S = problem.layout.station_frame(frames, i)
            P.append(c @ S[:3, :3].T + S[:3, 3])
            dP.append(problem.world_tangents(x, i, c, frames))  # (k, 8, 3)
        for i, sl in enumerate(problem.slices):
            if sl.stop == sl.start:
                continue
            if self.table is not None:
                n, h = self._table_normals()
                gs.append((P[i][:, :2] @ n.T - h - CELL_EPS).ravel() / reach)
                js.append(np.einsum("knj,ej->kne", dP[i][..., :2], n).reshape(k, -1).T / reach)
            if self.keepout is not None:
                d, grad = signed_distance(B[:2, 3], P[i][:, :2])
                J = np.einsum("nj,knj->k", grad, dP[i][..., :2])
                dc = -grad.sum(axis=0)  # d is invariant under moving axis and hull together
                for col, kk in zip(range(bsl.start, bsl.stop), base_block.free):
                    if kk < 2:
                        J[col] += dc[kk]
                gs.append(np.array([(d - self.keepout - CELL_EPS) / reach]))
                js.append(J[None] / reach)
        if self.floor is not None:
            fd = link_frames(robot, res.theta)  # (N, 8, 4, 4) base frame
            pe = fd[:, 2, :3, 3]
            z_row = B[2, :3]
            ze = pe @ z_row + B[2, 3]
            dq = res.dq if res.dq is not None else np.zeros((k,) + res.q.shape)
            dth = dq @ robot.joint_map.T
            dze = np.zeros((k, pe.shape[0]))
            for j in (0, 1):
                vj = np.cross(fd[:, j, :3, 2], pe - fd[:, j, :3, 3]) @ z_row
                dze += vj[None] * dth[..., j]
            world = pe @ B[:3, :3].T + B[:3, 3]
            for col, kk in zip(range(bsl.start, bsl.stop), base_block.free):
                if kk < 3:
                    dze[col] += 1.0 if kk == 2 else 0.0
                else:
                    dze[col] += np.cross(axes[kk], world - B[:3, 3])[:, 2]
            if diag is not None:  # the elbow moves with the pose's own angle through joints 1, 2
                dth_a = diag.dq @ robot.joint_map.T
                da = sum(np.cross(fd[:, j, :3, 2], pe - fd[:, j, :3, 3]) @ z_row * dth_a[:, j] for j in (0, 1))
                per[len(gs)] = (np.arange(pe.shape[0]), da / reach)
            gs.append((ze - self.floor - self.clearance - CELL_EPS) / reach)
            js.append(dze.T / reach)
            targets = problem._station_targets(x) if angles else None
            for i, sl in enumerate(problem.slices):
                if sl.stop == sl.start:
                    continue
                S = problem.layout.station_frame(frames, i)
                own = problem._wcp_in_station[i]
                if angles and problem.station_angles[i] is not None:  # the centres turned by the angles
                    from .toolaxis import ToolAngleFreedom

                    flange = targets[i] @ tf.invert(problem.tool)
                    own = (flange @ robot.geometry.B6_inv)[:, :3, 3]
                    tcp = S @ targets[i]  # (N_i, 4, 4) world
                    aw, _ = ToolAngleFreedom.tangents(tcp, own @ S[:3, :3].T + S[:3, 3])
                    per[len(gs)] = (np.arange(sl.start, sl.stop), aw[:, 2] / reach)
                w = own @ S[:3, :3].T + S[:3, 3]
                dw = problem.world_tangents(x, i, own, frames)
                gs.append((w[:, 2] - self.floor - self.clearance - CELL_EPS) / reach)
                js.append(dw[..., 2].T / reach)
        if self.gap is not None:
            for i, j in self.pairs:
                if (
                    problem.slices[i].stop == problem.slices[i].start
                    or problem.slices[j].stop == problem.slices[j].start
                ):
                    continue
                s, gA, gB = separation(P[i][:, :2], P[j][:, :2])
                J = np.einsum("nj,knj->k", gA, dP[i][..., :2]) + np.einsum("nj,knj->k", gB, dP[j][..., :2])
                gs.append(np.array([(s - self.gap - CELL_EPS) / reach]))
                js.append(J[None] / reach)
        if self.has_design:
            from .tolerance import DESIGN_EPS, _dr, _dsin5, workspace_radii

            shim = self._design(robot)
            if self.reach_margin > 0 or self.min_elbow > 0:
                r_hi, r_lo = workspace_radii(shim)
                r, dr = _dr(shim, res)
                if diag is not None:  # each pose's own angle: the same factor times its dcos_elbow
                    g = robot.geometry
                    da = (g.a2 * g.L3 / np.maximum(r, 1e-9)) * diag.dcos_elbow
                    poses = np.arange(r.shape[0])
                    per[len(gs)], per[len(gs) + 1] = (poses, -da / reach), (poses, da / reach)
                gs += [(r_hi - r) / reach, (r - r_lo) / reach]
                js += [-dr.T / reach, dr.T / reach]
            if self.min_wrist > 0:
                sg = np.sign(res.sin_q5)
                if diag is not None:
                    per[len(gs)] = (np.arange(res.q.shape[0]), sg * _dsin5(shim, res, diag.dq))
                gs.append(np.abs(res.sin_q5) - np.sin(self.min_wrist + DESIGN_EPS))
                js.append((sg[None] * _dsin5(shim, res)).T)
        if angles:
            from scipy import sparse

            if not gs:
                return np.zeros(0), sparse.csr_matrix((0, problem.n_vars))
            blocks = [problem.jacobian(J, *per[b]) if b in per else problem.jacobian(J, None) for b, J in enumerate(js)]
            return np.concatenate(gs), sparse.vstack(blocks, format="csr")
        if not gs:
            return np.zeros(0), np.zeros((0, k))
        return np.concatenate(gs), np.vstack(js)
