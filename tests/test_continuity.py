"""Continuity of joint values along a job (cellplace/continuity.py): chart, wraps, wrist flips."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cellplace import continuity as ct
from cellplace.check import check
from cellplace.job import load_job
from cellplace.optimize import optimize_job

JOBS = Path(__file__).resolve().parent.parent / "jobs"

DEG = np.pi / 180
L180 = np.full(6, -180.0) * DEG, np.full(6, 180.0) * DEG
KR6 = np.array([-170, -190, -120, -185, -120, -350]) * DEG, np.array([170, 45, 156, 185, 120, 350]) * DEG


def row(n):
    return np.stack([np.zeros(n, int), np.arange(n)], -1)


def base(n, q5=45.0):
    q = np.zeros((n, 6))
    q[:, 1] = 30 * DEG
    q[:, 4] = q5 * DEG
    return q


def test_hand_built_wrap_is_found_and_named():
    q = base(5)
    q[:, 2] = np.array([170, 175, 179.5, -179.5, -175]) * DEG
    res = ct.continuity(q, *L180, index=row(5))
    assert [(e.kind, e.a, e.b, e.joints) for e in res.events] == [("wrap", 2, 3, (2,))]
    assert res.reasons == ["wrap of joint 3 between (0,2) and (0,3): 179.5° → -179.5° (359.0° of travel)"]
    assert res.pose_reasons[3] == res.reasons and res.pose_reasons[2] == []
    assert np.isclose(res.step_travel[2, 2], 359 * DEG)
    assert np.allclose(res.step_travel[[0, 1, 3], 2], np.array([5, 4.5, 4.5]) * DEG)


def test_hand_built_flip_is_found_and_named():
    q = base(5)
    q[:, 4] = np.array([20, 10, 2, 2, 10]) * DEG
    q[:, 3] = np.array([0, 0, 0, 180, 180]) * DEG
    q[:, 5] = np.array([30, 30, 30, -150, -150]) * DEG
    res = ct.continuity(q, *KR6, index=row(5))
    assert [(e.kind, e.a, e.b, e.joints) for e in res.events] == [("flip", 2, 3, (3, 5))]
    (text,) = res.reasons
    assert text.startswith("wrist flip between (0,2) and (0,3): q4 +0.0° → ")
    assert text.endswith("near q5 = 2.0°") and "q6" in text
    assert not [e for e in res.events if e.kind == "wrap"]  # q4/q6 of a flip are not also wraps


def test_the_same_swing_far_from_the_singularity_is_a_wrap_not_a_flip():
    q = base(5, q5=40.0)
    q[:, 3] = np.array([0, 0, 0, 100, 100]) * DEG
    res = ct.continuity(q, *KR6, index=row(5))
    assert [(e.kind, e.joints) for e in res.events] == [("wrap", (3,))]
    assert res.reasons[0] == "joint 4 moves 100.0° between (0,2) and (0,3): 0.0° → 100.0° (over 90°)"


def test_smooth_sequence_reports_nothing_even_across_representations():
    rng = np.random.default_rng(4)
    n = 200
    steps = rng.normal(scale=1.5 * DEG, size=(n, 6))
    q = np.cumsum(steps, axis=0) + np.array([0, -60, 90, 178, 40, 0]) * DEG
    q[:, 3] = 178 * DEG + np.cumsum(steps[:, 3]) * 0.5  # q4 wanders around +-180 on a +-185 joint
    raw = q - 2 * np.pi * np.round(q / (2 * np.pi))  # what a solver reports: in (-180, 180]
    assert np.abs(np.diff(raw[:, 3])).max() > 300 * DEG  # the representation jumps ...
    res = ct.continuity(raw, *KR6, index=row(n), wrist=np.full(n, 0.5))
    assert res.continuous and res.events == [] and res.reasons == []  # ... the chart does not
    assert np.abs(np.diff(res.q[:, 3])).max() < 10 * DEG


def test_chart_is_equivalent_and_within_limits():
    rng = np.random.default_rng(9)
    lower, upper = KR6
    q = rng.uniform(lower, upper, size=(300, 6))
    q += 2 * np.pi * rng.integers(-2, 3, size=q.shape)  # any equivalents as input
    c, within = ct.chart(q, lower, upper)
    turns = (c - q) / (2 * np.pi)
    assert np.allclose(turns, np.round(turns), atol=1e-12)
    assert within.all() and np.all((c >= lower - 1e-9) & (c <= upper + 1e-9))
    bad = q.copy()
    bad[0, 0] = 175 * DEG  # joint 1 (+-170) has no equivalent inside: flagged, not invented
    c2, within2 = ct.chart(bad, lower, upper)
    assert not within2[0, 0] and within2[1:].all() and np.isclose(c2[0, 0], 175 * DEG)


def test_chart_uses_a_wide_range_to_stay_continuous():
    q = base(14)
    q[:, 5] = np.arange(170, 310, 10) * DEG  # q6 turning through 180 on a +-350 joint
    raw = q.copy()
    raw[:, 5] = -(np.remainder(-raw[:, 5] + np.pi, 2 * np.pi) - np.pi)
    res = ct.continuity(raw, *KR6, index=row(14))
    assert res.continuous
    assert np.allclose(np.diff(res.q[:, 5]), 10 * DEG)  # one chart: the turn, shifted by a whole turn or not
    shift = (res.q[:, 5] - q[:, 5]) / (2 * np.pi)
    assert np.allclose(shift, np.round(shift[0]))
    # the same turn on a +-180 joint must go the long way: one wrap, through the stop
    res180 = ct.continuity(raw, *L180, index=row(14))
    assert [(e.kind, e.joints, e.a, e.b) for e in res180.events] == [("wrap", (5,), 1, 2)]
    assert np.isclose(res180.events[0].travel[0], 350 * DEG)  # from 180 (the stop) to -170


def test_forced_jump_on_a_wide_joint():
    q = base(40)
    q[:, 5] = np.arange(40) * 20 * DEG  # 0 ... 780 deg: more than a +-350 joint holds
    res = ct.continuity(q, *KR6, index=row(40))
    wraps = [e for e in res.events if e.kind == "wrap"]
    assert wraps and all(e.joints == (5,) and e.travel[0] > 180 * DEG for e in wraps)
    assert res.within.all()


def test_neighbour_pairs():
    idx = np.array([[k, m] for k in range(2) for m in range(3)])
    pairs = ct.neighbour_pairs(idx)
    assert len(pairs) == 7 and np.all(pairs[:, 0] < pairs[:, 1])
    assert np.all(np.abs(idx[pairs[:, 0]] - idx[pairs[:, 1]]).sum(axis=1) == 1)
    idx2 = np.repeat(idx, 2, axis=0)  # two operations per position
    op = np.tile([0, 1], 6)
    pairs2 = ct.neighbour_pairs(idx2, op)
    assert len(pairs2) == 14 and np.all(op[pairs2[:, 0]] == op[pairs2[:, 1]])


def test_close_pairs_and_row_jumps():
    # 2 x 3 grid, k-major; the step (0,2) -> (1,0) is a row jump, not a neighbour
    idx = np.array([[k, m] for k in range(2) for m in range(3)])
    q = base(6)
    q[:, 0] = np.array([0, 5, 10, 110, 115, 120]) * DEG  # 100 deg on joint 1 at the row jump
    q[:, 0] -= 60 * DEG
    res = ct.continuity(q, *KR6, index=idx)
    # the row jump is allowed; the grid neighbours (0,l)-(1,l) moved 110 deg: wraps
    assert {(e.a, e.b) for e in res.events} == {(0, 3), (1, 4), (2, 5)}
    # ... unless it goes through a stop: 200 deg on joint 1 (+-170) from (0,2) to (1,0)
    q[:, 0] = np.array([-100, -95, -90, 110, 112, 114]) * DEG
    res = ct.continuity(q, *KR6, index=idx)
    assert (2, 3) in {(e.a, e.b) for e in res.events}
    assert "wrap of joint 1 between (0,2) and (1,0): -90.0° → 110.0° (200.0° of travel)" in res.reasons
    # two operations at one position are close: a 100 deg move between them is a break (kind "wrap")
    idx2 = np.repeat(row(2), 2, axis=0)
    q2 = base(4)
    q2[:, 1] = np.array([0, 100, 0, 5]) * DEG
    res2 = ct.continuity(q2, *KR6, index=idx2, operation=[0, 1, 0, 1], operation_names=("approach", "grasp"))
    assert res2.reasons[0].startswith("joint 2 moves 100.0° between (0,0) approach and (0,0) grasp")


def unconstrained_frame(job):
    """The optimum without the continuity constraint (``optimize: continuity: false``)."""
    lax = dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=False))
    return optimize_job(lax).frame


def strict(job):
    """The job with ``optimize: continuity: true`` (a motion break makes check fail)."""
    return dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=True))


@pytest.fixture(scope="module")
def tray():
    job = strict(load_job(JOBS / "tray-7x9-kr6-edge.yaml"))
    res = check(job, unconstrained_frame(job))
    assert res.all_feasible
    return job, res


def test_tray_optimum_has_a_wrist_flip(tray):
    job, res = tray
    r = ct.continuity(res.q, job.robot.lower, job.robot.upper, res.index, res.operation, job.operation_names, res.wrist)
    label = {tuple(res.index[i]): i for i in range(res.n)}
    a, b = label[(0, 3)], label[(0, 4)]
    flips = [e for e in r.events if e.kind == "flip" and (e.a, e.b) == (a, b)]
    assert len(flips) == 1 and 3 in flips[0].joints
    assert flips[0].text.startswith("wrist flip between (0,3) and (0,4): q4 ")
    q5 = res.q[a, 4] / DEG
    assert abs(q5) < 1.0 and f"near q5 = {q5:.1f}°" in flips[0].text
    # the solver's q4 = -180 -> +180 between (0,1) and (0,2) is one value on a +-185 joint: no break
    assert abs(abs(res.q_solver[label[(0, 1)], 3] - res.q_solver[label[(0, 2)], 3]) - 2 * np.pi) < 1e-6
    assert np.isclose(res.q[label[(0, 1)], 3], res.q[label[(0, 2)], 3])  # check's q is the charted value
    assert not [e for e in r.events if (e.a, e.b) == (label[(0, 1)], label[(0, 2)])]
    assert r.within.all()


def test_paper_optimum_has_a_wrap_of_joint_3():
    job = load_job(JOBS / "paper-5x6.yaml")
    res = check(job, unconstrained_frame(job))
    assert res.all_feasible
    r = ct.continuity(res.q, job.robot.lower, job.robot.upper, res.index, res.operation, job.operation_names, res.wrist)
    q3 = res.q[:2, 2] / DEG  # (0,0) and (0,1)
    assert q3[0] < -175 and q3[1] > 175
    want = f"wrap of joint 3 between (0,0) and (0,1): {q3[0]:.1f}° → {q3[1]:.1f}° ({abs(q3[1] - q3[0]):.1f}° of travel)"
    assert want in r.reasons


def test_chart_picks_the_start_that_lets_a_wide_joint_turn():
    q = base(41)
    q[:, 5] = (100 + 10 * np.arange(41)) * DEG  # 100 -> 500 deg: fits +-350 only as -260 -> 140
    raw = q.copy()
    raw[:, 5] = -(np.remainder(-raw[:, 5] + np.pi, 2 * np.pi) - np.pi)
    res = ct.continuity(raw, *KR6, index=row(41))
    assert res.continuous
    assert np.isclose(res.q[0, 5], -260 * DEG) and np.isclose(res.q[-1, 5], 140 * DEG)
    assert np.allclose(np.diff(res.q[:, 5]), 10 * DEG)


def test_chart_keeps_a_wide_joint_at_its_natural_value_where_the_travel_ties():
    """Charts a turn apart travel the same; the one with the most room to the stops is taken.
    A +-400 deg q6 at -8.1 deg was charted at -368.1 (the lowest in-limit equivalent), so its
    margin read 31.9 deg instead of 391.9 and exports carried the joint a turn away."""
    lower, upper = KR6[0].copy(), KR6[1].copy()
    lower[5], upper[5] = -400 * DEG, 400 * DEG
    q = base(1)
    q[0, 5] = -8.1 * DEG
    assert np.isclose(ct.continuity(q, lower, upper, index=row(1)).q[0, 5], -8.1 * DEG)
    # a sequence near 0 on the KR 6's +-350 deg joint: -10 .. 30 deg, not a turn away
    q = base(5)
    q[:, 5] = np.array([-10, 0, 10, 20, 30]) * DEG
    res = ct.continuity(q, *KR6, index=row(5))
    assert np.allclose(res.q[:, 5], q[:, 5])
    # seeded: a smooth sequence in any representation is charted as its in-limit shift by whole
    # turns with the most room to the stops (worked out here by trying the shifts)
    rng = np.random.default_rng(7)
    lo, hi = KR6[0][5], KR6[1][5]
    for _ in range(100):
        q = base(6)
        q[:, 5] = rng.uniform(-340, 340) * DEG + np.cumsum(rng.uniform(-2, 2, 6)) * DEG
        shifts = [q[:, 5] + 2 * np.pi * k for k in (-1, 0, 1)]
        fits = [c for c in shifts if c.min() >= lo and c.max() <= hi]
        want = max(fits, key=lambda c: min(np.min(c - lo), np.min(hi - c)))
        raw = q.copy()
        raw[:, 5] += 2 * np.pi * rng.integers(-1, 2, 6)  # any representation of the same angles
        res = ct.continuity(raw, *KR6, index=row(6))
        assert np.allclose(res.q[:, 5], want)


# --------------------------------------------------------------------------------------
# check reports the motion: table reasons, summary, JSON, CSV


def test_check_names_the_tray_flip_in_reasons_json_and_csv(tray):
    from cellplace.check import CSV_COLUMNS, csv_rows
    from cellplace.documents import check_document

    job, res = tray
    label = {tuple(res.index[i]): i for i in range(res.n)}
    b = label[(0, 4)]
    assert not res.continuous and res.motion_required and not res.ok  # feasible, not one motion
    flip = [t for t in res.reasons[b] if t.startswith("wrist flip between (0,3) and (0,4): q4 +180.0° → +0.0°")]
    assert len(flip) == 1
    assert "motion breaks" in res.motion_summary() and "wrist flip" in res.motion_summary()
    doc = check_document(res)
    m = doc["motion"]
    assert m["continuous"] is False and m["required"] is True
    ev = [e for e in m["events"] if e["index"] == [[0, 3], [0, 4]]]
    assert len(ev) == 1 and ev[0]["kind"] == "flip" and 4 in ev[0]["joints"] and ev[0]["text"] == flip[0]
    assert abs(ev[0]["travel"][0] - 180.0) < 1e-6
    # per pose the charted q (one chart: q4 stays +180 where the solver says -180) and the solver's
    poses = doc["poses"]
    assert poses[label[(0, 0)]]["q_solver"][3] == pytest.approx(-180.0) and poses[label[(0, 0)]]["q"][
        3
    ] == pytest.approx(180.0)
    assert all(
        abs(p["q"][3] - p["q_solver"][3]) % 360 < 1e-6 or abs(abs(p["q"][3] - p["q_solver"][3]) - 360) < 1e-6
        for p in poses
    )
    # travel per joint: q4 moved 180 between neighbours
    assert m["travel"]["neighbours"][3] == pytest.approx(180.0, abs=1e-6)
    rows = csv_rows(res)
    col = CSV_COLUMNS.index("motion_breaks")
    assert rows[b][col].startswith("wrist flip between (0,3) and (0,4)")
    assert float(rows[b][CSV_COLUMNS.index("step_deg")]) == pytest.approx(180.0, abs=1e-3)


def test_check_names_the_paper_wrap(tmp_path):
    job = strict(load_job(JOBS / "paper-5x6.yaml"))
    res = check(job, unconstrained_frame(job))
    assert res.all_feasible and not res.ok
    q3 = res.q[:2, 2] / DEG
    assert q3[0] < -175 and q3[1] > 175  # a +-180 joint: both ends in the limits, the move between them is 357.5 deg
    assert any(t.startswith("wrap of joint 3 between (0,0) and (0,1)") for t in res.reasons[1])
    assert "wrap of joint 3 between (0,0) and (0,1)" in res.motion_summary()


def test_continuity_false_makes_breaks_a_warning(tray):
    job, res = tray
    lax = dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=False))
    r2 = check(lax, res.box2world)
    assert not r2.continuous and r2.ok and "warning" in r2.motion_summary()


# -- the global stage's motion term (motion_penalty) and the continuity-aware checks ------------


def _theta(q):
    return q  # DH angles = joint values for these hand-worked cases (only q4, q5 matter)


def test_motion_penalty_hand_worked_chart():
    """A +-180 joint straddling its stop: 179 deg -> -179 deg is 181 deg on the chart, 1 deg out."""
    q = base(2)
    q[:, 0] = np.array([179.0, -179.0]) * DEG
    close = np.array([[0, 1]])
    lo, hi = L180
    got = ct.motion_penalty(q[None], _theta(q)[None], lo, hi, np.zeros(6), close)
    assert got.shape == (1,)
    np.testing.assert_allclose(got[0], (1.0 * DEG) ** 2, rtol=1e-9)
    # one side of the stop: no penalty; the check agrees on both
    q[:, 0] = np.array([178.0, 179.5]) * DEG
    assert ct.motion_penalty(q[None], q[None], lo, hi, np.zeros(6), close)[0] == 0
    assert ct.continuity(q, lo, hi, row(2)).continuous


def test_motion_penalty_hand_worked_travel_and_flip():
    lo, hi = KR6
    close = np.array([[0, 1]])
    q = base(2)
    q[:, 1] = np.array([0.0, 70.0]) * DEG  # a close pair: joint 2 moves 70 deg, 10 deg over SMOOTH_TRAVEL
    got = ct.motion_penalty(q[None], q[None], lo, hi, np.zeros(6), close)[0]
    np.testing.assert_allclose(got, (70 * DEG - ct.SMOOTH_TRAVEL) ** 2, rtol=1e-9)
    # a wrist flip near the straight wrist: q4 0 -> 180 deg at q5 = 1 deg
    q = base(2, q5=1.0)
    q[:, 3] = np.array([0.0, 180.0]) * DEG
    dot = np.sin(1 * DEG) ** 2 * np.cos(180 * DEG)
    want = (180 * DEG - ct.SMOOTH_TRAVEL) ** 2 + ((ct.WRIST_FLOOR - dot) / ct.WRIST_SCALE) ** 2
    got = ct.motion_penalty(q[None], q[None], lo, hi, np.zeros(6), close)[0]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert [e.kind for e in ct.continuity(q, lo, hi, row(2)).events] == ["flip"]


def test_motion_penalty_wide_joint_past_its_range():
    """A +-185 deg wrist turning 0 -> 380 deg in 20 deg steps (shown wrapped) spans more than its
    370 deg range: no chart fits (the check's forced jump). The centring turn (-360 deg) leaves
    -360 ... -200 deg beyond -185 by 175, 155, ..., 15 deg."""
    lo, hi = KR6
    q = base(20)
    q[:, 3] = _wrap_deg(20.0 * np.arange(20)) * DEG
    pairs = ct.close_pairs(row(20))
    got = ct.motion_penalty(q[None], q[None], lo, hi, np.zeros(6), pairs)[0]
    want = np.sum((np.arange(15.0, 176.0, 20.0) * DEG) ** 2)
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert any(e.kind == "wrap" and e.joints == (3,) for e in ct.continuity(q, lo, hi, row(20)).events)
    # a turn of 360 deg centred on the middle (-180 ... 180 deg, span 360 < 370) fits on one chart
    q = base(19)
    q[:, 3] = _wrap_deg(-180.0 + 20.0 * np.arange(19)) * DEG
    assert ct.motion_penalty(q[None], q[None], lo, hi, np.zeros(6), ct.close_pairs(row(19)))[0] == 0
    assert ct.continuity(q, lo, hi, row(19)).continuous


def _wrap_deg(x):
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


def test_close_pairs():
    idx = np.array([[0, 0], [0, 0], [0, 1], [0, 1]])  # two positions, two operations each
    op = np.array([0, 1, 0, 1])
    got = ct.close_pairs(idx, op).tolist()
    assert got == [[0, 1], [0, 2], [1, 3], [2, 3]]  # same position (0-1, 2-3) and neighbours per operation


@pytest.fixture(scope="module")
def tray_motion():
    from cellplace.optimize import optimize, problem_from_job

    job = load_job(JOBS / "tray-7x9-kr6-edge.yaml")
    job = dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=True))
    problem = problem_from_job(job)
    free = optimize(dataclasses.replace(problem, motion=None), report_tolerance=False)
    return job, problem, free


def test_score_zero_means_one_motion(tray_motion):
    """Seeded property: candidates around the tray's per-pose optimum; with the motion term a
    score of 0 is per-pose feasible and one motion by the exact check; the term only adds."""
    from cellplace import search as gs
    from cellplace.optimize import feasible_many

    job, problem, free = tray_motion
    rng = np.random.default_rng(7)
    box = problem.layout.blocks[0]
    X = free.x + rng.normal(scale=[0.08, 0.08, 0.08, 0.4], size=(60, 4))
    P = np.tile(box.p0, (len(X), 1))
    P[:, list(box.free)] = X
    args = (problem.robot, problem.configuration, problem.flange2box, problem.world2base, P, problem.joint_margins())
    plain = gs.score_candidates(*args)
    motion = gs.score_candidates(*args, close=problem.motion.close)
    assert np.all(motion >= plain)
    ok = feasible_many(problem, X)  # the exact check with the motion
    assert np.all(ok[motion == 0])
    assert (motion == 0).any() and (motion > plain).any()  # both kinds occur in this sample
    # blocking does not change a candidate's score
    small = gs.score_candidates(*args, block_poses=100, close=problem.motion.close)
    assert np.array_equal(small, motion)


def test_feasible_many_and_segment_respect_the_motion(tray_motion):
    from cellplace.optimize import feasible_many
    from cellplace.optimize.segment import nearest_on_segment

    job, problem, free = tray_motion
    relaxed = dataclasses.replace(problem, motion=None)
    assert free.feasible and feasible_many(relaxed, free.x[None])[0]
    assert not feasible_many(problem, free.x[None])[0]  # the per-pose optimum has wrist flips
    r = optimize_job(job, report_tolerance=False)
    assert r.feasible and feasible_many(problem, r.x[None])[0]
    # on the segment from the motion's optimum towards the per-pose one, the motion-aware search
    # stops before the flips; the per-pose one does not
    x, found = nearest_on_segment(problem, r.x, free.x)
    assert found and feasible_many(problem, x[None])[0]
    assert nearest_on_segment(relaxed, r.x, free.x)[0] == pytest.approx(free.x)


def test_reference_search_continuity_mode():
    """benchmarks/reference_search.py accepts one motion only with continuity=True (paper job)."""
    import sys

    sys.path.insert(0, str(JOBS.parent / "benchmarks"))
    from reference_search import reference_search

    from cellplace.optimize import problem_from_job
    from cellplace.optimize.problem import exact_status

    job = load_job(JOBS / "paper-5x6.yaml")
    out = reference_search(job, samples=3000, seed=1, refine=2, nm_evaluations=60, continuity=True)
    assert out["feasible"]
    problem = problem_from_job(job)
    q = exact_status(problem, out["x"])[3]
    r = job.robot
    assert ct.continuity(q, r.lower, r.upper, job.index, job.operation).continuous
    free = reference_search(job, samples=3000, seed=1, refine=2, nm_evaluations=60)
    assert free["feasible"] and free["distance"] < out["distance"]  # the motion costs distance here


def test_pallet_edge_the_per_pose_optimum_is_one_motion():
    """The M-20iA edge pallet: the per-pose optimum (145.5 mm) is one motion, so with the motion
    required optimize returns it (before the per-pose phase first: 754 mm, the run from C0
    without a frame); the global stage's starts of score 0 are one motion by the exact check."""
    from cellplace.optimize import feasible_many, problem_from_job
    from cellplace.optimize.multistart import search_starts

    job = load_job(JOBS / "pallet-8x10-m20ia-edge.yaml")
    strict = dataclasses.replace(job, optimize=dataclasses.replace(job.optimize, continuity=True))
    free = optimize_job(job, report_tolerance=False)
    r = optimize_job(strict, report_tolerance=False)
    assert free.feasible and r.feasible
    assert r.distance == pytest.approx(free.distance, abs=1e-6)
    q = check(strict, r.frame)
    assert q.all_feasible and q.continuous and q.ok
    problem = problem_from_job(strict)
    X, scores = search_starts(problem, strict.optimize.search)
    assert len(X) and np.all(feasible_many(problem, X[scores == 0])) and (scores == 0).any()


def test_step_flip_penalty_by_hand():
    """(move - 90 deg)^2 where q4/q6 move more than 90 deg with the wrist within 10 deg of
    straight at either end (the check's flip rule); 0 otherwise."""
    from cellplace.continuity import step_flip_penalty

    d = np.pi / 180
    q = np.zeros((4, 2, 6))
    theta = np.zeros((4, 2, 6))
    theta[:, :, 4] = 30 * d  # a bent wrist: no flip whatever q4 does
    q[0, 1, 3] = 180 * d
    theta[1, 0, 4] = 5 * d  # near straight at one end, q4 swings 180 deg the short way
    theta[1, 1, 4] = 40 * d
    q[1, 1, 3] = 180 * d
    theta[2, 0, 4] = 5 * d  # near straight, but q6 moves 80 deg only
    q[2, 1, 5] = 80 * d
    theta[3, :, 4] = 2 * d  # near straight, q6 from 170 to -170 deg: 20 deg the short way
    q[3, 0, 5], q[3, 1, 5] = 170 * d, -170 * d
    got = step_flip_penalty(q, theta, [[0, 1]])
    np.testing.assert_allclose(got, [0.0, (90 * d) ** 2, 0.0, 0.0], atol=1e-15)
    assert step_flip_penalty(q, theta, np.zeros((0, 2), int)).tolist() == [0.0] * 4


# -- continuous_many: the same verdict as continuity(), vectorised over candidates ------------

LIMITS = {
    "l180": L180,
    "kr6": KR6,
    "narrow": (np.array([-170, -120, -100, -150, -120, -170]) * DEG, np.array([170, 60, 150, 150, 120, 170]) * DEG),
    "wide": (np.array([-185, -190, -120, -350, -125, -360]) * DEG, np.array([185, 45, 156, 350, 125, 360]) * DEG),
}


def _random_case(rng, limits):
    """Joint sets ``(M, N, 6)`` of a random grid (one or two operations): random walks with
    small steps, sometimes a big step (a wrap), values pushed onto or near the stops (exactly
    at +-180 too), q5 near 0 with q4/q6 swings (flips), or wrapped into (-pi, pi]."""
    lo, hi = limits
    nx, ny, n_op = int(rng.integers(1, 6)), int(rng.integers(1, 6)), int(rng.integers(1, 3))
    k, l_ = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    pos = np.stack([k.ravel(), l_.ravel()], -1)
    index = np.repeat(pos, n_op, axis=0)
    operation = np.tile(np.arange(n_op), len(pos))
    n = index.shape[0]
    m = 24
    scale = rng.choice([2.0, 10.0, 40.0]) * DEG
    steps = rng.normal(0.0, scale, (m, n, 6))
    big = rng.random((m, n, 6)) < rng.choice([0.0, 0.02, 0.1])
    steps[big] += rng.choice([-1, 1], big.sum()) * rng.uniform(90, 300, big.sum()) * DEG
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    q = mid + rng.uniform(-1, 1, (m, 1, 6)) * half + np.cumsum(steps, axis=1)
    kind = rng.integers(0, 5)
    if kind == 1:  # onto the stops, exactly
        at = rng.random((m, n, 6)) < 0.3
        q = np.where(at, np.where(rng.random((m, n, 6)) < 0.5, lo, hi), q)
    elif kind == 2:  # near the stops
        at = rng.random((m, n, 6)) < 0.3
        q = np.where(at, hi - rng.uniform(-2, 2, (m, n, 6)) * DEG, q)
    elif kind == 3:  # a straight wrist with q4 and q6 swinging
        q[:, :, 4] = rng.uniform(-15, 15, (m, n)) * DEG
        flip = rng.random((m, n)) < 0.2
        q[:, :, 3] += np.cumsum(flip, axis=1) * np.pi
        q[:, :, 5] -= np.cumsum(flip, axis=1) * np.pi
    elif kind == 4:  # every joint at +-180 (the paper robot's q4): exactly, both signs
        q[:, :, 3] = np.where(rng.random((m, n)) < 0.5, np.pi, -np.pi)
    if rng.random() < 0.5:
        q = np.remainder(q + np.pi, 2 * np.pi) - np.pi  # as the backward transform reports them
    wrist = np.abs(np.sin(q[:, :, 4])) if rng.random() < 0.5 else None
    return q, index, operation, wrist


@pytest.mark.parametrize("limits", sorted(LIMITS))
def test_continuous_many_gives_the_verdict_of_the_full_analysis(limits):
    rng = np.random.default_rng(["l180", "kr6", "narrow", "wide"].index(limits) + 11)
    lo, hi = LIMITS[limits]
    seen = {True: 0, False: 0}
    for _ in range(60):
        q, index, operation, wrist = _random_case(rng, LIMITS[limits])
        fast = ct.continuous_many(q, lo, hi, index, operation, wrist)
        for i in range(q.shape[0]):
            w = None if wrist is None else wrist[i]
            full = ct.continuity(q[i], lo, hi, index, operation, None, w).continuous
            assert fast[i] == full, (limits, i)
            seen[full] += 1
    assert seen[True] > 50 and seen[False] > 50  # both verdicts exercised


def test_continuous_many_decides_most_candidates_itself(monkeypatch):
    """The fast path is taken (the full analysis is the fallback only near a threshold or a
    forced jump): counted by wrapping continuity()."""
    calls = []
    full = ct.continuity
    monkeypatch.setattr(ct, "continuity", lambda *a, **k: calls.append(1) or full(*a, **k))
    rng = np.random.default_rng(3)
    q = base(30) + np.cumsum(rng.normal(0, 2 * DEG, (200, 30, 6)), axis=1)
    q[50:, 7, 2] += 150 * DEG  # a wrap in three candidates of four
    out = ct.continuous_many(q, *KR6)
    assert out[:50].all() and not out[50:].any()
    assert len(calls) < 10


def test_continuous_many_on_jobs_matches_the_full_analysis():
    """Exact joints of bundled jobs at random frames around their optimum (seeded): the same verdict."""
    from cellplace.optimize import problem_from_job
    from cellplace.virtual import solve_branch

    frames = {"paper-5x6": [350, -125, 0, 0], "tray-7x9-kr6-edge": None, "plate-96-kr6": None}
    rng = np.random.default_rng(5)
    seen = set()
    for name, x in frames.items():
        problem = problem_from_job(load_job(JOBS / f"{name}.yaml"))
        x0 = problem.start() if x is None else np.array(x, float) * np.array([1e-3, 1e-3, 1e-3, DEG])
        X = x0 + rng.normal(0.0, 1.0, (96, problem.n_vars)) * np.r_[[0.15] * 3, [1.0] * 3][: problem.n_vars]
        res = solve_branch(problem.robot, problem.flange2base(X).reshape(-1, 4, 4), problem.configuration)
        Q = res.q.reshape(len(X), -1, 6)
        r, mp = problem.robot, problem.motion
        wrist = np.abs(np.sin(r.theta_from_q(Q)[..., 4]))
        fast = ct.continuous_many(Q, r.lower, r.upper, mp.index, mp.operation, wrist)
        for i in range(len(X)):
            full = ct.continuity(Q[i], r.lower, r.upper, mp.index, mp.operation, None, wrist[i]).continuous
            assert fast[i] == full, (name, i)
            seen.add(bool(full))
    assert seen == {True, False}


def test_continuous_many_at_a_threshold(monkeypatch):
    """A travel exactly at a threshold is left to the full analysis -- unless a break clear of
    every threshold decides the verdict already."""
    calls = []
    full = ct.continuity
    monkeypatch.setattr(ct, "continuity", lambda *a, **k: calls.append(1) or full(*a, **k))
    index = np.array([[0, 0], [0, 1], [1, 0], [1, 1]])  # steps (0,1)->(1,0): not close
    q = base(4)
    q[2:, 0] = 90 * DEG  # joint 1 moves 90 deg across a close pair (1,0)-(0,0): exactly the limit
    q[2:, 1] = 30 * DEG + 1e-13
    one = ct.continuous_many(q[None], *KR6, index=index)
    assert one[0] == full(q, *KR6, index=index).continuous and len(calls) == 1
    q2 = q.copy()
    q2[3, 2] = 150 * DEG  # and a clear wrap of joint 3: broken, decided without the full analysis
    assert not ct.continuous_many(q2[None], *KR6, index=index)[0] and len(calls) == 1
    assert not full(q2, *KR6, index=index).continuous
