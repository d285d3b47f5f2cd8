# A cell (issue 11) with a configuration chosen by the optimiser and the cell's constraints:
# a KUKA KR 6 R700 sixx on a pedestal (free in x, y and yaw) between a conveyor end behind
# it (fixed; `configuration: auto`: the optimiser picks the branch that serves it) and, in
# front, a fixture and an output tray (each free on the table). Every footprint stays on
# the table, outside the keep-out cylinder around axis 1 (wherever the pedestal goes) and
# 40 mm from every other station's (station_gap); elbow and wrist centre stay 60 mm above
# the floor. At the start the fixture is inside the keep-out and overlaps the tray, so
# `cellplace check` fails (exit 1); `cellplace optimize` moves the pedestal and the trays.
# One motion (the default): the per-pose optimum (73.0 mm from the start, `continuity: false`)
# serves the conveyor in a back configuration and the fixture and the tray in front-up-noflip;
# going from the conveyor to the fixture the arm swings over (joint 3 turns 224 deg, the short
# way through its stop) and the fixture and the tray straddle the radius where the wrist is
# straight (it flips between neighbours). The global stage, whose score has the motion term,
# finds a one-motion layout 260.3 mm from the start instead (largest move from one station to
# the next 180.0 deg, joint 4, conveyor -> fixture).
name: cell-auto-keepout
description: KR 6 R700 sixx on a pedestal; conveyor behind (configuration auto), fixture and tray in front; keep-out, table, floor, station gap
robot: kuka-kr6-r700-sixx
tool:
  xyz: [0, 0, 120]
base:
  frame: {xyz: [0, 0, 0], abc: [0, 0, 0]}
  variables: [x, y, a]
  bounds: {x: [-300, 300], y: [-300, 300], a: [-180, 180]}
optimize:
  objective: nearest
  table: {rectangle: [[-800, -800], [800, 800]]}
  keepout: {radius: 220}
  floor: {z: -100, clearance: 60}
  footprint_margin: 15
  station_gap: 40
stations:
  - name: conveyor
    box: {layout: grid, counts: [2, 4], spacing: [60, 60]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: auto
    frame: {xyz: [-480, -90, 0], abc: [0, 0, 0]}
  - name: fixture
    box: {layout: grid, counts: [3, 3], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [150, -50, 0], abc: [0, 0, 0]}
    optimize:
      variables: [x, y, a]
      bounds: {x: [-700, 700], y: [-700, 700]}
  - name: tray
    box: {layout: grid, counts: [3, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [250, 60, 0], abc: [0, 0, 0]}
    optimize:
      variables: [x, y]
      bounds: {x: [-700, 700], y: [-700, 700]}
