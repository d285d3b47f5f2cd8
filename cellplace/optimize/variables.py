"""Variable blocks: named groups of the optimiser's freedoms, stacked by a :class:`Layout`.

Modelled on casadi's Opti: every kind of freedom is one block type with its size,
names, bounds, start, reference (the value the distance is measured from), weights
(the distance metric), wrap (whole turns toward the reference) and how it moves the
poses: a frame ``parent <- child`` and its tangents, the arrays that
:func:`cellplace.virtual.solve_branch` takes (``dwcp`` ``(size, N, 3)`` and
``domega`` ``(size, 3)``, both in the robot's base frame). A :class:`Layout` stacks
blocks into one vector: ``world <- block 0 <- block 1 <- ... <- box``; fixed
components live inside a block (the scipy ``_remove_from_func`` idea) and never
reach the phases.

A new kind of freedom is one new block class (plus its tangent test); see
``tests/test_optimize_package.py`` for a z offset block written in the test only.

Per-pose blocks (``per_pose = True``, :class:`ToolAngles`) are not part of the frame
chain: each of their variables moves one pose only (a rotation of that pose's target),
so their derivatives are one direction per block whose pose ``i`` component is the
derivative of pose ``i`` w.r.t. its own variable (a diagonal, never an N x N block).
They come last in a layout, after every frame block.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .. import transforms as tf
from .constants import PARAMS

__all__ = ["Block", "BoxPose", "Layout", "PoseDerivatives", "ToolAngles"]


class Block:
    """One block of variables. Subclasses set ``size``, ``names``, ``bounds`` ``(size, 2)``,
    ``start`` ``(size,)``, ``reference`` ``(size,)`` and ``weights`` ``(size,)`` and
    implement :meth:`frame`, :meth:`frames` and :meth:`tangents`."""

    size: int
    names: tuple
    bounds: np.ndarray
    start: np.ndarray
    reference: np.ndarray
    weights: np.ndarray
    #: True for a block of per-pose variables (not part of the frame chain)
    per_pose: bool = False

    def frame(self, values: np.ndarray) -> np.ndarray:
        """``parent <- child`` ``(4, 4)`` at ``values`` ``(size,)``."""
        raise NotImplementedError

    def frames(self, V: np.ndarray) -> np.ndarray:
        """``(M, 4, 4)`` for ``V`` ``(M, size)`` (vectorised)."""
        raise NotImplementedError

    def tangents(self, values, frame, points, rot):
        """Velocities of ``points`` ``(N, 3)`` (given in the child frame) per variable:
        ``dwcp`` ``(size, N, 3)`` and ``domega`` ``(size, 3)``, rotated into the base
        frame by ``rot`` (base <- parent, ``(3, 3)``)."""
        raise NotImplementedError

    def wrap(self, values: np.ndarray) -> np.ndarray:
        """Angles moved by whole turns toward :attr:`reference` where the bounds allow
        (default: nothing to wrap)."""
        return np.array(values, dtype=float)


def _cross(w, rel):
    """``np.cross(w, rel)`` of one axis ``w`` ``(3,)`` and points ``rel`` ``(N, 3)``: the same
    products and differences in the same order (the same bits, a C-contiguous ``(N, 3)``),
    without np.cross's broadcasting and axis moves (most of its time at a few hundred points)."""
    out = np.empty(rel.shape)
    tmp = np.empty(rel.shape[:-1])
    r0, r1, r2 = rel[:, 0], rel[:, 1], rel[:, 2]
    np.multiply(w[1], r2, out=out[:, 0])
    np.multiply(w[2], r1, out=tmp)
    out[:, 0] -= tmp
    np.multiply(w[2], r0, out=out[:, 1])
    np.multiply(w[0], r2, out=tmp)
    out[:, 1] -= tmp
    np.multiply(w[0], r1, out=out[:, 2])
    np.multiply(w[1], r0, out=tmp)
    out[:, 2] -= tmp
    return out


class BoxPose(Block):
    """The box frame ``C = Trans(x, y, z) Rz(a) Ry(b) Rx(c)`` (m, rad), ``free`` a subset
    of the six (indices into PARAMS) free within ``bounds``; the others stay at ``p0``.
    ``angle_scale`` m per rad: the length that 1 rad counts as in the distance."""

    def __init__(self, p0: Sequence[float], free: Sequence[int], bounds, angle_scale: float = 0.5):
        self.p0 = np.asarray(p0, dtype=float)
        self.free = tuple(int(i) for i in free)
        self.size = len(self.free)
        self.names = tuple(PARAMS[i] for i in self.free)
        self.bounds = np.asarray(bounds, dtype=float).reshape(self.size, 2)
        self.reference = self.p0[list(self.free)]
        self.start = np.clip(self.reference, self.bounds[:, 0], self.bounds[:, 1])
        s = float(angle_scale)
        self.weights = np.array([1.0, 1.0, 1.0, s, s, s])[list(self.free)]

    def params(self, values) -> np.ndarray:
        """All six parameters ``(6,)``."""
        p = self.p0.copy()
        p[list(self.free)] = values
        return p

    def frame(self, values):
        p = self.params(values)
        return tf.frame_from_xyzabc(p[:3], p[3:])

    def frames(self, V):
        P = np.tile(self.p0, (V.shape[0], 1))
        P[:, list(self.free)] = V
        return tf.frame_from_xyzabc(P[:, :3], P[:, 3:])

    def tangents(self, values, frame, points, rot):
        p = self.params(values)
        R = frame[:3, :3]
        ca, sa, cb, sb = np.cos(p[3]), np.sin(p[3]), np.cos(p[4]), np.sin(p[4])
        # rotation axes of a, b, c in the parent frame: z, Rz(a) y, Rz(a) Ry(b) x
        axes = {3: np.array([0.0, 0.0, 1.0]), 4: np.array([-sa, ca, 0.0]), 5: np.array([ca * cb, sa * cb, -sb])}
        rel = np.einsum("ij,nj->ni", R, points)  # point - box origin, parent frame (N, 3); no BLAS
        dwcp, dom = [], []
        for k in self.free:  # at most six variables, each vectorised over poses
            if k < 3:
                dwcp.append(np.broadcast_to(rot[:, k], rel.shape))
                dom.append(np.zeros(3))
            else:
                w = axes[k]
                dwcp.append(np.einsum("ij,nj->ni", rot, _cross(w, rel)))
                dom.append(rot @ w)
        return np.stack(dwcp), np.stack(dom)

    def wrap(self, values):
        x = np.array(values, dtype=float)
        for i, k in enumerate(self.free):
            if k >= 3:
                a = self.p0[k] + np.remainder(x[i] - self.p0[k] + np.pi, 2 * np.pi) - np.pi
                if self.bounds[i, 0] <= a <= self.bounds[i, 1]:
                    x[i] = a
        return x


class PoseDerivatives:
    """The derivatives of every pose w.r.t. its own per-pose variable (a diagonal): ``dq``
    ``(N, 6)``, ``dv``, ``dlateral``, ``dcos_elbow``, ``daxis1_gap`` ``(N,)``, as the
    rows of :class:`~cellplace.virtual.BranchResult`'s derivative arrays (0 for a pose
    without a variable). ``BranchResult.diag`` holds it when the layout has a per-pose block."""

    __slots__ = ("dq", "dv", "dlateral", "dcos_elbow", "daxis1_gap")

    def __init__(self, dq, dv, dlateral, dcos_elbow, daxis1_gap):
        self.dq, self.dv, self.dlateral, self.dcos_elbow, self.daxis1_gap = dq, dv, dlateral, dcos_elbow, daxis1_gap

    @classmethod
    def split(cls, res, k):
        """Move row ``k`` (the per-pose direction) of ``res``'s derivative arrays into
        ``res.diag``; ``res.dq`` etc. keep the ``k`` frame rows."""
        names = ("dq", "dv", "dlateral", "dcos_elbow", "daxis1_gap")
        res.diag = cls(*(getattr(res, n)[k] for n in names))
        for n in names:
            setattr(res, n, getattr(res, n)[:k])
        return res


class ToolAngles(Block):
    """One angle psi (rad) per pose with a ``tool_axis``: the pose's TCP target becomes
    ``target @ Rz(psi)``, a rotation about the TCP's own z (an off-axis TCP: the wrist
    centre moves, so the optimiser carries psi). ``poses`` ``(n,)`` the indices of the
    poses with the freedom, ``bounds`` ``(n, 2)`` (a ``free`` pose: ``(-inf, inf)``,
    reported wrapped into [-pi, pi)), ``n_poses`` all poses. The start (and the reference)
    is 0 clipped into the bounds; the distance does not count the angles (weight 0)."""

    per_pose = True

    def __init__(self, poses, bounds, n_poses: int):
        self.poses = np.asarray(poses, dtype=int).reshape(-1)
        self.size = int(self.poses.size)
        self.n_poses = int(n_poses)
        self.names = tuple(f"psi{i}" for i in self.poses)
        self.bounds = np.asarray(bounds, dtype=float).reshape(self.size, 2)
        self.start = np.clip(np.zeros(self.size), self.bounds[:, 0], self.bounds[:, 1])
        self.reference = self.start.copy()
        self.weights = np.zeros(self.size)
        #: ``(n_poses,)`` the variable of each pose within the block, -1 for a pose without one
        self.column = np.full(self.n_poses, -1, dtype=int)
        self.column[self.poses] = np.arange(self.size)

    def angles(self, values) -> np.ndarray:
        """psi of every pose ``(..., n_poses)`` for ``values`` ``(..., size)`` (0 for poses without one)."""
        values = np.asarray(values, dtype=float)
        out = np.zeros(values.shape[:-1] + (self.n_poses,))
        out[..., self.poses] = values
        return out

    def frame(self, values):
        return np.eye(4)

    def frames(self, V):
        return np.broadcast_to(np.eye(4), (np.shape(V)[0], 4, 4)).copy()

    def tangents(self, values, frame, points, rot):
        raise TypeError("a per-pose block has no frame tangents: see Problem.evaluate")

    def wrap(self, values):
        """A free angle (unbounded) into [-pi, pi); a bounded one by whole turns into its bounds."""
        x = np.array(values, dtype=float)
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        free = ~np.isfinite(lo) | ~np.isfinite(hi)
        w = np.remainder(x + np.pi, 2 * np.pi) - np.pi
        lo_f = np.where(free, -np.pi, lo)
        inside = lo_f + np.remainder(x - lo_f, 2 * np.pi)
        kept = np.where((x >= lo) & (x <= hi), x, np.where(inside <= hi, inside, x))
        return np.where(free, w, kept)


class Layout:
    """Blocks stacked into one variable vector; the frame chain ``world <- blocks[0] <- ... <- blocks[-1]``."""

    def __init__(self, blocks: Sequence[Block]):
        self.blocks = list(blocks)
        if not self.blocks:
            raise ValueError("a layout needs at least one block")
        sizes = [b.size for b in self.blocks]
        ends = np.cumsum(sizes)
        self.slices = [slice(int(e - s), int(e)) for s, e in zip(sizes, ends)]
        self.size = int(ends[-1])
        self.names = tuple(n for b in self.blocks for n in b.names)
        self.bounds = np.vstack([b.bounds.reshape(-1, 2) for b in self.blocks])
        self.start = np.concatenate([b.start for b in self.blocks])
        self.reference = np.concatenate([b.reference for b in self.blocks])
        self.weights = np.concatenate([b.weights for b in self.blocks])
        per_pose = [b.per_pose for b in self.blocks]
        if True in per_pose and not all(per_pose[per_pose.index(True) :]):
            raise ValueError("per-pose blocks (ToolAngles) come last in a layout, after every frame block")
        if sum(per_pose) > 1:
            raise ValueError("a layout takes at most one per-pose block")
        if all(per_pose):
            raise ValueError("a layout needs a frame block (BoxPose) besides its per-pose block")
        #: the variables of the frame blocks are ``x[:frame_size]``; the per-pose block follows
        self.frame_size = int(sum(b.size for b in self.blocks if not b.per_pose))
        #: the per-pose block (:class:`ToolAngles`) or None, and its slice of the vector
        self.angles = next((b for b in self.blocks if b.per_pose), None)
        self.angle_slice = self.slices[-1] if self.angles is not None else slice(self.size, self.size)

    def split(self, x) -> list:
        """The values of every block (a list of arrays, one per block)."""
        x = np.asarray(x, dtype=float)
        return [x[..., s] for s in self.slices]

    def read(self, x) -> dict:
        """``{name: value}`` of every variable (results read per block)."""
        return dict(zip(self.names, (float(v) for v in np.asarray(x, dtype=float))))

    def index(self, kind: type, last: bool = False) -> int:
        """Position of the first (or ``last``) block of type ``kind``."""
        found = [i for i, b in enumerate(self.blocks) if isinstance(b, kind)]
        if not found:
            raise LookupError(f"no {kind.__name__} block in the layout")
        return found[-1] if last else found[0]

    def wrap(self, x) -> np.ndarray:
        return np.concatenate([b.wrap(v) for b, v in zip(self.blocks, self.split(x))])

    def block_frames(self, x) -> list:
        return [b.frame(v) for b, v in zip(self.blocks, self.split(x))]

    def frame(self, x, frames=None) -> np.ndarray:
        """``world <- box`` ``(4, 4)`` (from the :meth:`block_frames` if given)."""
        frames = self.block_frames(x) if frames is None else frames
        out = frames[0]
        for f in frames[1:]:
            out = out @ f
        return out

    def frames(self, X) -> np.ndarray:
        """``world <- box`` ``(M, 4, 4)`` for ``X`` ``(M, size)``."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        parts = [b.frames(v) for b, v in zip(self.blocks, self.split(X))]
        out = parts[0]
        for f in parts[1:]:
            out = out @ f
        return out

    def tangents(self, x, points_in_box, world2base_rot, frames=None):
        """``dwcp`` ``(frame_size, N, 3)`` and ``domega`` ``(frame_size, 1, 3)`` in the base frame of the
        points ``(N, 3)`` given in the box frame (the last frame block's child frame): the
        frame blocks' variables only (a per-pose block's direction is the problem's)."""
        values = self.split(x)
        frames = self.block_frames(x) if frames is None else frames
        n = len(self.blocks)
        # points in each block's child frame, from the box outward
        pts = [None] * n
        pts[-1] = points_in_box
        for i in range(n - 2, -1, -1):
            f = frames[i + 1]
            pts[i] = np.einsum("ij,nj->ni", f[:3, :3], pts[i + 1]) + f[:3, 3]
        dwcp, dom = [], []
        rot = world2base_rot
        for i, b in enumerate(self.blocks):
            if b.per_pose:  # its own per-pose direction (Problem.evaluate); identity in the chain
                continue
            dw, do = b.tangents(values[i], frames[i], pts[i], rot)
            dwcp.append(dw)
            dom.append(do)
            rot = rot @ frames[i][:3, :3]
        if len(dwcp) == 1:
            return dwcp[0], dom[0][:, None, :]
        return np.concatenate(dwcp), np.concatenate(dom)[:, None, :]
