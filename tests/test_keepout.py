"""Cell constraints: the box footprint inside a table and outside a keep-out around axis 1,
elbow and wrist centre above a floor clearance; smooth rows with analytic Jacobians, the
exact check, reasons and the optimiser."""

import json

import numpy as np
import pytest
from conftest import hand_frame

from cellplace.check import check, verify
from cellplace.cli import cli
from cellplace.errors import InputError
from cellplace.job import parse_job
from cellplace.optimize import optimize, problem_from_job
from cellplace.optimize.keepout import convex_polygon, footprint_corners, signed_distance
from cellplace.robot import link_frames

BASE = """\
robot: weiss-6r
box: {{layout: grid, counts: [3, 3], spacing: [50, 50]}}
tcp2slot: {{xyz: [0, 0, 0], abc: [0, 180, 0]}}
configuration: {config}
frame: {{xyz: [250, -50, -100], abc: [0, 0, 0]}}
optimize:
  variables: {variables}
  bounds: {{x: [-1500, 1500], y: [-1500, 1500], z: [-300, 300]}}
"""


def job_of(extra="", config="front-up-noflip", variables="[x, y, z, a]", tmp=None):
    return parse_job(BASE.format(config=config, variables=variables) + extra, file="cell.yaml")


#: the cell constraints per pose: C0 of BASE is not one motion (joint 3 wraps between (2,0)
#: and (2,1)) and q4 sits at the -180 deg stop, so with continuity on these tests would be
#: about the motion search, not the table, keep-out and floor
PER_POSE = "  continuity: false\n"


def test_no_keys_no_change():
    res = check(job_of())
    assert res.cell is None
    assert problem_from_job(res.job).cell is None


# -- geometry -------------------------------------------------------------------------------


def brute_distance(c, p, inside):
    """Distance of c from the boundary of the convex polygon p (dense samples on the edges)."""
    t = np.linspace(0, 1, 20001)[:, None]
    d = min(np.min(np.linalg.norm(a + t * (b - a) - c, axis=1)) for a, b in zip(p, np.roll(p, -1, axis=0)))
    return -d if inside else d


@pytest.mark.parametrize("c", [(0.0, 0.0), (0.35, 0.1), (2.0, 3.0), (0.5, 0.5), (-0.3, 0.9)])
def test_signed_distance_and_its_gradient(c):
    rng = np.random.default_rng(3)
    p = np.array([[0.2, -0.1], [1.0, 0.0], [1.1, 0.8], [0.3, 0.9], [0.6, 0.4], [0.7, 0.3]])  # two inside
    c = np.array(c)
    d, grad = signed_distance(c, p)
    hull = p[:4]
    e, w = np.roll(hull, -1, axis=0) - hull, c - hull
    inside = bool(np.all(e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0] > 0))
    assert d == pytest.approx(brute_distance(c, hull, inside), abs=1e-6)
    h = 1e-7
    for _ in range(3):
        dp = rng.normal(size=p.shape)
        fd = (signed_distance(c, p + h * dp)[0] - signed_distance(c, p - h * dp)[0]) / (2 * h)
        assert np.sum(grad * dp) == pytest.approx(fd, abs=1e-6)


def test_convex_polygon():
    assert convex_polygon([[0, 0], [1, 0], [1, 1], [0, 1]]) is not None
    cw = convex_polygon([[0, 0], [0, 1], [1, 1], [1, 0]])
    assert np.allclose(cw, [[1, 0], [1, 1], [0, 1], [0, 0]])  # made counter-clockwise
    assert convex_polygon([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]]) is None  # not convex
    assert convex_polygon([[0, 0], [1, 0], [2, 0], [1, 1]]) is None  # collinear
    assert convex_polygon([[0, 0], [1, 0]]) is None


def test_footprint_corners():
    pos = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.2, 0.05]])
    c = footprint_corners(pos, 0.01)
    assert c.min(axis=0) == pytest.approx([-0.01, -0.01, 0.0])
    assert c.max(axis=0) == pytest.approx([0.11, 0.21, 0.05])


# -- analytic Jacobians against central differences --------------------------------------

ALL = (
    "  table: {polygon: [[0, -600], [700, -500], [800, 300], [-100, 100]]}\n"
    "  keepout: {radius: 350}\n  footprint_margin: 20\n  floor: {z: -100, clearance: 150}\n"
)


@pytest.mark.parametrize("config", ["front-up-noflip", "front-down-flip"])
@pytest.mark.parametrize(
    "x", [[0.25, -0.05, -0.1, 0.0, 0.0, 0.0], [0.45, -0.2, 0.05, 0.3, 0.1, -0.2], [0.05, -0.05, 0.0, 0.5, 0.0, 0.0]]
)
def test_rows_against_central_differences(config, x):
    job = job_of(ALL, config=config, variables="[x, y, z, a, b, c]")
    p = problem_from_job(job)
    x = np.array(x)
    res, _ = p.evaluate(x)
    g, J = p.cell.rows(p, res, x)
    assert g.shape == (8 * 4 + 1 + 2 * 9,) and J.shape == (g.size, 6)
    h = 1e-6
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        gp = p.cell.rows(p, p.evaluate(x + e, derivatives=False, reference=res.q)[0], x + e)[0]
        gm = p.cell.rows(p, p.evaluate(x - e, derivatives=False, reference=res.q)[0], x - e)[0]
        assert np.allclose(J[:, i], (gp - gm) / (2 * h), atol=1e-7), i
    assert np.abs(J[33:42]).max() > 0.01  # the elbow rows move (through dq)


def test_rows_agree_with_the_exact_slacks():
    job = job_of(ALL)
    p = problem_from_job(job)
    x = np.array([0.3, -0.1, -0.05, 0.2])
    res, C = p.evaluate(x, derivatives=False)
    g = p.cell.rows(p, res, x)[0] * p.robot.reach + 1e-6
    chk = check(job, C)
    assert g[:32].min() == pytest.approx(chk.cell["table"], abs=1e-12)
    assert g[32] == pytest.approx(chk.cell["keepout"], abs=1e-12)  # the axis is outside the footprint here
    assert np.allclose(g[33:42], chk.cell["elbow"], atol=1e-9)
    assert np.allclose(g[42:], chk.cell["wcp"], atol=1e-9)


# -- exact checks and reasons ---------------------------------------------------------------


def test_keepout_reason_and_exact_distance():
    job = job_of("  keepout: {radius: 350}\n  footprint_margin: 20\n")
    res = check(job)
    # footprint [230, 370] x [-70, 70] mm around C0 at (250, -50): nearest point to the axis (230, 0)
    assert res.cell["keepout"] == pytest.approx(0.230 - 0.350)
    assert not res.feasible.any() and not verify(job, res)
    assert all("box footprint 120.0 mm inside the keep-out around axis 1 (radius 350 mm)" in r for r in res.reasons)
    far = check(job, hand_frame((400, -50, -100)))
    assert far.all_feasible and far.cell["keepout"] == pytest.approx(0.380 - 0.350)


def test_table_reason():
    job = job_of("  table: {rectangle: [[240, -600], [600, 500]]}\n")
    res = check(job)  # positions from x = 250 to 350: inside; with a 20 mm margin not
    assert res.all_feasible
    job = job_of("  table: {rectangle: [[240, -600], [600, 500]]}\n  footprint_margin: 20\n")
    res = check(job)
    assert res.cell["table"] == pytest.approx(-0.010)
    assert all("box footprint 10.0 mm outside the table" in r for r in res.reasons)


def test_floor_reasons_per_pose():
    job = job_of("  floor: {z: -100, clearance: 150}\n", config="front-down-noflip")
    res = check(job)
    elbow = link_frames(job.robot, job.robot.theta_from_q(res.q))[:, 2, 2, 3]
    want = elbow - (-0.100 + 0.150)
    assert np.allclose(res.cell["elbow"], want)
    wcp_z = -0.100 + 0.100  # the TCP at the box's z, the WCP 100 mm above it (tool pointing down)
    assert np.allclose(res.cell["wcp"], wcp_z - 0.050)
    for i in range(res.n):
        text = "; ".join(res.reasons[i])
        assert "wrist centre 50.0 mm below the floor clearance" in text
        if want[i] < 0:
            assert f"elbow {-want[i] * 1000:.1f} mm below the floor clearance" in text
    assert (want < 0).any()
    assert not res.feasible.any()


def test_loading_errors():
    with pytest.raises(InputError, match="convex polygon"):
        job_of("  table: {polygon: [[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]]}\n")
    with pytest.raises(InputError, match="exactly one of"):
        job_of("  table: {}\n")
    with pytest.raises(InputError, match="min < max"):
        job_of("  table: {rectangle: [[10, 0], [0, 10]]}\n")
    with pytest.raises(InputError, match="radius"):
        job_of("  keepout: {}\n")
    tilted = BASE.format(config=0, variables="[x, y, z]") + "  keepout: {radius: 100}\nbase2world: {abc: [0, 30, 0]}\n"
    with pytest.raises(InputError, match="tilts"):
        parse_job(tilted, file="cell.yaml")


# -- the optimiser ----------------------------------------------------------------------------


def test_keepout_respected_where_the_unconstrained_optimum_violates_it():
    free = job_of(PER_POSE)
    r0 = optimize(problem_from_job(free), maxiter=100)
    assert r0.feasible and r0.distance == 0.0  # C0 itself is reachable: the nearest optimum
    job = job_of(PER_POSE + "  keepout: {radius: 350}\n  footprint_margin: 20\n")
    assert not verify(job, check(job, r0.frame))  # ... and it lies inside the keep-out
    r = optimize(problem_from_job(job), maxiter=100)
    after = check(job, r.frame)
    assert verify(job, after), after.summary()
    assert after.cell["keepout"] >= 0 and after.cell["keepout"] < 1e-4  # pushed to the boundary
    assert r.distance > 0.1


def test_table_and_floor_respected_by_the_optimum():
    job = job_of(
        PER_POSE + "  keepout: {radius: 350}\n  footprint_margin: 20\n  table: {rectangle: [[0, -600], [600, -40]]}\n"
        "  floor: {z: -100, clearance: 150}\n"
    )
    r = optimize(problem_from_job(job), maxiter=100)
    after = check(job, r.frame)
    assert verify(job, after), after.summary()
    assert after.cell["table"] >= 0 and after.cell["keepout"] >= 0
    assert after.cell["wcp"].min() >= 0 and after.cell["elbow"].min() >= 0
    assert min(after.cell["table"], after.cell["keepout"], after.cell["wcp"].min()) < 1e-4  # something is active


def test_cli_check_exit_code_and_json(runner, tmp_path):
    path = tmp_path / "cell.yaml"
    path.write_text(BASE.format(config=0, variables="[x, y, z, a]") + "  keepout: {radius: 350}\n", encoding="utf-8")
    out = runner.invoke(cli, ["check", str(path), "--json"])
    assert out.exit_code == 1
    doc = json.loads(out.output)
    assert doc["feasible"] is False
    assert any("inside the keep-out" in r for r in doc["poses"][0]["reasons"])
    res = runner.invoke(cli, ["optimize", str(path), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["feasible"] is True


def test_held_tolerance_counts_the_cell_constraints():
    job = job_of(PER_POSE + "  keepout: {radius: 350}\n  footprint_margin: 20\n")
    r = optimize(problem_from_job(job), maxiter=100)
    assert verify(job, check(job, r.frame))
    # the optimum touches the keep-out (nearest to C0 inside it): any frame error breaks it
    assert r.tolerance.held < 1e-5
    assert r.tolerance.failure["what"] == "keep-out"
    free = optimize(problem_from_job(job_of(PER_POSE)), maxiter=100)
    assert free.tolerance.held > 1e-3  # without the key the same box has room


def test_verify_demands_one_motion_when_the_job_does():
    """``verify`` (the verdict of optimize, batch, study and the API) agrees with ``check``'s
    exit code: C0 of BASE is feasible per pose, but joint 6 wraps between neighbours."""
    job = job_of()  # continuity on: the default
    res = check(job)
    assert res.all_feasible and res.motion_required and not res.continuous
    assert not verify(job, res)
    per_pose = job_of(PER_POSE)
    assert verify(per_pose, check(per_pose))  # the same frame per pose: the motion is a warning
