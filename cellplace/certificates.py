"""Proofs that no box frame makes every pose feasible in one configuration.

:func:`prove_infeasible` returns ``None`` (nothing proved: the job may or may not be
feasible) or a :class:`Certificate` that holds for *every* frame the job's free
variables and bounds allow. Every argument uses only necessary conditions of the
exact check (:func:`cellplace.kinematics.solve` in configuration ``s``, joints within
``[lower + m, upper - m]``), widened by :data:`LENGTH_TOL` / :data:`ANGLE_TOL` so that
rounding cannot turn a feasible frame into a "proof". The arguments (the same text is in
docs/certificates.md):

**Notation.** The WCP of pose i in the box frame is ``w_i`` (fixed: the box moves
rigidly). In the base frame a WCP ``p`` has the distance ``R = |(p_x, p_y)|`` from
axis 1 and the height ``z' = p_z - d1`` above the shoulder; with the lateral offset
``e`` the arm plane passes at ``rho = sqrt(R^2 - e^2)`` from the axis (no solution if
``R < |e|``), and the configuration's shoulder sign ``sigma`` (+1 front, -1 back) puts
the WCP at ``x1 = sigma rho`` in DH frame 1. The arm-plane distance from axis 2 is
``r = |(x1 - a1, z')|``. Reachable (mathematical workspace) iff
``r_min <= r <= r_max`` with ``r_min = ||a2| - L3|``, ``r_max = |a2| + L3``,
``L3 = hypot(a3, d4)``.

**Joint 3 narrows the shell** (:func:`allowed_r`). Inside the workspace the elbow
angle ``phi = sigma_elbow * acos((r^2 - a2^2 - L3^2) / (2 a2 L3))`` depends on r only,
and without a coupling of joint 3 to joint 2 (FANUC, ABB IRB 2400 show J3 relative
to J2) the controller's ``q3 = sign3 (tau (phi - beta) - offset3)`` is affine in phi
(``beta`` fixed). So the set of r at which q3 can be within its limits is a union of
intervals, computed exactly; poses must have r in it. With a coupling the full
shell ``[r_min, r_max]`` is used.

**Kind "configuration".** If that set is empty, no pose is feasible anywhere.

**Kind "enclosing-ball"** (any variables, bounded or not). Every WCP of the
configuration lies within ``R_s`` of ``O1 = (0, 0, d1)``: ``|p - O1|^2 = x1^2 + e^2
+ z'^2`` and ``(x1 - a1)^2 + z'^2 <= r_hi^2`` with ``r_hi`` the largest allowed r and
``sigma x1 >= 0``. With ``alpha = sigma a1``: for ``alpha >= 0`` the maximum of
``x1^2 + z'^2`` on that half disc is ``(alpha + r_hi)^2``; for ``alpha < 0`` it is
``r_hi^2 - alpha^2`` (on the circle ``x1^2 + z'^2 = r_hi^2 - alpha^2 + 2 alpha sigma x1``,
largest at ``x1 = 0``). A rigid motion maps the WCPs ``w_i`` into that ball only if
their smallest enclosing ball has a radius ``<= R_s`` (a ball is invariant under
rotation). The smallest enclosing ball of any subset of the poses is no larger than
that of all, so a subset of <= 4 poses whose enclosing-ball radius exceeds ``R_s``
proves infeasibility for every frame. (Two poses farther apart than ``2 R_s`` are the
special case of a pair.)

**Kind "bound-box"** (branch and bound over the allowed frames). Unbounded angles
are periodic: a full turn around C0 holds every rotation. An unbounded translation
is bounded by the enclosing-ball argument: the box origin ``t`` of a feasible frame
satisfies ``|t - O1_world| <= R_s + |w_i|`` for every pose, so each coordinate lies
within ``R_s + min_i |w_i|`` of ``O1_world``. For a cell (centre ``c``, half widths
``h``) of that box of variables, the WCP of pose i stays within
``delta_i = |h_xyz| + 2 |w_i| sin(min(h_a + h_b + h_c, pi) / 2)`` of its position at the
centre: the translation moves it by at most the half diagonal, and the rotation
``Rz(a) Ry(b) Rx(c)`` differs from the centre's by an angle ``<= |da| + |db| + |dc|``
(the rotation angle is a bi-invariant metric on SO(3); change one angle at a time),
which moves a point at distance ``|w_i|`` from the origin by at most the chord
``2 |w_i| sin(angle / 2)``. A cell is infeasible if some pose's ball misses
the configuration's WCP set:

* **reach**: (R, z') is 1-Lipschitz in p, so on the ball R lies in
  ``[R_c - delta, R_c + delta]`` and z' in ``[z'_c - delta, z'_c + delta]``. With
  ``e = 0``, r itself is 1-Lipschitz (``r = |(sigma R - a1, z')|``) and lies in
  ``[r_c - delta, r_c + delta]``; with ``e != 0``, interval arithmetic on
  ``rho = sqrt(R^2 - e^2)`` (monotone) bounds ``x1 - a1`` and r. If that r interval
  meets none of the allowed r intervals, or ``R_c + delta < |e|`` (the whole ball
  within the lateral-offset cylinder), the pose is unreachable everywhere in the cell;
* **joint 1**: ``theta1 = atan2(p_y, p_x) - atan2(-s1 e, sigma rho)``. If the ball does
  not meet axis 1 (``R_c > delta``) the azimuth stays within ``asin(delta / R_c)`` of
  the centre's, and the second angle (monotone in rho) between its values at the
  ends of the rho interval. If the resulting q1 interval misses every 2*pi-shift of
  ``[lower1 + m1, upper1 - m1]``, joint 1 is outside its range everywhere in the cell.

* **joint 2**: ``theta2 = psi - gamma(r)`` with ``psi = atan2(s1 z', x1 - a1)`` the direction
  of the WCP from axis 2 in the arm plane and ``gamma`` the angle at the shoulder of the
  triangle (|a2|, L3, r), a function of r alone (law of cosines: its only stationary
  point is ``r* = sqrt(a2^2 - L3^2)``). With ``e = 0`` the arm-plane point moves at most
  delta, so psi stays within ``asin(delta / |u_c|)``; with ``e != 0`` the corners of the
  interval box bound psi (if the box misses the origin). gamma is bounded by its values at
  the ends of the (reachable part of the) r interval and at r*. A q2 interval that misses
  the allowed range proves the cell (no coupling of joint 2 is allowed; none exists);
* **joint 3 coupled to joint 2** (FANUC, ABB IRB 2400 show J3 relative to J2; then the
  r-only test above keeps the whole shell): solve adds the coupled joint's unwrapped
  controller value, so modulo 2*pi ``q3 = kappa phi(r) + lam (psi - gamma(r)) + mu theta1 + C3``
  with ``kappa = sign3 tau``, ``lam = -sign3 f sign2`` for a coupling ``theta3 += f q2`` (and ``mu``
  likewise for a coupling to joint 1; a coupled joint that is itself coupled is not used).
  For the usual ``lam = kappa`` (both bundled coupled robots) ``q3 = kappa (psi + eps(r)) + C3``,
  bounded by psi's interval and eps's extremes (as for theta23 below); otherwise phi
  (monotone in r), gamma and theta1 are bounded separately. An interval that misses every
  2*pi-shift of ``[lower3 + m3, upper3 - m3]`` proves the cell;
* **joint 5**: solve gives ``|theta5| = A``, the angle between axis 4 (z of DH frame 3) and
  ``-s4 s5`` axis 6, and ``q5`` affine in A for the configuration's wrist bit; the allowed A
  form intervals in [0, pi] (:func:`allowed_a5`). Axis 4 is ``Rz(theta1) X1 Rz(theta23) X23 e_z``,
  ``theta23 = theta2 + tau theta3 = psi + (phi - gamma)(r) - beta``, where ``phi - gamma`` is
  the angle at the WCP of the same triangle (stationary only at ``sqrt(L3^2 - a2^2)``). With
  the intervals of theta1 and theta23 (half widths h1, h23), axis 4 of every reachable WCP
  of the ball lies within ``h1 + h23`` of axis 4 at the middle values (rotation angle is a
  bi-invariant metric; one joint at a time), and axis 6 within the rotation bound of the
  cell (``min(h_a + h_b + h_c, pi)``) of its direction at the centre; the angle between
  two unit vectors moves by at most the sum, so A lies within that sum of its middle
  value. If that interval misses the allowed A, the cell is proved;
* **joints 4 and 6** (only where a range, less the margins, is under a turn): solve gives
  ``theta4 = atan2(k4 u_y, k4 u_x)`` with ``u = R03^T z_w`` (axis 6 in DH frame 3) and
  ``theta6 = atan2(-k6 v_y, k6 v_x)`` with ``v = R_w^T z3`` (axis 4 in the wrist frame), where
  ``k4 = s5 sgn5 f``, ``k6 = s4 sgn5 f`` and ``f = +1`` (noflip) or ``-1`` (flip: both joints turn by
  pi; ``sgn5`` is solve's noflip sign of sin(theta5)). Over the cell, u and v each turn by at
  most ``eps = h1 + h23 + rot`` from their values at the middle R03 and the centre's wrist frame
  (``angle(R^T z, Rc^T zc) <= dist(R, Rc) + angle(z, zc)``, with R03 within ``h1 + h23`` and the
  wrist frame within the cell's rotation bound ``rot``), and both make the angle
  ``P = acos(z3 . z_w)`` with the z axis of their frame. If the cap of radius eps around the
  centre's u misses both poles (``eps + 1e-6 < P < pi - eps - 1e-6``, so the wrist is never
  straight, where solve fixes q4 by choice), the azimuth of every u in it lies within
  ``asin(sin eps / sin P)`` of the centre's (the cap's tangent meridians; Napier's rule for the
  right spherical triangle pole-centre-tangent point), and the same for v. The resulting q4
  (q6) interval that misses every 2*pi-shift of ``[lower + m, upper - m]`` proves the cell.

At a single point (delta = 0, no rotation) these tests are exact for the reach, lateral,
joint 1, 2, 3 (coupled or not), 4, 5 and 6 conditions, up to the conceded rounding
(tests/test_certificates.py and tests/test_certificates_wrist.py check this on random joint
vectors). Of the bundled robots only the Puma 560 limits joint 4 to less than a turn, none
joint 6, and only the ABB IRB 2400's coupled joint 3 has a range under a turn (the FANUC
M-20iA's exceeds one).

Cells that are not proved are halved along the variable that moves the WCPs most,
up to a budget; the whole box is proved when every cell is. A cell whose centre passes
every test ends the search: no cell holding that point can ever be proved.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np

from . import kinematics as kin
from . import transforms as tf
from .ikcore import branch_signs
from .kinematics import CONFIG_NAMES

#: lengths (m) and angles (rad) every proof concedes to rounding; far above the exact
#: check's own tolerances (kinematics.REACH_TOL = 1e-9 m, robot.LIMIT_TOL = 1e-9 rad)
LENGTH_TOL = 1e-7
ANGLE_TOL = 1e-7
#: joints 4 and 6 are only bounded where axis 6 stays this far (rad) from axis 4 and from its
#: opposite over the cell (beyond the straight wrist, where solve fixes q4 by choice)
POLE_TOL = 1e-6
#: default branch-and-bound budget: cells, and seconds
MAX_CELLS = 20_000
TIME_LIMIT = 10.0
#: (cells x poses) evaluated per batch (memory about 1 kB each)
BATCH = 200_000

PARAMS = ("x", "y", "z", "a", "b", "c")
#: the codes of :meth:`Shell.misses`: (key in a bound-box certificate's numbers, the reason in words)
REASONS = (
    ("", ""),
    ("reach", "the wrist centre out of reach (the arm-plane distance outside what joint 3 allows)"),
    ("lateral", "the wrist centre inside the lateral-offset cylinder around axis 1"),
    ("joint1", "joint 1 beyond its limits (the wrist centre's azimuth)"),
    ("joint2", "joint 2 beyond its limits (the wrist centre's direction from the shoulder)"),
    ("joint5", "joint 5 beyond its limits (the angle between axes 4 and 6)"),
    ("joint3", "joint 3 beyond its limits (its value coupled to joint 2, from the arm's triangle)"),
    ("joint4", "joint 4 beyond its limits (the azimuth of axis 6 about axis 4, with the wrist flip)"),
    ("joint6", "joint 6 beyond its limits (the azimuth of axis 4 about axis 6, with the wrist flip)"),
)


@dataclass
class Certificate:
    """A proof of infeasibility for every allowed frame, in one configuration.

    ``kind``: ``"configuration"``, ``"enclosing-ball"`` or ``"bound-box"``; ``text``: the
    argument in words with the numbers (mm, deg); ``poses``: indices (0-based, the job's
    pose order) the argument uses; ``numbers``: the quantities (SI units) it rests on.
    """

    kind: str
    configuration: int
    text: str
    poses: tuple
    numbers: dict = field(default_factory=dict)

    def as_dict(self):
        return {
            "kind": self.kind,
            "configuration": CONFIG_NAMES[self.configuration],
            "text": self.text,
            "poses": [int(i) for i in self.poses],
            "numbers": {k: (float(v) if np.isscalar(v) else v) for k, v in self.numbers.items()},
        }


# --------------------------------------------------------------------------------------
# the configuration's WCP set


class Shell:
    """Necessary conditions on a WCP in configuration ``s`` (base frame), with margins ``(6,)`` rad."""

    def __init__(self, robot, s, margins):
        g = robot.geometry
        self.robot = robot
        self.s = int(s)
        m = np.broadcast_to(np.asarray(margins, dtype=float), (6,))
        self.margins = m
        srho, sphi = branch_signs(g)
        kb, jb = self.s & 1, (self.s >> 1) & 1
        self.sigma = float(srho[kb])
        self.sj = float(sphi[kb, jb])
        self.a1, self.d1, self.e = g.a1, g.d1, g.e
        self.ye = -g.s1 * g.e
        self.r_min = abs(abs(g.a2) - g.L3)
        self.r_max = abs(g.a2) + g.L3
        self.r_intervals = allowed_r(robot, self.s, m)
        self.r_hi = max((hi for _, hi in self.r_intervals), default=-np.inf)
        mid = 0.5 * (robot.lower + robot.upper)
        half = 0.5 * (robot.upper - robot.lower) - m + ANGLE_TOL
        self.q1_mid, self.q1_half = float(mid[0]), float(half[0])
        self.joint1_limited = self.q1_half < np.pi
        self.sign1, self.off1 = float(robot.signs[0]), float(robot.offset[0])
        self.q2_mid, self.q2_half = float(mid[1]), float(half[1])
        self.joint2_limited = self.q2_half < np.pi and not any(i == 1 for i, _, _ in robot.couplings)
        self.sign2, self.off2 = float(robot.signs[1]), float(robot.offset[1])
        a2, L3 = g.a2, g.L3
        # the only stationary points of gamma(r) and of phi(r) - gamma(r) (law of cosines)
        self.r_gamma = float(np.sqrt(a2 * a2 - L3 * L3)) if abs(a2) > L3 else None
        self.r_eps = float(np.sqrt(L3 * L3 - a2 * a2)) if L3 > abs(a2) else None
        bx, by = g.a3 / L3, (-g.tau * g.s3 * np.sign(g.d4)) * abs(g.d4) / L3
        self.beta = float(np.arctan2(by, bx))
        self._x23z = g.X23[:, 2].astype(float)
        self.kappa = -g.s4 * g.s5
        self.a5_intervals = allowed_a5(robot, self.s, m)
        self.joint5_limited = self.a5_intervals != [(-ANGLE_TOL, np.pi + ANGLE_TOL)]
        # joint 3 coupled to joint 2 (and/or 1): q3 = kappa phi + lam (psi - gamma) + mu theta1 + C3
        # (mod 2 pi), the controller's value from solve (docs/certificates.md)
        self.q3_mid, self.q3_half = float(mid[2]), float(half[2])
        couplings = robot.couplings
        coupled3 = [(j, f) for i, j, f in couplings if i == 2]
        uncoupled_sources = all(not any(i == j for i, _, _ in couplings) for j, _ in coupled3)
        self.joint3_coupled = bool(coupled3) and uncoupled_sources and self.q3_half < np.pi
        sign3 = float(robot.signs[2])
        self.kappa3 = sign3 * g.tau
        self.lam3 = sum(-sign3 * f * float(robot.signs[1]) for j, f in coupled3 if j == 1)
        self.mu3 = sum(-sign3 * f * float(robot.signs[0]) for j, f in coupled3 if j == 0)
        self.c3 = (
            -self.kappa3 * self.beta
            - sign3 * float(robot.offset[2])
            - self.lam3 * float(robot.offset[1])
            - self.mu3 * float(robot.offset[0])
        )
        # joints 4 and 6: DH theta4 = atan2(k4 u_y, k4 u_x), u = axis 6 in DH frame 3, and
        # theta6 = atan2(-k6 v_y, k6 v_x), v = axis 4 in the wrist frame; k4, k6 = +-1 from the
        # wrist bit (solve's noflip sign of sin(theta5) is sgn5; flip turns both by pi)
        sgn5 = float(robot.signs[4]) * (1.0 if g.theta5_straight == 0.0 else -1.0)
        flip = 1.0 - 2.0 * ((self.s >> 2) & 1)
        self.k4 = g.s5 * sgn5 * flip
        self.k6 = g.s4 * sgn5 * flip
        self.q4_mid, self.q4_half = float(mid[3]), float(half[3])
        self.q6_mid, self.q6_half = float(mid[5]), float(half[5])
        self.joint4_limited = self.q4_half < np.pi
        self.joint6_limited = self.q6_half < np.pi
        self.sign4, self.off4 = float(robot.signs[3]), float(robot.offset[3])
        self.sign6, self.off6 = float(robot.signs[5]), float(robot.offset[5])
        # the largest distance of a WCP of this configuration from O1 = (0, 0, d1)
        alpha = self.sigma * self.a1
        if not self.r_intervals:
            self.R_s = -np.inf
        elif alpha >= 0:
            self.R_s = float(np.hypot(alpha + self.r_hi, self.e))
        else:
            self.R_s = float(np.sqrt(max(self.r_hi**2 - alpha**2, 0.0) + self.e**2))

    def misses(self, c, delta, zw=None, rot=None, rw=None):
        """``(...)`` int codes for WCP balls (centre ``c`` ``(..., 3)`` in the base frame, radius
        ``delta`` ``(...)``) that contain no feasible WCP of the configuration: 0 = may meet it,
        1 = out of reach (shell), 2 = within the lateral-offset cylinder, 3 = joint 1 outside its
        range, 4 = joint 2, 6 = joint 3 coupled to joint 2 (or 1); with ``zw`` ``(..., 3)``, the
        direction of axis 6 at the centre, and ``rot`` ``(...)``, a bound (rad) on how far the
        pose's orientation turns: 5 = joint 5, 7 = joint 4; with ``rw`` ``(..., 3, 3)``, the wrist
        frame's rotation at the centre (``zw`` is its third column): 8 = joint 6."""
        return self._tests(c, delta, zw, rot, rw)[0]

    def enclosures(self, c, delta, zw=None, rot=None, rw=None):
        """Intervals guaranteed to hold the controller values (rad, before wrapping: each holds
        the exact value up to a multiple of 2 pi) of the coupled joint 3 (``"q3"``, robots with a
        coupling), joint 4 (``"q4"``, with ``zw``) and joint 6 (``"q6"``, with ``rw``) for every
        exactly reachable WCP in the balls (arguments as :meth:`misses`), whatever the joints'
        limits: a dict of ``(centre, half width, valid)`` arrays ``(...)``; where ``valid`` is
        False nothing is claimed."""
        return self._tests(c, delta, zw, rot, rw, every=True)[1]

    def _tests(self, c, delta, zw, rot, rw, every=False):
        if rw is not None and zw is None:
            zw = rw[..., 2]
        if zw is not None and rot is None:
            rot = 0.0
        R = np.hypot(c[..., 0], c[..., 1])
        zp = c[..., 2] - self.d1
        e = abs(self.e)
        code = np.zeros(R.shape, dtype=np.int8)
        enc = {}
        if e == 0.0:
            rc = np.hypot(self.sigma * R - self.a1, zp)
            r_lo, r_hi = rc - delta, rc + delta
            u, box = (self.sigma * R - self.a1, zp), None
        else:
            R_lo, R_hi = np.maximum(R - delta, 0.0), R + delta
            code[R_hi < e - LENGTH_TOL] = 2
            rho_lo = np.sqrt(np.maximum(R_lo**2 - e * e, 0.0))
            rho_hi = np.sqrt(np.maximum(R_hi**2 - e * e, 0.0))
            x_a = self.sigma * rho_lo - self.a1
            x_b = self.sigma * rho_hi - self.a1
            x_lo, x_hi = np.minimum(x_a, x_b), np.maximum(x_a, x_b)
            z_lo, z_hi = zp - delta, zp + delta
            r_lo = np.hypot(_min_abs(x_lo, x_hi), _min_abs(z_lo, z_hi))
            r_hi = np.hypot(np.maximum(np.abs(x_lo), np.abs(x_hi)), np.maximum(np.abs(z_lo), np.abs(z_hi)))
            u, box = (0.5 * (x_lo + x_hi), zp), (x_lo, x_hi, z_lo, z_hi)
        meets = np.zeros(R.shape, dtype=bool)
        for lo, hi in self.r_intervals:
            meets |= (r_hi >= lo) & (r_lo <= hi)
        code[(code == 0) & ~meets] = 1
        want3 = self.joint3_coupled or (every and (self.lam3 != 0.0 or self.mu3 != 0.0))
        wrist5 = zw is not None and self.joint5_limited
        wrist4 = zw is not None and (self.joint4_limited or every)
        wrist6 = rw is not None and (self.joint6_limited or every)
        wrist = wrist5 or wrist4 or wrist6
        need1 = self.joint1_limited or wrist or (want3 and self.mu3 != 0.0)
        need2 = self.joint2_limited or wrist or want3
        if need1:
            th1, h1, ok1 = self._theta1(c, R, delta)
            if self.joint1_limited:
                q1 = self.sign1 * (th1 - self.off1)
                code[(code == 0) & ok1 & _outside(q1 - self.q1_mid, h1, self.q1_half)] = 3
        if need2:
            ra = np.clip(r_lo, self.r_min, self.r_max)
            rb = np.clip(r_hi, self.r_min, self.r_max)
            psi, hpsi, ok2 = self._psi(u, box, delta)
            g_lo, g_hi = self._extremes(self._gamma, ra, rb, self.r_gamma)
            if self.joint2_limited:
                # theta2 = psi - gamma(r)
                centre = psi - 0.5 * (g_lo + g_hi)
                spread = hpsi + 0.5 * (g_hi - g_lo) + ANGLE_TOL
                q2 = self.sign2 * (centre - self.off2)
                miss2 = ok2 & (spread < np.pi) & _outside(q2 - self.q2_mid, spread, self.q2_half)
                code[(code == 0) & miss2] = 4
        if want3 or wrist:
            # eps = phi - gamma: the forearm's direction from the line shoulder -> WCP
            e_lo, e_hi = self._extremes(self._eps, ra, rb, self.r_eps)
        if want3:
            # q3 = kappa phi + lam (psi - gamma) + mu theta1 + C3 (solve adds the coupled joints'
            # unwrapped controller values; a 2 pi shift of those does not matter for q3 mod 2 pi)
            k3, lam, mu = self.kappa3, self.lam3, self.mu3
            if lam == k3:  # the usual case (FANUC, ABB): q3 = kappa (psi + eps(r)) + C3, tight
                centre3 = k3 * (psi + 0.5 * (e_lo + e_hi))
                half3 = hpsi + 0.5 * (e_hi - e_lo)
                ok3 = ok2.copy()
            else:  # phi (monotone in r) and gamma bounded separately: sound, less tight
                p_a, p_b = self._phi(ra), self._phi(rb)
                p_lo, p_hi = np.minimum(p_a, p_b), np.maximum(p_a, p_b)
                centre3 = k3 * 0.5 * (p_lo + p_hi) + lam * (psi - 0.5 * (g_lo + g_hi))
                half3 = 0.5 * (p_hi - p_lo) + abs(lam) * (hpsi + 0.5 * (g_hi - g_lo))
                ok3 = ok2.copy() if lam != 0.0 else np.ones(R.shape, dtype=bool)
            if mu != 0.0:
                centre3 = centre3 + mu * th1
                half3 = half3 + abs(mu) * h1
                ok3 &= ok1
            centre3 = centre3 + self.c3
            half3 = half3 + ANGLE_TOL
            ok3 &= half3 < np.pi
            enc["q3"] = (centre3, half3, ok3)
            if self.joint3_coupled:
                code[(code == 0) & ok3 & _outside(centre3 - self.q3_mid, half3, self.q3_half)] = 6
        if wrist:
            # theta23 = theta2 + tau theta3 = psi + eps(r) - beta
            th23 = psi + 0.5 * (e_lo + e_hi) - self.beta
            h23 = hpsi + 0.5 * (e_hi - e_lo)
            # R03 for the middle values; every reachable WCP of the ball has R03 within h1 + h23 of
            # it (a bi-invariant metric; one joint at a time)
            c1, s1_ = np.cos(th1), np.sin(th1)
            c23, s23 = np.cos(th23), np.sin(th23)
            uw = self._in_frame3(c1, s1_, c23, s23, zw)  # u = R03^T z_w: axis 6 in DH frame 3
            cosA = np.clip(uw[..., 2], -1.0, 1.0)
            spread = h1 + h23 + rot + ANGLE_TOL
            okw = ok1 & ok2 & (spread < np.pi)
        if wrist5:
            A = np.arccos(np.clip(self.kappa * cosA, -1.0, 1.0))
            meets5 = np.zeros(A.shape, dtype=bool)
            for lo, hi in self.a5_intervals:
                meets5 |= (A + spread >= lo) & (A - spread <= hi)
            code[(code == 0) & okw & ~meets5] = 5
        if wrist4 or wrist6:
            # u = R03^T z_w (axis 6 in DH frame 3) and v = R_w^T z3 (axis 4 in the wrist frame) turn
            # by at most `spread` (eps) over the cell; both make the angle P = acos(z3 . z_w) with
            # their frame's z axis. If the cap of radius eps around the centre's u misses both
            # poles, u's azimuth stays within asin(sin eps / sin P) of the centre's (the tangent
            # meridians of the cap; Napier's rule for the right spherical triangle).
            P = np.arccos(cosA)
            oka = okw & (P > spread + POLE_TOL) & (P < np.pi - spread - POLE_TOL)
            sinP = np.where(oka, np.sin(P), 1.0)
            haz = np.arcsin(np.clip(np.sin(np.minimum(spread, 0.5 * np.pi)) / sinP, 0.0, 1.0)) + ANGLE_TOL
        if wrist4:
            q4 = self.sign4 * (np.arctan2(self.k4 * uw[..., 1], self.k4 * uw[..., 0]) - self.off4)
            enc["q4"] = (q4, haz, oka)
            if self.joint4_limited:
                code[(code == 0) & oka & _outside(q4 - self.q4_mid, haz, self.q4_half)] = 7
        if wrist6:
            z3 = self._r03_column(c1, s1_, c23, s23, 2)
            vx, vy = np.sum(rw[..., 0] * z3, axis=-1), np.sum(rw[..., 1] * z3, axis=-1)
            q6 = self.sign6 * (np.arctan2(-self.k6 * vy, self.k6 * vx) - self.off6)
            enc["q6"] = (q6, haz, oka)
            if self.joint6_limited:
                code[(code == 0) & oka & _outside(q6 - self.q6_mid, haz, self.q6_half)] = 8
        return code, enc

    def _in_frame3(self, c1, s1, c23, s23, w):
        """``R03^T w`` ``(..., 3)`` for R03 = Rz(theta1) X1 Rz(theta23) X23 (cos and sin arrays)."""
        g = self.robot.geometry
        a = np.stack([c1 * w[..., 0] + s1 * w[..., 1], c1 * w[..., 1] - s1 * w[..., 0], w[..., 2]], -1)
        b = a @ g.X1  # X1^T a, as rows
        c = np.stack([c23 * b[..., 0] + s23 * b[..., 1], c23 * b[..., 1] - s23 * b[..., 0], b[..., 2]], -1)
        return c @ g.X23

    def _r03_column(self, c1, s1, c23, s23, k):
        """Column ``k`` of R03 = Rz(theta1) X1 Rz(theta23) X23 ``(..., 3)`` from cos and sin arrays."""
        g = self.robot.geometry
        col = g.X23[:, k].astype(float)
        v = np.stack([c23 * col[0] - s23 * col[1], s23 * col[0] + c23 * col[1], np.full(c23.shape, col[2])], -1)
        v = v @ g.X1.T
        return np.stack([c1 * v[..., 0] - s1 * v[..., 1], s1 * v[..., 0] + c1 * v[..., 1], v[..., 2]], -1)

    @staticmethod
    def _extremes(f, ra, rb, r_star):
        """min and max of ``f`` over ``[ra, rb]`` for an f whose only stationary point is ``r_star``
        (or None): the ends and ``r_star`` when inside."""
        vals = [f(ra), f(rb)]
        if r_star is not None:
            inside = (ra < r_star) & (r_star < rb)
            vals.append(np.where(inside, f(np.full(ra.shape, r_star)), vals[0]))
        return np.minimum.reduce(vals), np.maximum.reduce(vals)

    def _psi(self, u, box, delta):
        """Direction psi = atan2(uy, ux) of the WCP from axis 2 in the arm plane (ux = x1 - a1,
        uy = s1 z') over the ball: (middle, half width, valid)."""
        s1 = self.robot.geometry.s1
        if box is None:  # e = 0: (ux, uy) within delta of the centre's (a 1-Lipschitz map)
            ux, uy = u[0], s1 * u[1]
            n = np.hypot(ux, uy)
            ok = n > delta + LENGTH_TOL
            half = np.arcsin(np.clip(delta / np.where(ok, n, 1.0), 0.0, 1.0))
            return np.arctan2(uy, ux), half, ok
        # e != 0: the corners of the (ux, uy) box bound the direction, if the box misses the origin
        x_lo, x_hi, z_lo, z_hi = box
        y_lo, y_hi = np.minimum(s1 * z_lo, s1 * z_hi), np.maximum(s1 * z_lo, s1 * z_hi)
        ok = ~((x_lo <= LENGTH_TOL) & (x_hi >= -LENGTH_TOL) & (y_lo <= LENGTH_TOL) & (y_hi >= -LENGTH_TOL))
        psi_c = np.arctan2(0.5 * (y_lo + y_hi), 0.5 * (x_lo + x_hi))
        corners = [_wrap(np.arctan2(y, x) - psi_c) for x in (x_lo, x_hi) for y in (y_lo, y_hi)]
        d_lo, d_hi = np.minimum.reduce(corners), np.maximum.reduce(corners)
        return psi_c + 0.5 * (d_lo + d_hi), 0.5 * (d_hi - d_lo), ok

    def _theta1(self, c, R, delta):
        """theta1 = atan2(p_y, p_x) - atan2(-s1 e, sigma rho) over the ball: (middle, half width, valid)."""
        ok = R > delta + LENGTH_TOL
        Rs = np.where(ok, R, 1.0)
        spread = np.arcsin(np.clip(delta / Rs, 0.0, 1.0))
        e = abs(self.e)
        rho_c = np.sqrt(np.maximum(R * R - e * e, 0.0))
        beta_c = np.arctan2(self.ye, self.sigma * rho_c)
        if e > 0.0:  # the second angle moves monotonically with rho: its ends bound it
            moved = np.zeros(R.shape)
            for Rend in (np.maximum(R - delta, 0.0), R + delta):
                rho = np.sqrt(np.maximum(Rend * Rend - e * e, 0.0))
                moved = np.maximum(moved, np.abs(_wrap(np.arctan2(self.ye, self.sigma * rho) - beta_c)))
            spread = spread + moved
        th1 = np.arctan2(c[..., 1], c[..., 0]) - beta_c
        return th1, spread + ANGLE_TOL, ok & (spread < np.pi)

    def _cos_phi(self, r):
        g = self.robot.geometry
        return np.clip((r * r - g.a2 * g.a2 - g.L3 * g.L3) / (2 * g.a2 * g.L3), -1.0, 1.0)

    def _gamma(self, r):
        """Angle of the vector shoulder -> WCP in the arm frame of the upper arm, as solve computes it."""
        g = self.robot.geometry
        c = self._cos_phi(r)
        sin_abs = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        return np.arctan2(self.sj * (g.L3 * sin_abs), g.a2 + g.L3 * c)

    def _phi(self, r):
        """The elbow angle phi (signed, this configuration's elbow), monotone in r."""
        return self.sj * np.arccos(self._cos_phi(r))

    def _eps(self, r):
        """phi - gamma: the forearm's direction relative to the line shoulder -> WCP."""
        c = self._cos_phi(r)
        phi = self.sj * np.arccos(c)
        g0 = self._gamma(r)
        return phi - g0


def _outside(d, spread, H):
    """Whether the interval ``d +- spread`` (rad, relative to a joint's mid-range) misses every
    2*pi-shift of ``[-H, H]`` (``H`` < pi, ``spread`` < pi)."""
    d = _wrap(d)
    miss = np.ones(np.shape(d), dtype=bool)
    for k in (-1, 0, 1):
        lo, hi = d + 2 * np.pi * k - spread, d + 2 * np.pi * k + spread
        miss &= (hi < -H) | (lo > H)
    return miss


def _wrap(x):
    return np.remainder(x + np.pi, 2 * np.pi) - np.pi


def _min_abs(lo, hi):
    """Smallest |x| over [lo, hi] (elementwise)."""
    return np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))


def allowed_r(robot, s, margins):
    """The arm-plane distances r (m) at which configuration ``s`` reaches the WCP with joint 3
    within ``[lower3 + m3, upper3 - m3]``: a sorted list of ``(lo, hi)`` intervals, widened by
    LENGTH_TOL. The whole shell ``[r_min, r_max]`` when joint 3 is coupled to joint 2 or its
    range (less the margin) is a full turn."""
    g = robot.geometry
    a2, L3 = g.a2, g.L3
    r_min, r_max = abs(abs(a2) - L3), abs(a2) + L3
    full = [(r_min - LENGTH_TOL, r_max + LENGTH_TOL)]
    m3 = float(np.broadcast_to(margins, (6,))[2])
    H3 = 0.5 * (robot.upper[2] - robot.lower[2]) - m3 + ANGLE_TOL
    if any(i == 2 for i, _, _ in robot.couplings) or H3 >= np.pi:
        return full
    mid3 = 0.5 * (robot.upper[2] + robot.lower[2])
    srho, sphi = branch_signs(g)
    sj = float(sphi[s & 1, (s >> 1) & 1])
    bx = g.a3 / L3
    by = (-g.tau * g.s3 * np.sign(g.d4)) * abs(g.d4) / L3
    beta = float(np.arctan2(by, bx))
    # q3 = A phi + B (controller value, before wrapping), phi = sj * phi_abs, phi_abs in [0, pi]
    A = float(robot.signs[2]) * g.tau
    B = -float(robot.signs[2]) * (g.tau * beta + robot.offset[2])
    dom = (0.0, np.pi) if sj > 0 else (-np.pi, 0.0)
    out = []
    for k in range(-3, 4):
        ends = sorted(((mid3 + t * H3 + 2 * np.pi * k) - B) * A for t in (-1.0, 1.0))
        lo, hi = max(ends[0], dom[0]), min(ends[1], dom[1])
        if lo > hi:
            continue
        pa = sorted((abs(lo), abs(hi)))  # phi_abs interval
        r = [float(np.sqrt(max(a2 * a2 + L3 * L3 + 2 * a2 * L3 * np.cos(x), 0.0))) for x in pa]
        out.append((min(r) - LENGTH_TOL, max(r) + LENGTH_TOL))
    out.sort()
    merged = []
    for lo, hi in out:
        if merged and lo <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
        else:
            merged.append((lo, hi))
    return merged


def allowed_a5(robot, s, margins):
    """The wrist bend angles A = angle(axis 4, -s4 s5 axis 6) in [0, pi] at which configuration
    ``s`` has joint 5 within ``[lower5 + m5, upper5 - m5]``: sorted ``(lo, hi)`` intervals widened
    by ANGLE_TOL. solve gives theta5 = sgn5 A (noflip) or -sgn5 A (flip), with sgn5 = sign5 for a
    straight wrist at theta5 = 0 and -sign5 at pi; q5 = sign5 (theta5 - offset5)."""
    g = robot.geometry
    m5 = float(np.broadcast_to(margins, (6,))[4])
    H5 = 0.5 * (robot.upper[4] - robot.lower[4]) - m5 + ANGLE_TOL
    full = [(-ANGLE_TOL, np.pi + ANGLE_TOL)]
    if H5 >= np.pi or any(i == 4 for i, _, _ in robot.couplings):
        return full
    mid5 = 0.5 * (robot.upper[4] + robot.lower[4])
    sign5 = float(robot.signs[4])
    sgn5 = sign5 * (1.0 if g.theta5_straight == 0.0 else -1.0)
    wb = (s >> 2) & 1
    slope = sign5 * (1 - 2 * wb) * sgn5  # q5 = slope * A - sign5 * offset5
    B = -sign5 * float(robot.offset[4])
    out = []
    for k in range(-3, 4):
        ends = sorted(((mid5 + t * H5 + 2 * np.pi * k) - B) * slope for t in (-1.0, 1.0))
        lo, hi = max(ends[0], 0.0), min(ends[1], np.pi)
        if lo <= hi:
            out.append((lo - ANGLE_TOL, hi + ANGLE_TOL))
    out.sort()
    merged = []
    for lo, hi in out:
        if merged and lo <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
        else:
            merged.append((lo, hi))
    return merged


# --------------------------------------------------------------------------------------
# smallest enclosing ball (lower bound)


def _ball_small(P):
    """Radius of the smallest ball enclosing 2, 3 or 4 points ``(k, 3)``, or a lower bound of it
    (4 points whose circumcentre lies outside their tetrahedron: the largest face's ball)."""
    k = P.shape[0]
    if k == 2:
        return 0.5 * float(np.linalg.norm(P[1] - P[0]))
    if k == 3:
        a, b, c = P
        sides = [np.linalg.norm(b - c), np.linalg.norm(a - c), np.linalg.norm(a - b)]
        u, v = b - a, c - a
        uu, vv, uv = u @ u, v @ v, u @ v
        den = 2 * (uu * vv - uv * uv)
        longest = 0.5 * max(sides)
        if den <= 1e-30 * max(uu * vv, 1e-300):
            return float(longest)
        # circumcentre a + s u + t v
        s_ = vv * (uu - uv) / den
        t_ = uu * (vv - uv) / den
        if s_ < 0 or t_ < 0 or s_ + t_ > 1:  # obtuse: the longest side's ball
            return float(longest)
        return float(np.linalg.norm(s_ * u + t_ * v))
    faces = max(_ball_small(P[list(f)]) for f in itertools.combinations(range(4), 3))
    M = P[1:] - P[0]
    scale = float(np.max(np.abs(M))) or 1.0
    if abs(np.linalg.det(M / scale)) < 1e-9:  # flat: the faces' balls are the answer
        return faces
    rhs = 0.5 * np.sum(M * M, axis=1)
    x = np.linalg.solve(M, rhs)  # circumcentre - P[0]
    bary = np.linalg.solve(M.T, x)
    if np.all(bary >= 0) and bary.sum() <= 1:
        return max(faces, float(np.linalg.norm(x)))
    return faces


def enclosing_ball_lower_bound(points, candidates=10, iterations=300):
    """A lower bound ``(radius, indices)`` of the smallest ball enclosing ``points`` ``(N, 3)``.

    An approximate centre (Badoiu-Clarkson iterations, vectorised over the points) picks
    the ``candidates`` points farthest from it; the exact smallest ball of the best
    subset of 2..4 of them is returned. A subset's ball is never larger than the
    whole set's, so the radius is a lower bound whatever the approximation's quality.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    if P.shape[0] < 2:
        return 0.0, (0,)
    c = P.mean(axis=0)
    for i in range(iterations):
        far = P[np.argmax(np.sum((P - c) ** 2, axis=1))]
        c = c + (far - c) / (i + 2)
    d = np.sum((P - c) ** 2, axis=1)
    idx = np.argsort(d)[::-1][: min(candidates, P.shape[0])]
    # also the exact diameter pair among the candidates' partners: the farthest from each candidate
    partners = [int(np.argmax(np.sum((P - P[i]) ** 2, axis=1))) for i in idx[:3]]
    idx = list(dict.fromkeys([int(i) for i in idx] + partners))
    best, best_set = 0.0, (int(idx[0]),)
    for k in (2, 3, 4):
        for sub in itertools.combinations(idx, k):
            rad = _ball_small(P[list(sub)])
            if rad > best + 1e-12:
                best, best_set = rad, sub
    return best, tuple(int(i) for i in best_set)


# --------------------------------------------------------------------------------------
# the proofs


def wcp_in_box(robot, slot2box, tool):
    """WCPs ``(N, 3)`` (m) of TCP targets ``slot2box`` ``(N, 4, 4)`` in the box frame for ``tool`` (tcp2flange)."""
    flange = np.asarray(slot2box, dtype=float) @ tf.invert(np.asarray(tool, dtype=float))
    return (flange @ robot.geometry.B6_inv)[:, :3, 3]


def wrist_in_box(robot, slot2box, tool):
    """Rotations ``(N, 3, 3)`` of the wrist frame (DH frame 6 before theta6's offset frame B6)
    of TCP targets ``slot2box`` in the box frame; the third column is axis 6."""
    flange = np.asarray(slot2box, dtype=float) @ tf.invert(np.asarray(tool, dtype=float))
    return (flange @ robot.geometry.B6_inv)[:, :3, :3]


def axis6_in_box(robot, slot2box, tool):
    """Directions ``(N, 3)`` of axis 6 (z of the wrist frame, DH frame 6 before theta6's offset
    frame B6) of TCP targets ``slot2box`` in the box frame."""
    flange = np.asarray(slot2box, dtype=float) @ tf.invert(np.asarray(tool, dtype=float))
    return (flange @ robot.geometry.B6_inv)[:, :3, 2]


def _label(labels, i):
    return labels[i] if labels is not None else f"pose {i}"


def prove_infeasible(
    robot,
    configuration,
    slot2box,
    tool,
    world2base,
    p0,
    var,
    bounds,
    margins,
    labels=None,
    max_cells=MAX_CELLS,
    time_limit=TIME_LIMIT,
    branch_and_bound=True,
):
    """A :class:`Certificate` that no frame allowed by ``var``/``bounds`` is feasible, or None.

    ``slot2box`` ``(N, 4, 4)`` TCP targets in the box frame, ``tool`` tcp2flange,
    ``world2base`` (4, 4), ``p0`` ``(6,)`` (x y z a b c, m and rad) the parameters
    of C0, ``var`` indices into (x, y, z, a, b, c) of the free variables, ``bounds``
    ``(k, 2)`` (+-inf allowed), ``margins`` ``(6,)`` (or scalar) joint margins in rad
    every pose must keep. ``labels`` name the poses in the text (default ``pose i``).
    ``None`` means "not proved", never "feasible".
    """
    s = int(configuration)
    shell = Shell(robot, s, margins)
    W = wcp_in_box(robot, slot2box, tool)
    Z = wrist_in_box(robot, slot2box, tool)
    name = CONFIG_NAMES[s]
    if not shell.r_intervals:
        return Certificate(
            "configuration",
            s,
            f"in {name} joint 3 cannot be within its limits (less the margin) at any reachable wrist "
            "position: no pose is feasible at any frame.",
            tuple(range(W.shape[0])),
            {"r_min": shell.r_min, "r_max": shell.r_max},
        )
    cert = _enclosing_ball(shell, W, labels)
    if cert is not None or not branch_and_bound:
        return cert
    return _branch_and_bound(shell, W, Z, world2base, p0, var, bounds, labels, max_cells, time_limit)


def _enclosing_ball(shell, W, labels):
    radius, subset = enclosing_ball_lower_bound(W)
    if radius <= shell.R_s + LENGTH_TOL:
        return None
    names = ", ".join(_label(labels, i) for i in subset)
    g = shell.robot.geometry
    limited = shell.r_hi < shell.r_max - 2 * LENGTH_TOL
    reach_note = (
        f"arm-plane reach {shell.r_hi * 1e3:.1f} mm (joint 3's limits; {shell.r_max * 1e3:.1f} mm stretched)"
        if limited
        else f"arm-plane reach |a2| + L3 = {shell.r_max * 1e3:.1f} mm"
    )
    text = (
        f"the wrist centres of {names} cannot all lie in any ball of radius under {radius * 1e3:.1f} mm, "
        f"wherever the box is (it moves rigidly), but every wrist centre the robot reaches in "
        f"{CONFIG_NAMES[shell.s]} lies within {shell.R_s * 1e3:.1f} mm of the shoulder-height point on axis 1 "
        f"({reach_note}, shoulder offset a1 = {g.a1 * 1e3:.1f} mm, lateral offset {g.e * 1e3:.1f} mm)."
    )
    return Certificate(
        "enclosing-ball",
        shell.s,
        text,
        subset,
        {"enclosing_radius": radius, "workspace_radius": shell.R_s, "r_reach": shell.r_hi},
    )


def variable_box(shell, W, world2base, p0, var, bounds):
    """``(lo, hi)`` ``(k,)`` of the free variables holding every feasible frame (see the module
    docstring: a full turn for unbounded angles, the enclosing-ball bound for translations);
    None if a translation's implied range misses its bounds (then nothing is feasible)."""
    var = [int(i) for i in var]
    b = np.asarray(bounds, dtype=float).reshape(len(var), 2)
    lo, hi = b[:, 0].copy(), b[:, 1].copy()
    base2world = tf.invert(world2base)
    o1w = base2world[:3, :3] @ np.array([0.0, 0.0, shell.d1]) + base2world[:3, 3]
    reach = shell.R_s + float(np.min(np.linalg.norm(W, axis=1))) + LENGTH_TOL
    for i, k in enumerate(var):
        if k < 3:
            lo[i] = max(lo[i], o1w[k] - reach)
            hi[i] = min(hi[i], o1w[k] + reach)
            if lo[i] > hi[i]:
                return None
        elif not (np.isfinite(lo[i]) and np.isfinite(hi[i])) or hi[i] - lo[i] > 2 * np.pi:
            if np.isfinite(lo[i]):
                lo[i], hi[i] = lo[i], lo[i] + 2 * np.pi
            elif np.isfinite(hi[i]):
                lo[i], hi[i] = hi[i] - 2 * np.pi, hi[i]
            else:
                lo[i], hi[i] = p0[k] - np.pi, p0[k] + np.pi
    return lo, hi


def cell_balls(shell, W, Z, world2base, p0, var, C, H):
    """The balls and turns of cells of frames: centres ``C`` and half widths ``H`` ``(M, k)`` of
    the free variables ``var`` (the others at ``p0``), WCPs ``W`` ``(N, 3)`` and wrist rotations
    ``Z`` ``(N, 3, 3)`` in the box frame. Returns the keyword arguments of :meth:`Shell.misses`
    for every (cell, pose): ``c`` ``(M, N, 3)`` the WCPs at the cell centre (base frame),
    ``delta`` ``(M, N)`` a radius holding them over the whole cell, ``rot`` ``(M, 1)`` a bound
    on the turn of the box's rotation (rad), and ``zw`` (axis 6 at the centre) or, if the
    configuration needs joint 6, ``rw`` (the wrist rotation at the centre)."""
    var = [int(i) for i in var]
    is_t = np.array([k < 3 for k in var], dtype=bool)
    wn = np.linalg.norm(W, axis=1)
    P = np.tile(np.asarray(p0, dtype=float), (C.shape[0], 1))
    P[:, var] = C
    F = world2base @ tf.frame_from_xyzabc(P[:, :3], P[:, 3:])  # box2base (M, 4, 4)
    Rt = np.ascontiguousarray(F[:, :3, :3].transpose(0, 2, 1))  # (M, 3, 3) R^T: row vectors times R^T
    centres = W @ Rt + F[:, None, :3, 3]  # (M, N, 3); matmul (BLAS), not einsum
    ht = np.sqrt(np.sum((H * is_t) ** 2, axis=1))
    ha = np.minimum(np.sum(H * ~is_t, axis=1), np.pi)
    delta = ht[:, None] + 2 * wn[None, :] * np.sin(0.5 * ha)[:, None] + LENGTH_TOL
    out = {"c": centres, "delta": delta, "rot": ha[:, None]}
    if shell.joint6_limited:
        out["rw"] = F[:, None, :3, :3] @ Z[None]  # (M, N, 3, 3)
    else:
        out["zw"] = np.ascontiguousarray(Z[:, :, 2]) @ Rt  # axis 6 at the centre (M, N, 3)
    return out


def _branch_and_bound(shell, W, Z, world2base, p0, var, bounds, labels, max_cells, time_limit):
    t0 = time.perf_counter()
    var = [int(i) for i in var]
    p0 = np.asarray(p0, dtype=float)
    box = variable_box(shell, W, world2base, p0, var, bounds)
    if box is None:
        return Certificate(
            "bound-box",
            shell.s,
            f"the translation bounds keep the box farther from axis 1 than any pose can be reached in "
            f"{CONFIG_NAMES[shell.s]} (every wrist centre lies within {shell.R_s * 1e3:.1f} mm of the "
            "shoulder-height point on axis 1).",
            (),
            {"workspace_radius": shell.R_s, "cells": 0},
        )
    lo, hi = box
    n = W.shape[0]
    wn = np.linalg.norm(W, axis=1)
    is_t = np.array([k < 3 for k in var], dtype=bool)
    # how far (m) a unit half width moves the WCPs: 1 for translations, max |w| per radian for angles
    impact = np.where(is_t, 1.0, max(float(wn.max()), 1e-9))
    stack_c = [0.5 * (lo + hi)]
    stack_h = [0.5 * (hi - lo)]
    cells = proved = 0
    reasons = np.zeros(len(REASONS), dtype=np.int64)
    pose_count = np.zeros(n, dtype=np.int64)
    reason_pose = np.zeros((len(REASONS), n), dtype=np.int64)
    per = max(1, BATCH // n)
    while stack_c:
        if cells >= max_cells or time.perf_counter() - t0 > time_limit:
            return None
        take = min(per, len(stack_c), max_cells - cells)
        C = np.array(stack_c[-take:])
        H = np.array(stack_h[-take:])
        del stack_c[-take:], stack_h[-take:]
        cells += take
        code = shell.misses(**cell_balls(shell, W, Z, world2base, p0, var, C, H))  # (M, N)
        done = (code > 0).any(axis=1)
        proved += int(done.sum())
        first = np.argmax(code > 0, axis=1)
        for m_ in np.flatnonzero(done):  # bookkeeping per proved cell (cells, not poses)
            reasons[code[m_, first[m_]]] += 1
            pose_count[first[m_]] += 1
            reason_pose[code[m_, first[m_]], first[m_]] += 1
        open_ = np.flatnonzero(~done)
        if open_.size == 0:
            continue
        Co, Ho = C[open_], H[open_]
        # a centre that passes every test can never be excluded: stop (cost: one more test per cell)
        if _any_centre_feasible(shell, W, Z, world2base, p0, var, Co):
            return None
        dim = np.argmax(Ho * impact, axis=1)
        for c_, h_, d_ in zip(Co, Ho, dim, strict=True):  # cells, not poses
            h2 = h_.copy()
            h2[d_] *= 0.5
            for sgn in (-1.0, 1.0):
                c2 = c_.copy()
                c2[d_] += sgn * h2[d_]
                stack_c.append(c2)
                stack_h.append(h2)
    top = np.argsort(pose_count)[::-1][:3]
    top = [int(i) for i in top if pose_count[i] > 0]
    seconds = time.perf_counter() - t0
    ranges = []
    for i, k in enumerate(var):
        unit, scale = ("mm", 1e3) if k < 3 else ("deg", 180 / np.pi)
        ranges.append(f"{PARAMS[k]} in [{lo[i] * scale:.1f}, {hi[i] * scale:.1f}] {unit}")
    why = []
    for code_, (_, words) in enumerate(REASONS):
        if code_ and reasons[code_]:
            most = int(np.argmax(reason_pose[code_]))
            why.append(f"{words} in {reasons[code_]} (most often {_label(labels, most)})")
    text = (
        f"every frame with {', '.join(ranges) or 'the fixed parameters'} "
        f"(bounds, full turns for free angles, and the translations any feasible frame needs) was split into "
        f"{proved} cells; in each, some pose provably cannot be reached in {CONFIG_NAMES[shell.s]} within the "
        f"limits: {'; '.join(why)}. Poses used most: {', '.join(_label(labels, i) for i in top)}."
    )
    numbers = {"cells": proved, "seconds": seconds}
    numbers.update({key: int(reasons[code_]) for code_, (key, _) in enumerate(REASONS) if code_})
    numbers.update({"lo": lo.tolist(), "hi": hi.tolist()})
    return Certificate("bound-box", shell.s, text, tuple(top), numbers)


def _any_centre_feasible(shell, W, Z, world2base, p0, var, C):
    """Whether some cell centre ``C`` ``(M, k)`` passes every test of :meth:`Shell.misses` with
    radius 0. Then no cell containing that point can ever be proved (the tests are sound, and
    the point's WCPs lie in every such cell's balls), so the search stops: nothing to prove."""
    balls = cell_balls(shell, W, Z, world2base, p0, var, C, np.zeros_like(C))
    balls["delta"] = np.zeros(balls["c"].shape[:2])
    code = shell.misses(**balls)
    return bool((code == 0).all(axis=1).any())


def prove_job(job, configuration=None, **kwargs):
    """:func:`prove_infeasible` for a loaded job (its variables, bounds, min_margin, C0)."""
    spec = job.optimize
    xyz, abc = tf.xyzabc_from_frame(job.box2world)
    var = [PARAMS.index(v) for v in spec.variables]
    labels = [f"({k},{m})" for k, m in job.index]
    if len(job.operation_names) > 1:
        labels = [f"{lab} {job.operation_names[o]}" for lab, o in zip(labels, job.operation, strict=True)]
    return prove_infeasible(
        job.robot,
        job.configuration if configuration is None else configuration,
        job.slot2box,
        job.tool,
        tf.invert(job.base2world),
        np.concatenate([xyz, abc]),
        var,
        spec.bounds_array(),
        np.full(6, spec.min_margin),
        labels=labels,
        **kwargs,
    )


def prove_problem(problem, **kwargs):
    """:func:`prove_infeasible` for an optimiser problem (duck-typed: ``robot``, ``configuration``,
    ``slot2box``, ``tool``, ``base2world``, ``p0``, ``var``, ``bounds``, ``min_margin``, the
    fields of :class:`cellplace.optimize.Problem`). ``labels`` and the budget pass through.

    The margin is the problem's ``min_margin`` on every joint: the exact check's criterion
    (not the optimiser's extra LIMIT_EPS, which would prove a stricter problem)."""
    return prove_infeasible(
        problem.robot,
        problem.configuration,
        problem.slot2box,
        problem.tool,
        tf.invert(problem.base2world),
        np.asarray(problem.p0, dtype=float),
        problem.var,
        problem.bounds,
        np.full(6, float(problem.min_margin)),
        **kwargs,
    )


def exact_feasible(robot, s, flange2base_sets, margins):
    """Exact eight-branch check, ``(M,)`` bool: every pose of each set ``(M, N, 4, 4)`` (flange
    frames in the base frame) solved in configuration ``s`` with joints in ``[lower + m, upper - m]``."""
    F = np.asarray(flange2base_sets, dtype=float)
    M, N = F.shape[:2]
    res = kin.solve(robot, F.reshape(-1, 4, 4))
    q = res.q[:, s]
    m = np.broadcast_to(np.asarray(margins, dtype=float), (6,))
    ok = (res.status[:, s] != kin.OUT_OF_REACH) & robot.within_limits(q)
    ok &= (np.minimum(q - robot.lower, robot.upper - q) >= m - 1e-9).all(axis=-1)
    return ok.reshape(M, N).all(axis=1)


__all__ = [
    "Certificate",
    "Shell",
    "allowed_r",
    "enclosing_ball_lower_bound",
    "exact_feasible",
    "prove_infeasible",
    "prove_job",
    "prove_problem",
    "variable_box",
    "wcp_in_box",
]
