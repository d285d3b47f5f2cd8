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

from dataclasses import dataclass

import numpy as np

__all__ = [
    "AXIS_TOL_POS",
    "AXIS_TOL_ROT",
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
            return ToolAngleFreedom.of(per_pose)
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

    @classmethod
    def of(cls, per_pose):
        """From a per-pose list of None (fixed grasp), ``"free"`` or ``(lo, hi)`` (rad)."""
        return cls(*_per_pose(per_pose))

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

    def best_angles(self, robot, configuration, tcp2base, tool, min_margin=0.0):
        """Per pose ``(N,)`` rad the angle in its interval with the largest worst margin (the
        six joints' distances to their limits, rad, and the wrist centre's distance from the
        stretched or folded arm per unit of reach; exact transform in ``configuration``); ties (within :data:`TIE`) go
        to the larger second-worst margin, and so on (leximin), then to the angle nearest 0
        (clipped into the interval); a pose out of reach for every angle: the one nearest the
        workspace. 0 for poses without the freedom. The joints' distances count beyond
        ``min_margin`` (rad, the job's ``optimize.min_margin``), so that an angle the exact
        check accepts is preferred to one with a wider reach margin that it refuses.
        ``tcp2base`` ``(N, 4, 4)`` the nominal targets, ``tool`` ``tcp2flange``."""
        psi = np.zeros(self.n_poses)
        idx = np.flatnonzero(self.enabled)
        if idx.size == 0:
            return psi
        T = np.asarray(tcp2base, dtype=float)[idx]
        lo, hi, free = self.lo[idx], self.hi[idx], self.free[idx]
        centre = np.clip(0.0, lo, hi)
        u = np.where(
            free[:, None], np.linspace(0.0, 1.0, GRID, endpoint=False)[None], np.linspace(0.0, 1.0, GRID)[None]
        )
        cand = lo[:, None] + u * (hi - lo)[:, None]
        best = self._best(robot, configuration, T, tool, cand, centre, min_margin)
        step = np.where(free, 2 * np.pi / GRID, (hi - lo) / (GRID - 1))
        offsets = np.linspace(-1.0, 1.0, REFINE)
        for _ in range(ROUNDS):
            cand = best[:, None] + offsets[None] * step[:, None]
            cand = np.where(free[:, None], cand, np.clip(cand, lo[:, None], hi[:, None]))
            best = self._best(robot, configuration, T, tool, cand, centre, min_margin)
            step = step / 8
        psi[idx] = np.where(free, wrap_pi(best), best)
        return psi

    @staticmethod
    def _best(robot, configuration, T, tool, cand, centre, min_margin=0.0):
        """The candidate ``(n,)`` of ``cand`` ``(n, G)`` best per pose: the largest worst
        margin of seven, the six joints' distances to their limits (rad) and the wrist
        centre's distance from the stretched or folded arm divided by the robot's reach (the
        reach margin, as the optimiser's reach rows measure it); among those within :data:`TIE`
        of it, the largest second-worst, and so on (leximin); then the angle nearest
        ``centre``. Out of reach: below every margin, nearer the workspace better."""
        from .. import kinematics as kin
        from .. import transforms as tf
        from ..virtual import solve_branch

        n, g = cand.shape
        tool_inv = tf.invert(tool)
        geo = robot.geometry
        base = geo.a2 * geo.a2 + geo.L3 * geo.L3
        r_str, r_fold = abs(geo.a2) + geo.L3, abs(abs(geo.a2) - geo.L3)
        reach = max(robot.reach, 1e-3)
        margins = np.empty((n, g, 7))
        per = max(1, SEARCH_BLOCK // g)
        for i in range(0, n, per):
            c = cand[i : i + per]
            F = (T[i : i + per, None] @ rz(c)) @ tool_inv
            res = solve_branch(robot, F.reshape(-1, 4, 4), configuration)
            # the wrist centre's distance from the stretched and the folded arm, per unit of reach
            # (linear in the WCP's motion, as the optimiser's reach rows)
            r = np.sqrt(np.maximum(base + 2 * geo.a2 * geo.L3 * res.cos_elbow, 0.0))
            room = np.minimum(r_str - r, r - r_fold) / reach
            joints = np.minimum(res.q - robot.lower, robot.upper - res.q) - min_margin
            m = np.concatenate([joints, room[:, None]], axis=-1)
            m = np.sort(m, axis=-1)
            out = (res.status == kin.OUT_OF_REACH)[:, None]
            m = np.where(out, OUT_SCORE - (np.abs(res.v) + res.lateral)[:, None], m)
            margins[i : i + per] = m.reshape(c.shape + (7,))
        alive = np.ones((n, g), dtype=bool)
        for j in range(7):
            key = np.where(alive, margins[..., j], -np.inf)
            alive &= key >= key.max(axis=1, keepdims=True) - TIE
        key = np.where(alive, -np.abs(wrap_pi(cand - centre[:, None])), -np.inf)
        return cand[np.arange(n), np.argmax(key, axis=1)]
