"""Cell jobs (``stations:``): loading, errors, check and optimize through the command line,
result.yaml round trip, tied stations, and the one-station cell against the classic job."""

import json
import textwrap

import numpy as np
import pytest
from conftest import JOBS

from cellplace import transforms as tf
from cellplace.cell import check_cell, load_cell, optimize_cell_job, parse_cell
from cellplace.cli import cli
from cellplace.errors import InputError
from cellplace.job import load_job, parse_job
from cellplace.optimize import optimize_job

CELLS = ["cell-3-stations.yaml", "cell-2-stations-fixed-base.yaml", "cell-auto-keepout.yaml"]


def _json(runner, *args):
    res = runner.invoke(cli, [*args, "--json"])
    return res.exit_code, json.loads(res.output)


@pytest.mark.parametrize("name", CELLS)
def test_bundled_cell_fails_at_the_start_and_optimize_fixes_it(runner, tmp_path, name):
    code, doc = _json(runner, "check", str(JOBS / name))
    assert code == 1 and doc["cell"] and not doc["feasible"]
    cell = load_cell(JOBS / name)
    assert [s["name"] for s in doc["stations"]] == [cell.stations[i].name for i in cell.visit] == doc["order"]
    assert sum(s["n_poses"] for s in doc["stations"]) == doc["n_poses"] == cell.n_poses
    out = tmp_path / "out"
    code, opt = _json(runner, "optimize", str(JOBS / name), "--out", str(out))
    assert code == 0 and opt["feasible"] and all(s["feasible"] for s in opt["stations"])
    assert {p.name for p in out.iterdir()} == {"result.yaml", "poses.csv", "plan.png", "report.md"}
    # the written cell passes the exact check, at the optimised frames
    code, again = _json(runner, "check", str(out / "result.yaml"))
    assert code == 0 and again["feasible"]
    np.testing.assert_allclose(again["base"]["frame"]["matrix"], opt["base"]["frame"]["matrix"], atol=1e-6)
    for a, b in zip(again["stations"], opt["stations"]):
        np.testing.assert_allclose(a["frame"]["matrix"], b["frame"]["matrix"], atol=1e-6)
    rows = (out / "poses.csv").read_text().splitlines()
    assert rows[0].startswith("station,k,l,") and len(rows) == 1 + cell.n_poses


def test_three_station_cell_moves_the_base_and_the_tied_tray_follows():
    cell = load_cell(JOBS / "cell-3-stations.yaml")
    out = optimize_cell_job(cell)
    assert out.feasible
    assert np.linalg.norm(out.base2world[:2, 3] - cell.base2world[:2, 3]) > 0.05  # the base moved
    np.testing.assert_allclose(out.base2world[2, 3], 0.0, atol=1e-15)  # z and tilt are not free
    fixture, output = cell.index("fixture"), cell.index("output")
    offset = cell.stations[output].offset
    np.testing.assert_allclose(tf.invert(out.station2world[fixture]) @ out.station2world[output], offset, atol=1e-12)
    after = check_cell(cell, out.base2world, out.station2world)
    assert after.feasible and all(after.verified)


def test_fixed_base_stays_and_stations_move():
    cell = load_cell(JOBS / "cell-2-stations-fixed-base.yaml")
    out = optimize_cell_job(cell)
    assert out.feasible
    np.testing.assert_array_equal(out.base2world, cell.base2world)
    for i, s in enumerate(cell.stations):
        assert not np.allclose(out.station2world[i], s.job.box2world)  # both started partly out of reach


def test_one_station_cell_gives_the_classic_answer(tmp_path):
    """Per pose (continuity: false on both sides: with the default the tray's one-motion
    optimum, 179.6 mm, is found by the job's global stage, which the cell optimiser does not
    have), the one-station cell and the classic job give the same answer."""
    text = (JOBS / "tray-7x9-kr6-edge.yaml").read_text()
    assert "\noptimize:\n" in text and "continuity" not in text
    classic_path = tmp_path / "classic.yaml"
    classic_path.write_text(text.replace("\noptimize:\n", "\noptimize:\n  continuity: false\n", 1))
    classic = load_job(classic_path)
    assert not classic.optimize.continuity and load_job(JOBS / "tray-7x9-kr6-edge.yaml").optimize.continuity
    body = text[text.index("box:") :]
    station = textwrap.indent(body.replace("  objective: nearest\n  solver: slsqp\n", ""), "    ")
    head = "robot: kuka-kr6-r700-sixx\ntool: {xyz: [0, 0, 120]}\n"
    default = parse_cell(head + "stations:\n  - name: tray\n" + station, file=str(tmp_path / "d.yaml"), job_dir=JOBS)
    assert default.optimize.continuity and default.stations[0].job.optimize.continuity  # on, as a job's
    cell_text = head + "optimize: {continuity: false}\nstations:\n  - name: tray\n" + station
    cell = parse_cell(cell_text, file=str(tmp_path / "one.yaml"), job_dir=JOBS)
    assert not cell.stations[0].job.optimize.continuity
    a = optimize_job(classic)
    b = optimize_cell_job(cell)
    assert a.feasible and b.feasible
    np.testing.assert_allclose(b.station2world[0], a.frame, atol=1e-9)
    assert b.result.distance == pytest.approx(a.distance, abs=1e-9)
    assert b.result.nit == a.nit
    # and through the command line: the station's poses are the classic job's, value for value
    from click.testing import CliRunner

    path = tmp_path / "one.yaml"
    path.write_text(cell_text)
    runner = CliRunner()
    code_a, doc_a = _json(runner, "optimize", str(classic_path))
    code_b, doc_b = _json(runner, "optimize", str(path))
    assert code_a == code_b == 0
    station = doc_b["stations"][0]
    assert station["poses"] == doc_a["poses"] and station["frame"] == doc_a["frame"]
    assert doc_b["distance_to_initial_mm"] == pytest.approx(doc_a["distance_to_initial_mm"], abs=1e-9)


BAD = {
    "unknown relative_to": ("relative_to: nowhere", "stations[1].relative_to", "unknown station 'nowhere'"),
    "tied with variables": (
        "relative_to: a\n    optimize: {variables: [x]}",
        "stations[1].optimize.variables",
        "moves with it",
    ),
}


def _two(extra_b, top=""):
    return textwrap.dedent(
        """\
        robot: kuka-kr6-r700-sixx
        {top}
        stations:
          - name: a
            box: {{layout: grid, counts: [2, 2], spacing: [50, 50]}}
            tcp2slot: {{abc: [0, 180, 0]}}
            frame: {{xyz: [400, 0, 0]}}
          - name: b
            box: {{layout: grid, counts: [2, 2], spacing: [50, 50]}}
            tcp2slot: {{abc: [0, 180, 0]}}
            frame: {{xyz: [0, 100, 0]}}
            {extra}
        """
    ).format(top=top, extra=extra_b)


@pytest.mark.parametrize("name", list(BAD))
def test_bad_cells_name_the_key(name):
    extra, key, message = BAD[name]
    with pytest.raises(InputError) as err:
        parse_cell(_two(extra), file="c.yaml")
    assert err.value.key == key and message in err.value.message


@pytest.mark.parametrize(
    "top, key, message",
    [
        ("order: [a]", "order", "missing b"),
        ("order: [a, c]", "order[1]", "unknown station 'c'"),
        ("base: {variables: [x, q]}", "base.variables[1]", "unknown variable 'q'"),
        ("optimize: {objective: robust}", "optimize.objective", "not available for cells"),
        ("optimize: {variables: [x]}", "optimize.variables", "a cell has no optimize.variables"),
    ],
)
def test_bad_cell_top_level_keys(top, key, message):
    with pytest.raises(InputError) as err:
        parse_cell(_two("", top=top), file="c.yaml")
    assert err.value.key == key and message in err.value.message


def test_order_is_the_visiting_order_and_parents_stack_first():
    cell = parse_cell(_two("relative_to: a", top="order: [b, a]"), file="c.yaml")
    assert [s.name for s in cell.stations] == ["a", "b"]  # a first: b hangs on it
    assert [cell.stations[i].name for i in cell.visit] == ["b", "a"]
    np.testing.assert_allclose(cell.stations[1].job.box2world[:3, 3], [0.4, 0.1, 0.0], atol=1e-15)


def test_cli_refuses_frame_and_config_for_a_cell_and_a_classic_loader_says_cell(runner):
    res = runner.invoke(cli, ["check", str(JOBS / "cell-3-stations.yaml"), "--config", "1"])
    assert res.exit_code == 2 and "--config is not for a cell job" in res.output
    with pytest.raises(InputError, match="a cell job"):
        parse_job((JOBS / "cell-3-stations.yaml").read_text(), file="c.yaml", job_dir=JOBS)


def test_implausible_station_numbers_are_refused_with_their_key():
    text = _two("").replace("frame: {xyz: [0, 100, 0]}", "frame: {xyz: [1e200, 100, 0]}")
    with pytest.raises(InputError) as err:
        parse_cell(text, file="c.yaml")
    assert err.value.key == "stations[1].frame.xyz[0]"


def test_cell_margin_objective_reports_degrees(runner, tmp_path):
    # per pose (continuity: false): with the default the margin phase starts from a layout
    # whose wrist flips (no global stage for cells) and finds no one-motion layout
    path = tmp_path / "margin.yaml"
    text = (JOBS / "cell-2-stations-fixed-base.yaml").read_text()
    path.write_text(text.replace("optimize:\n", "optimize:\n  continuity: false\n", 1))
    code, doc = _json(runner, "optimize", str(path), "--objective", "margin")
    assert code == 0 and doc["objective"]["name"] == "margin" and doc["objective"]["unit"] == "deg"
    worst = min(s["worst_margin_deg"] for s in doc["stations"])
    assert doc["objective"]["value"] == pytest.approx(worst, abs=1e-6)


def test_optimize_refuses_a_cell_with_nothing_free(runner, tmp_path):
    # the fixed-base job with both stations' variables removed: nothing for the optimiser to move
    text = (JOBS / "cell-2-stations-fixed-base.yaml").read_text()
    drop = ("variables:", "bounds:")
    lines = [ln for ln in text.splitlines() if not ln.strip().startswith(drop) and ln != "    optimize:"]
    path = tmp_path / "fixed.yaml"
    path.write_text("\n".join(lines) + "\n")
    cell = load_cell(path)
    with pytest.raises(InputError, match="nothing to optimise"):
        optimize_cell_job(cell)
    res = runner.invoke(cli, ["optimize", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert "nothing to optimise" in res.output and "Traceback" not in res.output
    assert not any((tmp_path / "out").glob("*"))  # nothing written (the folder is checked up front)
    assert runner.invoke(cli, ["check", str(path)]).exit_code in (0, 1)  # check still judges it
