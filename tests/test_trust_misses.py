"""The trust benchmark's misses with one motion (issue 9): the global stage's score of a job
sees every break the exact check counts, also a wrist flip on a step that is not a close pair."""

import numpy as np

from cellplace import continuity as ct
from cellplace import kinematics as kin
from cellplace import search as gs
from cellplace.robot import load_robot
from cellplace.virtual import solve_branch

DEG = np.pi / 180


def _row_change(q4_third, q5=5.0):
    """A 2 x 2 box visited (0,0), (0,1), (1,0), (1,1) on a KR 6 R700 sixx: the step (0,1) -> (1,0)
    is a change of row, not a close pair. The poses are the flange frames of hand-picked joints
    (the box frame is the base frame), so the exact transform gives these joints back: q4 50, 0,
    ``q4_third``, 50 deg, q5 ``q5`` deg everywhere."""
    robot = load_robot("kuka-kr6-r700-sixx")
    q = np.tile(np.array([10.0, -80.0, 80.0, 0.0, q5, 0.0]) * DEG, (4, 1))
    q[:, 3] = np.array([50.0, 0.0, q4_third, 50.0]) * DEG
    index = np.array([(0, 0), (0, 1), (1, 0), (1, 1)])
    return robot, q, kin.fk(robot, q), index


def _scores(robot, flange2box, close):
    p0 = np.zeros((1, 6))  # the box frame at the base frame: flange2box are the flange frames
    kw = dict(robot=robot, configuration=0, flange2box=flange2box, world2base=np.eye(4), P=p0, margins=np.zeros(6))
    return gs.score_candidates(**kw)[0], gs.score_candidates(**kw, close=close)[0]


def test_open_steps_are_the_steps_that_are_not_close_pairs():
    index = np.array([(0, 0), (0, 1), (1, 0), (1, 1)])
    close = ct.close_pairs(index)
    assert close.tolist() == [[0, 1], [0, 2], [1, 3], [2, 3]]
    assert gs.open_steps(close, 4).tolist() == [[1, 2]]  # the change of row
    assert gs.open_steps(close[:, ::-1], 4).tolist() == [[1, 2]]  # either orientation
    assert gs.open_steps(np.zeros((0, 2), int), 3).tolist() == [[0, 1], [1, 2]]
    assert gs.open_steps(np.zeros((0, 2), int), 1).shape == (0, 2)


def test_score_sees_a_wrist_flip_on_a_change_of_row():
    """Hand-worked: q4 turns 0 -> 100 deg across the change of row while q5 = 5 deg (within
    FLIP_Q5 of straight): the check's wrist flip. Every close pair moves q4 by 50 deg (under
    SMOOTH_TRAVEL, the bend turning by 50 deg: no wrist term), so the old score (per pose and
    motion_penalty of the close pairs) is 0; the score now adds (100 - 90)^2 deg^2."""
    robot, q, F, index = _row_change(100.0)
    np.testing.assert_allclose(solve_branch(robot, F, 0).q, q, atol=1e-12)  # the transform gives q back
    close = ct.close_pairs(index)
    theta = robot.theta_from_q(q)[None]
    old = ct.motion_penalty(q[None], theta, robot.lower, robot.upper, np.zeros(6), close)[0]
    assert old == 0.0
    per_pose, motion = _scores(robot, F, close)
    assert per_pose == 0.0
    np.testing.assert_allclose(motion, (10.0 * DEG) ** 2, rtol=1e-6)
    res = ct.continuity(q, robot.lower, robot.upper, index, wrist=np.abs(np.sin(theta[0, :, 4])))
    assert not res.continuous and [e.kind for e in res.events] == ["flip"]
    assert (res.events[0].a, res.events[0].b) == (1, 2)


def test_score_zero_where_the_row_change_does_not_flip():
    # q4 moves 80 deg (under FLIP_SWING) across the row change: one motion, score 0
    robot, q, F, index = _row_change(80.0)
    close = ct.close_pairs(index)
    assert _scores(robot, F, close) == (0.0, 0.0)
    assert ct.continuity(q, robot.lower, robot.upper, index).continuous
    # q4 moves 100 deg but the wrist is bent 30 deg: no flip by the check, no penalty
    robot, q, F, index = _row_change(100.0, q5=30.0)
    assert _scores(robot, F, close) == (0.0, 0.0)
    assert ct.continuity(q, robot.lower, robot.upper, index).continuous
