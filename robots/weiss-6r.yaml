# The robot of the paper (Weiss, "Optimal Object Placement using a Virtual Axis", Fig. 1).
name: weiss-6r
# no manufacturer: the textbook robot of the paper ('cellplace robots' shows the model alone)
model: Textbook 6R of the paper (Weiss, Fig. 1), Puma-like
source: >-
  M. Weiss, Optimal Object Placement using a Virtual Axis, OTH Regensburg, Fig. 1:
  l23 = 315 mm, l35 = 365 mm, tool Tz(100 mm); joint limits -180..180 deg.
checked: >-
  Reference values of the paper: WCP at (315, 0, 365) for q = 0 and (680, 0, 0) for
  q3 = -90 deg (stretched); tests/test_kinematics.py checks both.
# Standard DH, mm and deg: A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha), theta = offset + sign * q.
dh:
  - {d: 0,   a: 0,   alpha: 90,  offset: 0, sign: 1}
  - {d: 0,   a: 315, alpha: 0,   offset: 0, sign: 1}
  - {d: 0,   a: 0,   alpha: -90, offset: 0, sign: 1}
  - {d: 365, a: 0,   alpha: 90,  offset: 0, sign: 1}
  - {d: 0,   a: 0,   alpha: -90, offset: 0, sign: 1}
  - {d: 0,   a: 0,   alpha: 0,   offset: 0, sign: 1}
limits:
  min: [-180, -180, -180, -180, -180, -180]
  max: [180, 180, 180, 180, 180, 180]
tool:
  xyz: [0, 0, 100]
  abc: [0, 0, 0]
