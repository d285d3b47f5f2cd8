"""tool_axis: a free rotation about the TCP z per pose, solved in closed form through q6."""

import json

import numpy as np
import pytest
from conftest import hand_frame, weiss_with_limits

from cellplace import kinematics as kin
from cellplace.check import CSV_COLUMNS, check, csv_columns, csv_rows, iter_csv_rows, verify
from cellplace.cli import cli
from cellplace.documents import check_document
from cellplace.errors import InputError
from cellplace.job import load_job
from cellplace.optimize import optimize, problem_from_job
from cellplace.optimize.toolaxis import on_flange_axis, wrap_pi

Q6 = 20  # deg: joint 6 limited to +-20, far narrower than the nominal q6 of the job below

JOB = """\
robot: tight.yaml
box: {{layout: grid, counts: [3, 4], spacing: [50, 50]}}
tcp2slot: {{xyz: [0, 0, 0], abc: [0, 180, 0]}}
{operations}
frame: {{xyz: [350, -125, 0], abc: [70, 0, 0]}}
optimize:
  variables: [x, y, z, a]
  bounds: {{x: [-1500, 1500], y: [-1500, 1500], z: [-300, 300], a: [-180, 180]}}
"""


@pytest.fixture
def make_job(write_file):
    write_file("tight.yaml", weiss_with_limits([-180] * 5 + [-Q6], [180] * 5 + [Q6]))

    def make(axis=None, tool=None, name="job.yaml"):
        ops = "" if axis is None else f"operations:\n  - {{name: grasp, tool_axis: {axis}}}"
        text = JOB.format(operations=ops)
        if tool is not None:
            text += f"tool: {tool}\n"
        return load_job(write_file(name, text))

    return make


def test_nominal_job_is_infeasible_by_joint_6(make_job):
    res = check(make_job())
    assert not res.feasible.any()
    assert res.tool_axis is None
    assert all(any(r.startswith("joint 6 beyond") for r in reasons) for reasons in res.reasons)
    assert csv_columns(res) == CSV_COLUMNS  # unchanged output without the key


def test_free_tool_axis_turns_the_job_feasible(make_job):
    nominal = check(make_job())
    res = check(make_job("free"))
    assert res.all_feasible and verify(res.job, res)
    # same reach, same first five joints; only q6 and the angle differ
    assert np.allclose(res.q[:, :5], nominal.q[:, :5], atol=1e-9)
    # the rule: q6 at the middle of its range (0 here) at every pose
    assert np.allclose(res.q[:, 5], 0.0, atol=1e-9)
    assert np.all(np.abs(res.tool_axis) <= np.pi)


def test_reported_angles_reproduce_every_pose(make_job):
    res = check(make_job("free"))
    job = res.job
    reached = kin.fk_tcp(job.robot, res.q, job.tool)
    for i in range(res.n):
        # the target rotated about its own z by the reported angle, built by hand
        want = res.tcp2base[i] @ hand_frame(abc_deg=(np.degrees(res.tool_axis[i]), 0, 0))
        assert np.allclose(reached[i], want, atol=1e-9)
    assert not np.allclose(res.tool_axis, 0.0)  # the angles do something


def test_interval_limits_the_angle_and_exact_limits_hold(make_job):
    res = check(make_job("[-180, 30]"))
    assert np.all(res.tool_axis >= -np.pi - 1e-12) and np.all(res.tool_axis <= np.radians(30) + 1e-12)
    assert res.all_feasible
    lower, upper = res.job.robot.lower, res.job.robot.upper
    assert np.all((res.q >= lower - 1e-12) & (res.q <= upper + 1e-12))


def test_interval_too_narrow_stays_infeasible_at_its_best_end(make_job):
    nominal = check(make_job())
    res = check(make_job("[-10, 10]"))  # nominal q6 is about +90: 10 deg cannot bring it within +-20
    assert not res.feasible.any()
    # q6 is beyond its upper limit, so the end that lowers it is chosen (kappa = +1 on this robot)
    assert np.allclose(res.tool_axis, np.radians(-10))
    assert np.allclose(res.q[:, 5], nominal.q[:, 5] - np.radians(10))
    assert all(any(r.startswith("joint 6 beyond") for r in reasons) for reasons in res.reasons)


def test_outputs_report_the_angle(make_job, tmp_path):
    res = check(make_job("free"))
    doc = check_document(res)
    assert [p["tool_axis_deg"] for p in doc["poses"]] == pytest.approx(np.degrees(res.tool_axis), abs=1e-8)
    assert csv_columns(res)[-1] == "tool_axis_deg"
    rows = csv_rows(res)
    assert [float(r[-1]) for r in rows] == pytest.approx(np.degrees(res.tool_axis), abs=1e-5)
    assert "tool_axis_deg" not in check_document(check(make_job()))["poses"][0]
    # streamed: every block carries the angle of its own poses, the columns as the header
    assert list(iter_csv_rows(res, block=5)) == rows
    assert all(len(r) == len(csv_columns(res)) for r in rows)
    part = csv_rows(res, 3, 7)
    assert [float(r[-1]) for r in part] == pytest.approx(np.degrees(res.tool_axis[3:7]), abs=1e-5)
    streamed = check_document(res, stream=True)["poses"]
    assert [p["tool_axis_deg"] for p in json.loads(json.dumps(list(streamed)))] == pytest.approx(
        np.degrees(res.tool_axis), abs=1e-8
    )


def test_cli_check_passes_with_the_freedom(make_job, runner):
    job = make_job("free")
    out = runner.invoke(cli, ["check", str(job.file), "--json"])
    assert out.exit_code == 0, out.output
    assert json.loads(out.output)["feasible"] is True
    table = runner.invoke(cli, ["check", str(job.file)])
    assert "tool axis" in table.output
    nominal = make_job(name="nominal.yaml")
    assert runner.invoke(cli, ["check", str(nominal.file)]).exit_code == 1


def test_optimize_uses_the_freedom(make_job):
    # free: C0 itself is feasible, the optimiser stays there
    job = make_job("free")
    r = optimize(problem_from_job(job), maxiter=50)
    assert r.feasible and r.distance < 1e-9
    assert verify(job, check(job, r.frame))
    # without it the optimiser has to move the box (turn it), and the exact check agrees
    job0 = make_job(name="nominal.yaml")
    r0 = optimize(problem_from_job(job0), maxiter=50)
    assert r0.distance > 0.01


def test_optimize_with_an_interval_moves_the_box_less(make_job):
    job = make_job("[-40, 40]")
    r = optimize(problem_from_job(job), maxiter=100)
    after = check(job, r.frame)
    assert verify(job, after), after.summary()
    assert np.all(np.abs(after.tool_axis) <= np.radians(40) + 1e-9)
    job0 = make_job(name="nominal.yaml")
    r0 = optimize(problem_from_job(job0), maxiter=100)
    assert verify(job0, check(job0, r0.frame))
    assert r.distance < r0.distance - 0.01  # 40 deg of freedom about the tool save box rotation


@pytest.mark.parametrize("axis", ["free", "[-40, 40]", "[60, 120]"])
def test_derivatives_against_central_differences(make_job, axis):
    job = make_job(axis)
    problem = problem_from_job(job)
    x = np.array([0.30, -0.10, 0.02, np.radians(50)])
    res, _ = problem.evaluate(x)
    fd = problem_from_job(job)
    fd.gradients = "fd"
    res_fd, _ = fd.evaluate(x)
    assert np.allclose(res.q, res_fd.q)
    assert np.allclose(res.dq, res_fd.dq, atol=1e-6)
    if axis == "free":
        assert np.allclose(res.dq[..., 5], 0.0)
    if axis == "[60, 120]":  # clipped at an end: q6 moves with the box
        assert np.abs(res.dq[..., 5]).max() > 0.1


def test_tcp_off_the_flange_axis_is_not_closed_form(make_job):
    """Off the flange axis the angles are optimiser variables (tests/test_toolaxis_offaxis.py);
    a rotation about the flange z itself keeps the TCP on the axis: still the closed form."""
    from cellplace.optimize.toolaxis import ToolAngleFreedom, ToolAxis

    job = make_job("free", tool="{xyz: [20, 0, 100], abc: [0, 0, 0]}")
    assert isinstance(ToolAxis.for_job(job), ToolAngleFreedom)
    job = make_job("free", tool="{xyz: [0, 0, 100], abc: [0, 10, 0]}")
    assert isinstance(ToolAxis.for_job(job), ToolAngleFreedom)
    job = make_job("free", tool="{xyz: [0, 0, 100], abc: [30, 0, 0]}")
    assert isinstance(ToolAxis.for_job(job), ToolAxis)
    assert check(job).all_feasible
    assert np.allclose(check(job).q[:, 5], 0.0, atol=1e-9)  # the closed-form rule: q6 at the middle


def test_bad_tool_axis_values(make_job):
    with pytest.raises(InputError, match="expected 'free' or"):
        make_job("loose")
    with pytest.raises(InputError, match="lo < hi"):
        make_job("[30, 10]")
    with pytest.raises(InputError, match="else 'free'"):
        make_job("[-180, 180]")


def test_on_flange_axis_tolerance():
    tool = hand_frame((0, 0, 100))
    assert on_flange_axis(tool)
    assert on_flange_axis(hand_frame((0.0005, 0, 100)))  # 0.5 um: within 1 um
    assert not on_flange_axis(hand_frame((0.002, 0, 100)))  # 2 um
    assert on_flange_axis(hand_frame((0, 0, 100), (0, 180, 0)))  # z reversed: still parallel
    assert not on_flange_axis(hand_frame((0, 0, 100), (0, 1e-3, 0)))


def test_wrap_pi():
    assert wrap_pi(np.pi) == pytest.approx(-np.pi)
    assert wrap_pi(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


@pytest.mark.parametrize("axis", ["free", "[-40, 40]", "[150, 200]", "[-200, -150]"])
def test_optimiser_and_check_agree_on_every_joint(make_job, axis):
    """exact_status (the optimiser's verdict) and check report the same q6: the equivalent
    nearest the middle of the range, also when the shift crosses +-180 deg."""
    from cellplace.optimize import exact_status

    job = make_job(axis)
    problem = problem_from_job(job)
    for x in ([0.35, -0.125, 0.0, np.radians(70)], [0.3, -0.2, 0.05, np.radians(-20)]):
        feasible, _, _, q = exact_status(problem, np.array(x))
        res = check(job, problem.box2world(np.array(x)))
        assert np.allclose(q, res.q, atol=1e-9)
        # the optimiser's verdict includes the motion (continuity on by default): check's ``ok``
        assert feasible == res.ok
