"""The frame an optimiser run reports lies inside the job's bounds, whatever the solver.

trust-constr treats bounds as constraints, so its iterates (and a run stopped by its budget)
may leave them; a run on the job below once reported x = -150 mm with bounds [200, 1300] mm.
"""

import numpy as np
import pytest

from cellplace.job import parse_job
from cellplace.optimize import optimize_job

ROBOT = """\
name: weiss-tight
dh:
  - {d: 0,   a: 0,   alpha: 90,  offset: 0, sign: 1}
  - {d: 0,   a: 315, alpha: 0,   offset: 0, sign: 1}
  - {d: 0,   a: 0,   alpha: -90, offset: 0, sign: 1}
  - {d: 365, a: 0,   alpha: 90,  offset: 0, sign: 1}
  - {d: 0,   a: 0,   alpha: -90, offset: 0, sign: 1}
  - {d: 0,   a: 0,   alpha: 0,   offset: 0, sign: 1}
limits:
  min: [-180, -180, -180, -150, -180, -45]
  max: [180, 180, 180, 150, 180, 45]
tool: {xyz: [0, 0, 100], abc: [0, 0, 0]}
"""

JOB = """\
robot: tight.yaml
box: {layout: grid, counts: [3, 4], spacing: [50, 50]}
tcp2slot: {xyz: [0, 0, 0], abc: [0, 180, 0]}
tool: {xyz: [0, 120, 100], abc: [0, 0, 0]}
frame: {xyz: [1000, -125, 0], abc: [70, 0, 0]}
optimize:
  variables: [x, y, z]
  bounds: {x: [200, 1300], y: [-400, 400], z: [-100, 100]}
  solver: SOLVER
"""


@pytest.mark.parametrize("solver", ["slsqp", "trust-constr"])
def test_reported_frame_is_inside_the_bounds(tmp_path, solver):
    (tmp_path / "tight.yaml").write_text(ROBOT)
    job = parse_job(JOB.replace("SOLVER", solver), file=str(tmp_path / "job.yaml"), job_dir=tmp_path)
    res = optimize_job(job)
    xyz = res.params[:3] * 1000  # mm
    lo, hi = np.array([200, -400, -100]), np.array([1300, 400, 100])
    assert np.all(xyz >= lo - 1e-6) and np.all(xyz <= hi + 1e-6), xyz
    for run in res.search["runs"]:  # every start's end point too
        p = np.asarray(run["params"][:3]) * 1000
        assert np.all(p >= lo - 1e-6) and np.all(p <= hi + 1e-6), (run["start"], p)
