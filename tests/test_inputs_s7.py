"""A designer's unit and input mistakes (s7-textb): hints for millimetre/degree numbers that look
like metres/radians, motion-break texts, proof texts, variables' messages, sweep's angles, robots."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from cellplace import continuity as ct
from cellplace.errors import InputError, InputHint
from cellplace.job import parse_job

JOBS = Path(__file__).resolve().parent.parent / "jobs"
#: a plausible job (mm, deg): a 3 x 3 tray 500 mm in front of a KR 6 R700, the tool pointing down
JOB = """\
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
box: {layout: grid, counts: [3, 3], spacing: [50, 50]}
tcp2slot: {abc: [0, 180, 0]}
frame: {xyz: [450, -50, 0], abc: [0, 0, 0]}
optimize: {}
"""

DEG = np.pi / 180
L180 = np.full(6, -180.0) * DEG, np.full(6, 180.0) * DEG


def _row(n):
    return np.stack([np.zeros(n, int), np.arange(n)], -1)


def _q(n):
    q = np.zeros((n, 6))
    q[:, 1] = 30 * DEG
    q[:, 4] = 45 * DEG
    return q


# --- 2. a big move inside the limits is not a wrap ----------------------------------------------


def test_a_big_move_inside_the_limits_is_named_as_a_move_not_a_wrap():
    q = _q(3)
    q[:, 0] = np.array([10.0, 112.9, 115.0]) * DEG  # 102.9 deg between neighbours, within +-180
    res = ct.continuity(q, *L180, index=_row(3))
    assert [(e.kind, e.a, e.b, e.joints) for e in res.events] == [("wrap", 0, 1, (0,))]  # the kind is stable
    assert res.reasons == ["joint 1 moves 102.9° between (0,0) and (0,1): 10.0° → 112.9° (over 90°)"]
    assert "wrap" not in res.reasons[0]


def test_a_move_through_a_stop_is_still_a_wrap():
    q = _q(3)
    q[:, 0] = np.array([170.0, 179.0, -179.0]) * DEG  # the short way crosses the +-180 stop: 358 deg
    res = ct.continuity(q, *L180, index=_row(3))
    assert [(e.kind, e.a, e.b) for e in res.events] == [("wrap", 1, 2)]
    assert res.reasons == ["wrap of joint 1 between (0,1) and (0,2): 179.0° → -179.0° (358.0° of travel)"]


def test_a_row_change_of_more_than_90_but_under_180_is_no_break_at_all():
    """Not close (the next row, not a grid neighbour): only a move through a stop counts there."""
    q = _q(2)
    q[:, 0] = np.array([0.0, 150.0]) * DEG
    index = np.array([[0, 0], [5, 1]])
    assert ct.continuity(q, *L180, index=index).events == []


# --- 3. a proof reads on after "no feasible frame exists: " -------------------------------------


def test_the_translation_bounds_proof_starts_in_lower_case():
    from test_certificates import make_job

    from cellplace.certificates import prove_job

    job = make_job("kuka-kr6-r700-sixx", "[2, 2]", "[50, 50]", {"x": (5000, 6000), "y": (-50, 50), "z": (0, 100)})
    cert = prove_job(job, time_limit=5.0)
    assert cert is not None and cert.kind == "bound-box" and cert.numbers["cells"] == 0
    assert cert.text.startswith("the translation bounds keep the box farther from axis 1")


def test_the_impossible_job_s_verdict_reads_on_in_lower_case(runner):
    import json

    from cellplace.cli import cli

    res = runner.invoke(cli, ["optimize", str(JOBS / "impossible.yaml"), "--json", "--no-timing"])
    doc = json.loads(res.output)
    assert res.exit_code == 1 and doc["verdict"] == "proved_infeasible"
    assert doc["summary"].startswith("no feasible frame exists: the wrist centres of ")
    assert doc["proof"][0].islower()


# --- 4. variables: where they go, what a, b, c are ----------------------------------------------

_CELL = """\
robot: kuka-kr6-r700-sixx
{top}
stations:
  - name: a
    box: {{layout: grid, counts: [2, 2], spacing: [50, 50]}}
    tcp2slot: {{abc: [0, 180, 0]}}
    frame: {{xyz: [400, 0, 0]}}
    {extra}
"""


def _cell_error(top="", extra=""):
    from cellplace.cell import parse_cell

    with pytest.raises(InputError) as err:
        parse_cell(_CELL.format(top=top, extra=extra), file="c.yaml")
    return err.value


def test_a_cell_s_optimize_variables_says_where_the_variables_go():
    err = _cell_error(top="optimize: {variables: [x, y], objective: nearest}")
    assert err.key == "optimize.variables" and err.line == 2
    assert err.message.startswith("a cell has no optimize.variables: the variables and bounds go with what they move")
    assert "base: {frame: ..., variables:" in err.message and "stations[*].optimize: {variables:" in err.message
    err = _cell_error(top="optimize: {bounds: {x: [0, 1]}}")
    assert err.key == "optimize.bounds" and "a cell has no optimize.bounds" in err.message


@pytest.mark.parametrize(
    "name, meant, turn", [("yaw", "a", "about z"), ("pitch", "b", "about y"), ("Roll", "c", "about x")]
)
def test_base_variables_yaw_is_told_it_is_a(name, meant, turn):
    err = _cell_error(top=f"base: {{variables: [x, {name}]}}")
    assert err.key == "base.variables[1]"
    assert f"unknown variable '{name}'; did you mean '{meant}' (the " in err.message and turn in err.message
    assert "a = yaw about z, b = pitch about y, c = roll about x" in err.message
    assert err.message.endswith("of the robot base in the world")


def test_a_station_s_and_a_job_s_variables_name_the_abc_turns_too():
    err = _cell_error(extra="optimize: {variables: [x, rz]}")
    assert err.key == "stations[0].optimize.variables[1]" and "did you mean 'a'" in err.message
    assert err.message.endswith("of the station's frame")
    with pytest.raises(InputError) as job_err:
        parse_job(JOB.replace("optimize: {}", "optimize: {variables: [x, y, yaw]}"), file="j.yaml")
    assert job_err.value.key == "optimize.variables[2]"
    assert "did you mean 'a' (the yaw, the turn about z)?" in job_err.value.message
    with pytest.raises(InputError) as plain:  # no alias: the list and what a, b, c are
        parse_job(JOB.replace("optimize: {}", "optimize: {variables: [x, w]}"), file="j.yaml")
    assert plain.value.message == (
        "unknown variable 'w'; expected a subset of x, y, z, a, b, c (a = yaw about z, b = pitch about y,"
        " c = roll about x: the ABC angles)"
    )


# --- 1. numbers that look like metres or radians: hints, never errors ---------------------------


def _hints(text, loader=parse_job):
    """The InputHints loading ``text`` issues (any other warning fails the test)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loader(text, file="j.yaml")
    assert all(issubclass(w.category, InputHint) for w in caught), [str(w.message) for w in caught]
    return [w.message for w in caught]


@pytest.mark.parametrize(
    "old, new, key, words",
    [
        ("frame: {xyz: [450, -50, 0]", "frame: {xyz: [0.45, -0.05, 0]", "frame.xyz", "e.g. [450, -50, 0]"),
        ("tool: {xyz: [0, 0, 120]}", "tool: {xyz: [0, 0, 0.12]}", "tool.xyz", "e.g. [0, 0, 120]"),
        ("tcp2slot: {abc: [0, 180, 0]}", "tcp2slot: {abc: [0, 3.14, 0]}", "tcp2slot.abc", "3.14 is about pi"),
        ("abc: [0, 0, 0]}", "abc: [1.5708, 0, 0]}", "frame.abc", "1.5708 is about pi/2"),
        ("abc: [0, 0, 0]}", "abc: [-3.1416, 0, 0]}", "frame.abc", "e.g. [-180, 0, 0]"),
        ("frame: {xyz: [450, -50, 0], abc: [0, 0, 0]}", 'frame: "0.45 -0.05 0 0 0 0"', "frame", "metres"),
        ("optimize: {}", "base2world: {xyz: [0, 0, 0.3]}\noptimize: {}", "base2world.xyz", "metres"),
        (
            "optimize: {}",
            "operations: [{name: up, offset: {xyz: [0, 0, -0.05]}}, {name: down}]\noptimize: {}",
            "operations[0].offset.xyz",
            "an operation within 0.71 mm of the slot",
        ),
    ],
)
def test_a_metre_or_radian_number_gets_a_hint_and_the_run_goes_on(old, new, key, words):
    assert old in JOB
    (hint,) = _hints(JOB.replace(old, new))
    assert hint.key == key and words in hint.message and hint.file == "j.yaml"
    assert "did you give metres?" in hint.message or "did you give radians?" in hint.message
    assert isinstance(hint.line, int)


def test_the_hint_names_the_robot_s_reach_and_the_threshold():
    (hint,) = _hints(JOB.replace("frame: {xyz: [450, -50, 0]", "frame: {xyz: [0.45, -0.05, 0]"))
    from cellplace.robot import load_robot

    reach = load_robot("kuka-kr6-r700-sixx").geometry.max_wcp_radius * 1000
    assert f"for a robot reaching {reach:.0f} mm" in hint.message
    assert f"a box within {reach / 200:.2g} mm of the origin" in hint.message


@pytest.mark.parametrize(
    "old, new",
    [
        ("frame: {xyz: [450, -50, 0]", "frame: {xyz: [0, 0, 0]"),  # the origin itself: no unit to guess
        ("tool: {xyz: [0, 0, 120]}", "tool: {xyz: [0, 0, 10]}"),  # a short tool, but millimetres
        ("tcp2slot: {abc: [0, 180, 0]}", "tcp2slot: {abc: [0, 3, 0]}"),  # within +-pi, but not about pi
        ("tcp2slot: {abc: [0, 180, 0]}", "tcp2slot: {abc: [0, 90, 0]}"),
        ("tcp2slot: {abc: [0, 180, 0]}", "tcp2slot: {abc: [0, 3.14, 10]}"),  # one angle beyond +-pi: degrees
        ("optimize: {}", "operations: [{name: up, offset: {xyz: [0, 0, -5]}}, {name: down}]\noptimize: {}"),
    ],
)
def test_a_plausible_job_gets_no_hint(old, new):
    assert old in JOB
    assert _hints(JOB.replace(old, new)) == []


def test_a_file_in_metres_and_radians_that_says_so_gets_no_hint():
    text = (
        JOB.replace("[0, 0, 120]", "[0, 0, 0.12]")
        .replace("[450, -50, 0]", "[0.45, -0.05, 0]")
        .replace("spacing: [50, 50]", "spacing: [0.05, 0.05]")
        .replace("abc: [0, 180, 0]", "abc: [0, 3.14159, 0]")
    )
    with pytest.raises(InputError) as err:  # the box spacing in metres is an error, and says so alone
        parse_job(text, file="j.yaml")
    assert err.value.key == "box.spacing" and err.value.message.endswith("did you give metres? add units: {length: m}")
    assert len(_hints(text.replace("spacing: [0.05, 0.05]", "spacing: [50, 50]"))) == 3
    assert _hints(text + "units: {length: m, angle: rad}\n") == []
    metres = _hints(text + "units: {length: m}\n")  # the angles still in radians
    assert [h.key for h in metres] == ["tcp2slot.abc"]


def test_no_bundled_job_or_cell_gets_a_hint():
    from cellplace.cell import load_cell, maybe_load_cell
    from cellplace.job import load_job

    paths = sorted(JOBS.glob("*.yaml"))
    assert len(paths) >= 10
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputHint)
        for path in paths:
            (load_cell if maybe_load_cell(path) is not None else load_job)(path)


def test_a_cell_s_stations_and_base_get_hints_too():
    from cellplace.cell import parse_cell

    text = _CELL.format(top="base: {frame: {xyz: [0.1, 0, 0]}}", extra="").replace(
        "frame: {xyz: [400, 0, 0]}", "frame: {xyz: [0.4, 0, 0], abc: [0, 0, 1.5708]}"
    )
    hints = _hints(text, parse_cell)
    assert [h.key for h in hints] == ["base.frame.xyz", "stations[0].frame.xyz", "stations[0].frame.abc"]
    assert _hints(_CELL.format(top="", extra=""), parse_cell) == []


def test_the_hint_joins_the_error_the_file_then_fails_with():
    text = JOB.replace("frame: {xyz: [450, -50, 0]", "frame: {xyz: [0.45, -0.05, 0]").replace(
        "optimize: {}", "optimize: {objective: fastest}"
    )
    with pytest.raises(InputError) as err:
        parse_job(text, file="j.yaml")
    assert err.value.key == "optimize.objective"
    assert "unknown objective 'fastest'" in err.value.message
    assert "; hint: frame.xyz: [0.45, -0.05, 0] mm: a box within" in err.value.message
    assert "did you give metres?" in err.value.message


def test_check_and_optimize_print_the_hint_and_json_stays_json(runner, tmp_path):
    import json

    from cellplace.cli import cli

    path = tmp_path / "radians.yaml"
    path.write_text(
        JOB.replace("abc: [0, 0, 0]}", "abc: [0, 0, 0.0873]}").replace("abc: [0, 180, 0]", "abc: [0, 3.1416, 0]")
    )
    res = runner.invoke(cli, ["check", str(path)])
    hint = f"hint: {path}:4: tcp2slot.abc: [0, 3.1416, 0] deg: every angle within ±3.15 and 3.1416 is about pi"
    assert res.exit_code in (0, 1) and hint in res.stderr and f"hint: {path}" not in res.stdout
    assert res.stderr.count("hint: ") == 1  # 0.0873 (5 deg in radians) alone is not about pi or pi/2
    res = runner.invoke(cli, ["check", str(path), "--json"])
    assert hint in res.stderr
    json.loads(res.stdout)  # stdout is the document alone
    res = runner.invoke(cli, ["optimize", str(path), "--no-timing"])
    assert hint in res.stderr and res.exit_code in (0, 1)


# --- 5. sweep shows the angles as given -----------------------------------------------------------


def test_sweep_prints_the_input_s_angles_not_the_read_back(runner):
    from cellplace.cli import cli
    from cellplace.job import frame_dict
    from cellplace.transforms import frame_from_xyzabc

    read_back = frame_dict(frame_from_xyzabc(np.zeros(3), np.array([0, 180, 0]) * DEG))["abc"]
    assert np.allclose(np.abs(read_back), [180, 0, 180])  # the same frame, other angles (conventions.md)
    args = ["sweep", "weiss-6r", "--to", "1300 0 215", "--steps", "21"]
    res = runner.invoke(cli, [*args, "--from", "500 0 215 0 180 0"])
    assert res.exit_code == 0, res.output
    first = res.output.splitlines()[0]
    assert "TCP from (500.0 0.0 215.0) to (1300.0 0.0 215.0) mm, abc (0.00 180.00 0.00) deg" in first
    res = runner.invoke(cli, [*args, "--from", "500, 0, 215, 10, 170, -5"])
    assert "abc (10.00 170.00 -5.00) deg" in res.output.splitlines()[0]


# --- 6. the textbook robot in 'cellplace robots' ------------------------------------------------


def test_robots_lists_the_textbook_robot_by_its_model(runner):
    from cellplace.cli import cli
    from cellplace.robot import load_robot

    robot = load_robot("weiss-6r")
    assert robot.manufacturer == "" and robot.model.startswith("Textbook 6R of the paper")
    res = runner.invoke(cli, ["robots"], terminal_width=250)
    (line,) = [row for row in res.output.splitlines() if row.startswith("weiss-6r ")]
    assert "Textbook 6R of the paper (Weiss, Fig. 1), Puma-like" in line and "none" not in line


def test_a_huge_or_odd_number_is_still_the_loader_s_error_not_a_crash_of_the_hints():
    for frame in ("{xyz: [" + "9" * 400 + ", 0, 0]}", "{xyz: [.inf, 0, 0]}", "{xyz: [a, 0, 0]}", '"0.4 0 0 0 x 0"'):
        with pytest.raises(InputError) as err:
            parse_job(JOB.replace("frame: {xyz: [450, -50, 0], abc: [0, 0, 0]}", f"frame: {frame}"), file="j.yaml")
        assert err.value.key.startswith("frame") and "hint:" not in err.value.message


def test_a_move_just_over_90_shows_enough_digits_to_be_over_90():
    q = _q(2)
    q[:, 0] = np.array([0.0, 90.004]) * DEG
    (text,) = ct.continuity(q, *L180, index=_row(2)).reasons
    assert text == "joint 1 moves 90.004° between (0,0) and (0,1): 0.0° → 90.0° (over 90°)"
