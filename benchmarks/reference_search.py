"""An independent reference search for the trust benchmark: dense seeded sampling, then a
local refinement toward C0 that shares nothing with cellplace's optimiser.

Only the exact check is shared: each pose is solved by :func:`cellplace.virtual.solve_branch`
in the job's configuration (the branch :func:`cellplace.kinematics.solve` returns at index
s), feasible when not out of reach and every joint within ``[lower + m, upper - m]``; the
final point is confirmed once more with the eight-branch ``kinematics.solve``.

1. Region: the bounds where finite; a full turn around C0 for a free angle without
   bounds; for a free translation without bounds, 1.5 times the range any feasible frame
   needs by the triangle inequality (derived here, not taken from cellplace.certificates,
   whose proofs this search checks).
2. Sampling (seeded): half the candidates uniform in the region, half aimed: free angles
   uniform, free translations chosen so that the centroid of the box's WCPs lands at a
   random point of the ball in which every reachable WCP lies. Candidates are screened
   on the extreme poses (the WCPs farthest along 26 directions, plus random ones) and
   the survivors checked on every pose.
3. Refinement of the feasible samples nearest C0: a scan and bisection along the
   segment to C0 (the feasible point nearest C0 on it), then Nelder-Mead on the
   distance with an exact-feasibility penalty (scipy's simplex method, not
   cellplace's SLSQP / trust-constr), then the segment once more.

Distances are the job's: ``sqrt(|dxyz|^2 + (angle_scale |dabc|)^2)`` over the free variables.

``continuity=True`` (``optimize: continuity``): a frame is accepted only if, besides every pose,
:func:`cellplace.continuity.continuity` of its exact joints (the job's visiting order and grid
neighbours) finds no break -- the screening on the extreme poses stays per pose (a necessary
condition), every check on all poses (the sampling's, the segment's, Nelder-Mead's and the
final confirmation) also demands one motion. The search itself knows nothing of the optimiser's
continuity rows or the global stage's score.
"""

from __future__ import annotations

import time

import numpy as np

from cellplace import continuity as ct
from cellplace import kinematics as kin
from cellplace import transforms as tf
from cellplace.certificates import PARAMS, exact_feasible, wcp_in_box
from cellplace.virtual import solve_branch

#: poses x candidates per batch of the exact check
BLOCK = 100_000


class _Context:
    def __init__(self, job, configuration=None, continuity=False):
        spec = job.optimize
        self.job = job
        self.continuity = bool(continuity)
        self.robot = job.robot
        self.s = job.configuration if configuration is None else int(configuration)
        self.var = [PARAMS.index(v) for v in spec.variables]
        xyz, abc = tf.xyzabc_from_frame(job.box2world)
        self.p0 = np.concatenate([xyz, abc])
        self.x0 = self.p0[self.var]
        self.bounds = spec.bounds_array()
        self.margins = np.full(6, spec.min_margin)
        self.world2base = tf.invert(job.base2world)
        self.S = job.slot2box @ tf.invert(job.tool)  # flange targets in the box frame
        self.W = wcp_in_box(job.robot, job.slot2box, job.tool)
        g = job.robot.geometry
        self.d1 = g.d1
        # every WCP lies within |a1| + |a2| + L3 + |e| of (0, 0, d1) (triangle inequality on the
        # chain), a bound derived here, not taken from cellplace.certificates
        self.wcp_radius = g.max_wcp_radius + abs(g.e)
        self.weights = np.array([1, 1, 1] + [spec.angle_scale] * 3, dtype=float)[self.var]
        self.evaluations = 0
        self.region = self._region()
        self.screen = self._screen_poses()

    def _region(self):
        """Sampling box of the free variables: finite bounds as given; a free translation without
        bounds within 1.5 x (WCP radius + the nearest WCP's distance from the box origin) of the
        shoulder point (a superset of what any feasible frame needs); a free angle without
        bounds (or wider than a turn) a full turn around C0."""
        lo, hi = self.bounds[:, 0].copy(), self.bounds[:, 1].copy()
        base2world = tf.invert(self.world2base)
        o1 = base2world[:3, :3] @ np.array([0.0, 0.0, self.d1]) + base2world[:3, 3]
        reach = 1.5 * (self.wcp_radius + float(np.min(np.linalg.norm(self.W, axis=1))))
        for i, k in enumerate(self.var):
            if k < 3:
                if not np.isfinite(lo[i]):
                    lo[i] = o1[k] - reach
                if not np.isfinite(hi[i]):
                    hi[i] = o1[k] + reach
            elif not (np.isfinite(lo[i]) and np.isfinite(hi[i])) or hi[i] - lo[i] > 2 * np.pi:
                if np.isfinite(lo[i]):
                    hi[i] = lo[i] + 2 * np.pi
                elif np.isfinite(hi[i]):
                    lo[i] = hi[i] - 2 * np.pi
                else:
                    lo[i], hi[i] = self.p0[k] - np.pi, self.p0[k] + np.pi
        if np.any(lo > hi):
            return None
        return lo, hi

    def _screen_poses(self, extra=16):
        W = self.W
        dirs = np.array(
            [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)]
        )
        idx = set(int(i) for i in np.argmax(W @ dirs.T, axis=0))
        rng = np.random.default_rng(0)
        idx |= set(int(i) for i in rng.choice(W.shape[0], size=min(extra, W.shape[0]), replace=False))
        return np.array(sorted(idx))

    def distance(self, X):
        d = (np.atleast_2d(X) - self.x0) * self.weights
        return np.sqrt(np.sum(d * d, axis=1))

    def feasible(self, X, poses=None):
        """Exact check of candidates ``X`` ``(M, k)`` on ``poses`` (default all): ``(M,)`` bool."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        S = self.S if poses is None else self.S[poses]
        n = S.shape[0]
        r = self.robot
        out = np.empty(X.shape[0], dtype=bool)
        per = max(1, BLOCK // n)
        for i in range(0, X.shape[0], per):
            Xb = X[i : i + per]
            P = np.tile(self.p0, (Xb.shape[0], 1))
            P[:, self.var] = Xb
            C = self.world2base @ tf.frame_from_xyzabc(P[:, :3], P[:, 3:])
            F = (C[:, None] @ S[None]).reshape(-1, 4, 4)
            res = solve_branch(r, F, self.s)
            ok = (res.status != kin.OUT_OF_REACH) & r.within_limits(res.q)
            ok &= (np.minimum(res.q - r.lower, r.upper - res.q) >= self.margins).all(axis=-1)
            ok = ok.reshape(Xb.shape[0], n).all(axis=1)
            if self.continuity and poses is None:
                Q = res.q.reshape(Xb.shape[0], n, 6)
                for c in np.flatnonzero(ok):  # the candidates that passed every pose
                    ok[c] = self.one_motion(Q[c])
            out[i : i + per] = ok
        self.evaluations += X.shape[0]
        return out

    def one_motion(self, q):
        """Whether the joints ``q`` ``(N, 6)`` (all poses, the job's order) are one motion."""
        r, job = self.robot, self.job
        wrist = np.abs(np.sin(r.theta_from_q(q)[:, 4]))
        return ct.continuity(q, r.lower, r.upper, job.index, job.operation, None, wrist).continuous

    def feasible_screened(self, X):
        ok = self.feasible(X, self.screen)
        if ok.any():
            ok[ok] = self.feasible(X[ok])
        return ok

    def confirm(self, x):
        """Eight-branch exact check (kinematics.solve) of one candidate."""
        P = self.p0.copy()
        P[self.var] = x
        C = self.world2base @ tf.frame_from_xyzabc(P[:3], P[3:])
        ok = bool(exact_feasible(self.robot, self.s, (C @ self.S)[None], self.margins)[0])
        if ok and self.continuity:
            ok = self.one_motion(solve_branch(self.robot, C @ self.S, self.s).q)
        return ok


def _sample(ctx, rng, m):
    lo, hi = ctx.region
    k = len(ctx.var)
    X = rng.uniform(lo, hi, size=(m, k))
    aimed = rng.uniform(size=m) < 0.5
    t_idx = [i for i, v in enumerate(ctx.var) if v < 3]
    if aimed.any() and t_idx:
        na = int(aimed.sum())
        P = np.tile(ctx.p0, (na, 1))
        P[:, ctx.var] = X[aimed]
        R = tf.frame_from_xyzabc(np.zeros((na, 3)), P[:, 3:])[:, :3, :3]
        base2world = tf.invert(ctx.world2base)
        o1 = base2world[:3, :3] @ np.array([0.0, 0.0, ctx.d1]) + base2world[:3, 3]
        d = rng.normal(size=(na, 3))
        d *= (ctx.wcp_radius * rng.uniform(size=(na, 1)) ** (1 / 3)) / np.linalg.norm(d, axis=1, keepdims=True)
        target = o1 + d
        t = target - R @ ctx.W.mean(axis=0)
        Xa = X[aimed]
        for i in t_idx:
            Xa[:, i] = np.clip(t[:, ctx.var[i]], lo[i], hi[i])
        X[aimed] = Xa
    return X


def _segment(ctx, x_from, x_to, scan=33, bisect=30):
    """The feasible point nearest ``x_to`` on the segment from the feasible ``x_from``: the
    last feasible point of a scan, then bisection toward the next scanned point."""
    t = np.linspace(0.0, 1.0, scan)
    X = x_from + t[:, None] * (x_to - x_from)
    ok = ctx.feasible(X)
    ok[0] = True
    j = int(np.flatnonzero(ok).max())
    if j == scan - 1:
        return X[-1]
    a, b = t[j], t[j + 1]
    for _ in range(bisect):
        c = 0.5 * (a + b)
        if ctx.feasible(x_from + c * (x_to - x_from))[0]:
            a = c
        else:
            b = c
    return x_from + a * (x_to - x_from)


def _nelder_mead(ctx, x, evaluations):
    from scipy.optimize import minimize

    lo, hi = ctx.region
    d0 = float(ctx.distance(x)[0])

    def f(z):
        z = np.clip(z, lo, hi)
        dist = float(ctx.distance(z)[0])
        return dist if ctx.feasible(z)[0] else dist + 10.0 * (1.0 + d0)

    step = np.maximum(0.05 * max(d0, 1e-3) / ctx.weights, 1e-6)
    simplex = np.vstack([x] + [x + np.eye(len(x))[i] * step[i] for i in range(len(x))])
    simplex = np.clip(simplex, lo, hi)
    out = minimize(
        f,
        x,
        method="Nelder-Mead",
        bounds=list(zip(lo, hi, strict=True)),
        options={"maxfev": evaluations, "initial_simplex": simplex, "xatol": 1e-6, "fatol": 1e-7},
    )
    z = np.clip(out.x, lo, hi)
    return z if ctx.feasible(z)[0] and ctx.distance(z)[0] <= d0 else x


def reference_search(job, samples=20_000, seed=0, refine=6, nm_evaluations=300, configuration=None, continuity=False):
    """Search job's frames independently of cellplace.optimize; returns a dict:
    ``feasible``, ``x`` (free variables, or None), ``distance`` (m, the job's weighting),
    ``found`` (feasible samples), ``evaluations`` (candidate checks), ``seconds``.
    ``continuity``: accept one motion only (see the module text)."""
    t0 = time.perf_counter()
    ctx = _Context(job, configuration, continuity)
    out = {"feasible": False, "x": None, "distance": np.inf, "found": 0, "evaluations": 0, "seconds": 0.0}
    if ctx.region is None:
        out["seconds"] = time.perf_counter() - t0
        return out
    lo, hi = ctx.region
    rng = np.random.default_rng(seed)
    x_c0 = np.clip(ctx.x0, lo, hi)
    best = None
    if ctx.feasible(x_c0[None])[0]:
        best = [x_c0]
    else:
        chunk = 2000
        for start in range(0, samples, chunk):
            X = _sample(ctx, rng, min(chunk, samples - start))
            ok = ctx.feasible_screened(X)
            if ok.any():
                best = list(X[ok]) if best is None else best + list(X[ok])
        out["found"] = 0 if best is None else len(best)
    if best is None:
        out["evaluations"] = ctx.evaluations
        out["seconds"] = time.perf_counter() - t0
        return out
    B = np.array(best)
    order = np.argsort(ctx.distance(B))
    starts = [B[i] for i in order[:refine]]
    results = []
    for x in starts:
        x = _segment(ctx, x, x_c0)
        if ctx.distance(x)[0] > 0:
            x = _nelder_mead(ctx, x, nm_evaluations)
            x = _segment(ctx, x, x_c0)
        results.append(x)
    R = np.array(results)
    dist = ctx.distance(R)
    for i in np.argsort(dist):
        if ctx.confirm(R[i]):
            out.update(feasible=True, x=R[i], distance=float(dist[i]))
            break
    out["evaluations"] = ctx.evaluations
    out["seconds"] = time.perf_counter() - t0
    return out
