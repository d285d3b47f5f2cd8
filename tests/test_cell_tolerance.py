"""A cell's placement tolerance: the robot base's (``base: tolerance``, every station moving
with it) and a station's frame error re-checked with the whole cell's motion (the transfers to
the stations before and after it), reported, designed for and verified
(cellplace/optimize/cell.py ``FrameErrors``, cellplace/cell.py ``base_tolerance``)."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cellplace import transforms as tf
from cellplace.cell import (
    base_tolerance,
    cell_problem,
    check_cell,
    check_result,
    load_cell,
    optimize_cell_job,
    parse_cell,
    station_job,
)
from cellplace.errors import InputError
from cellplace.optimize.cell import FrameErrors, fixed_problem
from cellplace.optimize.tolerance import REPORT_SAMPLES, held_tolerance, uniform_delta, unit_samples

ROOT = Path(__file__).resolve().parent.parent

# two one-row stations on either side of the robot: joint 1 turns 179.8 deg from a's last pose
# to b's first (b's frame turned by 180 deg keeps joint 6 where it was); each station alone is
# far inside the workspace, the transfer a few tenths of a degree from the check's 180 deg
TRANSFER = """\
name: transfer
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base: {frame: {xyz: [0, 0, 0]}}
order: [a, b]
stations:
  - name: a
    box: {layout: grid, counts: [1, 2], spacing: [20, 20]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [2, 450, 0], abc: [0, 0, 0]}
    optimize: {variables: [x, y]}
  - name: b
    box: {layout: grid, counts: [1, 2], spacing: [20, 20]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [0, -450, 0], abc: [180, 0, 0]}
"""
REQUEST = "optimize: {tolerance: {xyz: [8, 8, 8], abc: [0.8, 0.8, 0.8]}}\n"

# both stations start out of reach; the base (x, y free) on an AGV docks to +-2 mm / +-0.2 deg
AGV = """\
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base:
  frame: {xyz: [0, 0, 0]}
  variables: [x, y]
  bounds: {x: [-300, 300], y: [-300, 300]}
  tolerance: {xyz: [2, 2, 2], abc: [0.2, 0.2, 0.2]}
stations:
  - name: far
    box: {layout: grid, counts: [3, 3], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [650, -50, 0]}
  - name: side
    box: {layout: grid, counts: [3, 3], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [100, 600, 0]}
    optimize: {variables: [x, y]}
"""
AGV_PLAIN = AGV.replace("  tolerance: {xyz: [2, 2, 2], abc: [0.2, 0.2, 0.2]}\n", "")


def _cell(text, name="c.yaml"):
    return parse_cell(textwrap.dedent(text), file=name)


def _at(cell, out):
    """The fixed problem at a result's frames and its (empty) variable vector."""
    p = fixed_problem(cell_problem(cell, out.configurations), out.base2world, out.station2world)
    return p, p.start()


def _moved(frame, d):
    """``frame`` with its six parameters moved by ``d`` (m, rad)."""
    xyz, abc = tf.xyzabc_from_frame(frame)
    p = np.concatenate([xyz, abc]) + d
    return tf.frame_from_xyzabc(p[:3], p[3:])


# -- the key ------------------------------------------------------------------------------


def test_base_tolerance_is_read_in_mm_and_deg_and_in_the_schema():
    import jsonschema

    from cellplace import fileschema as fs

    cell = _cell(AGV)
    np.testing.assert_allclose(cell.base_tolerance, [0.002, 0.002, 0.002, *np.radians([0.2, 0.2, 0.2])])
    assert _cell(AGV_PLAIN).base_tolerance is None
    assert cell_problem(cell).base_tolerance is not None
    import yaml

    jsonschema.Draft202012Validator(fs.CELL).validate(yaml.safe_load(AGV))
    bad = yaml.safe_load(AGV.replace("xyz: [2, 2, 2], abc", "xyz: [200, 2, 2], abc"))
    assert list(jsonschema.Draft202012Validator(fs.CELL).iter_errors(bad))


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ("xyz: [2, 2, 2], abc", "xyz: [200, 2, 2], abc", "base.tolerance.xyz", "< 100"),
        ("abc: [0.2, 0.2, 0.2]}", "abc: [12, 0, 0]}", "base.tolerance.abc", "< 10"),
        ("{xyz: [2, 2, 2], abc: [0.2, 0.2, 0.2]}", "{xy: [2, 2]}", "base.tolerance", "xy"),
    ],
)
def test_bad_base_tolerance_names_the_key(old, new, key, message):
    with pytest.raises(InputError) as err:
        _cell(AGV.replace(old, new))
    assert err.value.key.startswith(key) and message in err.value.message


@pytest.mark.parametrize(
    "old, new, key, got",
    [
        ("xyz: [2, 2, 2], abc", "xyz: [200, 2, 2], abc", "base.tolerance.xyz", "got [200.0, 2.0, 2.0]"),
        ("abc: [0.2, 0.2, 0.2]}", "abc: [12, 0, 0]}", "base.tolerance.abc", "got [12.0, 0.0, 0.0]"),
    ],
)
def test_a_too_large_base_tolerance_quotes_the_values_as_written(old, new, key, got):
    # the values as plain numbers, not numpy's repr (np.float64(200.0))
    with pytest.raises(InputError) as err:
        _cell(AGV.replace(old, new))
    assert err.value.key == key and err.value.message.endswith(got)
    assert "np." not in err.value.message


# -- the derivatives and the check ------------------------------------------------------


@pytest.mark.parametrize("station", [None, 0, 2])
def test_frame_error_derivatives_match_central_differences(station):
    """The joints' derivatives w.r.t. the moved block's six parameters (the stacked Jacobian:
    through base2world for the base) against central differences of the exact transform."""
    cell = load_cell(ROOT / "jobs" / "cell-3-stations.yaml")
    problem = cell_problem(cell)
    x = problem.start() + np.array([80e-3, -110e-3, 0.02, 20e-3, 10e-3])  # near the optimum
    fe = FrameErrors(problem, x, station)
    s = fe.sensitivity()
    h = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        _, (rp, _) = fe.sub._exact_many(fe.p + e)
        _, (rm, _) = fe.sub._exact_many(fe.p - e)
        qp = np.concatenate([r.q for r in rp if r is not None])
        qm = np.concatenate([r.q for r in rm if r is not None])
        fd = (np.remainder(qp - qm + np.pi, 2 * np.pi) - np.pi) / (2 * h)
        np.testing.assert_allclose(s.dq[k], fd, atol=2e-5, rtol=1e-4)
        rp_ = np.concatenate([r.cos_elbow for r in rp if r is not None])
        rm_ = np.concatenate([r.cos_elbow for r in rm if r is not None])
        from cellplace.optimize.tolerance import _radius

        np.testing.assert_allclose(s.dr[k], (_radius(fe.sub, rp_) - _radius(fe.sub, rm_)) / (2 * h), atol=1e-6)


@pytest.mark.parametrize("station", [None, 1])
def test_frame_check_agrees_with_cellplace_check_of_the_moved_frames(station):
    """Seeded errors around the held tolerance: each frame's verdict is the one ``check`` gives
    for the cell with that frame moved (a different code path: cellplace.check per station and
    the whole cell's motion analysis), some passing and some failing."""
    cell = load_cell(ROOT / "jobs" / "cell-3-stations.yaml")
    out = optimize_cell_job(cell, tolerance=False)
    problem, x = _at(cell, out)
    fe = FrameErrors(problem, x, station)
    t = fe.held().held
    rng = np.random.default_rng(7)
    D = rng.uniform(-1, 1, (24, 6)) * uniform_delta(t) * rng.uniform(0.5, 3.0, (24, 1))
    ok, _ = fe.frames_ok(D)
    assert ok.any() and not ok.all()
    for d, verdict in zip(D, ok):
        base, frames = out.base2world, list(out.station2world)
        if station is None:
            base = _moved(base, d)
        else:
            frames[station] = _moved(frames[station], d)
        assert check_cell(cell, base, frames, out.configurations).feasible == bool(verdict)


def _slow_check(fe, delta, samples=None, seed=0, known=None, passed=None):
    """The reference of ``FrameErrors.check``: every frame (the nominal one, the corners and the
    samples, likeliest failure first) in one ``frames_ok`` call, none skipped."""
    from cellplace.optimize.tolerance import VERIFY_SAMPLES, ToleranceCheck, _linear_slack

    n = VERIFY_SAMPLES if samples is None else samples
    D = np.unique(unit_samples(n, seed) * np.asarray(delta, dtype=float), axis=0)
    if D.shape[0] > 1:
        D = D[np.argsort(_linear_slack(fe._plain, fe.model(), D), kind="stable")]
    D = np.vstack([np.zeros(6), D])
    ok, failure = fe.frames_ok(D)
    return ToleranceCheck(bool(ok.all()), int(D.shape[0]), failure)


def _same_failure(a, b):
    if a is None or b is None:
        return a is None and b is None
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("job", ["cell-3-stations.yaml", "cell-2-stations-fixed-base.yaml"])
def test_fast_held_and_check_match_the_slow_path(job, monkeypatch):
    """The blocks of ``check`` (one when the model predicts a pass) and the frames ``held`` does
    not check again (the nominal one, a step's corners) change no result: per station and for
    the base the held figure, beyond, the first failure and the checks are those of the slow
    path (every frame of every step checked in one call); and seeded checks around the held
    figure (some holding, some not) give the slow path's verdict and failure."""
    cell = load_cell(ROOT / "jobs" / job)
    out = optimize_cell_job(cell, tolerance=False)
    problem, x = _at(cell, out)
    rng = np.random.default_rng(3)
    fast, verdicts = [], set()
    for station in [*range(len(cell.stations)), None]:
        fe = FrameErrors(problem, x, station)
        h = fe.held()
        fast.append(h)
        for scale in rng.uniform(0.5, 2.0, 4):  # around the held figure: both verdicts
            d = uniform_delta(max(h.held, 1e-6) * scale) * rng.uniform(0.5, 1.0, 6)
            for n in (0, REPORT_SAMPLES):
                c, ref = fe.check(d, n), _slow_check(fe, d, n)
                assert (c.held, c.n_frames) == (ref.held, ref.n_frames) and _same_failure(c.failure, ref.failure)
                verdicts.add(c.held)
    assert verdicts == {True, False}
    monkeypatch.setattr(FrameErrors, "check", _slow_check)
    for station, h in zip([*range(len(cell.stations)), None], fast, strict=True):
        ref = FrameErrors(problem, x, station).held()
        assert (h.held, h.beyond, h.checks, h.n_frames) == (ref.held, ref.beyond, ref.checks, ref.n_frames)
        assert _same_failure(h.failure, ref.failure)


def test_held_base_tolerance_is_the_bisection_boundary_and_names_the_failure():
    cell = load_cell(ROOT / "jobs" / "cell-3-stations.yaml")
    out = optimize_cell_job(cell)
    rec = out.base_tolerance
    h = rec["held"]
    assert rec["requested"] is None and 0 < h.held < h.beyond <= h.held * 1.001 + 1e-6
    problem, x = _at(cell, out)
    fe = FrameErrors(problem, x)
    assert fe.check(uniform_delta(h.held), REPORT_SAMPLES).held
    assert not fe.check(uniform_delta(h.beyond), REPORT_SAMPLES).held
    f = h.failure
    assert f["station"] in range(3) and 0 <= f["pose"] < cell.stations[f["station"]].job.n_poses
    assert f["what"] in ("reach", "joint", "motion") and np.abs(f["delta"]).max() <= h.beyond * np.pi / 1.8 + 1e-12
    # the base moves every station: it holds no more than the station that holds least
    assert h.held <= min(t["held"].held for t in out.tolerances) * 1.01


def test_cell_constraints_and_design_keys_name_the_failure():
    """The table (every station's footprint) and min_wrist count in the frame checks: b lies
    off the table (the base holds nothing: ``table`` at b), a's wrist is 0.09 deg above
    min_wrist (its tolerance ends there: ``min_wrist`` at a)."""
    text = TRANSFER.replace(
        "order: [a, b]", "optimize: {min_wrist: 17.2, table: {rectangle: [[-100, 400], [100, 520]]}}\norder: [a, b]"
    )
    cell = _cell(text)
    frames = [s.job.box2world for s in cell.stations]
    base = base_tolerance(cell, cell.base2world, frames, [0, 0])["held"]
    assert base.held == 0 and base.failure["what"] == "table" and base.failure["station"] == 1
    from cellplace.cell import station_tolerances

    a, b = station_tolerances(cell, cell.base2world, frames, [0, 0])
    assert 0 < a["held"].held < 1e-3 and a["held"].failure["what"] == "min_wrist" and a["held"].failure["station"] == 0
    assert b["held"].held == 0 and b["held"].failure["what"] == "table"


# -- the whole motion under a station's error ----------------------------------------------


def test_a_transfer_that_breaks_at_a_corner_makes_the_station_tolerance_not_held():
    """Station a alone (its own poses' motion) holds far more than its transfer to b allows:
    joint 1's 179.8 deg transfer passes 180 deg (the short way crosses the stop) at a corner
    of a few mm. Reported as the transfer's motion failure."""
    cell = _cell(TRANSFER)
    assert check_cell(cell).feasible
    out = optimize_cell_job(cell)
    assert out.result.distance < 1e-9  # feasible at the start: kept
    # the station's own motion only (the job's check, as before): several mm
    job = station_job(cell, 0, out.base2world, out.station2world[0], out.configurations[0])
    from cellplace.optimize import problem_from_job

    own = held_tolerance(problem_from_job(job), problem_from_job(job).start())
    assert own.held > 10e-3
    a = out.tolerances[0]["held"]
    assert a.held < 2.5e-3 and a.failure["what"] == "motion"
    assert a.failure["station"] in (0, 1)  # a's last pose or b's first: the transfer
    # a corner of the requested 8 mm box breaks the transfer: not held, by check's own analysis
    asked = _cell(REQUEST + TRANSFER)
    rec = base_tolerance(asked, out.base2world, out.station2world, out.configurations)
    assert rec["requested"] is None  # no base tolerance asked for
    from cellplace.cell import station_tolerances

    recs = station_tolerances(asked, out.base2world, out.station2world, out.configurations)
    assert not recs[0]["requested"].held and recs[0]["requested"].failure["what"] == "motion"
    d = recs[0]["requested"].failure["delta"]
    frames = list(out.station2world)
    frames[0] = _moved(frames[0], d)
    broken = check_cell(asked, out.base2world, frames, out.configurations)
    assert all(broken.verified) and not broken.continuous
    assert any(e.kind == "wrap" and 0 in e.joints for e in broken.motion.events)


def test_the_transfer_is_designed_for_when_a_tolerance_is_requested(monkeypatch):
    """With ``optimize: tolerance`` the transfer rows keep the joint allowances of both poses
    of the step: a moves until every corner and sample of its 8 mm / 0.8 deg box keeps the
    transfer under 180 deg (verified by cellplace check at each of the 64 corners). Without
    those allowances the transfer row stops at its plain bound and the tolerance fails."""
    from cellplace.optimize import continuity as oc

    cell = _cell(REQUEST + TRANSFER)
    out = optimize_cell_job(cell)
    checked = check_result(cell, out)
    assert out.feasible and out.result.tolerant and checked.feasible and checked.tolerance_held
    assert 1e-3 < out.result.distance < 60e-3
    delta = cell.optimize.tolerance
    for d in unit_samples(0) * delta:  # every corner, by check (an independent code path)
        frames = list(out.station2world)
        frames[0] = _moved(frames[0], d)
        assert check_cell(cell, out.base2world, frames, out.configurations).feasible
    # the same design without the transfer rows' allowances: not held
    monkeypatch.setattr(oc, "_transfer_bound", lambda allow, ta, tb, nj: oc.TRANSFER)
    plain = optimize_cell_job(cell)
    assert not plain.result.tolerant and not check_result(cell, plain).feasible


# -- the base's tolerance designed for ---------------------------------------------------


def test_requested_base_tolerance_is_designed_for_and_verified():
    """Without the key the nearest layout sits on the workspace edge (the base holds ~0); with
    ``base: tolerance`` the optimiser keeps room for the base's error in every pose and the
    result holds it: by FrameErrors at 200 seeded samples and by cellplace check at every
    corner (the base moved, every station with it)."""
    plain = optimize_cell_job(_cell(AGV_PLAIN))
    assert plain.feasible and plain.base_tolerance["held"].held < 1e-3
    cell = _cell(AGV)
    out = optimize_cell_job(cell)
    checked = check_result(cell, out)
    assert out.feasible and out.result.tolerant and checked.feasible and checked.tolerance_held
    assert checked.base_tolerance["requested"].held and checked.base_tolerance["held"].held >= 2e-3
    problem, x = _at(cell, out)
    assert FrameErrors(problem, x).check(cell.base_tolerance, samples=200, seed=3).held
    for d in unit_samples(0) * cell.base_tolerance:
        assert check_cell(cell, _moved(out.base2world, d), out.station2world, out.configurations).feasible
    assert out.result.distance > plain.result.distance  # room costs distance


def test_base_tolerance_not_held_makes_the_cell_not_feasible():
    """At the start frames of the transfer cell the base holds < 1 mm (its shift turns joint 1
    at a and b apart): a requested 5 mm is reported NOT held with the failing station and
    pose, and the cell's check is not feasible although every pose and the motion are."""
    text = TRANSFER.replace(
        "base: {frame: {xyz: [0, 0, 0]}}", "base: {frame: {xyz: [0, 0, 0]}, tolerance: {xyz: [5, 5, 5]}}"
    )
    cell = _cell(text)
    checked = check_cell(cell)
    assert checked.feasible
    frames = [s.job.box2world for s in cell.stations]
    checked.base_tolerance = rec = base_tolerance(cell, cell.base2world, frames, [0, 0])
    assert rec["held"].held < 1e-3 and not rec["requested"].held
    assert rec["requested"].failure["station"] in (0, 1) and rec["requested"].failure["what"] == "motion"
    assert all(checked.verified) and checked.continuous and not checked.tolerance_held and not checked.feasible
    # the verdict says why: every pose feasible, one motion, but the base's tolerance not held
    from types import SimpleNamespace

    from cellplace.documents import cell_verdict_text

    out = SimpleNamespace(result=SimpleNamespace(starts=1), base2world=cell.base2world)
    text = cell_verdict_text(out, checked)
    assert text.startswith("no feasible frame found from 1 run (the start frames);") and "with 0 poses failing" in text
    cause = text.split("; requested tolerance NOT held: ")[1]
    assert cause.startswith("robot base (requested ±(5 5 5) mm / ±(0 0 0) deg, holds ±0.") and cause.endswith(")")
    from cellplace.cell import station_labels

    f = rec["requested"].failure
    s = cell.stations[f["station"]]
    assert f"; first failure {s.name} {station_labels(s.job)[f['pose']]}: motion at the error xyz (" in cause


# -- outputs ------------------------------------------------------------------------------


def test_base_tolerance_in_text_json_and_report(tmp_path):
    from click.testing import CliRunner

    from cellplace.cli import cli

    path = tmp_path / "agv.yaml"
    path.write_text(AGV)
    runner = CliRunner()
    res = runner.invoke(cli, ["optimize", str(path), "--json", "--no-timing", "--out", str(tmp_path / "out")])
    doc = json.loads(res.output)
    assert res.exit_code == (0 if doc["feasible"] else 1)
    bt = doc["base_tolerance"]
    assert bt["held_mm"] >= 2 and bt["requested"]["held"] and bt["requested"]["xyz"] == [2, 2, 2]
    assert bt["requested"]["abc"] == pytest.approx([0.2, 0.2, 0.2])
    f = bt["first_failure"]
    assert f["station"] in ("far", "side") and f["what"] in ("reach", "joint", "motion") and len(f["delta"]["xyz"]) == 3
    assert doc["tolerance_held"] is True
    assert all("first_failure" in s["tolerance"] for s in doc["stations"])
    text = runner.invoke(cli, ["optimize", str(path), "--no-timing"]).output
    assert "robot base tolerance (every station with it): holds ±" in text and "requested base tolerance held" in text
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Placement tolerance" in report and "| robot base |" in report and "| station far |" in report
