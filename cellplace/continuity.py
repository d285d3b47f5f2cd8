"""Continuity of a job's joint values: one configuration is not yet one motion.

Every pose of a job may be feasible in one configuration while the robot still cannot
go from one pose to the next without a big move: a joint of range +-180 deg that sits
at -179.2 deg at one position and at 178.3 deg at the next must turn 357.5 deg the long
way (its short way is through the stop), and a wrist near the straight position (q5
near 0) may have q4 and q6 swing by 180 deg between neighbouring positions (a wrist
flip through the singularity). This module finds such breaks from plain arrays (rad).

**Chart.** :func:`chart` picks, per joint and pose, the 2*pi-equivalent of ``q`` to
use, so that the values form one continuous chart inside the limits where one exists:

* a joint whose range is under 2*pi has at most one equivalent inside its limits: that
  one (or, if none, the one nearest the middle, flagged in ``within``);
* a wider joint (e.g. +-350 deg, or +-180 deg exactly) may have several: going along the
  sequence, each pose takes the in-limit equivalent nearest to the previous pose's
  value (greedy), starting from whichever in-limit equivalent of the first pose gives
  the fewest forced jumps, then the least travel, then the most room to the stops (so a
  joint keeps its natural value, not one a turn away, where the travel ties).
  Vectorised: the unwrapped sequence is a cumulative sum of wrapped differences; only
  where it leaves the limits (a forced jump) is the rest shifted by a turn, so the work
  is one pass per forced jump.

**Travel.** Between two charted values the joint moves along the straight segment (it
cannot pass its stops), so the in-limit travel is ``|c_b - c_a|``; more than 180 deg
means the short way round is blocked by a stop.

**Pairs analysed.** The steps of the visiting order (the job's pose order: positions in
layout order, operations inside a position, pose ``n = p * O + o``) and every pair of
grid neighbours (same operation, positions whose ``(k, l)`` differ by one in one index).
*Close* pairs -- grid neighbours and operations at one position -- are near in space, so
any large joint move there is a break; other sequence steps (to the next row) may move a
joint a lot on purpose, so there only a move through a stop counts.

**Thresholds** (module constants, arguments of :func:`continuity`):

* wrap: a joint moves more than :data:`WRAP_TRAVEL` (90 deg) between a close pair, or
  more than 180 deg (its short way crosses a stop) between any pair. Both are events of
  kind ``"wrap"``; the text says "wrap of joint j" only for a move of more than 180 deg
  (through a stop), else "joint j moves T° between a and b ... (over 90°)";
* wrist flip: q4 or q6 swings more than :data:`FLIP_SWING` (90 deg) while the wrist is
  within :data:`FLIP_Q5` (10 deg) of straight at either end (``|sin theta5|``, default
  ``|sin q5|``, below ``sin(FLIP_Q5)``). A flip is reported instead of wraps of joints 4
  and 6 at that pair.

Neighbouring positions of a box are a few centimetres apart: their joints move a few
degrees, so 90 deg is far above motion and far below a wrap (~360 deg) or a flip (~180).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "WRAP_TRAVEL",
    "STOP_TRAVEL",
    "FLIP_SWING",
    "SMOOTH_TRAVEL",
    "chart",
    "Event",
    "Continuity",
    "neighbour_pairs",
    "close_pairs",
    "continuity",
    "continuous_many",
    "analysis_pairs",
    "motion_penalty",
    "step_flip_penalty",
]

DEG = np.pi / 180
#: a joint moving more than this (rad) between close poses is a break ("wrap")
WRAP_TRAVEL = 90 * DEG
#: more than this (rad) between any two poses: the short way round crosses a stop
STOP_TRAVEL = 180 * DEG
#: a q4 or q6 swing above this (rad) ...
FLIP_SWING = 90 * DEG
#: ... with the wrist within this angle (rad) of straight is a wrist flip
FLIP_Q5 = 10 * DEG
#: largest joint move (rad) the optimiser (its travel rows) and the global stage's score allow
#: between close poses: two thirds of the check's WRAP_TRAVEL
SMOOTH_TRAVEL = WRAP_TRAVEL * 2 / 3
#: the wrist term's floor of ``u_a . u_b`` (0: the bend may not turn by more than 90 deg across
#: a close pair; a straight wrist that does not turn is fine) and its scale (sin^2 of 10 deg)
WRIST_FLOOR = 0.0
WRIST_SCALE = np.sin(FLIP_Q5) ** 2


#: below the travel bound by more than this (rad), a pair's plain joint move has no travel term: its
#: short-way move (:func:`_wrapped`) differs from it by the wrap's rounding only (a few 1e-16 rad)
TRAVEL_SLACK = 1e-12


def _wrapped(x):
    """``x`` taken into (-pi, pi] (a new array: :func:`_wrap_own` on a copy, the same bits)."""
    return _wrap_own(np.array(x, dtype=float))


def _wrap_own(x):
    """:func:`_wrapped` of ``x``, a float array of the caller's own, in place (the same operations,
    the same bits; no temporaries). Returns ``x``."""
    np.negative(x, out=x)
    x += np.pi
    np.remainder(x, 2 * np.pi, out=x)
    x -= np.pi
    np.negative(x, out=x)
    return x


def _beyond(x, mid, h):
    """``max(|x - mid| - h, 0)^2`` in place in ``x`` (an array of the caller's own; the same bits as
    the plain expression). Returns ``x``."""
    x -= mid
    np.abs(x, out=x)
    x -= h
    np.maximum(x, 0.0, out=x)
    x *= x
    return x


def _nearest_middle(q, lower, upper):
    mid = 0.5 * (lower + upper)
    return q - (2 * np.pi) * np.floor((q - mid + np.pi) * (0.5 / np.pi))


def _greedy(q, start, lo, hi):
    """Greedy in-limit chart of one wide joint ``q`` (N,) from ``start`` (an equivalent of q[0]).

    Returns ``(c (N,), jumps)``: ``jumps`` the number of forced shifts by a turn.
    """
    steps = _wrapped(np.diff(q))
    c = start + np.concatenate([[0.0], np.cumsum(steps)])
    jumps = 0
    i = 0
    while True:  # one pass per forced jump, each vectorised over the remaining poses
        # snap to exact equivalents of q (the cumulative sum drifts by rounding)
        c[i:] = q[i:] + (2 * np.pi) * np.round((c[i:] - q[i:]) * (0.5 / np.pi))
        out = (c[i:] < lo - 1e-12) | (c[i:] > hi + 1e-12)
        if not out.any():
            return c, jumps
        j = i + int(np.argmax(out))
        c[j:] += -2 * np.pi if c[j] > hi else 2 * np.pi
        jumps += 1
        i = j


def chart(q, lower, upper):
    """Charted joint values ``(N, 6)`` and ``within`` ``(N, 6)`` bool (see the module text).

    ``q`` ``(N, 6)`` rad in the visiting order; ``lower``, ``upper`` ``(6,)`` rad. Every
    charted value is a 2*pi-equivalent of the input; it is inside the limits wherever
    the input has an equivalent there (``within``).
    """
    q = np.asarray(q, dtype=float).reshape(-1, 6)
    lower = np.asarray(lower, dtype=float).reshape(6)
    upper = np.asarray(upper, dtype=float).reshape(6)
    out = _nearest_middle(q, lower, upper)
    n = q.shape[0]
    wide = upper - lower >= 2 * np.pi - 1e-12
    for j in np.flatnonzero(wide):  # at most six joints; each vectorised over the poses
        if n == 0:
            break
        lo, hi = lower[j], upper[j]
        first = out[0, j]
        starts = first + 2 * np.pi * np.arange(-3, 4)
        starts = starts[(starts >= lo - 1e-12) & (starts <= hi + 1e-12)]
        best = None
        for s in starts:  # the in-limit equivalents of the first pose (two or three)
            c, jumps = _greedy(q[:, j], s, lo, hi)
            # charts a turn apart have the same travel up to rounding: rounded, so that the tie goes
            # to the one with the most room to the stops (the natural value, not one a turn away)
            room = float(min(np.min(c - lo), np.min(hi - c)))
            key = (jumps, round(float(np.sum(np.abs(np.diff(c)))), 9), -round(room, 9))
            if best is None or key < best[0]:
                best = (key, c)
        out[:, j] = best[1]
    within = (out >= lower - 1e-9) & (out <= upper + 1e-9)
    return out, within


@dataclass
class Event:
    """One break between poses ``a`` and ``b`` (indices into the sequence)."""

    kind: str  # "wrap" or "flip"
    a: int
    b: int
    joints: tuple  # 0-based
    travel: tuple  # rad, per joint in ``joints``
    text: str


@dataclass
class Continuity:
    """Result of :func:`continuity` (rad).

    ``q`` ``(N, 6)`` the charted joints, ``within`` ``(N, 6)``; ``step_travel`` ``(N - 1, 6)``
    joint travel of each step of the visiting order; ``pairs`` ``(E, 2)`` grid-neighbour
    pose indices and ``pair_travel`` ``(E, 6)``; ``events`` the breaks (each pair once,
    in pose order); ``reasons`` their texts; ``pose_reasons`` per pose the texts of the
    breaks it ends (its later pose).
    """

    q: np.ndarray
    within: np.ndarray
    step_travel: np.ndarray
    pairs: np.ndarray
    pair_travel: np.ndarray
    events: list = field(default_factory=list)

    @property
    def reasons(self):
        return [e.text for e in self.events]

    @property
    def continuous(self):
        return not self.events

    @property
    def pose_reasons(self):
        out = [[] for _ in range(self.q.shape[0])]
        for e in self.events:
            out[e.b].append(e.text)
        return out


def neighbour_pairs(index, operation=None):
    """Pose pairs ``(E, 2)`` (a < b) of grid neighbours: same operation, ``(k, l)`` one apart in one index."""
    index = np.asarray(index, dtype=int).reshape(-1, 2)
    n = index.shape[0]
    op = np.zeros(n, dtype=int) if operation is None else np.asarray(operation, dtype=int).reshape(n)
    if n == 0:
        return np.zeros((0, 2), dtype=int)
    lo = index.min(axis=0)
    span = index.max(axis=0) - lo + 2
    n_op = int(op.max()) + 1

    def key(ij, o):
        ij = ij - lo
        return (ij[:, 0] * span[1] + ij[:, 1]) * n_op + o

    keys = key(index, op)
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    found = []
    for d in ((1, 0), (0, 1)):
        k2 = key(index + np.array(d), op)
        pos = np.minimum(np.searchsorted(sk, k2), n - 1)
        hit = sk[pos] == k2
        other = order[pos]
        a, b = np.arange(n)[hit], other[hit]
        found.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=-1))
    return _unique_pairs(np.concatenate(found), n)


def _unique_pairs(pairs, n):
    """Sorted unique rows of ``pairs`` ``(E, 2)`` int in ``[0, n)`` (one integer key per row)."""
    key = np.sort(pairs[:, 0].astype(np.int64) * n + pairs[:, 1])
    key = key[np.concatenate([[True], np.diff(key) != 0])] if key.size else key
    return np.stack([key // n, key % n], axis=-1).astype(int).reshape(-1, 2)


def _label(i, index, operation, names):
    text = f"({index[i, 0]},{index[i, 1]})"
    if names is not None and len(names) > 1:
        text += f" {names[operation[i]]}"
    return text


def continuity(
    q,
    lower,
    upper,
    index=None,
    operation=None,
    operation_names=None,
    wrist=None,
    wrap_travel=WRAP_TRAVEL,
    flip_swing=FLIP_SWING,
    flip_q5=FLIP_Q5,
):
    """Chart ``q`` ``(N, 6)`` (rad, visiting order) and find its wraps and wrist flips.

    ``lower``, ``upper`` ``(6,)`` rad; ``index`` ``(N, 2)`` int grid indices (default: a
    single row ``(0, n)``), ``operation`` ``(N,)`` int and ``operation_names`` (for
    labels and for which steps stay at one position); ``wrist`` ``(N,)`` the wrist's
    ``|sin theta5|`` (0 = straight; default ``|sin q5|``). Returns :class:`Continuity`.
    """
    q = np.asarray(q, dtype=float).reshape(-1, 6)
    n = q.shape[0]
    index = np.stack([np.zeros(n, int), np.arange(n)], -1) if index is None else np.asarray(index, int)
    operation = np.zeros(n, dtype=int) if operation is None else np.asarray(operation, dtype=int)
    c, within = chart(q, lower, upper)
    wrist = np.abs(np.sin(c[:, 4])) if wrist is None else np.asarray(wrist, dtype=float)
    near_straight = wrist < np.sin(flip_q5)

    seq = np.stack([np.arange(n - 1), np.arange(1, n)], axis=-1) if n > 1 else np.zeros((0, 2), int)
    step_travel = np.abs(np.diff(c, axis=0))
    pairs = neighbour_pairs(index, operation)
    pair_travel = np.abs(c[pairs[:, 1]] - c[pairs[:, 0]])

    # every pair once: close = grid neighbours or two operations at one position
    all_pairs = _unique_pairs(np.concatenate([seq, pairs]), max(n, 1))
    a, b = all_pairs[:, 0], all_pairs[:, 1]
    same_pos = np.all(index[a] == index[b], axis=1)
    dist = np.abs(index[a] - index[b]).sum(axis=1)
    close = same_pos | ((dist == 1) & (operation[a] == operation[b]))
    travel = np.abs(c[b] - c[a])  # (E, 6)
    limit = np.where(close, wrap_travel, STOP_TRAVEL)[:, None]
    wrap = travel > limit + 1e-12
    swing = travel[:, [3, 5]] > flip_swing
    flip = swing.any(axis=1) & (near_straight[a] | near_straight[b])
    wrap[:, [3, 5]] &= ~flip[:, None]

    events = []
    names = operation_names
    for e in np.flatnonzero(flip | wrap.any(axis=1)):  # the breaks only: few
        i, k = int(a[e]), int(b[e])
        la, lb = _label(i, index, operation, names), _label(k, index, operation, names)
        if flip[e]:
            j = 3 if swing[e, 0] else 5
            at = i if wrist[i] <= wrist[k] else k
            others = [
                f"q{jj + 1} {c[i, jj] / DEG:.1f}° → {c[k, jj] / DEG:.1f}°"
                for jj in (3, 5)
                if jj != j and travel[e, jj] > flip_swing
            ]
            extra = f", {', '.join(others)}" if others else ""
            text = (
                f"wrist flip between {la} and {lb}: q{j + 1} {c[i, j] / DEG:+.1f}° → {c[k, j] / DEG:+.1f}°{extra}"
                f" near q5 = {c[at, 4] / DEG:.1f}°"
            )
            joints = tuple(int(jj) for jj in (3, 5) if travel[e, jj] > flip_swing)
            events.append(Event("flip", i, k, joints, tuple(float(travel[e, jj]) for jj in joints), text))
        for j in np.flatnonzero(wrap[e]):
            if travel[e, j] > STOP_TRAVEL:  # the short way round crosses a stop: a wrap
                text = (
                    f"wrap of joint {j + 1} between {la} and {lb}: {c[i, j] / DEG:.1f}° → {c[k, j] / DEG:.1f}°"
                    f" ({travel[e, j] / DEG:.1f}° of travel)"
                )
            else:  # inside the limits, only more than the close pairs' bound (kind "wrap" all the same)
                moved, digits = travel[e, j] / DEG, 1
                while round(moved, digits) <= wrap_travel / DEG and digits < 9:  # never "90.0° (over 90°)"
                    digits += 1
                text = (
                    f"joint {j + 1} moves {moved:.{digits}f}° between {la} and {lb}:"
                    f" {c[i, j] / DEG:.1f}° → {c[k, j] / DEG:.1f}° (over {wrap_travel / DEG:g}°)"
                )
            events.append(Event("wrap", i, k, (int(j),), (float(travel[e, j]),), text))
    return Continuity(q=c, within=within, step_travel=step_travel, pairs=pairs, pair_travel=pair_travel, events=events)


def analysis_pairs(index, operation=None):
    """The pairs :func:`continuity` analyses, each once: ``(a (E,), b (E,), close (E,) bool)``
    (steps of the visiting order and grid neighbours; ``close``: grid neighbours and two
    operations at one position). They depend on the grid only: compute them once per job."""
    index = np.asarray(index, dtype=int).reshape(-1, 2)
    n = index.shape[0]
    operation = np.zeros(n, dtype=int) if operation is None else np.asarray(operation, dtype=int).reshape(n)
    seq = np.stack([np.arange(n - 1), np.arange(1, n)], axis=-1) if n > 1 else np.zeros((0, 2), int)
    all_pairs = _unique_pairs(np.concatenate([seq, neighbour_pairs(index, operation)]), max(n, 1))
    a, b = all_pairs[:, 0], all_pairs[:, 1]
    same_pos = np.all(index[a] == index[b], axis=1)
    dist = np.abs(index[a] - index[b]).sum(axis=1)
    return a, b, same_pos | ((dist == 1) & (operation[a] == operation[b]))


#: :func:`continuous_many` decides a candidate itself only when every compared quantity is at
#: least this far (rad, or |sin| for the wrist) from its threshold; else the full analysis decides
FAST_MARGIN = 1e-9


def continuous_many(
    Q,
    lower,
    upper,
    index=None,
    operation=None,
    wrist=None,
    wrap_travel=WRAP_TRAVEL,
    flip_swing=FLIP_SWING,
    flip_q5=FLIP_Q5,
    pairs=None,
):
    """``(M,)`` bool: ``continuity(Q[m], ...).continuous`` for each of ``M`` joint sets ``Q``
    ``(M, N, 6)`` (rad, visiting order), vectorised over the candidates (the optimiser's exact
    check of many frames). Arguments as :func:`continuity`; ``wrist`` ``(M, N)``; ``pairs``
    :func:`analysis_pairs` of ``index`` and ``operation`` (computed here if None).

    The same verdict as :func:`continuity`, by the same chart: a narrow joint's chart is its
    nearest-middle equivalents; a wide joint's greedy chart from an in-limit start that needs
    no forced jump is ``start + cumsum(short steps)`` snapped to exact equivalents (the same
    expression as :func:`_greedy`), and when such a start exists the full analysis picks one
    of them (fewest jumps first), whose travels differ from any other's only by rounding.
    When every in-limit start of a wide joint needs a forced jump, the chart has one, and the
    step there travels more than 180 deg: a wrap (decided here too). A candidate with a step,
    travel or wrist value within :data:`FAST_MARGIN` of its threshold is decided by
    :func:`continuity` itself (one call each).
    """
    Q = np.asarray(Q, dtype=float)
    m, n = Q.shape[0], Q.shape[1]
    Q = Q.reshape(m, n, 6)
    lower = np.asarray(lower, dtype=float).reshape(6)
    upper = np.asarray(upper, dtype=float).reshape(6)
    if index is None:
        index = np.stack([np.zeros(n, int), np.arange(n)], -1)
    index = np.asarray(index, dtype=int).reshape(n, 2)
    operation = np.zeros(n, dtype=int) if operation is None else np.asarray(operation, dtype=int).reshape(n)
    if pairs is None:
        pairs = analysis_pairs(index, operation)
    out = np.ones(m, dtype=bool)
    if m == 0 or n <= 1:
        return out
    c = _nearest_middle(Q, lower, upper)
    undecided = np.zeros(m, dtype=bool)
    jumped = np.zeros(m, dtype=bool)  # a forced jump of a wide joint: a wrap (decided)
    wide = np.flatnonzero(upper - lower >= 2 * np.pi - 1e-12)
    if wide.size:  # vectorised over candidates, wide joints and their starts
        lo, hi = lower[wide][:, None], upper[wide][:, None]  # (J, 1)
        q = np.moveaxis(Q[:, :, wide], 2, 1)  # (M, J, N)
        starts = c[:, 0, wide][:, :, None] + 2 * np.pi * np.arange(-3, 4)  # (M, J, 7)
        valid = (starts >= lo - 1e-12) & (starts <= hi + 1e-12)
        steps = _wrapped(np.diff(q, axis=2))  # (M, J, N - 1)
        cum = np.concatenate([np.zeros((m, wide.size, 1)), np.cumsum(steps, axis=2)], axis=2)
        g = starts[..., None] + cum[:, :, None, :]  # (M, J, 7, N)
        g = q[:, :, None] + (2 * np.pi) * np.round((g - q[:, :, None]) * (0.5 / np.pi))
        inside = (g >= lo[..., None] - 1e-12) & (g <= hi[..., None] + 1e-12)
        ok = valid & inside.all(axis=3)  # (M, J, 7): the starts without a forced jump
        has = ok.any(axis=2)
        # every in-limit start needs a forced jump: the chart the full analysis picks has one, at
        # the first pose its start leaves the limits, where the step of the visiting order
        # travels 2 pi - |short step| > pi: a wrap (unless that short step is within the margin of pi)
        first = np.argmax(~inside, axis=3)  # (M, J, 7)
        s_at = np.take_along_axis(steps, np.maximum(first - 1, 0), axis=2)
        sure = (first >= 1) & (np.abs(s_at) < np.pi - FAST_MARGIN)
        jumped = (~has & valid.any(axis=2) & (sure | ~valid).all(axis=2)).any(axis=1)
        undecided = ~has.all(axis=1)
        k = np.argmax(ok, axis=2)  # (M, J)
        c[:, :, wide] = np.moveaxis(np.take_along_axis(g, k[:, :, None, None], axis=2)[:, :, 0], 1, 2)
    given = wrist is not None
    wrist = np.asarray(wrist, dtype=float).reshape(m, n) if given else np.abs(np.sin(c[:, :, 4]))
    a, b, close = pairs
    travel = np.abs(c[:, b] - c[:, a])  # (M, E, 6)
    limit = np.where(close, wrap_travel, STOP_TRAVEL)[None, :, None] + 1e-12
    wrap = travel > limit
    s = np.sin(flip_q5)
    near = wrist < s
    swing = travel[:, :, [3, 5]] > flip_swing
    near_ab = near[:, a] | near[:, b]
    broken = (wrap.any(axis=2) | (swing.any(axis=2) & near_ab)).any(axis=1)
    # closeness to a threshold: the full analysis decides (its chart may differ by rounding) --
    # unless a break clear of every threshold already decides the verdict
    M_ = FAST_MARGIN
    tight = (np.abs(travel - limit) < M_).any(axis=(1, 2))
    swing_tight = np.abs(travel[:, :, [3, 5]] - flip_swing) < M_
    tight |= swing_tight.any(axis=(1, 2))
    w_tight = np.abs(wrist - s) < M_
    tight |= ((w_tight[:, a] | w_tight[:, b]) & (swing | swing_tight).any(axis=2)).any(axis=1)
    near_sure = wrist < s - M_
    sure = (travel > limit + M_).any(axis=(1, 2))
    sure |= ((travel[:, :, [3, 5]] > flip_swing + M_).any(axis=2) & (near_sure[:, a] | near_sure[:, b])).any(axis=1)
    charted = ~undecided  # every wide joint charted without a forced jump: the chart above is the check's
    undecided = (undecided & ~jumped) | (charted & tight & ~sure)
    out = ~jumped & ~(charted & broken)
    for i in np.flatnonzero(undecided):  # rare: the full analysis, one candidate at a time
        out[i] = continuity(
            Q[i], lower, upper, index, operation, None, wrist[i] if given else None, wrap_travel, flip_swing, flip_q5
        ).continuous
    return out


def close_pairs(index, operation=None):
    """Close pose pairs ``(E, 2)`` (a < b, each once): grid neighbours (:func:`neighbour_pairs`)
    and steps of the visiting order that stay at one position (two operations)."""
    index = np.asarray(index, dtype=int).reshape(-1, 2)
    n = index.shape[0]
    op = np.zeros(n, dtype=int) if operation is None else np.asarray(operation, dtype=int).reshape(n)
    seq = np.stack([np.arange(n - 1), np.arange(1, n)], -1) if n > 1 else np.zeros((0, 2), int)
    same = np.all(index[seq[:, 0]] == index[seq[:, 1]], axis=1)
    return _unique_pairs(np.concatenate([neighbour_pairs(index, op), seq[same]]), max(n, 1))


def motion_penalty(q, theta, lower, upper, margins, close, travel=SMOOTH_TRAVEL):
    """Continuity part of the global stage's score: ``(M,)`` (rad^2, >= 0) for the exact
    joints ``q`` ``(M, N, 6)`` of ``M`` candidate frames (poses in the visiting order) and
    their DH angles ``theta`` (same shape); ``margins`` ``(6,)`` rad, ``close`` ``(E, 2)``
    pose pairs (:func:`close_pairs`). The sum of three terms, each a sum along the pose
    (or pair) axis of one candidate (``np.sum``, so independent of BLAS threads):

    * **chart** -- joints with a range under two turns: the values unwrapped along the
      visiting order (cumulative short-way steps), shifted by the whole turn that centres
      their span on the middle of the range (the optimiser's chart rows), ``c``;
      ``max(|c - mid| - (H - margin), 0)^2 - max(|d| - (H - margin), 0)^2`` with ``d``
      the per-pose wrapped distance from the middle (the per-pose score's own limit term,
      never larger: ``|c - mid| >= |d|``). So per-pose limits plus this term is the chart
      violation: 0 when every pose lies on one chart inside the limits (no wrap through a
      stop along the visiting order; for a joint of more than one turn, e.g. +-185 deg,
      no forced jump of the check's greedy chart: the centring turn is the best one).
    * **travel** -- every close pair, every joint: ``max(|delta| - travel, 0)^2``, ``delta``
      the short-way move (a wrap or a flip between neighbours moves a joint by 90 deg or more).
    * **wrist flip** -- every close pair: ``max(WRIST_FLOOR - u_a . u_b, 0)^2 / WRIST_SCALE^2``
      with the wrist's bend vector ``u = sin theta5 (cos theta4, sin theta4)`` (the
      optimiser's wrist rows): positive when the bend turns by more than 90 deg across the
      pair (a flip: q4 swings by 180 deg through the straight wrist).

    0 means the optimiser's continuity rows (:mod:`cellplace.optimize.continuity`) hold up
    to their small margins: no forced wrap along the visiting order, no joint moving more
    than ``travel`` between close poses, no wrist flip -- which the exact check
    (:func:`continuity`, 90 deg) accepts. A start of score 0 is inside the rows' feasible set.
    """
    q = np.asarray(q, dtype=float)
    m, n = q.shape[0], q.shape[1]
    out = np.zeros(m)
    if m == 0 or n == 0:
        return out
    lower = np.asarray(lower, dtype=float).reshape(6)
    upper = np.asarray(upper, dtype=float).reshape(6)
    mid = 0.5 * (lower + upper)
    H = 0.5 * (upper - lower) - np.asarray(margins, dtype=float).reshape(6)
    joints = np.flatnonzero(upper - lower < 4 * np.pi)
    parts = []
    # (in place on arrays of its own, M x N x J and M x E x 6: the same operations in the same
    # order as the plain expressions, the same bits, without their temporaries)
    if joints.size:
        ql = np.ascontiguousarray(q[:, :, joints])  # contiguous: the sums' order is the memory order
        mj, hj = mid[joints], H[joints]
        steps = _wrap_own(np.diff(ql, axis=1))
        c = np.empty_like(ql)  # the first pose, then the cumulative short-way steps
        c[:, 0] = 0.0
        np.cumsum(steps, axis=1, out=c[:, 1:])
        c += ql[:, :1]
        centre = 0.5 * (c.max(axis=1) + c.min(axis=1))  # (M, J)
        c -= (2 * np.pi * np.round((centre - mj) / (2 * np.pi)))[:, None]
        vc = _beyond(c, mj, hj)
        ql -= mj  # d, the per-pose wrapped distance from the middle
        ql += np.pi
        np.remainder(ql, 2 * np.pi, out=ql)
        ql -= np.pi
        vd = _beyond(ql, 0.0, hj)
        vc -= vd  # vc^2 - vd^2
        np.maximum(vc, 0.0, out=vc)
        parts.append(np.sum(vc, axis=-1))  # (M, N)
    close = np.asarray(close, dtype=int).reshape(-1, 2)
    if close.shape[0]:
        a, b = close[:, 0], close[:, 1]
        # fancy indexing along the pose axis leaves the pair axis outermost in memory: copied
        # contiguous, so that each candidate's sums run in the same order whatever M
        diff = np.ascontiguousarray(q[:, b] - q[:, a])  # (M, E, 6)
        # the term is 0.0 where the plain move is under the bound: there the short-way move is the
        # move itself up to the wrap's rounding (a few 1e-16 rad), so only the other entries are
        # wrapped (the same bits: the same operations on them, +0.0 elsewhere as max(., 0.0) gives)
        over = np.zeros_like(diff)
        big = np.abs(diff) > travel - TRAVEL_SLACK
        if big.any():
            sub = _wrap_own(diff[big])
            np.abs(sub, out=sub)  # delta, the short-way move
            sub -= travel
            np.maximum(sub, 0.0, out=sub)
            sub *= sub
            over[big] = sub
        pair = np.sum(over, axis=-1)  # (M, E)
        theta = np.asarray(theta, dtype=float)
        s5 = np.sin(theta[..., 4])
        ux, uy = s5 * np.cos(theta[..., 3]), s5 * np.sin(theta[..., 3])
        dot = np.ascontiguousarray(ux[:, a] * ux[:, b] + uy[:, a] * uy[:, b])
        w = np.maximum(WRIST_FLOOR - dot, 0.0) / WRIST_SCALE
        parts.append(np.ascontiguousarray(pair + w * w))
    for part in parts:
        out += np.sum(part, axis=1)
    return out


def step_flip_penalty(q, theta, steps, swing=FLIP_SWING, flip_q5=FLIP_Q5):
    """Wrist-flip part of a score for steps that are not close pairs (a cell's move from one
    station to the next, a change of row): ``(M,)`` (rad^2, >= 0) for the exact joints ``q``
    ``(M, N, 6)`` and DH angles ``theta`` (same shape) of ``M`` candidates; ``steps`` ``(E, 2)``
    pose pairs. The check's rule (:func:`continuity`): q4 or q6 moving more than ``swing`` the
    short way while the wrist is within ``flip_q5`` of straight at either end is a flip; the
    penalty is ``(move - swing)^2`` there, so 0 where no such step flips. (Close pairs are
    :func:`motion_penalty`'s wrist term.)"""
    q = np.asarray(q, dtype=float)
    steps = np.asarray(steps, dtype=int).reshape(-1, 2)
    out = np.zeros(q.shape[0])
    if steps.shape[0] == 0 or q.shape[1] == 0:
        return out
    a, b = steps[:, 0], steps[:, 1]
    wrist = np.abs(np.sin(np.asarray(theta, dtype=float)[:, :, 4]))  # (M, N)
    near = (wrist[:, a] < np.sin(flip_q5)) | (wrist[:, b] < np.sin(flip_q5))  # (M, E)
    move = np.abs(_wrapped(q[:, b][:, :, [3, 5]] - q[:, a][:, :, [3, 5]]))  # (M, E, 2)
    over = np.maximum(move - swing, 0.0)
    return np.sum(np.where(near[:, :, None], over * over, 0.0).reshape(q.shape[0], -1), axis=1)
