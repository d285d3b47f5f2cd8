"""A cell is searched the same way as a job: the global stage, several starts, the proofs.

:func:`optimize_cell_global` is what ``cellplace optimize CELL`` runs (issue 11), the cell's
counterpart of :func:`cellplace.optimize.multistart.optimize_global`:

1. the cell's local method (:func:`~cellplace.optimize.cell.optimize_cell`: the feasibility
   phases, the objective's phase, the design keys' continuation and the tolerance stage)
   from the start frames;
2. unless nothing can beat it (``nearest`` feasible at the start frames themselves, distance
   0; ``feasibility`` and a feasible layout) or the budget says ``starts: 0``: the global
   stage over the stacked variables ``[base | station 0 | ...]`` (:class:`CellLayout`):
   :func:`cell_design` (``candidates`` layouts, a scrambled Sobol design of seed ``seed``
   over the bounds of the base and of every free station; where a position has no bounds,
   the robot's reach shell, as :func:`cellplace.search.candidate_design` does),
   :func:`score_cells` (exact, every station's poses in its own configuration, vectorised
   over candidates x poses), the best distinct starts (:func:`cellplace.search.select_starts`),
   a compass-search polish (:func:`cellplace.search.polish`) and the local method from each
   (``nearest`` with a feasible run from the start frames: a start :func:`joined_to` that
   run's result by a feasible segment is dropped -- a heuristic "same basin" test, listed in
   the record's ``dropped``; decided against run 0 only, so the same for any workers);
3. the best verified result by :func:`~cellplace.optimize.multistart.rank` (feasible first,
   then the objective, then the worst margin, then the earlier start);
4. no start feasible: :func:`prove_cell` tries to prove that no layout the variables and
   bounds allow is feasible (verdict ``proved_infeasible`` with the proof's text), else the
   verdict is ``not_found`` ("no feasible frame found from N starts": proves nothing).

``configuration: auto`` (:func:`~cellplace.optimize.cell.optimize_cell_auto`): every
combination of configurations tried gets step 1 (the screening: its rank decides the
order); steps 2-3 run for the best :data:`AUTO_SEARCHED` combination(s) and those whose
screening ties with the best's, then for the next ones only while none searched is feasible
(:func:`_auto_search`; the record's ``configurations_searched``); the proof must hold for every configuration an auto station
may take (all eight).

The score of a candidate layout (m^2 + rad^2, 0 = every pose reachable, within the joint
limits less the margins and every cell constraint kept)::

    sum over stations, poses (v^2 + lateral^2 + sum_j viol_j^2)  +  sum (negative cell slacks)^2

with ``viol`` :func:`cellplace.search.limit_violation` (wrap-aware, the optimiser's margins)
and the slacks of :meth:`~cellplace.optimize.keepout.StationLimits.exact` (table, keep-out,
floor, design keys, station gap). Every reduction that decides a result is a sum along one
candidate's poses, so a score does not depend on how candidates are blocked; the whole call
runs on one BLAS thread (:func:`~cellplace.optimize.threads.one_blas_thread`), so the result
is the same for any BLAS thread count. The starts' local runs run in this process or, with
``budget.workers > 1``, in a spawned process pool (:func:`cellplace.search.map_starts`, each
run on one BLAS thread): the same bytes for any number of workers.

Proofs (:func:`prove_cell`, sound: only necessary conditions of the exact check, with the
rounding the certificates concede, :mod:`cellplace.certificates`):

* a station none of whose allowed configurations lets joint 3 within its limits at any reach
  (kind ``configuration``; holds for every frame);
* **rigid groups** (kind ``enclosing-ball``): stations whose poses keep their relative
  positions whatever the variables (the stations fixed in the world, or a free station with
  those ``relative_to`` it) move rigidly relative to the robot base, whether the base moves
  or not; every wrist centre (WCP) the robot reaches in configuration ``s`` lies within
  ``R_s`` of the shoulder-height point on axis 1 (:class:`cellplace.certificates.Shell`), so
  if the WCPs of a group cannot all lie in a ball of radius ``max R_s`` (over the group's
  allowed configurations), no layout works. A single station is its own group (its own
  ``R_s``). Independent of where anything is;
* with a **fixed base** only (nothing moves the base, so the station's frame relative to the
  base is the only freedom): each station's own branch and bound over its frame's
  variables and bounds (:func:`cellplace.certificates.prove_infeasible`, kind
  ``bound-box``), or, for a station that nothing moves, the certificates' tests at its one
  frame. With a free base no frame-dependent certificate is used.

SI units (m, rad); no I/O.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time

import numpy as np

from .. import continuity as ct
from .. import search as gs
from .. import transforms as tf
from ..job import SearchSpec
from .cell import CellResult, optimize_cell, optimize_cell_auto
from .multistart import PROOF_CELLS, SAME_START, budget_record, rank, run_record
from .threads import one_blas_thread

__all__ = [
    "AUTO_SEARCHED",
    "CellCertificate",
    "SCREEN_POSES",
    "POLISH_POSES",
    "cell_design",
    "cell_starts",
    "joined_to",
    "optimize_cell_global",
    "prove_cell",
    "score_cells",
]

#: poses (over all stations) every candidate is first scored on: a spread subset of each
#: station's WCPs, at least one per station (the best candidates are then re-scored on all)
SCREEN_POSES = 12
#: poses (over all stations) the polish scores on; the polished starts are re-scored on all
POLISH_POSES = 24
#: candidate layouts x poses per batched exact transform (bounded memory, ~1 kB per pose)
BLOCK_POSES = 8192
#: ``configuration: auto``: combinations (best screened first) that get the global stage, with
#: those whose screening ties with the best's; further ones only while none searched is feasible
AUTO_SEARCHED = 1
#: layouts checked along the segment from a start to the result of the run from the start
#: frames (:func:`joined_to`)
SEGMENT_POINTS = 17


# ----------------------------------------------------------------------------------------
# scoring


def _slack_penalty(slacks, m):
    """``(m,)``: the sum of squared negative cell slacks (m, rad) per candidate."""
    out = np.zeros(m)
    if slacks is None:
        return out
    for key in ("table", "keepout", "elbow", "wcp", "design"):
        for s in slacks.get(key) or ():
            if s is None:
                continue
            neg = np.minimum(np.asarray(s, dtype=float).reshape(m, -1), 0.0)
            out += np.sum(neg * neg, axis=1)
    for _pair, s in sorted((slacks.get("separation") or {}).items()):
        neg = np.minimum(np.asarray(s, dtype=float).reshape(m), 0.0)
        out += neg * neg
    return out


def score_cells(problem, X, margins=None, block_poses=BLOCK_POSES) -> np.ndarray:
    """Score ``(M,)`` of candidate layouts ``X`` ``(M, k)`` (the stacked variables) of a
    :class:`~cellplace.optimize.cell.CellProblem`: every station's poses by the exact
    (unsmoothed) virtual transform in its own configuration (``tool_axis`` stations with q6
    turned as in the exact check), ``v^2 + lateral^2`` plus the squared
    :func:`~cellplace.search.limit_violation` beyond ``margins`` (default the optimiser's,
    :meth:`CellProblem.joint_margins`), plus the squared negative cell slacks, plus (a cell
    with a motion) :func:`cellplace.continuity.motion_penalty` of the exact joints in the
    visiting order with each station's close pairs and
    :func:`cellplace.continuity.step_flip_penalty` of the other steps of the visiting order
    (from one station to the next, row changes). 0: every pose feasible (with the
    margins), every cell constraint kept and (with a motion) the continuity rows held, so
    one motion by the exact check too. Candidates are solved
    in blocks of about ``block_poses`` poses; a candidate's score does not depend on the
    blocking."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    M = X.shape[0]
    out = np.zeros(M)
    if M == 0:
        return out
    r = problem.robot
    margins = problem.joint_margins() if margins is None else np.broadcast_to(np.asarray(margins, float), (6,))
    per = max(1, int(block_poses) // max(problem.n_poses, 1))
    motion = getattr(problem, "motion", None)
    if motion is not None:  # the motion term: every pose of a candidate in the visiting order
        order = np.arange(problem.n_poses) if motion.order is None else np.asarray(motion.order, dtype=int)
        where = np.empty_like(order)
        where[order] = np.arange(order.size)  # stacked pose -> its place in the visiting order
        close = where[np.asarray(motion.close, dtype=int).reshape(-1, 2)]
        n = order.size
        seq = np.stack([np.arange(n - 1), np.arange(1, n)], -1) if n > 1 else np.zeros((0, 2), int)
        cs = np.sort(close, axis=1)
        near = np.zeros(max(n - 1, 0), dtype=bool)  # steps of the visiting order that are close pairs
        near[cs[cs[:, 1] - cs[:, 0] == 1, 0]] = True
        steps = seq[~near]  # the other steps: transfers, row changes
    for a in range(0, M, per):
        Xb = X[a : a + per]
        m = Xb.shape[0]
        _, (results, slacks) = problem._exact_many(Xb)
        qs = []
        for res in results:  # stations in stacking order: a fixed order of the additions
            if res is None:
                continue
            viol = gs.limit_violation(res.q, r.lower, r.upper, margins)
            per_pose = res.v * res.v + res.lateral * res.lateral + np.sum(viol * viol, axis=-1)
            out[a : a + m] += np.sum(per_pose.reshape(m, -1), axis=1)
            qs.append(res.q.reshape(m, -1, 6))
        out[a : a + m] += _slack_penalty(slacks, m)
        if motion is not None and qs:
            # as a job's score (cellplace.search.score_candidates with close pairs): chart along
            # the whole cell's visiting order (a transfer through a stop leaves the chart),
            # travel and wrist-flip terms of each station's close pairs; 0 also means one motion
            q = np.concatenate(qs, axis=1)[:, order]
            theta = r.theta_from_q(q)
            out[a : a + m] += ct.motion_penalty(q, theta, r.lower, r.upper, margins, close)
            out[a : a + m] += ct.step_flip_penalty(q, theta, steps)  # the check's flips on the other steps
    return out


def _pose_subset(problem, count):
    """The problem with each station's poses cut to a spread subset (about ``count`` poses in
    all, at least one per station; :func:`cellplace.search.spread_subset` of its WCPs), the
    same variables and constraints but the stations' separation (``station_gap``: the exact
    distance of every two footprints costs more than the poses; the full score has it)."""
    limits = problem.limits
    if limits is not None and limits.gap is not None:
        limits = dataclasses.replace(limits, gap=None, pairs=())
        limits = limits if limits.active else None
    elif problem.n_poses <= count:
        return problem
    n = problem.n_poses
    specs = []
    for st in problem.stations:
        ni = st.slot2station.shape[0]
        if ni == 0:
            specs.append(st)
            continue
        want = max(1, int(round(count * ni / n)))
        pick = gs.spread_subset(_wcps(problem, st.slot2station), want)
        specs.append(_station_subset(st, pick))
    # the screening has no motion term (a subset's pairs would not be neighbours): the full score has it
    return problem._rebuilt(specs, limits, continuity=False)


def _station_subset(st, pick):
    """Station ``st`` with only its poses ``pick``: every per-pose field cut alike (targets,
    grid indices and operations, the tool-axis freedom)."""
    more = {}
    if st.index is not None:
        more["index"] = np.asarray(st.index)[pick]
    if st.operation is not None:
        more["operation"] = np.asarray(st.operation)[pick]
    if st.tool_axis is not None:
        ta = st.tool_axis
        more["tool_axis"] = dataclasses.replace(
            ta, enabled=ta.enabled[pick], free=ta.free[pick], lo=ta.lo[pick], hi=ta.hi[pick]
        )
    return dataclasses.replace(st, slot2station=st.slot2station[pick], **more)


def _wcps(problem, slot2station):
    """``(N, 3)`` WCPs of TCP targets ``slot2station`` in the station's frame."""
    flange = np.asarray(slot2station, dtype=float) @ tf.invert(problem.tool)
    return (flange @ problem.robot.geometry.B6_inv)[:, :3, 3]


# ----------------------------------------------------------------------------------------
# the candidate design


def _angle_columns(problem):
    """``(k,)`` per stacked variable 3 for an angle, 0 for a length (the ``var`` convention of
    :func:`cellplace.search.weighted_delta`: only ``>= 3`` matters)."""
    return [3 if j >= 3 else 0 for b in problem.layout.blocks if not b.per_pose for j in b.free]


def _anchor(problem):
    """``(point (3,) world, configuration)``: the centroid WCP (the pose nearest the mean) of
    the stations that nothing moves in the world, at their start frames, or None if every
    station moves."""
    frames = problem.layout.block_frames(problem.start())
    pts, conf = [], None
    for i, st in enumerate(problem.stations):
        if any(problem.layout.blocks[b].size for b in problem.layout.chains[i]) or st.slot2station.shape[0] == 0:
            continue
        S = problem.layout.station_frame(frames, i)
        w = _wcps(problem, st.slot2station) @ S[:3, :3].T + S[:3, 3]
        pts.append(w)
        conf = st.configuration if conf is None else conf
    if not pts:
        return None
    P = np.concatenate(pts)
    return P[int(np.argmin(np.sum((P - P.mean(axis=0)) ** 2, axis=1)))], int(conf)


def _shell_points(robot, configuration, U):
    """WCPs ``(M, 3)`` in the base frame from three design columns ``U`` ``(M, 3)`` in [0, 1):
    the distance from the shoulder in the workspace shell (5 % padding each side), the
    elevation and the azimuth (as :func:`cellplace.search.candidate_design`)."""
    g = robot.geometry
    r_in, r_out = gs.shell_radii(robot)
    pad = 0.05 * (r_out - r_in)
    r = r_in + pad + U[:, 0] * (r_out - r_in - 2 * pad)
    elev = (U[:, 1] - 0.5) * np.pi
    azim = (2 * U[:, 2] - 1) * np.pi
    srho = float(gs._branch_signs(g)[0][int(configuration) & 1])
    rho = np.maximum(r * np.cos(elev) + srho * g.a1, 0.0)
    z = g.d1 + r * np.sin(elev)
    R_axis = np.hypot(rho, g.e)
    return np.stack([R_axis * np.cos(azim), R_axis * np.sin(azim), z], axis=-1)


def cell_design(problem, n_candidates=gs.DEFAULT_CANDIDATES, seed=0, tilt_range=gs.TILT_RANGE) -> np.ndarray:
    """Candidate layouts ``(M, k)`` (the stacked variables), the start first.

    One scrambled Sobol sequence of seed ``seed`` over the columns of every block with free
    variables (the base first, then the stations in stacking order; per block position,
    yaw, tilts), each free variable:

    * bounded: uniform over its bounds;
    * an unbounded angle: yaw ``a0 + [-pi, pi)``, tilts within ``tilt_range`` of the start;
    * an unbounded position of a station: three columns place the station's centroid WCP in
      the robot's reach shell around the candidate's base (distance from the shoulder,
      elevation, azimuth; :func:`cellplace.search.candidate_design`'s shell design); of the
      base: the same shell, seen from the stations fixed in the world (their centroid WCP
      in the candidate base's shell); without such stations the base keeps its start
      position there. Bounded positions of the block are clipped into their bounds.

    The design is clipped into the layout's bounds. Deterministic for a given ``seed``.
    Per-pose tool angles (an off-axis ``tool_axis``) are not designed: the rows hold the
    frame variables only, ``(M, layout.frame_size)`` (:func:`cell_starts` scores them with
    the angles at 0 and settles them per start, as a job's global stage does)."""
    layout = problem.layout
    n_candidates = max(1, int(n_candidates))
    kf = layout.frame_size
    start = problem.start()[:kf]
    count = n_candidates - 1
    plans, ncol = [], 0
    blocks = [b for b in layout.blocks if not b.per_pose]  # the frame blocks (the angle block is last)
    for block in blocks:
        if block.size == 0:
            plans.append(None)
            continue
        finite = np.isfinite(block.bounds).all(axis=1)
        pos = [i for i in range(block.size) if block.free[i] < 3]
        ang = [i for i in range(block.size) if block.free[i] >= 3]
        shell = any(not finite[i] for i in pos)
        cols = (3 if shell else len([i for i in pos if finite[i]])) + len(ang)
        plans.append((ncol, finite, pos, ang, shell))
        ncol += cols
    U = gs._sobol(ncol, count, seed)
    P = [np.tile(b.p0, (U.shape[0], 1)) for b in blocks]  # (count, 6) per block
    for bi, block in enumerate(blocks):
        plan = plans[bi]
        if plan is None:
            continue
        col, finite, pos, ang, shell = plan
        col += 3 if shell else 0
        for i in ang:  # angles first: a shell placement needs the block's rotation
            u, j = U[:, col], block.free[i]
            col += 1
            if finite[i]:
                P[bi][:, j] = block.bounds[i, 0] + u * (block.bounds[i, 1] - block.bounds[i, 0])
            elif j == 3:
                P[bi][:, j] = block.p0[j] + (2 * u - 1) * np.pi
            else:
                P[bi][:, j] = block.p0[j] + (2 * u - 1) * tilt_range
        if not shell:
            for i in pos:
                if finite[i]:
                    P[bi][:, block.free[i]] = block.bounds[i, 0] + U[:, col] * (block.bounds[i, 1] - block.bounds[i, 0])
                    col += 1
    # shell placements: the base from the world-fixed stations, then each station from its base
    for bi, block in enumerate(blocks):
        plan = plans[bi]
        if plan is None or not plan[4]:
            continue
        c0, finite, pos, _, _ = plan
        Us = U[:, c0 : c0 + 3]
        R = gs.box_frames(P[bi])[:, :3, :3]
        if bi == 0:
            anchor = _anchor(problem)
            if anchor is None:
                continue  # every station moves with the base's free position: keep the start's
            point, conf = anchor
            wcp_base = _shell_points(problem.robot, conf, Us)
            t = point[None] - np.einsum("mij,mj->mi", R, wcp_base)  # base origin: point = t + R wcp_base
        else:
            i = bi - 1
            st = problem.stations[i]
            if layout.chains[i] != [bi] or st.slot2station.shape[0] == 0:
                continue  # (a free block is always a root station's; kept for safety)
            W = _wcps(problem, st.slot2station)
            centroid = W[int(np.argmin(np.sum((W - W.mean(axis=0)) ** 2, axis=1)))]
            B = gs.box_frames(P[0])
            wcp_base = _shell_points(problem.robot, st.configuration, Us)
            wcp_world = np.einsum("mij,mj->mi", B[:, :3, :3], wcp_base) + B[:, :3, 3]
            t = wcp_world - np.einsum("mij,j->mi", R, centroid)
        for i in pos:
            j = block.free[i]
            P[bi][:, j] = t[:, j] if not finite[i] else np.clip(t[:, j], block.bounds[i, 0], block.bounds[i, 1])
    X = np.hstack([P[bi][:, list(b.free)] for bi, b in enumerate(blocks)]).reshape(U.shape[0], -1)
    X = np.clip(X, layout.bounds[:kf, 0], layout.bounds[:kf, 1])
    return np.vstack([start[None], X])


def _with_angles(problem, Y):
    """Frame-variable rows ``Y`` ``(M, frame_size)`` of ``problem`` with its tool angles at 0
    appended (``(M, k)``; ``Y`` itself without angles): how the global stage scores them."""
    extra = problem.n_vars - problem.layout.frame_size
    return Y if extra == 0 else np.hstack([Y, np.zeros((Y.shape[0], extra))])


# ----------------------------------------------------------------------------------------
# the stage


def cell_starts(problem, budget: SearchSpec, screen_poses=SCREEN_POSES, polish_poses=POLISH_POSES):
    """The global stage of a cell: starts ``(S, k)`` and their scores ``(S,)`` (0 = every pose
    and constraint kept there), best first, without the start frames' own layout.

    As :func:`cellplace.search.global_starts`: the design (:func:`cell_design`), all scored
    on a spread subset of about ``screen_poses`` poses (:func:`score_cells`; without the
    stations' separation, which the full score has), the best
    ``RESCORE_PER_START * starts`` (and the start) re-scored on every pose, distinct basins
    (:func:`cellplace.search.select_starts`, equal scores: nearer the start first), a
    compass-search polish of the score on about ``polish_poses`` poses when some start
    scores above 0 (a start whose full score got worse is put back), starts that met merged.
    Deterministic for a given ``budget.seed``.

    Per-pose tool angles (an off-axis ``tool_axis``), as a job's global stage: the design and
    the polish move the frame variables only, every candidate scored with its angles at 0;
    each start's angles then settled (:meth:`CellProblem.settle_angles`)."""
    k = problem.n_vars
    kf = problem.layout.frame_size
    if budget.starts <= 0 or kf == 0:
        return np.zeros((0, k)), np.zeros(0)
    var = _angle_columns(problem)
    scale = problem.angle_scale
    x0 = problem.start()
    X = cell_design(problem, budget.candidates, budget.seed)
    dist = np.sqrt(np.sum(gs.weighted_delta(X, x0[:kf], var, scale) ** 2, axis=1))
    screen = _pose_subset(problem, screen_poses)
    coarse = score_cells(screen, _with_angles(screen, X))
    keep = np.lexsort((dist, coarse))[: max(budget.starts, gs.RESCORE_PER_START * budget.starts)]
    keep = np.union1d(keep, [0])  # the start always competes on every pose
    Xk, dk = X[keep], dist[keep]
    fine = score_cells(problem, _with_angles(problem, Xk))
    pick = gs.select_starts(Xk, fine, var, scale, budget.starts, gs.MIN_DISTANCE, tiebreak=dk)
    starts, scores = Xk[pick], fine[pick]
    if np.any(scores > 0):  # nothing to polish at score 0
        sub = _pose_subset(problem, polish_poses)

        def pscore(Y):
            return score_cells(sub, _with_angles(sub, Y))

        moved, _ = gs.polish(pscore, starts, pscore(starts), var, problem.layout.bounds[:kf], scale)
        moved_scores = score_cells(problem, _with_angles(problem, moved))
        back = moved_scores > scores
        starts = np.where(back[:, None], starts, moved)
        scores = np.where(back, scores, moved_scores)
        d = np.sqrt(np.sum(gs.weighted_delta(starts, x0[:kf], var, scale) ** 2, axis=1))
        pick = gs.select_starts(starts, scores, var, scale, budget.starts, gs.MIN_DISTANCE, tiebreak=d)
        starts, scores = starts[pick], scores[pick]
    starts = _with_angles(problem, starts)
    if k > kf:  # the reported angles at each start's frames
        starts = np.stack([problem.settle_angles(x) for x in starts]).reshape(-1, k)
    d = np.sqrt(np.sum(((starts - x0) * problem.weights) ** 2, axis=1))
    keep = d > SAME_START
    return starts[keep], scores[keep]


def joined_to(problem, X, x, points=SEGMENT_POINTS) -> np.ndarray:
    """``(S,)`` bool: start ``X[i]`` is joined to the layout ``x`` by a straight segment of
    feasible layouts -- the exact check (the optimiser's margins, every cell constraint) at
    ``points`` evenly spaced layouts from ``X[i]`` to ``x``, both ends included. A heuristic
    "same basin" test (:func:`_search` drops such starts): a segment feasible at its samples
    can still leave the feasible set between them, and a start in the same feasible region
    could still lead the local method to another local optimum."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    alive = np.ones(X.shape[0], dtype=bool)
    t = np.linspace(0.0, 1.0, int(points))
    seen = np.zeros(t.size, dtype=bool)
    for stride in (4, 2, 1):  # coarse samples first: a broken segment is usually found there
        take = np.flatnonzero(~seen & (np.arange(t.size) % stride == 0))
        seen[take] = True
        idx = np.flatnonzero(alive)
        if idx.size == 0 or take.size == 0:
            continue
        D = np.asarray(x, dtype=float)[None, None, :] - X[idx, None, :]
        Y = X[idx, None, :] + t[None, take, None] * D
        alive[idx] = problem.feasible_many(Y.reshape(-1, X.shape[1])).reshape(idx.size, -1).all(axis=1)
    return alive


def _skip_reason(first, objective, budget):
    if budget.starts <= 0:
        return "starts: 0 (the local method from the start frames only)"
    r = first.result
    if objective == "nearest" and first.feasible and r.distance <= SAME_START and r.tolerant is not False:
        return "the start frames are feasible: no layout is nearer"
    if objective == "feasibility" and first.feasible:
        return "a feasible layout from the start frames (objective feasibility)"
    return None


def _labelled(progress, i, n):
    if progress is None:
        return None
    return lambda phase, it, val: progress(f"start {i}/{n} {phase}", it, val)


def _local_run(problem, solver, objective, maxiter, x0):
    """One local run from ``x0`` (module level: picklable for the spawned process pool), on
    one BLAS thread as in this process (the design and tolerance stages run outside
    :func:`~cellplace.optimize.core.optimize`'s own limit)."""
    with one_blas_thread():
        return optimize_cell(problem, solver, objective, maxiter, None, x0=x0)


def _search(problem, solver, objective, maxiter, progress, budget, first=None):
    """Steps 1-3 of the module docstring for one combination of configurations -> the best
    :class:`CellResult`, its ``result`` carrying ``starts`` and the ``search`` record.
    ``first``: the local method's result from the start frames if already run (the
    screening of ``configuration: auto``), else it is run here."""
    t0 = time.perf_counter()
    if first is None:
        first = optimize_cell(problem, solver, objective, maxiter, progress)
    runs, starts, scores = [first], [problem.start()], [None]
    skipped = _skip_reason(first, objective, budget)
    t_stage, dropped = 0.0, []
    if skipped is None:
        ts = time.perf_counter()
        X, sc = cell_starts(problem, budget)
        if objective == "nearest" and first.feasible and first.result.tolerant is not False and len(X):
            joined = joined_to(problem, X, first.result.x)
            dropped = [
                {"x": [float(v) for v in X[i]], "score": float(sc[i]), "joined_to_run": 0}
                for i in np.flatnonzero(joined)
            ]
            X, sc = X[~joined], sc[~joined]
        t_stage = time.perf_counter() - ts
        if budget.workers > 1 and len(X) > 1:  # the same runs in spawned processes: the same results
            fn = functools.partial(_local_run, problem, solver, objective, maxiter)
            runs += gs.map_starts(fn, list(X), workers=budget.workers)
        else:
            for i, x in enumerate(X, start=1):
                runs.append(optimize_cell(problem, solver, objective, maxiter, _labelled(progress, i, len(X)), x0=x))
        starts += list(X)
        scores += [float(s) for s in sc]
    best_i = min(range(len(runs)), key=lambda i: (rank(runs[i].result), i))
    best = runs[best_i]
    record = {
        **budget_record(budget, t_stage, skipped),
        "dropped": dropped,
        "chosen": int(best_i),
        "variables": list(problem.layout.names),
        "runs": [run_record(i, starts[i], scores[i], o.result, feasible=o.feasible) for i, o in enumerate(runs)],
    }
    best.result = dataclasses.replace(
        best.result,
        seconds=time.perf_counter() - t0,
        starts=len(runs),
        verdict="feasible" if best.feasible else "not_found",
        proof=None,
        search=record,
    )
    return best


def optimize_cell_global(
    problem,
    solver="slsqp",
    objective="nearest",
    maxiter=200,
    progress=None,
    budget=None,
    auto=None,
    labels=None,
) -> CellResult:
    """The cell's local method from the start frames and from the global stage's starts; the
    best verified result (module docstring). ``budget`` a :class:`cellplace.job.SearchSpec`
    (default 4 starts, 2048 candidates, seed 0, one worker: ``workers > 1`` runs the starts
    in a spawned process pool, the same results); ``auto`` per station (stacking order)
    whether its configuration is chosen (:func:`~cellplace.optimize.cell.optimize_cell_auto`,
    every combination screened, the best searched: :func:`_auto_search`);
    ``labels`` per station its poses' names for the proof's text.

    The returned :class:`CellResult`'s ``result`` has ``starts`` (local runs made, over every
    combination of configurations tried), ``seconds`` (the whole call), ``verdict``
    (``feasible`` / ``proved_infeasible`` / ``not_found``), ``proof`` (the text, with
    ``proved_infeasible`` only) and ``search`` (the chosen combination's record: budget, the
    global stage's seconds, why it was skipped, the chosen run, one entry per run (SI);
    ``certificate`` the proof's record and ``proof_seconds`` when a proof was tried)."""
    budget = SearchSpec() if budget is None else budget
    with one_blas_thread():  # (its first use imports scipy: before the clock starts)
        t0 = time.perf_counter()
        total = [0]
        searched = None
        if auto is not None and any(auto):
            best, searched, n_runs = _auto_search(problem, auto, solver, objective, maxiter, progress, budget)
            total[0] += n_runs
        else:
            best = _search(problem, solver, objective, maxiter, progress, budget)
            total[0] += best.result.starts
        record = dict(best.result.search)
        if searched is not None:
            record["configurations_searched"] = searched
        verdict, proof = ("feasible", None) if best.feasible else ("not_found", None)
        if not best.feasible:
            tp = time.perf_counter()
            allowed = [
                list(range(8)) if (auto is not None and auto[i]) else [st.configuration]
                for i, st in enumerate(problem.stations)
            ]
            cert = prove_cell(problem, allowed, labels)
            record["proof_seconds"] = time.perf_counter() - tp
            if cert is not None:
                verdict, proof = "proved_infeasible", cert.text
                record["certificate"] = cert.as_dict()
        best.result = dataclasses.replace(
            best.result,
            seconds=time.perf_counter() - t0,
            starts=int(total[0]),
            verdict=verdict,
            proof=proof,
            search=record,
        )
    return best


def _auto_search(problem, auto, solver, objective, maxiter, progress, budget):
    """``configuration: auto``: every combination :func:`optimize_cell_auto` tries is screened
    with the local method from the start frames (run 0 of its search), then the global stage
    (:func:`_search`, reusing that run) for the combinations in screened rank order: the best
    :data:`AUTO_SEARCHED` and those whose screening ties with the best's (the screening cannot
    tell them apart), further ones only while none of those searched is feasible.
    Returns ``(best CellResult with its choice, searched combinations, local runs made)``.

    The choice's ``tried`` entries of the searched combinations carry their searched results
    (feasible, rank); the others their screening's. The best searched result ranks no worse
    than its own screening run, so no worse than any combination not searched (screened
    after it); a better optimum of a combination not searched can be missed (the price of
    not searching every one)."""
    screened = {}  # configurations -> (problem, local result, order)

    def screen(p, solver_, objective_, maxiter_, progress_):
        out = optimize_cell(p, solver_, objective_, maxiter_, progress_)
        key = tuple(int(st.configuration) for st in p.stations)
        screened.setdefault(key, (p, out, len(screened)))
        return out

    chosen = optimize_cell_auto(problem, auto, solver, objective, maxiter, progress, local=screen)
    choice = chosen.choice
    order = sorted(screened.items(), key=lambda kv: (rank(kv[1][1].result), kv[1][2]))
    best, searched, n_runs = None, [], len(screened)
    finals, lead = {}, None
    for n, (key, (p, first, _)) in enumerate(order):
        screen_rank = rank(first.result)
        lead = screen_rank if lead is None else lead
        if n >= AUTO_SEARCHED and best.feasible and screen_rank > lead:  # ties with the best screened: searched
            break
        out = _search(p, solver, objective, maxiter, progress, budget, first=first)
        out.configurations = list(key)
        n_runs += out.result.starts - 1
        searched.append(list(key))
        finals[key] = out
        if best is None or rank(out.result) < rank(best.result):
            best = out
    tried = []
    for configs, feasible, key_rank in choice.tried:
        f = finals.get(tuple(configs))
        tried.append((configs, feasible, key_rank) if f is None else (configs, bool(f.feasible), rank(f.result)))
    best.choice = dataclasses.replace(choice, tried=tried)
    return best, searched, n_runs


# ----------------------------------------------------------------------------------------
# proofs


@dataclasses.dataclass
class CellCertificate:
    """A proof that no layout of the cell is feasible: ``kind`` (``configuration``,
    ``enclosing-ball``, ``bound-box``, ``fixed-frame``), ``stations`` the names it is about,
    ``text`` the argument in words (mm, deg), ``numbers`` the quantities (SI) it rests on."""

    kind: str
    stations: tuple
    text: str
    numbers: dict = dataclasses.field(default_factory=dict)

    def as_dict(self):
        return {"kind": self.kind, "stations": list(self.stations), "text": self.text, "numbers": dict(self.numbers)}


def _station_label(labels, i, j):
    if labels is not None and labels[i] is not None and j < len(labels[i]):
        return str(labels[i][j])
    return f"pose {j}"


def _config_names(configs):
    from ..kinematics import CONFIG_NAMES

    if sorted(configs) == list(range(8)):
        return "any configuration"
    return ", ".join(CONFIG_NAMES[c] for c in configs)


def _rigid_groups(problem):
    """Stations whose poses keep their relative positions whatever the variables: grouped by
    the last block with free variables in their chain (None: nothing moves them in the
    world). Returns ``{key: [(station index, rest (4, 4))]}``, ``rest`` the station's frame
    in that block's frame (the world's for None), from the fixed blocks after it."""
    layout = problem.layout
    frames = layout.block_frames(problem.start())
    groups = {}
    for i in range(len(problem.stations)):
        chain = layout.chains[i]
        free = [j for j, b in enumerate(chain) if layout.blocks[b].size]
        last = free[-1] if free else -1
        rest = np.eye(4)
        for b in chain[last + 1 :]:
            rest = rest @ frames[b]
        groups.setdefault(None if last < 0 else chain[last], []).append((i, rest))
    return groups


def prove_cell(problem, allowed=None, labels=None, max_cells=PROOF_CELLS):
    """A :class:`CellCertificate` that no layout the cell's variables and bounds allow is
    feasible, or None (not proved; never "feasible"). ``allowed`` per station the
    configurations it may take (default its own); ``labels`` per station its poses' names.
    The arguments (module docstring) in order: a configuration without any allowed reach,
    the enclosing ball of each station, of each rigid group of stations, then -- with the
    base fixed only -- each station's branch and bound (``max_cells`` cells, no time limit:
    the same verdict on any machine) or, for a station nothing moves, the tests at its frame.
    Uses the joint limits and ``min_margin`` only (the design keys, the cell constraints and a
    requested tolerance only make a cell harder, so the proof holds for them too)."""
    from .. import certificates as cert

    stations = problem.stations
    allowed = [[st.configuration] for st in stations] if allowed is None else [list(a) for a in allowed]
    margins = np.full(6, float(problem.min_margin))
    shells = {}

    def shell(c):
        if c not in shells:
            shells[c] = cert.Shell(problem.robot, c, margins)
        return shells[c]

    present = [i for i, st in enumerate(stations) if st.slot2station.shape[0] > 0]
    # stations with per-pose tool angles (an off-axis tool_axis): their wrist centres turn with the
    # angles, so the WCP arguments (2, 3) leave them out (a proof over the others still holds)
    fixed = [i for i in present if getattr(problem, "station_angles", [None] * len(stations))[i] is None]
    # 1. a station none of whose configurations lets joint 3 reach
    for i in present:
        if all(not shell(c).r_intervals for c in allowed[i]):
            return CellCertificate(
                "configuration",
                (stations[i].name,),
                f"station {stations[i].name}: in {_config_names(allowed[i])} joint 3 cannot be within its limits "
                "(less the margin) at any reachable wrist position: none of its poses is feasible at any frame.",
                {"r_min": shell(allowed[i][0]).r_min, "r_max": shell(allowed[i][0]).r_max},
            )
    # 2. enclosing balls: each station alone, then each rigid group of several stations
    singles = [[(i, np.eye(4))] for i in fixed]
    groups = [[m for m in g if m[0] in fixed] for g in _rigid_groups(problem).values()]
    for members in singles + [g for g in groups if len(g) > 1]:
        found = _group_ball(problem, members, allowed, shell, labels)
        if found is not None:
            return found
    # 3. the base fixed: each station's frame relative to the base is its only freedom
    if problem.layout.blocks[0].size == 0:
        for i in fixed:
            found = _fixed_base_proof(problem, i, allowed[i], margins, shell, labels, max_cells)
            if found is not None:
                return found
    return None


def _group_ball(problem, members, allowed, shell, labels):
    """The enclosing-ball argument for stations ``members`` ``[(i, rest)]`` rigid together."""
    from .. import certificates as cert

    W, who = [], []
    for i, rest in members:
        w = _wcps(problem, problem.stations[i].slot2station)
        W.append(w @ rest[:3, :3].T + rest[:3, 3])
        who += [(i, j) for j in range(w.shape[0])]
    W = np.concatenate(W)
    configs = sorted({c for i, _ in members for c in allowed[i]})
    R_s = max(shell(c).R_s for c in configs)
    radius, subset = cert.enclosing_ball_lower_bound(W)
    if not radius > R_s + cert.LENGTH_TOL:
        return None
    st = problem.stations
    names = tuple(dict.fromkeys(st[who[k][0]].name for k in subset))
    poses = ", ".join(f"{st[who[k][0]].name} {_station_label(labels, *who[k])}" for k in subset)
    if len(members) == 1:
        i = members[0][0]
        head = f"station {st[i].name}: the wrist centres of {poses} cannot all lie in any ball of radius under "
        tail = "wherever the station is (it moves rigidly)"
    else:
        group = ", ".join(st[i].name for i, _ in members)
        head = (
            f"stations {group} keep their relative positions whatever the variables (they move rigidly together "
            f"relative to the robot base): the wrist centres of {poses} cannot all lie in any ball of radius under "
        )
        tail = "wherever they are"
    text = (
        f"{head}{radius * 1e3:.1f} mm, {tail}, but every wrist centre the robot reaches in "
        f"{_config_names(configs)} lies within {R_s * 1e3:.1f} mm of the shoulder-height point on axis 1."
    )
    return CellCertificate(
        "enclosing-ball", names, text, {"enclosing_radius": float(radius), "workspace_radius": float(R_s)}
    )


def _fixed_base_proof(problem, i, configs, margins, shell, labels, max_cells):
    """Station ``i`` with the base fixed: its frame's branch and bound in each configuration
    (a certificate in every one proves the cell), or the tests at its one frame."""
    from .. import certificates as cert

    layout = problem.layout
    st = problem.stations[i]
    frames = layout.block_frames(problem.start())
    world2base = tf.invert(frames[0])
    chain = layout.chains[i]
    free = [j for j, b in enumerate(chain) if layout.blocks[b].size]
    names = [_station_label(labels, i, j) for j in range(st.slot2station.shape[0])]
    texts, numbers = [], {}
    for c in configs:
        sh = shell(c)
        if st.tool_axis is not None and sh.joint6_limited:
            return None  # q6 turns freely about the flange axis: the joint-6 test does not apply
        if not free:  # nothing moves the station: the tests at its one frame (box2base fixed)
            S = layout.station_frame(frames, i)
            W = cert.wcp_in_box(problem.robot, st.slot2station, problem.tool)
            Z = cert.wrist_in_box(problem.robot, st.slot2station, problem.tool)
            balls = cert.cell_balls(sh, W, Z, world2base @ S, np.zeros(6), (), np.zeros((1, 0)), np.zeros((1, 0)))
            code = sh.misses(**balls)[0]
            bad = np.flatnonzero(code > 0)
            if bad.size == 0:
                return None
            j = int(bad[0])
            texts.append(
                f"in {_config_names([c])} {names[j]} fails: {cert.REASONS[int(code[j])][1]} "
                f"({bad.size} of {code.size} poses fail)"
            )
            continue
        (j,) = free  # a cell's chain has one free block (the root station's; tied ones have none)
        prefix = np.eye(4)
        for b in chain[:j]:
            prefix = prefix @ frames[b]
        rest = np.eye(4)
        for b in chain[j + 1 :]:
            rest = rest @ frames[b]
        block = layout.blocks[chain[j]]
        proof = cert.prove_infeasible(
            problem.robot,
            c,
            rest[None] @ st.slot2station,
            problem.tool,
            world2base @ prefix,
            block.p0,
            block.free,
            block.bounds,
            margins,
            labels=names,
            max_cells=max_cells,
            time_limit=math.inf,
        )
        if proof is None:
            return None
        texts.append(f"in {_config_names([c])}: {proof.text}")
        numbers[f"config{c}"] = proof.as_dict()
    kind = "fixed-frame" if not free else "bound-box"
    what = "nothing moves it" if not free else "its frame's variables and bounds"
    text = f"station {st.name} (the robot base is fixed; {what}): " + " ".join(texts)
    return CellCertificate(kind, (st.name,), text, numbers)
