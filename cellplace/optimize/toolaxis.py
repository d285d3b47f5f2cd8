"""Free rotation about the TCP's z axis (``tool_axis`` of an operation), in closed form.

A symmetric workpiece may be grasped at any angle psi about the TCP's z axis (Weiss
2018, "Cartesian degrees of freedom using virtual joints"): the target becomes
``tcp2base @ Rz(psi)``. When the TCP lies on the flange axis (tool z parallel to the
flange z and the TCP on it, :func:`on_flange_axis`) and the flange axis is axis 6, the
rotation moves only joint 6: ``q6(psi) = q6(0) + kappa * psi`` with ``kappa = +-1``
(:func:`q6_rate`), so no optimiser variable is needed.

The rule (:meth:`ToolAxis.choose`): per pose, the psi that puts q6 at the middle of its
range (the best margin); with ``[lo, hi]`` the nearest admissible psi to it, i.e. psi
clipped to the interval (whichever end gives q6 the larger margin if the middle's psi
lies outside). Every pose therefore gets the *same* q6 (the middle) wherever the
interval allows: neighbouring poses are consistent in joint space, and joint 6 does not
move between them. The only jump of psi is at +-180 deg, where Rz(+180) = Rz(-180) is
the same grasp and q6 the same.

Off the flange axis (the TCP off the flange's z axis, or the tool z not parallel to it,
or a flange axis that is not joint 6's) the rotation moves the wrist centre and every
joint: :class:`ToolAngleFreedom` then gives the optimiser one variable per pose (the
:class:`~cellplace.optimize.variables.ToolAngles` block, derivatives in
:meth:`ToolAngleFreedom.tangents`), and the reported angle at a given box frame is the
one that maximises the pose's worst joint-limit margin (:meth:`ToolAngleFreedom.best_angles`,
the analogue of q6 at the middle of its range: a 1-D search per pose, vectorised).

Pure math, SI units (rad); no I/O.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = [
    "AXIS_TOL_POS",
    "AXIS_TOL_ROT",
    "Motion",
    "ToolAngleFreedom",
    "ToolAxis",
    "closed_form",
    "on_flange_axis",
    "q6_rate",
    "rz",
    "wrap_pi",
]

#: the TCP may be this far (m) off the flange axis and still count as on it
AXIS_TOL_POS = 1e-6
#: the tool's z may be this far (rad) from the flange z and still count as parallel
AXIS_TOL_ROT = 1e-6


def wrap_pi(a):
    """Angles wrapped into [-pi, pi)."""
    return np.remainder(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi


def on_flange_axis(tool, tol_pos=AXIS_TOL_POS, tol_rot=AXIS_TOL_ROT) -> bool:
    """True if the TCP of ``tool`` (``tcp2flange``, (4, 4), m) lies on the flange's z axis
    and its z is parallel (same direction or opposite) to the flange's z."""
    tool = np.asarray(tool, dtype=float)
    z = tool[:3, 2]
    angle = np.arccos(np.clip(abs(z[2]), -1.0, 1.0))
    return bool(np.hypot(tool[0, 3], tool[1, 3]) <= tol_pos and angle <= tol_rot)


def q6_rate(robot, tol=AXIS_TOL_ROT):
    """``kappa`` with ``dq6 = kappa * dpsi`` for a rotation psi about the flange z, or None if
    the flange's z is not joint 6's axis (``B6`` moves it off DH z6) or a rotation of joint 6
    would move another controller joint (a coupling)."""
    b6 = robot.geometry.B6
    z = b6[:3, 2]
    if np.hypot(b6[0, 3], b6[1, 3]) > AXIS_TOL_POS or abs(abs(z[2]) - 1.0) > tol:
        return None
    sigma = float(np.sign(z[2]))  # flange Rz(psi) = DH Rz(sigma psi): theta6 += sigma psi
    dq = np.linalg.inv(robot.joint_map)[:, 5]
    if np.any(np.abs(np.delete(dq, 5)) > 1e-12):
        return None
    return sigma * float(dq[5])


def closed_form(robot, tool) -> bool:
    """Whether the rotation about the TCP z of ``tool`` moves joint 6 only (:class:`ToolAxis`)."""
    return on_flange_axis(tool) and q6_rate(robot) is not None


def rz(psi):
    """``Rz(psi)`` ``(..., 4, 4)`` for angles ``psi`` ``(...)`` (rad)."""
    psi = np.asarray(psi, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    out = np.zeros(psi.shape + (4, 4))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    out[..., 3, 3] = 1.0
    return out


def _per_pose(per_pose):
    """``enabled``, ``free`` (N,) bool and ``lo``, ``hi`` (N,) rad of a per-pose list of None,
    ``"free"`` or ``(lo, hi)`` (free poses: [-pi, pi))."""
    n = len(per_pose)
    enabled = np.array([p is not None for p in per_pose], dtype=bool)
    free = np.array([isinstance(p, str) for p in per_pose], dtype=bool)
    lo = np.full(n, -np.pi)
    hi = np.full(n, np.pi)
    for i, p in enumerate(per_pose):
        if p is not None and not isinstance(p, str):
            lo[i], hi[i] = p
    return enabled, free, lo, hi


@dataclass(frozen=True, eq=False)
class ToolAxis:
    """The tool-axis freedom of N poses: ``enabled`` (N,) bool, ``lo``, ``hi`` (N,) rad (the
    admissible psi; ``free`` poses have [-pi, pi)), ``free`` (N,) bool, and the robot's
    joint-6 data ``kappa``, ``lower6``, ``upper6`` (rad)."""

    enabled: np.ndarray
    free: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    kappa: float
    lower6: float
    upper6: float

    @classmethod
    def of(cls, robot, per_pose):
        """From a per-pose list of None (fixed grasp), ``"free"`` or ``(lo, hi)`` (rad)."""
        kappa = q6_rate(robot)
        if kappa is None:
            raise ValueError("the flange axis is not joint 6's axis")
        enabled, free, lo, hi = _per_pose(per_pose)
        return cls(enabled, free, lo, hi, float(kappa), float(robot.lower[5]), float(robot.upper[5]))

    @classmethod
    def for_job(cls, job):
        """The job's freedom (its operations' ``tool_axis``), or None if no operation has one:
        a :class:`ToolAxis` (closed form) where the TCP lies on the flange axis, else a
        :class:`ToolAngleFreedom` (an optimiser variable per pose)."""
        ops = getattr(job, "op_tool_axis", ())
        if not any(p is not None for p in ops):
            return None
        per_pose = [ops[o] for o in job.operation]
        if not closed_form(job.robot, job.tool):
            spec = getattr(job, "optimize", None)
            design = tuple(float(getattr(spec, k, 0.0)) for k in ("reach_margin", "min_elbow", "min_wrist"))
            return ToolAngleFreedom.of(per_pose, design)
        return cls.of(job.robot, per_pose)

    @property
    def mid6(self):
        return 0.5 * (self.lower6 + self.upper6)

    def _margin(self, q6):
        """q6's margin (rad) at its 2*pi-equivalent nearest the middle of the range."""
        half = 0.5 * (self.upper6 - self.lower6)
        return half - np.abs(wrap_pi(q6 - self.mid6))

    def choose(self, q6):
        """The angle psi (N,) rad for nominal joint-6 values ``q6`` (N,) and whether it lies
        strictly inside its interval (N,) bool (there dq6/dx = 0: q6 is held at the middle).
        ``q6`` may hold M x N values (M candidate frames, pose axis last, flattened)."""
        q6 = np.asarray(q6, dtype=float)
        shape = q6.shape
        q6 = q6.reshape(-1, self.enabled.shape[0])  # M x N poses (many candidate frames at once)
        psi, inside = self._choose(q6)
        return psi.reshape(shape), np.broadcast_to(inside, q6.shape).reshape(shape)

    def _choose(self, q6):
        best = wrap_pi((self.mid6 - q6) / self.kappa)  # q6 + kappa * best = the middle (mod 2 pi)
        psi = np.where(self.free, best, 0.0)
        inside = self.free & self.enabled
        bounded = self.enabled & ~self.free
        if bounded.any():
            lo, hi = self.lo, self.hi
            cand = lo + np.remainder(best - lo, 2 * np.pi)  # the equivalent of best at or above lo
            ok = cand <= hi
            m_lo = self._margin(q6 + self.kappa * lo)
            m_hi = self._margin(q6 + self.kappa * hi)
            end = np.where(
                m_hi > m_lo + 1e-12, hi, np.where(m_lo > m_hi + 1e-12, lo, np.where(abs(hi) < abs(lo), hi, lo))
            )
            psi = np.where(bounded, np.where(ok, cand, end), psi)
            inside = inside | (bounded & ok)
        psi = np.where(self.enabled, psi, 0.0)
        return psi, inside

    def apply(self, res, reference=None):
        """Rotate every enabled pose of a :class:`~cellplace.virtual.BranchResult` by its chosen
        psi: ``res.q[:, 5]`` (and ``res.dq[..., 5]``) changed in place; returns psi (N,) rad.

        The new q6 is the 2*pi-equivalent that :func:`~cellplace.virtual.solve_branch` would
        report: nearest ``reference[:, 5]`` if given (``(N, 6)``, continuity along an
        optimiser's path), else nearest the middle of the range. Where psi lies inside its interval q6
        sits at the middle whatever the placement, so its derivative is 0; at an end of the
        interval psi is constant and q6 moves with the pose.
        """
        psi, inside = self.choose(res.q[:, 5])
        q6 = res.q[:, 5] + self.kappa * psi
        centre = self.mid6 if reference is None else np.asarray(reference, dtype=float)[:, 5]
        res.q[:, 5] = centre + wrap_pi(q6 - centre)
        if res.dq is not None:
            res.dq[..., 5] = np.where(inside, 0.0, res.dq[..., 5])
        return psi


#: the 1-D search of :meth:`ToolAngleFreedom.best_angles`: samples of the coarse grid over
#: the interval (2 deg apart for ``free``), then rounds of 17 samples over +-one spacing
#: around the best, the spacing divided by 8 each round (2 deg / 8^10: far below 1e-9 rad)
GRID = 181
ROUNDS = 10
REFINE = 17
#: poses x samples per batched backward transform of the search (bounded memory)
SEARCH_BLOCK = 20_000
#: margins (rad) closer than this count as equal in the leximin comparison of :meth:`ToolAngleFreedom.best_angles`
TIE = 1e-9
#: the score of a pose out of reach: below every margin (rad), minus how far out it is (m)
OUT_SCORE = -100.0
#: common angles :meth:`ToolAngleFreedom.motion_angles` climbs from (one motion asked for)
MOTION_STARTS = 8
#: common angles (local maxima) :meth:`ToolAngleFreedom.motion_angles` tries after the climbed ones
COMMON_BEST = 4
#: at most this many joints get sided candidates (:meth:`ToolAngleFreedom._sided`: 2^k of them)
SIDED_JOINTS = 2


@dataclass(frozen=True, eq=False)
class ToolAngleFreedom:
    """The tool-axis freedom where it is not solved in closed form (the TCP off the flange
    axis): ``enabled``, ``free`` (N,) bool, ``lo``, ``hi`` (N,) rad as :class:`ToolAxis`.

    The optimiser carries one angle per enabled pose (:meth:`block`); the target of pose
    ``i`` is ``tcp2base_i @ Rz(psi_i)``. At a fixed box frame the reported angle is
    :meth:`best_angles` (the largest worst joint margin), so ``check`` and ``optimize``
    report the same angles at the same frame.
    """

    enabled: np.ndarray
    free: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    #: the job's design keys ``(reach_margin (m), min_elbow (rad), min_wrist (rad))`` (0 = not
    #: asked for): the angle rule ranks their slacks too (:meth:`_margins`)
    design: tuple = (0.0, 0.0, 0.0)

    @classmethod
    def of(cls, per_pose, design=(0.0, 0.0, 0.0)):
        """From a per-pose list of None (fixed grasp), ``"free"`` or ``(lo, hi)`` (rad), and the
        design keys ``(reach_margin, min_elbow, min_wrist)`` (m, rad, rad)."""
        return cls(*_per_pose(per_pose), tuple(float(d) for d in design))

    @property
    def n_poses(self) -> int:
        return int(self.enabled.shape[0])

    def block(self):
        """The optimiser's :class:`~cellplace.optimize.variables.ToolAngles` block (free poses unbounded)."""
        from .variables import ToolAngles

        idx = np.flatnonzero(self.enabled)
        lo = np.where(self.free[idx], -np.inf, self.lo[idx])
        hi = np.where(self.free[idx], np.inf, self.hi[idx])
        return ToolAngles(idx, np.stack([lo, hi], axis=1), self.n_poses)

    @staticmethod
    def tangents(tcp2base, wcp):
        """The derivative of pose ``i`` w.r.t. its own angle: ``dwcp`` ``(N, 3)`` and ``domega``
        ``(N, 3)`` in the base frame, for the rotated targets ``tcp2base`` ``(N, 4, 4)``
        (``target @ Rz(psi)``) and their wrist centres ``wcp`` ``(N, 3)``.

        Turning the target by d psi about its own z is an angular velocity ``omega = z_tcp``
        (the target's z axis, which the rotation keeps) about the axis through the TCP, so
        every point of the flange moves by ``omega x (p - tcp)``."""
        z = tcp2base[:, :3, 2]
        return np.cross(z, wcp - tcp2base[:, :3, 3]), z

    def best_angles(self, robot, configuration, tcp2base, tool, min_margin=0.0, motion=None):
        """Per pose ``(N,)`` rad the angle in its interval with the largest worst margin (the
        six joints' distances to their limits, rad, the wrist centre's distance from the
        stretched or folded arm per unit of reach beyond ``reach_margin``, and the slacks of
        the design keys ``min_elbow``, ``min_wrist`` asked for, :attr:`design`; exact
        transform in ``configuration``); ties (within :data:`TIE`) go
        to the larger second-worst margin, and so on (leximin), then to the angle nearest 0
        (clipped into the interval); a pose out of reach for every angle: the one nearest the
        workspace. 0 for poses without the freedom. The joints' distances count beyond
        ``min_margin`` (rad, the job's ``optimize.min_margin``), so that an angle the exact
        check accepts is preferred to one with a wider reach margin that it refuses.
        ``tcp2base`` ``(N, 4, 4)`` the nominal targets, ``tool`` ``tcp2flange``.

        ``motion`` (a :class:`Motion`, the job asks for one motion): if the per-pose angles
        break the motion, :meth:`motion_angles` looks for angles of one motion with every
        pose feasible; found, they are returned instead (else the per-pose angles)."""
        psi = np.zeros(self.n_poses)
        idx = np.flatnonzero(self.enabled)
        if idx.size == 0:
            return psi
        T = np.asarray(tcp2base, dtype=float)[idx]
        lo, hi, free = self.lo[idx], self.hi[idx], self.free[idx]
        centre = np.clip(0.0, lo, hi)
        cand = self._grid(idx)
        margins = self._margins(robot, configuration, T, tool, cand, min_margin)
        best = _pick(margins, cand, centre)
        best = self._refine(robot, configuration, T, tool, best, centre, idx, min_margin)
        psi[idx] = np.where(free, wrap_pi(best), best)
        if motion is not None:
            other = self.motion_angles(robot, configuration, tcp2base, tool, min_margin, motion, psi, (cand, margins))
            if other is not None:
                return other
        return psi

    def _grid(self, idx):
        """The coarse grid ``(n, GRID)`` of the poses ``idx``: 2 deg apart for ``free`` (no
        endpoint), ``GRID`` samples from ``lo`` to ``hi`` for an interval."""
        lo, hi, free = self.lo[idx], self.hi[idx], self.free[idx]
        u = np.where(
            free[:, None], np.linspace(0.0, 1.0, GRID, endpoint=False)[None], np.linspace(0.0, 1.0, GRID)[None]
        )
        return lo[:, None] + u * (hi - lo)[:, None]

    def _refine(self, robot, configuration, T, tool, best, centre, idx, min_margin, chart=None):
        """:data:`ROUNDS` rounds of :data:`REFINE` samples over +-one spacing around ``best``
        ``(n,)`` (the spacing divided by 8 each round); ``T``, ``best``, ``centre`` may hold
        several copies of the poses ``idx`` (``(R * n, ...)``, ``idx`` tiled); ``chart`` the
        joints' centre of :meth:`_margins`."""
        lo, hi, free = self.lo[idx], self.hi[idx], self.free[idx]
        step = np.where(free, 2 * np.pi / GRID, (hi - lo) / (GRID - 1))
        offsets = np.linspace(-1.0, 1.0, REFINE)
        for _ in range(ROUNDS):
            cand = best[:, None] + offsets[None] * step[:, None]
            cand = np.where(free[:, None], cand, np.clip(cand, lo[:, None], hi[:, None]))
            best = _pick(self._margins(robot, configuration, T, tool, cand, min_margin, chart), cand, centre)
            step = step / 8
        return best

    def motion_angles(self, robot, configuration, tcp2base, tool, min_margin, motion, psi=None, grid=None):
        """Angles ``(N,)`` rad of one motion with every pose feasible, or None if none is found
        (the rule of :meth:`best_angles` with ``motion``; a function of the targets only, so
        ``check`` and ``optimize`` report the same).

        The per-pose angles ``psi`` (default :meth:`best_angles` without ``motion``) if they
        pass; else three families of candidates, tried in this order, each vectorised over the
        poses: :meth:`_sided` (a joint that wraps charted on one side of its stop),
        :meth:`_climbed` (every pose climbs its margin from common starting angles) and
        :meth:`_common` (one common angle). A candidate passes if it is one motion
        (:func:`cellplace.continuity.continuity`, as ``check``) with every pose reachable,
        within the limits by ``min_margin`` and holding the design keys (:meth:`_passes`); the
        first family with a passing candidate decides: its candidate with the largest smallest
        joint margin over the poses, ties to the earlier one."""
        idx = np.flatnonzero(self.enabled)
        if psi is None:
            psi = self.best_angles(robot, configuration, tcp2base, tool, min_margin)
        if idx.size == 0 or self._passes(robot, configuration, tcp2base, tool, psi, min_margin, motion) is not None:
            return psi
        T = np.asarray(tcp2base, dtype=float)[idx]
        families = (
            lambda: self._sided(robot, configuration, tcp2base, T, tool, idx, psi, min_margin, motion),
            lambda: self._climbed(robot, configuration, T, tool, idx, min_margin, grid),
            lambda: self._common(robot, configuration, T, tool, idx, min_margin),
        )
        for family in families:  # three families, the later ones only when the earlier found nothing
            outs, qs, held, status = [], [], [], []
            for angles in family():  # a few candidates, each vectorised over the poses
                out = np.zeros(self.n_poses)
                out[idx] = angles
                res = self._joints(robot, configuration, tcp2base, tool, out)
                outs.append(out)
                qs.append(res.q)
                status.append(res.status)
                held.append(all(np.all(v >= 0) for v in self._design_slacks(robot, res)))
            if not outs:
                continue
            # one motion: the family's candidates checked together (Motion.ok_many, the same verdicts)
            ok = np.asarray(held) & motion.ok_many(robot, np.stack(qs), np.stack(status), min_margin)
            found = [(-np.min(np.minimum(qs[k] - robot.lower, robot.upper - qs[k])), k) for k in np.flatnonzero(ok)]
            if found:
                return outs[min(found)[1]]
        return None

    def _climbed(self, robot, configuration, T, tool, idx, min_margin, grid=None):
        """:data:`MOTION_STARTS` candidates ``(n,)``: from each common angle (spread evenly over
        every pose's interval, as a fraction of it) every pose climbs its leximin margin on the
        coarse grid (``grid`` = ``(cand, margins)`` if already computed) to the nearest local
        best (ties stop the climb), refined as :meth:`best_angles` does. Neighbouring poses
        climbing from one angle end in the same basin, so their joints stay close."""
        free = self.free[idx]
        cand, margins = grid if grid is not None else (None, None)
        if cand is None:
            cand = self._grid(idx)
            margins = self._margins(robot, configuration, T, tool, cand, min_margin)
        n, g = cand.shape
        r = MOTION_STARTS
        u = (np.arange(r) + 0.5) / r  # fractions of every pose's interval
        start = np.rint(u[:, None] * np.where(free, g, g - 1)[None]).astype(int) % g  # (R, n) grid indices
        at = _climb(margins, start, free)  # (R, n)
        best = cand[np.arange(n)[None], at].ravel()
        best = self._refine(
            robot, configuration, np.tile(T, (r, 1, 1)), tool, best, best.copy(), np.tile(idx, r), min_margin
        )
        return list(np.where(np.tile(free, r), wrap_pi(best), best).reshape(r, n))

    def _sided(self, robot, configuration, tcp2base, T, tool, idx, psi, min_margin, motion):
        """Candidates ``(n,)`` for a motion whose per-pose angles ``psi`` put a joint on both
        sides of a stop (a wrap of a joint whose range is at most one turn: its values near
        both limits): the per-pose rule of :meth:`best_angles` with the joint's values charted
        around ``mid +- pi/2`` instead of the middle (:meth:`_margins` ``centre``), which
        counts a value on the other side of the stop as beyond the limit. Every combination
        of sides of up to :data:`SIDED_JOINTS` such joints (the ones that wrap, lowest first)."""
        from .. import continuity as ct

        q = self._joints(robot, configuration, tcp2base, tool, psi).q
        wrist = np.abs(np.sin(robot.theta_from_q(q)[:, 4]))
        events = ct.continuity(q, robot.lower, robot.upper, motion.index, motion.operation, None, wrist).events
        narrow = robot.upper - robot.lower <= 2 * np.pi + 1e-9
        joints = sorted({j for e in events if e.kind == "wrap" for j in e.joints if narrow[j]})[:SIDED_JOINTS]
        if not joints:
            return []
        mid = 0.5 * (robot.lower + robot.upper)
        lo, hi = self.lo[idx], self.hi[idx]
        zero = np.clip(0.0, lo, hi)
        cand = self._grid(idx)
        out = []
        for signs in np.array(np.meshgrid(*[[1.0, -1.0]] * len(joints), indexing="ij")).reshape(len(joints), -1).T:
            centre = mid.copy()
            centre[joints] += signs * np.pi / 2
            best = _pick(self._margins(robot, configuration, T, tool, cand, min_margin, centre), cand, zero)
            best = self._refine(robot, configuration, T, tool, best, zero, idx, min_margin, centre)
            out.append(np.where(self.free[idx], wrap_pi(best), best))
        return out

    def _common(self, robot, configuration, T, tool, idx, min_margin):
        """Up to :data:`COMMON_BEST` candidates ``(n,)`` that turn every pose ``idx`` by one
        common angle (the same grasp in the box frame for every pose, inside every pose's
        interval): the best local maxima, on a grid of :data:`GRID` common angles, of the
        poses' smallest worst margin (leximin over the poses' sorted worst margins is not
        needed: the smallest decides feasibility), each refined as :meth:`_refine` does."""
        lo, hi = float(self.lo[idx].max()), float(self.hi[idx].min())
        if lo > hi:
            return []
        full = bool(self.free[idx].all()) or hi - lo >= 2 * np.pi - 1e-12
        grid = lo + (hi - lo) * np.linspace(0.0, 1.0, GRID, endpoint=not full)
        n = idx.size

        def score(c):  # c (G,) common angles -> (G,) the smallest worst margin over the poses
            m = self._margins(robot, configuration, T, tool, np.broadcast_to(c, (n, c.size)), min_margin)
            return m[..., 0].min(axis=0)

        f = score(grid)
        left, right = np.roll(f, 1), np.roll(f, -1)
        if not full:
            left[0], right[-1] = -np.inf, -np.inf
        peaks = np.flatnonzero((f >= left) & (f >= right))
        peaks = peaks[np.argsort(-f[peaks], kind="stable")][:COMMON_BEST]
        step = (hi - lo) / (GRID if full else GRID - 1)
        offsets = np.linspace(-1.0, 1.0, REFINE)
        out = []
        for c in grid[peaks]:  # a few peaks, each a 1-D search vectorised over the poses
            for _ in range(ROUNDS):
                cand = c + offsets * step
                cand = cand if full else np.clip(cand, lo, hi)
                c = float(cand[np.argmax(score(cand))])  # ties to the first (the lowest angle)
                step = step / 8
            step = (hi - lo) / (GRID if full else GRID - 1)
            out.append(np.full(n, wrap_pi(c) if full else c))
        return out

    @staticmethod
    def _joints(robot, configuration, tcp2base, tool, psi):
        """The exact transform (a BranchResult) of the targets turned by ``psi``."""
        from .. import transforms as tf
        from ..virtual import solve_branch

        F = np.asarray(tcp2base, dtype=float) @ rz(psi) @ tf.invert(tool)
        return solve_branch(robot, F, configuration)

    def _passes(self, robot, configuration, tcp2base, tool, psi, min_margin, motion):
        """The joints ``(N, 6)`` at the angles ``psi`` if every pose is feasible (reachable,
        within the limits by ``min_margin``, the design keys held) and they are one motion
        (:meth:`Motion.ok`), else None."""
        res = self._joints(robot, configuration, tcp2base, tool, psi)
        if not motion.ok(robot, res.q, res.status, min_margin):
            return None
        slack = self._design_slacks(robot, res)
        return res.q if all(np.all(v >= 0) for v in slack) else None

    def _design_slacks(self, robot, res):
        """The design keys' slacks per pose (a list of ``(N,)``, >= 0 holds; the exact check's
        :func:`~cellplace.optimize.tolerance.pose_slacks`): ``reach_margin`` in units of the
        robot's reach, ``min_elbow`` and ``min_wrist`` in rad; only the keys asked for."""
        reach_margin, min_elbow, min_wrist = self.design
        geo = robot.geometry
        a2, L3 = abs(geo.a2), geo.L3
        out = []
        if reach_margin > 0 or min_elbow > 0:
            r = np.sqrt(np.maximum(geo.a2 * geo.a2 + L3 * L3 + 2 * geo.a2 * L3 * res.cos_elbow, 0.0))
            if reach_margin > 0:
                out.append((np.minimum(a2 + L3 - r, r - abs(a2 - L3)) - reach_margin) / max(robot.reach, 1e-3))
            if min_elbow > 0:
                out.append(np.arccos(np.clip((r * r - a2 * a2 - L3 * L3) / (2 * a2 * L3), -1.0, 1.0)) - min_elbow)
        if min_wrist > 0:
            out.append(np.arcsin(np.minimum(np.abs(res.sin_q5), 1.0)) - min_wrist)
        return out

    def _margins(self, robot, configuration, T, tool, cand, min_margin=0.0, centre=None):
        """The sorted margins ``(n, G, K)`` (K = 7 plus the design keys asked for) of the candidates ``cand`` ``(n, G)`` of every pose
        (:func:`_pick` chooses among them): the six joints' distances to their limits (rad)
        beyond ``min_margin`` and the wrist centre's distance from the stretched or folded arm
        divided by the robot's reach (the reach margin, as the optimiser's reach rows measure
        it, beyond ``reach_margin``), the design keys' slacks asked for (``min_elbow``,
        ``min_wrist``, rad: :meth:`_design_slacks`), ascending. Out of reach: below every
        margin, nearer the workspace better.

        ``centre`` ``(6,)`` rad (optional): each joint's value taken as its 2*pi-equivalent
        within half a turn of it before its distances to the limits are measured (a value on
        the far side of the turn opposite ``centre`` counts as beyond a limit): moved off the
        middle of the range, this keeps every pose on one side of a stop (:meth:`motion_angles`)."""
        from .. import kinematics as kin
        from .. import transforms as tf
        from ..virtual import solve_branch

        n, g = cand.shape
        tool_inv = tf.invert(tool)
        geo = robot.geometry
        base = geo.a2 * geo.a2 + geo.L3 * geo.L3
        r_str, r_fold = abs(geo.a2) + geo.L3, abs(abs(geo.a2) - geo.L3)
        reach = max(robot.reach, 1e-3)
        extra = int(self.design[1] > 0) + int(self.design[2] > 0)  # min_elbow, min_wrist
        margins = np.empty((n, g, 7 + extra))
        per = max(1, SEARCH_BLOCK // g)
        for i in range(0, n, per):
            c = cand[i : i + per]
            F = (T[i : i + per, None] @ rz(c)) @ tool_inv
            res = solve_branch(robot, F.reshape(-1, 4, 4), configuration)
            # the wrist centre's distance from the stretched and the folded arm, per unit of reach
            # (linear in the WCP's motion, as the optimiser's reach rows)
            r = np.sqrt(np.maximum(base + 2 * geo.a2 * geo.L3 * res.cos_elbow, 0.0))
            room = (np.minimum(r_str - r, r - r_fold) - self.design[0]) / reach
            q = res.q if centre is None else centre + wrap_pi(res.q - centre)
            joints = np.minimum(q - robot.lower, robot.upper - q) - min_margin
            keys = self._design_slacks(robot, res)[int(self.design[0] > 0) :]  # min_elbow, min_wrist
            m = np.concatenate([joints, room[:, None], *[k[:, None] for k in keys]], axis=-1)
            m = np.sort(m, axis=-1)
            out = (res.status == kin.OUT_OF_REACH)[:, None]
            m = np.where(out, OUT_SCORE - (np.abs(res.v) + res.lateral)[:, None], m)
            margins[i : i + per] = m.reshape(c.shape + (m.shape[-1],))
        return margins


@dataclass(frozen=True, eq=False)
class Motion:
    """What one motion means for :meth:`ToolAngleFreedom.motion_angles`: the poses' grid
    ``index`` ``(N, 2)`` and ``operation`` ``(N,)`` (visiting order and close pairs, as
    :func:`cellplace.continuity.continuity` takes them)."""

    index: np.ndarray
    operation: np.ndarray

    @functools.cached_property
    def pairs(self):
        """The pairs the exact check analyses (:func:`cellplace.continuity.analysis_pairs`), once
        (None without grid indices: :func:`~cellplace.continuity.continuous_many` makes them)."""
        from .. import continuity as ct

        return None if self.index is None else ct.analysis_pairs(self.index, self.operation)

    def ok(self, robot, q, status, min_margin=0.0):
        """Every pose reachable and within the limits by ``min_margin`` (to 1e-9 rad), and
        ``q`` ``(N, 6)`` one motion (the exact check of ``check`` and the optimiser)."""
        return bool(self.ok_many(robot, np.asarray(q, dtype=float)[None], np.asarray(status)[None], min_margin)[0])

    def ok_many(self, robot, Q, status, min_margin=0.0):
        """:meth:`ok` of ``M`` joint sets ``Q`` ``(M, N, 6)`` with their ``status`` ``(M, N)`` at
        once: ``(M,)`` bool, one motion by :func:`cellplace.continuity.continuous_many` (the
        verdict of :func:`cellplace.continuity.continuity`, vectorised over the candidates)."""
        from .. import continuity as ct
        from .. import kinematics as kin

        Q = np.asarray(Q, dtype=float)
        ok = ~np.any(np.asarray(status) == kin.OUT_OF_REACH, axis=-1) & np.all(robot.within_limits(Q), axis=-1)
        ok &= ~np.any(np.minimum(Q - robot.lower, robot.upper - Q) < min_margin - 1e-9, axis=(-2, -1))
        if ok.any():
            sub = Q[ok]
            wrist = np.abs(np.sin(robot.theta_from_q(sub)[..., 4]))
            ok[ok] = ct.continuous_many(
                sub, robot.lower, robot.upper, self.index, self.operation, wrist, pairs=self.pairs
            )
        return ok


def _better(a, b):
    """``a`` leximin-better than ``b`` (sorted margins ``(..., K)``): at the first of the
    K that differs by more than :data:`TIE`, ``a``'s is larger."""
    d = a - b
    sig = np.abs(d) > TIE
    first = np.argmax(sig, axis=-1)
    return sig.any(axis=-1) & (np.take_along_axis(d, first[..., None], axis=-1)[..., 0] > 0)


def _climb(margins, start, free):
    """Grid indices ``(R, n)``: from ``start`` ``(R, n)`` every pose steps to its better grid
    neighbour (leximin, ``margins`` ``(n, G, K)``) while that is strictly better; ``free``
    poses' grids wrap around. At most ``G`` steps, vectorised over starts and poses."""
    n, g, _ = margins.shape
    at = start.copy()
    rows = np.arange(n)[None]
    for _ in range(g):
        left = np.where(free[None], (at - 1) % g, np.maximum(at - 1, 0))
        right = np.where(free[None], (at + 1) % g, np.minimum(at + 1, g - 1))
        ml, mr, mc = margins[rows, left], margins[rows, right], margins[rows, at]
        step = np.where(_better(mr, ml), right, left)
        ms = np.where(_better(mr, ml)[..., None], mr, ml)
        move = _better(ms, mc)
        if not move.any():
            break
        at = np.where(move, step, at)
    return at


def _pick(margins, cand, centre):
    """The candidate ``(n,)`` of ``cand`` ``(n, G)`` best per pose by its sorted ``margins``
    ``(n, G, K)``: the largest worst margin; among those within :data:`TIE` of it, the
    largest second-worst, and so on (leximin); then the angle nearest ``centre``."""
    n = cand.shape[0]
    alive = np.ones(cand.shape, dtype=bool)
    for j in range(margins.shape[-1]):
        key = np.where(alive, margins[..., j], -np.inf)
        alive &= key >= key.max(axis=1, keepdims=True) - TIE
    key = np.where(alive, -np.abs(wrap_pi(cand - centre[:, None])), -np.inf)
    return cand[np.arange(n), np.argmax(key, axis=1)]
