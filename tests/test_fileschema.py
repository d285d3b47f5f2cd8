"""``cellplace schema job|robot``: the JSON Schema from the loader's own key tables.

Every bundled job and robot is valid under it; documented error cases are invalid under
it and refused by the loader, so the schema and the loader agree on both sides.
"""

import json

import jsonschema
import pytest
import yaml
from conftest import JOBS, ROBOTS

from cellplace import fileschema as fs
from cellplace import job as job_module
from cellplace import kinematics, robot, units
from cellplace.cli import cli
from cellplace.errors import InputError
from cellplace.job import parse_job
from cellplace.robot import robot_from_data

VALIDATOR = jsonschema.Draft202012Validator


def plain(path):
    return yaml.safe_load(path.read_text(encoding="utf-8"))


def test_schemas_are_valid_draft_2020_12(runner):
    for kind in ("job", "robot"):
        result = runner.invoke(cli, ["schema", kind])
        assert result.exit_code == 0
        doc = json.loads(result.stdout)
        assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        VALIDATOR.check_schema(doc)
    assert runner.invoke(cli, ["schema", "cell"]).exit_code == 2


def test_tables_repeat_the_loaders_constants():
    assert fs.CONFIG_NAMES == tuple(kinematics.CONFIG_NAMES)
    assert fs.LAYOUTS == job_module.LAYOUTS and fs.VARIABLES == job_module.VARIABLES
    assert fs.OBJECTIVES == job_module.OBJECTIVES and fs.SOLVERS == job_module.SOLVERS
    assert set(fs.LENGTH_UNITS) == set(units.LENGTH_UNITS) and set(fs.ANGLE_UNITS) == set(units.ANGLE_UNITS)
    assert job_module.JOB_KEYS == set(fs.job_schema()["$defs"]["job"]["properties"])  # ["cell"]: the cell job
    assert robot.ROBOT_KEYS == set(fs.robot_schema()["properties"])


@pytest.mark.parametrize("path", sorted(JOBS.glob("*.yaml")), ids=lambda p: p.name)
def test_bundled_jobs_are_valid(path):
    VALIDATOR(fs.job_schema()).validate(plain(path))


@pytest.mark.parametrize("path", sorted(ROBOTS.glob("*.yaml")), ids=lambda p: p.name)
def test_bundled_robots_are_valid(path):
    VALIDATOR(fs.robot_schema()).validate(plain(path))


def test_every_loader_key_reaches_the_loader(tmp_path):
    """A key the schema lists is accepted by the loader's mapping check (no 'unknown key')."""
    data = plain(JOBS / "paper-5x6.yaml")
    data["operations"] = [{"name": "pick", "offset": {"xyz": [0, 0, 10]}}, {"name": "place"}]
    data["units"] = {"length": "mm", "angle": "deg"}
    data["base2world"] = {"xyz": [0, 0, 0]}
    data["optimize"] = {
        "variables": ["x", "y"],
        "bounds": {"x": [-500, 500]},
        "max_iterations": 50,
        "objective": "robust",
        "tolerance": {"xyz": [1, 1, 0], "abc": [0.5, 0, 0]},
        "reach_margin": 5,
        "min_elbow": 10,
        "min_wrist": 5,
    }
    data["frame"] = "350 -125 0 0 0 0"  # the command line's form
    VALIDATOR(fs.job_schema()).validate(data)
    parse_job(yaml.safe_dump(data), file="j.yaml", job_dir=str(JOBS))


PAPER = plain(JOBS / "paper-5x6.yaml")
WEISS = plain(ROBOTS / "weiss-6r.yaml")


def changed(doc, path, value):
    import copy

    out = copy.deepcopy(doc)
    *parents, last = path
    node = out
    for key in parents:
        node = node[key]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    return out


JOB_ERRORS = {
    "unknown top key": changed(PAPER, ["colour"], "red"),
    "missing frame": changed(PAPER, ["frame"], KeyError),
    "counts of three": changed(PAPER, ["box", "counts"], [5, 6, 7]),
    "zero count": changed(PAPER, ["box", "counts"], [0, 6]),
    "negative spacing": changed(PAPER, ["box", "spacing"], [-50, 50]),
    "unknown layout": changed(PAPER, ["box", "layout"], "ring"),
    "frame key typo": changed(PAPER, ["frame", "xzy"], [0, 0, 0]),
    "abc a string": changed(PAPER, ["frame", "abc"], [0, 0, "x"]),
    "configuration 8": changed(PAPER, ["configuration"], 8),
    "unknown solver": changed(PAPER, ["optimize"], {"solver": "adam"}),
    "smoothing 1": changed(PAPER, ["optimize"], {"smoothing": 1}),
    "tolerance of 10 deg": changed(PAPER, ["optimize"], {"tolerance": {"abc": [10, 0, 0]}}),
    "frame a number": changed(PAPER, ["frame"], 5),
    "bad unit": changed(PAPER, ["units"], {"length": "inch"}),
    "operation with both frames": changed(
        PAPER, ["operations"], [{"name": "a", "tcp2slot": {"xyz": [0, 0, 0]}, "offset": {"xyz": [0, 0, 1]}}]
    ),
    "hex with counts and rows": changed(
        PAPER, ["box"], {"layout": "hex", "counts": [3, 3], "rows": [3], "spacing": [50, 50]}
    ),
}


@pytest.mark.parametrize("case", sorted(JOB_ERRORS))
def test_documented_job_errors_are_invalid_and_refused(case):
    data = JOB_ERRORS[case]
    assert not VALIDATOR(fs.job_schema()).is_valid(data), case
    with pytest.raises(InputError):
        parse_job(yaml.safe_dump(data), file="j.yaml", job_dir=str(JOBS))


ROBOT_ERRORS = {
    "missing limits": changed(WEISS, ["limits"], KeyError),
    "five dh rows": changed(WEISS, ["dh"], WEISS["dh"][:5]) if "dh" in WEISS else None,
    "dh and opw": changed(WEISS, ["opw"], {"a1": 0, "a2": 0, "b": 0, "c1": 1, "c2": 1, "c3": 1, "c4": 1}),
    "sign 2": changed(WEISS, ["dh", 0, "sign"], 2) if "dh" in WEISS else None,
    "unknown limit key": changed(WEISS, ["limits", "speed"], [1] * 6),
    "tool without xyz": changed(WEISS, ["tool"], {"abc": [0, 0, 0]}),
}


@pytest.mark.parametrize("case", sorted(k for k, v in ROBOT_ERRORS.items() if v is not None))
def test_documented_robot_errors_are_invalid_and_refused(case):
    data = ROBOT_ERRORS[case]
    assert not VALIDATOR(fs.robot_schema()).is_valid(data), case
    with pytest.raises(InputError):
        robot_from_data(data, file="r.yaml")


def test_cell_tables_match_the_cell_loader():
    """The cell schema allows exactly the keys cellplace/cell.py reads (one list, two users)."""
    from cellplace import cell

    assert fs.keys(fs.CELL)["allowed"] == cell.CELL_KEYS
    assert fs.keys(fs.STATION)["allowed"] == cell.STATION_KEYS
    assert fs.keys(fs.CELL["properties"]["base"])["allowed"] == cell.BASE_KEYS
    assert fs.keys(fs.CELL["properties"]["optimize"])["allowed"] == cell.CELL_OPTIMIZE_KEYS
