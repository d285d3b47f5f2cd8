"""A new cell designer's first two hours (s7): the rough edges found and fixed.

Each test reproduces what a designer did from the README and docs alone and checks the
message or output that used to mislead: a URDF named as a job's robot, a tolerance line
that read "+-0.000 mm" for a frame that does not check at all, a held tolerance at the
bisection's ceiling that read as a measured figure, a JSON Schema whose errors blamed the
wrong keys, and export files that differed between two runs.
"""

import textwrap

import pytest
from click.testing import CliRunner

from cellplace.cli import cli


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def write(tmp_path, text, name="job.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def one_line_error(result, *fragments):
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "Traceback" not in result.output
    return lines[0]


# ---------------------------------------------------------------------------- a URDF as the robot


@pytest.mark.parametrize("name", ["arm.urdf", "robots/arm.URDF", "arm.xacro", "arm.urdf.xacro"])
def test_a_urdf_named_as_the_robot_says_to_import_it(tmp_path, name):
    """The docs say robots/ has URDF support; a designer writes ``robot: arm.urdf``. The
    message used to be "unknown robot; did you mean 'abb-irb120-3-0.58'?" (the URDF's name
    is close to a built-in one): it now says how to make a robot file from it."""
    (tmp_path / "robots").mkdir()
    job = write(
        tmp_path,
        f"""\
        robot: {name}
        box: {{layout: grid, counts: [2, 2], spacing: [30, 30]}}
        tcp2slot: {{abc: [0, 180, 0]}}
        frame: "350 -50 100 0 0 0"
        """,
    )
    line = one_line_error(run("check", job), "job.yaml:1: robot:", f"cellplace robot import {name} --out")
    assert "did you mean" not in line and "unknown robot" not in line


def test_a_cell_with_a_urdf_robot_gets_the_same_message(tmp_path):
    job = write(
        tmp_path,
        """\
        robot: irb120_3_58.urdf
        stations:
          - {name: a, box: {layout: grid, counts: [2, 2], spacing: [30, 30]}, tcp2slot: {abc: [0, 180, 0]},
             frame: "350 -50 100 0 0 0"}
        """,
    )
    one_line_error(run("check", job), "robot:", "cellplace robot import irb120_3_58.urdf --out")
