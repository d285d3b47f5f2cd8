"""A cell's visiting order (issue 11): station by station (the default) or interleaved
position by position (``order: [{interleave: [input, output]}, fixture]``), and the smooth
wrist rows of the steps from one station to the next.

* the key: groups, the hand-worked sequence (unequal sizes, operations), bad input;
* the check follows the declared sequence: a hand-made two-station cell that is one motion
  station by station and breaks interleaved, named in ``check`` (text, JSON, CSV order);
* the optimiser follows it: ``MotionPairs.order`` / ``transfers``, its exact check agreeing
  with ``check``, the global stage's score, an optimum that is one motion interleaved;
* the transfer rows (travel and wrist) in an interleaved order against central differences.

Every verdict is the exact analysis (:func:`cellplace.continuity.continuity`). SI inside.
"""

import csv
import json
import textwrap

import numpy as np
import pytest

from cellplace.cell import cell_problem, check_cell, check_result, optimize_cell_job, parse_cell
from cellplace.cli import cli
from cellplace.errors import InputError
from cellplace.optimize.cell import visit_sequence
from cellplace.optimize.cellsearch import score_cells
from cellplace.optimize.continuity import continuity_rows

HEAD = """\
robot: kuka-kr6-r700-sixx
tool: {xyz: [0, 0, 120]}
"""


def _arc(angles, r=450.0):
    """List positions (mm) on a circle of radius ``r`` about the base, at ``angles`` (deg)."""
    return "[" + ", ".join(f"[{r * np.cos(np.radians(a)):.1f}, {r * np.sin(np.radians(a)):.1f}]" for a in angles) + "]"


#: two fixed stations on an arc about the robot, tool down: joint 1 at +150, +110, +70 deg
#: for a and -40, -80, -120 deg for b (the KR6's joint 1: +-170 deg). Station by station the
#: only step between them is a's last (70) to b's first (-40): 110 deg. Interleaved, the step
#: from a's first (150) to b's first (-40) turns joint 1 by 190 deg: through its stop.
ARC = f"""\
order: ORDER
stations:
  - name: a
    box: {{layout: list, positions: {_arc([-150, -110, -70])}}}
    tcp2slot: {{abc: [0, 180, 0]}}
    frame: {{xyz: [0, 0, 0]}}
  - name: b
    box: {{layout: list, positions: {_arc([40, 80, 120])}}}
    tcp2slot: {{abc: [0, 180, 0]}}
    frame: {{xyz: [0, 0, 0]}}
    FREE
"""

INTERLEAVED = "[{interleave: [a, b]}]"


def _arc_cell(order="[a, b]", free="", name="arc.yaml"):
    return parse_cell(HEAD + ARC.replace("ORDER", order).replace("FREE", free), file=name)


def _three(order, extra_a=""):
    """Three fixed stations: a 3-position row (two operations), a 2-position row, a fixture."""
    return parse_cell(
        HEAD
        + textwrap.dedent(
            f"""\
            order: {order}
            stations:
              - name: input
                box: {{layout: grid, counts: [1, 3], spacing: [50, 50]}}
                tcp2slot: {{abc: [0, 180, 0]}}
                operations: [{{name: approach, offset: {{xyz: [0, 0, -40]}}}}, {{name: pick}}]
                frame: {{xyz: [350, -300, 0]}}{extra_a}
              - name: output
                box: {{layout: grid, counts: [1, 2], spacing: [50, 50]}}
                tcp2slot: {{abc: [0, 180, 0]}}
                frame: {{xyz: [350, 200, 0]}}
              - name: fixture
                box: {{layout: list, positions: [[0, 0]]}}
                tcp2slot: {{abc: [0, 180, 0]}}
                frame: {{xyz: [450, 0, 0]}}
            """
        ),
        file="three.yaml",
    )


# --------------------------------------------------------------------------------------
# the key


def test_default_is_station_by_station_and_interleave_goes_position_by_position():
    """Hand-worked sequences. input: 3 positions x 2 operations (poses 0..5, position p = pose
    // 2), output: 2 positions; interleaved: input's position 0 (both operations), output's
    position 0, input 1, output 1, then input's last position (output has run out), then the
    fixture."""
    plain = _three("[input, output, fixture]")
    assert plain.visit_groups() == [[0], [1], [2]] and plain.order_document() == ["input", "output", "fixture"]
    assert plain.sequence().tolist() == [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [0, 5], [1, 0], [1, 1], [2, 0]]
    mixed = _three("[{interleave: [input, output]}, fixture]")
    assert mixed.visit == [0, 1, 2] and mixed.visit_groups() == [[0, 1], [2]]
    assert mixed.order_document() == [{"interleave": ["input", "output"]}, "fixture"]
    assert mixed.sequence().tolist() == [[0, 0], [0, 1], [1, 0], [0, 2], [0, 3], [1, 1], [0, 4], [0, 5], [2, 0]]
    assert plain.order_text() == "input, output, fixture"
    assert mixed.order_text() == "input and output interleaved, fixture"
    # the listed order inside the group decides who goes first; the longer one may come first
    rev = _three("[fixture, {interleave: [output, input]}]")
    assert [rev.stations[i].name for i in rev.visit] == ["fixture", "output", "input"]
    names = [(rev.stations[i].name, j) for i, j in rev.sequence().tolist()]
    assert names == [
        ("fixture", 0),
        ("output", 0),
        ("input", 0),
        ("input", 1),
        ("output", 1),
        ("input", 2),
        ("input", 3),
        ("input", 4),
        ("input", 5),
    ]
    # no order key: the listed stations one by one, as before
    default = parse_cell(HEAD + ARC.replace("order: ORDER\n", "").replace("FREE", ""), file="d.yaml")
    assert default.visit_groups() == [[0], [1]] and default.order_document() == ["a", "b"]


def test_visit_sequence_of_three_interleaved_stations():
    """Round robin over three stations of 1, 3 and 2 positions (one operation each)."""

    def row(n):
        return (np.stack([np.zeros(n, int), np.arange(n)], -1), np.zeros(n, int))

    seq = visit_sequence([[0, 1, 2]], [row(1), row(3), row(2)])
    assert seq.tolist() == [[0, 0], [1, 0], [2, 0], [1, 1], [2, 1], [1, 2]]
    assert visit_sequence([[2], [0, 1]], [row(1), row(2), row(1)]).tolist() == [[2, 0], [0, 0], [1, 0], [1, 1]]


@pytest.mark.parametrize(
    "order, key, message",
    [
        ("[{interleave: [a]}]", "order[0].interleave", "at least two station names"),
        ("[{interleave: a}]", "order[0].interleave", "at least two station names"),
        ("[{interleave: [a, c]}]", "order[0].interleave[1]", "unknown station 'c'"),
        ("[{interleave: [a, b]}, a]", "order", "given twice: a"),
        ("[{interleave: [a, a]}, b]", "order", "given twice: a"),
        ("[{interlace: [a, b]}]", "order[0].interlace", "did you mean 'interleave'"),
        ("[3, b]", "order[0]", "expected a station name or {interleave: [station, station, ...]}"),
        ("[{interleave: [a, 2]}]", "order[0].interleave[1]", "expected a non-empty string"),
        ("[[a, b]]", "order[0]", "expected a station name or {interleave"),
    ],
)
def test_bad_order_entries(order, key, message):
    with pytest.raises(InputError) as err:
        _arc_cell(order)
    assert err.value.key == key and message in err.value.message


def test_bad_order_is_a_one_line_error_on_the_command_line(runner, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(HEAD + ARC.replace("ORDER", "[{interleave: [a]}, b]").replace("FREE", ""))
    res = runner.invoke(cli, ["check", str(path)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert str(path) in line and "order[0].interleave" in line and "at least two station names" in line


def test_schema_takes_both_entry_forms():
    jsonschema = pytest.importorskip("jsonschema")
    from cellplace.fileschema import job_schema

    schema = job_schema()
    base = {"robot": "weiss-6r", "stations": [{"name": "a", "box": {}, "tcp2slot": {}, "frame": {}}]}
    for order, ok in (
        (["a", {"interleave": ["b", "c"]}], True),
        ([{"interleave": ["b"]}], False),
        ([{"interleave": ["b", "c"], "by": "pose"}], False),
        ([3], False),
    ):
        doc = dict(base, order=order)
        errors = list(jsonschema.Draft202012Validator(schema["$defs"]["cell"]).iter_errors(doc))
        order_errors = [e for e in errors if list(e.absolute_path)[:1] == ["order"]]
        assert (not order_errors) == ok, (order, [e.message for e in order_errors])


# --------------------------------------------------------------------------------------
# the check follows the declared sequence


def test_arc_cell_is_one_motion_station_by_station_and_breaks_interleaved():
    plain = check_cell(_arc_cell())
    assert plain.n_feasible == plain.n == 6 and all(plain.verified)
    q1 = [np.degrees(r.q[:, 0]) for r in plain.results]
    np.testing.assert_allclose(q1[0], [150, 110, 70], atol=0.01)
    np.testing.assert_allclose(q1[1], [-40, -80, -120], atol=0.01)
    assert plain.continuous and plain.feasible
    assert [(a, b) for a, b, _ in plain.station_steps()] == [(0, 1)]

    mixed = check_cell(_arc_cell(INTERLEAVED))
    assert mixed.n_feasible == 6 and all(mixed.verified) and all(r.continuous for r in mixed.results)
    assert not mixed.continuous and not mixed.feasible
    assert mixed.motion_poses == [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2)]
    assert [(a, b) for a, b, _ in mixed.station_steps()] == [(0, 1), (1, 0), (0, 1), (1, 0), (0, 1)]
    first = mixed.motion.events[0]
    assert first.kind == "wrap" and first.joints == (0,) and np.degrees(first.travel[0]) == pytest.approx(190, abs=0.05)
    assert mixed.motion_poses[first.a] == (0, 0) and mixed.motion_poses[first.b] == (1, 0)
    assert "wrap of joint 1 between a (0,0) and b (0,0)" in first.text
    # every a -> b step turns joint 1 by 190 deg (through the stop); b -> a by 150 deg (not)
    wraps1 = [(mixed.motion_poses[e.a], mixed.motion_poses[e.b]) for e in mixed.motion.events if e.joints == (0,)]
    assert wraps1 == [((0, 0), (1, 0)), ((0, 1), (1, 1)), ((0, 2), (1, 2))]
    # and q6 (+-350 deg), turning the short way on every transfer, winds up: a's neighbouring
    # positions 0 and 1 (visited with b's position 0 between them) are charted a turn apart
    wraps6 = {(mixed.motion_poses[e.a], mixed.motion_poses[e.b]): e for e in mixed.motion.events if e.joints == (5,)}
    assert len(mixed.motion.events) == 6 and ((0, 0), (0, 1)) in wraps6
    assert np.degrees(wraps6[(0, 0), (0, 1)].travel[0]) == pytest.approx(320, abs=0.05)


def test_check_names_the_interleaved_break_text_json_and_csv(runner, tmp_path):
    path = tmp_path / "arc.yaml"
    path.write_text(HEAD + ARC.replace("ORDER", "[a, b]").replace("FREE", ""))
    res = runner.invoke(cli, ["check", str(path)])
    assert res.exit_code == 0 and "motion: one motion over 2 stations" in res.output

    path.write_text(HEAD + ARC.replace("ORDER", INTERLEAVED).replace("FREE", ""))
    res = runner.invoke(cli, ["check", str(path), "--csv", str(tmp_path / "poses.csv")])
    assert res.exit_code == 1
    assert "motion: 6 motion breaks: wrap of joint 1 between a (0,0) and b (0,0)" in res.output
    with open(tmp_path / "poses.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["station"], r["k"]) for r in rows] == [
        ("a", "0"),
        ("b", "0"),
        ("a", "1"),
        ("b", "1"),
        ("a", "2"),
        ("b", "2"),
    ]

    res = runner.invoke(cli, ["check", str(path), "--json"])
    assert res.exit_code == 1
    doc = json.loads(res.output)
    assert doc["order"] == [{"interleave": ["a", "b"]}] and [s["name"] for s in doc["stations"]] == ["a", "b"]
    m = doc["motion"]
    assert not m["continuous"] and m["events"][0]["stations"] == ["a", "b"] and m["events"][0]["poses"] == [0, 0]
    assert [(s["from"], s["to"]) for s in m["between_stations"]] == [("a", "b"), ("b", "a")] * 2 + [("a", "b")]
    assert m["between_stations"][0]["travel"][0] == pytest.approx(190, abs=0.05)
    assert m["between_stations"][1]["travel"][0] == pytest.approx(150, abs=0.05)


# --------------------------------------------------------------------------------------
# the optimiser follows it


def test_optimiser_pairs_exact_check_and_score_follow_the_sequence():
    plain, mixed = cell_problem(_arc_cell()), cell_problem(_arc_cell(INTERLEAVED))
    assert plain.motion.order is None and list(plain.motion.transfers) == [3]
    assert list(mixed.motion.order) == [0, 3, 1, 4, 2, 5] and list(mixed.motion.transfers) == [1, 2, 3, 4, 5]
    np.testing.assert_array_equal(plain.motion.close, mixed.motion.close)  # close pairs: each station's own
    x = plain.start()
    assert plain.exact(x)[0] == check_cell(_arc_cell()).feasible is True
    assert mixed.exact(x)[0] == check_cell(_arc_cell(INTERLEAVED)).feasible is False
    # the global stage's motion score: 0 station by station, positive interleaved (joint 1's
    # chart along the interleaved order leaves the limits)
    assert score_cells(plain, x[None])[0] == 0.0 and score_cells(mixed, x[None])[0] > 1.0
    # and the problems keep their order through the variants the search makes
    assert mixed.with_configurations([0, 0]).motion.order.tolist() == [0, 3, 1, 4, 2, 5]


def test_optimiser_finds_one_motion_in_the_interleaved_order():
    """b free in x, y, a: station by station the start is already one motion (the optimum at 0
    mm); interleaved the optimiser moves b, and the check of the result, in the interleaved
    order, is one motion; the station-by-station optimum checked interleaved is not."""
    free = "optimize: {variables: [x, y, a]}"
    plain_cell, mixed_cell = _arc_cell(free=free), _arc_cell(INTERLEAVED, free=free)
    plain = optimize_cell_job(plain_cell, tolerance=False)
    assert plain.feasible and plain.result.distance == pytest.approx(0.0, abs=1e-9)
    assert not check_cell(mixed_cell, plain.base2world, plain.station2world).continuous
    out = optimize_cell_job(mixed_cell, tolerance=False)
    assert out.feasible and out.result.distance > 0.05
    after = check_result(mixed_cell, out)
    assert after.feasible and after.continuous and after.motion_poses[:2] == [(0, 0), (1, 0)]
    assert len(after.station_steps()) == 5


def test_optimize_files_follow_the_interleaved_order(runner, tmp_path):
    """``optimize --out`` of the interleaved cell: report.md names the order, poses.csv is in
    the visiting order, result.yaml keeps the order key and checks one motion (exit 0)."""
    path = tmp_path / "arc.yaml"
    path.write_text(HEAD + ARC.replace("ORDER", INTERLEAVED).replace("FREE", "optimize: {variables: [x, y, a]}"))
    out = tmp_path / "out"
    res = runner.invoke(cli, ["optimize", str(path), "--out", str(out), "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "motion: one motion over 2 stations" in res.output
    assert "2 stations (a and b interleaved, in visiting order)" in (out / "report.md").read_text()
    with open(out / "poses.csv", newline="") as fh:
        assert [r["station"] for r in csv.DictReader(fh)] == ["a", "b"] * 3
    assert "interleave: [a, b]" in (out / "result.yaml").read_text()
    res = runner.invoke(cli, ["check", str(out / "result.yaml")])
    assert res.exit_code == 0 and "motion: one motion over 2 stations" in res.output


# --------------------------------------------------------------------------------------
# rows against central differences


def _free_interleaved():
    """Base free in every variable, two free stations and a tied one, interleaved: a station
    with two operations against one with one, position by position, then the third."""
    return parse_cell(
        HEAD
        + textwrap.dedent(
            """\
            base:
              frame: {xyz: [0, 0, 0]}
              variables: [x, y, z, a, b, c]
            order: [{interleave: [tied, fixed]}, tray]
            stations:
              - name: fixed
                box: {layout: grid, counts: [2, 3], spacing: [50, 50]}
                tcp2slot: {abc: [0, 180, 0]}
                operations: [{name: approach, offset: {xyz: [0, 0, -40]}}, {name: pick}]
                frame: {xyz: [350, -300, 0]}
              - name: tray
                box: {layout: grid, counts: [3, 3], spacing: [50, 50]}
                tcp2slot: {abc: [0, 180, 0]}
                frame: {xyz: [200, 100, 0], abc: [10, 4, -3]}
                optimize: {variables: [x, y, z, a, b, c]}
              - name: tied
                relative_to: tray
                box: {layout: grid, counts: [2, 2], spacing: [40, 40]}
                tcp2slot: {abc: [0, 180, 0]}
                frame: {xyz: [0, 250, 20], abc: [30, 0, 0]}
            """
        ),
        file="free.yaml",
    )


def _fd(problem, x, res, rows=None):
    k = problem.n_vars
    h = 1e-6
    cols = []
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        gp = continuity_rows(problem, problem.evaluate(x + e, derivatives=False, reference=res.q)[0], False)[0]
        gm = continuity_rows(problem, problem.evaluate(x - e, derivatives=False, reference=res.q)[0], False)[0]
        cols.append((gp - gm) / (2 * h))
    fd = np.stack(cols, axis=1)
    return fd if rows is None else fd[rows]


def test_interleaved_transfer_rows_match_central_differences():
    cell = _free_interleaved()
    problem = cell_problem(cell)
    seq = cell.sequence()
    names = [cell.stations[i].name for i, _ in seq.tolist()]
    # tied (4 positions) and fixed (6 positions x 2 operations) alternate, fixed's last two
    # positions in a row, then the tray
    assert names[:6] == ["tied", "fixed", "fixed", "tied", "fixed", "fixed"] and names[-9:] == ["tray"] * 9
    transfers = problem.motion.transfers
    assert transfers.size == 8  # 7 changes inside the interleaved group, 1 to the tray
    k = problem.n_vars
    x = problem.start() + 0.02 * np.sin(np.arange(k) + 0.3)
    res, _ = problem.evaluate(x)
    g, J = continuity_rows(problem, res)
    fd = _fd(problem, x, res)
    scale = np.abs(fd).max()
    np.testing.assert_allclose(J, fd, atol=1e-5 * scale, rtol=1e-4)
    # the transfer rows (the last ones: wrist then travel) move with the variables and agree too
    r = problem.robot
    joints = np.flatnonzero(r.upper - r.lower <= 2 * np.pi + 1e-9)
    narrow = int(np.sum((r.upper - r.lower)[joints] < 2 * np.pi - 1e-9))
    n_transfer = transfers.size * narrow
    tail = slice(g.size - n_transfer, g.size)
    assert np.abs(fd[tail]).max() > 1e-3 * scale
    wrist = slice(g.size - n_transfer - 4 * transfers.size, g.size - n_transfer)  # 4 per step
    assert np.abs(fd[wrist]).max() > 1e-3 * scale
    # the screened rows' Jacobian (rows=) is the same bits as the full one's rows
    rows = np.arange(g.size)[:: max(1, g.size // 50)]
    rows = np.union1d(rows, np.arange(g.size - n_transfer - 4 * transfers.size, g.size))
    _, Jr = continuity_rows(problem, res, rows=rows)
    np.testing.assert_array_equal(Jr, J[rows])


# --------------------------------------------------------------------------------------
# smooth wrist rows on transfers

#: one pose (a) nearly under the wrist's straight position (q5 = 4.3 deg, q4 = -180) and a
#: fixed 2 x 2 tray (b) a quarter turn away (q4 = 0): each station alone is one motion, every
#: pose is feasible, but the step from a to b swings q4 by 180 deg next to the straight wrist
#: -- the check's wrist flip on a transfer. a is free in x, y.
TRANSFER_FLIP = """\
stations:
  - name: a
    box: {layout: list, positions: [[0, 0]]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [300, 0, 0]}
    optimize: {variables: [x, y]}
  - name: b
    box: {layout: grid, counts: [2, 2], spacing: [50, 50]}
    tcp2slot: {abc: [0, 180, 0]}
    frame: {xyz: [0, -450, 0]}
"""


def _smax(s, p, eps):
    return 0.5 * (s + p) + np.sqrt((0.5 * (s - p)) ** 2 + eps**2) - eps


def test_transfer_wrist_rows_hand_worked_at_a_transfer_flip():
    from cellplace.optimize.continuity import FLIP_BEND, FLIP_EPS, FLIP_TRAVEL, TRANSFER

    cell = parse_cell(HEAD + TRANSFER_FLIP, file="flip.yaml")
    checked = check_cell(cell)
    assert checked.n_feasible == checked.n == 5 and all(checked.verified) and all(r.continuous for r in checked.results)
    (event,) = checked.motion.events
    assert event.kind == "flip" and checked.motion_poses[event.a] == (0, 0) and checked.motion_poses[event.b] == (1, 0)
    assert "wrist flip between a (0,0) and b (0,0)" in event.text
    problem = cell_problem(cell)
    assert list(problem.motion.transfers) == [1]
    res, _ = problem.evaluate(problem.start())
    q = res.q
    assert np.degrees(q[0, 4]) == pytest.approx(4.3, abs=0.1) and abs(np.degrees(q[1, 3] - q[0, 3])) > 170
    g = continuity_rows(problem, res, derivatives=False)[0]
    r = problem.robot
    joints = np.flatnonzero(r.upper - r.lower <= 2 * np.pi + 1e-9)
    narrow = int(np.sum((r.upper - r.lower)[joints] < 2 * np.pi - 1e-9))
    rows = g[g.size - narrow - 4 : g.size - narrow]  # (q4, end a), (q4, end b), (q6, a), (q6, b)
    theta5 = r.theta_from_q(q)[:, 4]
    P = np.sin(FLIP_BEND)
    p = (np.sin(theta5[[0, 1]]) ** 2 - P * P) / (2 * P)
    want = []
    for j in (3, 5):
        mid = 0.5 * (r.upper[j] + r.lower[j])
        if r.upper[j] - r.lower[j] < 2 * np.pi - 1e-9:  # in-limit values (one each)
            d = (q[1, j] - mid + np.pi) % (2 * np.pi) - (q[0, j] - mid + np.pi) % (2 * np.pi)
        else:
            d = (q[1, j] - q[0, j] + np.pi) % (2 * np.pi) - np.pi
        s = (FLIP_TRAVEL**2 - d**2) / (2 * FLIP_TRAVEL)
        want += [_smax(s, p[0], FLIP_EPS), _smax(s, p[1], FLIP_EPS)]
    np.testing.assert_allclose(rows, want, rtol=1e-12, atol=1e-12)
    assert rows[0] < -0.05 and rows[1] > 0  # q4's swing next to a's straight wrist; b's wrist is bent
    assert g[-narrow] == pytest.approx((TRANSFER**2 - (q[1, 0] - q[0, 0]) ** 2) / (2 * TRANSFER))  # joint 1: fine


def test_transfer_wrist_rows_derivative_through_the_smooth_max():
    """``_transfer_wrist``'s Jacobian by central differences in the joints themselves (``dq`` the
    identity), at joint values where each row's two arguments nearly meet (the swing's room
    equal to the wrist's, within the smoothing): both branches of the max contribute."""
    from cellplace.optimize.continuity import FLIP_BEND, FLIP_TRAVEL, _transfer_wrist

    problem = cell_problem(parse_cell(HEAD + TRANSFER_FLIP, file="flip.yaml"))
    r = problem.robot
    rng = np.random.default_rng(7)
    n = problem.n_poses
    q = 0.5 * (r.lower + r.upper) + rng.uniform(-0.3, 0.3, (n, 6))
    q[:, 4] = np.radians([16.0, 14.0, 20.0, 22.0, 18.0])  # q5: the wrist bent by 14..22 deg
    P = np.sin(FLIP_BEND)
    th5 = r.theta_from_q(q)[:, 4]
    p = (np.sin(th5[[0, 1]]) ** 2 - P * P) / (2 * P)
    for j, pj in ((3, p[0] + 0.002), (5, p[1] - 0.003)):  # swing's room about the wrist's
        d = np.sqrt(FLIP_TRAVEL**2 - 2 * FLIP_TRAVEL * pj)
        q[1, j] = q[0, j] + d
    transfers = problem.motion.transfers
    dq = np.eye(n * 6).reshape(n * 6, n, 6)
    g, J = _transfer_wrist(problem, q, dq, transfers)
    assert g.shape == (4,) and J.shape == (4, n * 6)
    h = 1e-7
    fd = np.empty_like(J)
    for k in range(n * 6):
        e = np.zeros(n * 6)
        e[k] = h
        gp = _transfer_wrist(problem, q + e.reshape(n, 6), None, transfers)[0]
        gm = _transfer_wrist(problem, q - e.reshape(n, 6), None, transfers)[0]
        fd[:, k] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(J, fd, atol=1e-7 * np.abs(fd).max(), rtol=1e-6)
    # rows 0 (q4, a) and 3 (q6, b) sit in the blend: the swing and the wrist both move them
    for row, j, pose in ((0, 3, 0), (3, 5, 1)):
        assert abs(J[row, 1 * 6 + j]) > 0.1 and abs(J[row, pose * 6 + 4]) > 0.1


def test_optimiser_now_finds_one_motion_across_a_transfer_flip(monkeypatch):
    """From its start (the flip) the local method alone (no global starts) now moves a off the
    straight wrist, to a layout the check finds one motion. Without the transfer wrist rows the
    local method stops at the start (the rows it has all hold there; the exact check refuses
    it) -- the global stage's score (its step-flip term) found a one-motion start before too,
    but the rows' optimum is nearer the start than that one (37.9 vs 40.6 mm, measured)."""
    from cellplace.optimize import continuity as oc

    cell = parse_cell(HEAD + TRANSFER_FLIP, file="flip.yaml")
    out = optimize_cell_job(cell, tolerance=False, search={"starts": 0})
    after = check_result(cell, out)
    assert out.feasible and after.feasible and after.continuous
    q5 = np.degrees(after.results[0].q[0, 4])
    assert 10.0 < q5 < 10.5  # just off the check's 10 deg: the nearest such layout
    near = out.result.distance
    assert 0.03 < near < 0.045
    # without the rows (the same code, the transfer wrist block off): not found from the start
    monkeypatch.setattr(oc, "TRANSFER_WRIST", False)
    old = optimize_cell_job(cell, tolerance=False, search={"starts": 0})
    assert not old.feasible and not check_result(cell, old).continuous
    old_search = optimize_cell_job(cell, tolerance=False)
    assert old_search.feasible and old_search.result.distance > near


def test_tolerant_chart_rows_take_each_pose_allowance_in_the_visiting_order():
    """With a tolerance the chart row of the i-th pose of the visiting order is ``H - a`` less
    that pose's own joint allowance: an allowance on one stacked pose moves the chart rows of
    its place in the interleaved sequence only (it used to move the row of the sequence's
    position with the same stacked index: another station's pose)."""
    cell = _three("[{interleave: [input, output]}, fixture]")
    problem = cell_problem(cell)
    order = problem.motion.order
    assert order is not None and not np.array_equal(order, np.arange(order.size))
    res = problem.evaluate(problem.start(), derivatives=False)[0]
    n = problem.n_poses
    plain = continuity_rows(problem, res, derivatives=False, allow=np.zeros((n, 6)))[0]
    pose = int(order[2])  # output's first pose, visited third, stacked at 6
    assert pose != 2
    allow = np.zeros((n, 6))
    allow[pose] = 0.01
    g = continuity_rows(problem, res, derivatives=False, allow=allow)[0]
    nj = int((problem.robot.upper - problem.robot.lower <= 2 * np.pi + 1e-9).sum())
    changed = np.flatnonzero(np.any(g[: n * nj].reshape(n, nj) != plain[: n * nj].reshape(n, nj), axis=1))
    assert changed.tolist() == [2]
