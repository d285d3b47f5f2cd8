# A hexagonal board of 19 tiles (rows of 3-4-5-4-3, as the board of "Settlers of
# Catan" in the paper's demonstrator) for the paper's robot. Rows are centred on
# the widest one, so neighbouring rows are offset by half a pitch. The tile pitch
# is 70 mm across the flats; rows of a hexagonal lattice are 70 * sqrt(3)/2 = 60.62 mm
# apart. The robot puts a token on each tile: approach 50 mm above, then place.
# At this placement every pose is feasible but the poses are not one motion (joint 3
# wraps through its stop between rows), so `cellplace check jobs/hex-19.yaml` exits 1;
# `cellplace optimize jobs/hex-19.yaml` re-places the board as one motion.
name: hex-19
description: Hexagonal board of 19 tiles (3-4-5-4-3), approach and place
robot: weiss-6r
box:
  layout: hex
  rows: [3, 4, 5, 4, 3]     # tiles per row; tile k of row l at x = (k + (5 - n_l)/2) * 70, y = l * 60.62
  spacing: [70, 60.62]      # Dx (pitch within a row), Dy (row distance), mm
tcp2slot:                   # token gripper pointing down onto the tile centre
  abc: [0, 180, 0]
operations:
  - name: approach
    offset: {xyz: [0, 0, -50]}   # 50 mm above (the TCP's z points down)
  - name: place
configuration: front-up-noflip
frame:                      # the board's first tile (k = 0 of row 0); board centre at about (420, 0)
  xyz: [280, -121.24, 0]
  abc: [0, 0, 0]
optimize:
  variables: [x, y, a]
  objective: manipulability
