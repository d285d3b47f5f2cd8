"""report.md of a cell job (``optimize CELL --out DIR``): the verdict per station, frames in mm and
deg, the failing poses with their reasons, the base, the worst margin; honest wording."""

import csv
import json
import re

import pytest
import yaml
from conftest import JOBS

from cellplace.cli import cli

FAR_CELL = """\
name: far
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
base2world: {xyz: [0, 0, 0]}
stations:
  - name: near
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [400, 0, 0]}
  - name: far
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    configuration: front-up-noflip
    frame: {xyz: [3000, 0, 0]}
    optimize:
      variables: [x]
      bounds: {x: [2900, 3100]}
"""


def _optimize(runner, job, out, *extra):
    res = runner.invoke(cli, ["optimize", str(job), "--out", str(out), "--json", *extra])
    return res.exit_code, json.loads(res.stdout)


def _table(text, heading):
    """The rows of the first Markdown table after ``## heading`` as lists of cells."""
    lines = text[text.index(f"## {heading}") :].splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    block = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        block.append(ln)
    return [[c.strip() for c in ln.strip("|").split(" | ")] for ln in block[2:]]


def _numbers(text):
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", text)]


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    from click.testing import CliRunner

    out = tmp_path_factory.mktemp("cell3") / "out"
    code, doc = _optimize(CliRunner(), JOBS / "cell-3-stations.yaml", out)
    return code, doc, out, (out / "report.md").read_text(encoding="utf-8")


def test_report_md_is_written_with_the_cell_files(three):
    code, doc, out, text = three
    assert code == 0 and doc["feasible"]
    assert sorted(p.name for p in out.iterdir()) == ["plan.png", "poses.csv", "report.md", "result.yaml"]
    assert text.startswith("# cellplace optimize: cell-3-stations (cell)\n")
    assert "Result: **feasible** (55/55 poses feasible under the exact check)" in text
    assert f"Verdict: {doc['summary']}" in text
    assert "![Plan view (top)" in text and "(plan.png)" in text
    assert "## Poses still failing" not in text
    assert re.search(r"^\| timing \(whole search\) \| \d+\.\d{3} s \|$", text, flags=re.M)


def test_report_md_stations_match_result_yaml_and_the_csv(three):
    """Per station: verdict, poses, configuration, frame (mm, deg) and worst margin, against the
    files written beside it (result.yaml's frames, poses.csv's margins) and the JSON document."""
    _, doc, out, text = three
    rows = {r[0]: r for r in _table(text, "Stations")}
    assert list(rows) == ["input", "fixture", "output"]  # the visiting order
    by_name = {s["name"]: s for s in doc["stations"]}
    result = yaml.safe_load((out / "result.yaml").read_text(encoding="utf-8"))
    margins = {}
    with open(out / "poses.csv", newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            if row["margin_deg"]:
                margins.setdefault(row["station"], []).append(float(row["margin_deg"]))
    for name, r in rows.items():
        st = by_name[name]
        assert r[1] == (st["relative_to"] or "") and r[2] == "feasible"
        assert r[3] == f"{st['n_feasible']}/{st['n_poses']}" and r[4] == f"{st['n_feasible_initial']}/{st['n_poses']}"
        assert r[5] == "0 (front-up-noflip)"
        worst = _numbers(r[6])[0]
        assert worst == pytest.approx(min(margins[name]), abs=5e-4)  # 3 decimals in the report
        xyz_abc = _numbers(r[7])
        assert xyz_abc == pytest.approx([*st["frame"]["xyz"], *st["frame"]["abc"]], abs=0.051)
        entry = next(e for e in result["stations"] if e["name"] == name)
        if st["relative_to"] is None:  # result.yaml holds the free stations' absolute frames
            assert xyz_abc[:3] == pytest.approx(entry["frame"]["xyz"], abs=0.051)
    base = text[text.index("## Robot base") : text.index("## Stations")]
    assert "- free variables: x, y, a" in base
    optimum = _numbers(base.split("- optimum: ")[1].splitlines()[0])
    assert optimum == pytest.approx([*doc["base"]["frame"]["xyz"], *doc["base"]["frame"]["abc"]], abs=5e-4)
    assert _numbers(base.split("- start: ")[1].splitlines()[0]) == [0.0] * 6
    solver = dict((r[0], r[1]) for r in _table(text, "Solver"))
    n = doc["starts"]  # 1 when every global start is joined to the run from the start frames (cellsearch)
    assert (
        solver["verdict"].startswith(f"feasible (from {n} run{'s' if n != 1 else ''} (the start frames")
        and solver["feasible (exact check)"] == "yes"
    )
    assert solver["distance to the start"].startswith(f"{doc['distance_to_initial_mm']:.3f} mm")
    overall = min(min(v) for v in margins.values())
    assert _numbers(solver["worst joint margin"])[0] == pytest.approx(overall, abs=5e-4)


def test_infeasible_cell_report_says_proved_and_lists_the_failing_poses(runner, tmp_path):
    job = tmp_path / "far.yaml"
    job.write_text(FAR_CELL, encoding="utf-8")
    code, doc = _optimize(runner, job, tmp_path / "out", "--no-plots")
    # the base is fixed and the far station's bounds keep it out of reach: proved (a not_found
    # cell's report: tests/test_cell_search.py)
    assert code == 1 and doc["verdict"] == "proved_infeasible" and doc["proof"].startswith("station far")
    text = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "Result: **no feasible frame exists** (proved)" in text
    assert f"Verdict: no feasible frame exists: {doc['proof']}" in text
    rows = {r[0]: r for r in _table(text, "Stations")}
    assert rows["near"][2] == "feasible" and rows["far"][2] == "NOT feasible" and rows["far"][3] == "0/4"
    failing = text[text.index("## Poses still failing") :].split("\n\n")[1].splitlines()
    assert len(failing) == 4 and all(ln.startswith("- far (") and "out of reach by" in ln for ln in failing)
    csv_rows = list(csv.DictReader(open(tmp_path / "out" / "poses.csv", newline="", encoding="utf-8")))
    bad = [r for r in csv_rows if r["feasible"] == "false"]
    assert len(bad) == 4 and all(r["station"] == "far" for r in bad)
    assert {f"- far ({r['k']},{r['l']}): {r['reasons']}" for r in bad} == set(failing)
    assert "plan.png" not in text  # --no-plots


def test_no_timing_report_is_the_same_bytes_twice(runner, tmp_path):
    job = JOBS / "cell-2-stations-fixed-base.yaml"
    for name in ("a", "b"):
        res = runner.invoke(cli, ["optimize", str(job), "--out", str(tmp_path / name), "--no-timing", "--no-plots"])
        assert res.exit_code == 0, res.output
        assert ", 0." not in res.stdout.split("solver: ")[1].split("(")[0]  # no seconds on screen
    a, b = ((tmp_path / n / "report.md").read_text(encoding="utf-8") for n in ("a", "b"))
    assert a == b and "| timing" not in a
    assert "- free variables: none (fixed)" in a


def test_min_margin_not_kept_is_said(runner, tmp_path):
    """Every pose feasible but the cell's min_margin not kept: NOT feasible, and why."""
    job = tmp_path / "margin.yaml"
    job.write_text(
        FAR_CELL.replace("base2world: {xyz: [0, 0, 0]}", "base2world: {xyz: [0, 0, 0]}\noptimize: {min_margin: 80}")
        .replace("frame: {xyz: [3000, 0, 0]}", "frame: {xyz: [450, 0, 0]}")
        .replace("bounds: {x: [2900, 3100]}", "bounds: {x: [449, 451]}"),
        encoding="utf-8",
    )
    code, doc = _optimize(runner, job, tmp_path / "out", "--no-plots")
    assert code == 1 and not doc["feasible"]
    text = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    rows = {r[0]: r for r in _table(text, "Stations")}
    not_kept = [n for n, r in rows.items() if r[2] == "NOT feasible"]
    assert not_kept
    for name in not_kept:
        st = next(s for s in doc["stations"] if s["name"] == name)
        if st["n_feasible"] == st["n_poses"]:
            assert (
                f"- {name}: every pose feasible, but the worst margin is below optimize.min_margin (80.000 deg)" in text
            )
