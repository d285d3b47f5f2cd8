"""A proof that no feasible frame lies within a given distance of C0 (``nearest``'s early exit).

After the local method from C0 found a feasible frame at weighted distance ``d*``, the
global stage of :func:`cellplace.optimize.multistart.optimize_global` can only improve on
it with a feasible frame nearer than ``d*``. :func:`nothing_within` tries to prove that no
frame the bounds allow within ``r`` (a little less than ``d*``) of C0 is feasible; if it
succeeds, the run from C0 is within ``d* - r`` of the nearest frame and the global stage
is skipped (its record says why).

**The necessary condition** (the enclosing-ball argument of :mod:`cellplace.certificates`):
every wrist centre (WCP) the robot reaches in the configuration lies within ``R_s`` of
the shoulder-height point ``O1`` on axis 1 (:attr:`cellplace.certificates.Shell.R_s`,
joint 3's limits and the margin included). The box moves rigidly: pose i's WCP is
``t + R w_i`` (world frame; ``t`` the box origin, ``R`` its rotation, ``w_i`` the WCP in
the box frame), so a feasible frame has ``|t - (O1 - R w_i)| <= R_s`` for every pose.

**Branch and bound over the free angles only.** The ball's angle range (``C0 +- r /
angle_scale``, within the bounds) is split into cells. In a cell (centre rotation
``R_c``, half widths summing to ``h``) the rotation differs from ``R_c`` by an angle
``<= h`` (as in the certificates), which moves ``w_i`` by at most
``delta_i = 2 |w_i| sin(min(h, pi) / 2)``; so ``t`` lies in every ball
``B_i = B(O1 - R_c w_i, R_s + delta_i + LENGTH_TOL)``. With the fixed translations at C0's
values each ball is a ball in the free translations (or empty: then no frame of the cell
is feasible). The nearest point to C0's translation of the intersection of two balls
``B_i ∩ B_j`` is computed in closed form (the projection onto one ball if it lies in the
other, else the nearest point of the circle where their spheres meet); dropping all other
poses and the bounds only enlarges the set, so that distance ``L`` is a lower bound of the
translation part of any feasible frame in the cell. With ``g`` the smallest angle distance
of the cell from C0's angles, every feasible frame in the cell is at least
``sqrt(L^2 + (angle_scale g)^2)`` from C0; the cell is done when that is ``>= r``. Pairs
are taken among the poses farthest out of their balls at C0's translation.

Why that is enough: the cells cover, per free angle, ``C0 +- r / angle_scale`` within
the bounds or, where that is a full turn or more, ``C0 +- pi`` (every rotation: an angle
moved by a whole turn is the same frame, and no farther from C0's). A feasible frame in
the bounds nearer than ``r`` (plain, unwrapped distance, as the optimiser measures) so has
a representative in some cell, at no more than its distance, and that cell cannot be done.

The budget is a number of cells (no clock): the same job gets the same answer on any
machine. None means "not proved" (the global stage then runs as usual), never "there is
a nearer frame".
"""

from __future__ import annotations

import numpy as np

from .. import certificates as cert
from .. import transforms as tf
from .problem import Problem
from .variables import BoxPose

__all__ = ["BALL_CELLS", "BALL_GAP", "BALL_PAIRS", "nothing_within", "two_ball_distance"]

#: angle cells the proof may test at most
BALL_CELLS = 1024
#: the proved radius is ``d* (1 - BALL_GAP)``: the global stage could gain at most this fraction
BALL_GAP = 1e-3
#: poses (farthest out of their balls) whose pairs bound each cell
BALL_PAIRS = 6
#: cells tested per batch
BATCH = 256
#: an open cell is split into this many along its widest angle (fewer, larger batches)
SPLIT = 8


def two_ball_distance(p, c1, r1, c2, r2):
    """Distance ``(...)`` from points ``p`` ``(..., D)`` to ``B(c1, r1) ∩ B(c2, r2)`` (centres
    ``(..., D)``, radii ``(...)``); ``inf`` where the intersection is empty. Exact: the
    nearest point is ``p`` itself, its projection onto one ball if that lies in the other,
    or else the nearest point of the (D-2)-sphere where the two spheres meet."""
    p, c1, c2 = (np.asarray(a, dtype=float) for a in (p, c1, c2))
    r1, r2 = np.asarray(r1, dtype=float), np.asarray(r2, dtype=float)
    eps = 1e-12
    out = np.full(np.broadcast_shapes(p.shape[:-1], c1.shape[:-1], r1.shape), np.inf)
    d1 = np.linalg.norm(p - c1, axis=-1)
    d2 = np.linalg.norm(p - c2, axis=-1)
    d = np.linalg.norm(c2 - c1, axis=-1)
    empty = (d > r1 + r2) | (r1 < 0) | (r2 < 0)
    inside = (d1 <= r1) & (d2 <= r2)
    # projections onto each ball
    q1 = c1 + (p - c1) * (np.minimum(1.0, r1 / np.maximum(d1, eps)))[..., None]
    q2 = c2 + (p - c2) * (np.minimum(1.0, r2 / np.maximum(d2, eps)))[..., None]
    ok1 = np.linalg.norm(q1 - c2, axis=-1) <= r2 * (1 + 1e-12) + 1e-15
    ok2 = np.linalg.norm(q2 - c1, axis=-1) <= r1 * (1 + 1e-12) + 1e-15
    e1 = np.where(ok1, np.maximum(d1 - r1, 0.0), np.inf)
    e2 = np.where(ok2, np.maximum(d2 - r2, 0.0), np.inf)
    # both spheres active: the circle at axial position a from c1, radius h
    u = (c2 - c1) / np.maximum(d, eps)[..., None]
    a = (d * d + r1 * r1 - r2 * r2) / (2 * np.maximum(d, eps))
    h = np.sqrt(np.maximum(r1 * r1 - a * a, 0.0))
    rel = p - c1
    pu = np.sum(rel * u, axis=-1)
    perp = np.sqrt(np.maximum(np.sum(rel * rel, axis=-1) - pu * pu, 0.0))
    if p.shape[-1] == 1:  # on a line the spheres are points: the circle is empty
        circ = np.full(out.shape, np.inf)
    else:
        circ = np.sqrt((pu - a) ** 2 + (perp - h) ** 2)
    best = np.minimum(np.minimum(e1, e2), np.where(ok1 | ok2, np.inf, circ))
    out = np.where(inside, 0.0, best)
    return np.where(empty, np.inf, out)


def nothing_within(problem: Problem, radius: float, max_cells=BALL_CELLS):
    """``{"radius", "cells", "workspace_radius"}`` if no frame the bounds allow strictly
    within ``radius`` (m, weighted) of C0 is feasible (proved; see the module docstring),
    else None. Only for the default layout (one :class:`BoxPose` block); the margin is
    ``min_margin`` on every joint (the exact check's: design keys, a tolerance, cell
    limits and continuity only make the problem harder, so the proof holds for them)."""
    blocks = problem.layout.blocks
    if len(blocks) != 1 or not isinstance(blocks[0], BoxPose) or not radius > 0:
        return None
    var = [int(i) for i in problem.var]
    shell = cert.Shell(problem.robot, problem.configuration, np.full(6, float(problem.min_margin)))
    R_s = shell.R_s
    done = {"radius": float(radius), "cells": 0, "workspace_radius": float(R_s)}
    if not shell.r_intervals:
        return done  # no pose is feasible anywhere
    W = cert.wcp_in_box(problem.robot, problem.slot2box, problem.tool)
    wn = np.linalg.norm(W, axis=1)
    p0 = np.asarray(problem.p0, dtype=float)
    ref = np.asarray(problem.layout.reference, dtype=float)
    w = np.asarray(problem.weights, dtype=float)
    bounds = np.asarray(problem.bounds, dtype=float)
    base2world = np.asarray(problem.base2world, dtype=float)
    o1 = base2world[:3, :3] @ np.array([0.0, 0.0, shell.d1]) + base2world[:3, 3]
    ang = [i for i, j in enumerate(var) if j >= 3]
    free_t = [j for j in var if j < 3]
    fixed_t = [j for j in range(3) if j not in free_t]
    t0 = p0[:3]
    # the angles' range: the ball's, within the bounds
    if ang:
        wa = w[ang]
        half = np.where(wa > 0, radius / np.where(wa > 0, wa, 1.0), np.inf)
        turn = half >= np.pi  # a full turn around C0's holds every rotation (bounds dropped: a superset)
        lo = np.where(turn, ref[ang] - np.pi, np.maximum(bounds[ang, 0], ref[ang] - half))
        hi = np.where(turn, ref[ang] + np.pi, np.minimum(bounds[ang, 1], ref[ang] + half))
        if np.any(lo > hi):
            return done
    else:
        wa = np.zeros(0)
        lo = hi = np.zeros(0)
    pf = t0[free_t]

    def lower_bound(C, H):
        """``(M,)`` lower bound of the distance of the feasible frames in each cell (inf: none)."""
        M = C.shape[0]
        P = np.tile(p0, (M, 1))
        P[:, [var[i] for i in ang]] = C
        Rc = tf.frame_from_xyzabc(P[:, :3], P[:, 3:])[:, :3, :3]  # (M, 3, 3) world rotations
        centres = o1 - np.einsum("mij,nj->mni", Rc, W)  # (M, N, 3): t must lie within rho of these
        hsum = np.minimum(np.sum(H, axis=1), np.pi)
        rho = R_s + 2 * wn[None, :] * np.sin(0.5 * hsum)[:, None] + cert.LENGTH_TOL  # (M, N)
        # the fixed translations at C0's: balls in the free translations (radius^2 < 0: empty)
        rho2 = rho * rho - np.sum((t0[fixed_t] - centres[:, :, fixed_t]) ** 2, axis=-1)
        empty = (rho2 < 0).any(axis=1)
        if free_t:
            rho_f = np.sqrt(np.maximum(rho2, 0.0))
            cf = centres[:, :, free_t]  # (M, N, F)
            out = np.linalg.norm(pf - cf, axis=-1) - rho_f  # how far C0's translation is out of each ball
            top = np.argsort(-out, axis=1, kind="stable")[:, : min(BALL_PAIRS, W.shape[0])]
            ii, jj = np.triu_indices(top.shape[1])  # pairs (and each ball alone: i == j)
            m = np.arange(M)[:, None]
            a_, b_ = top[:, ii], top[:, jj]
            L = two_ball_distance(pf, cf[m, a_], rho_f[m, a_], cf[m, b_], rho_f[m, b_]).max(axis=1)
        else:
            L = np.where(empty, np.inf, 0.0)
        gap = np.maximum(np.abs(C - ref[ang]) - H, 0.0) * wa if ang else np.zeros((M, 0))
        return np.where(empty, np.inf, np.sqrt(L * L + np.sum(gap * gap, axis=1)))

    stack_c, stack_h = [0.5 * (lo + hi)], [0.5 * (hi - lo)]
    cells = 0
    while stack_c:
        if cells >= max_cells:
            return None
        take = min(BATCH, len(stack_c), max_cells - cells)
        C = np.array(stack_c[-take:]).reshape(take, len(ang))
        H = np.array(stack_h[-take:]).reshape(take, len(ang))
        del stack_c[-take:], stack_h[-take:]
        cells += take
        open_ = np.flatnonzero(lower_bound(C, H) < radius)
        if open_.size == 0:
            continue
        if not ang:
            return None  # nothing to split: the necessary condition holds within the ball
        # a centre whose own bound (no rotation spread) is under the radius: splitting cannot help
        if (lower_bound(C[open_], np.zeros_like(H[open_])) < radius).any():
            return None
        for m_ in open_:  # cells, not poses: SPLIT pieces along the widest angle
            h2 = H[m_].copy()
            d_ = int(np.argmax(h2))
            h2[d_] /= SPLIT
            for j in range(SPLIT):
                c2 = C[m_].copy()
                c2[d_] += (2 * j + 1 - SPLIT) * h2[d_]
                stack_c.append(c2)
                stack_h.append(h2)
    done["cells"] = int(cells)
    return done
