"""The global stage's motion_penalty computed in place (cellplace.continuity): the same bits as the
plain expressions of its docstring. The travel term is wrapped only where a pair's plain move
reaches the bound less TRAVEL_SLACK (elsewhere it is 0.0): checked on moves just under, at and
over the bound, across wraps by whole turns and at +-pi."""

import numpy as np
import pytest

from cellplace import continuity as ct

TWO_PI = 2 * np.pi


def _plain_wrapped(x):
    return -(np.remainder(-x + np.pi, TWO_PI) - np.pi)


def _plain_penalty(q, theta, lower, upper, margins, close, travel):
    """The docstring's three terms as plain expressions (the code before it worked in place)."""
    m, n = q.shape[:2]
    out = np.zeros(m)
    mid = 0.5 * (lower + upper)
    H = 0.5 * (upper - lower) - margins
    joints = np.flatnonzero(upper - lower < 4 * np.pi)
    parts = []
    if joints.size:
        ql = np.ascontiguousarray(q[:, :, joints])
        steps = _plain_wrapped(np.diff(ql, axis=1))
        c = ql[:, :1] + np.concatenate([np.zeros((m, 1, joints.size)), np.cumsum(steps, axis=1)], axis=1)
        centre = 0.5 * (c.max(axis=1) + c.min(axis=1))
        c -= (TWO_PI * np.round((centre - mid[joints]) / TWO_PI))[:, None]
        vc = np.maximum(np.abs(c - mid[joints]) - H[joints], 0.0)
        d = np.remainder(ql - mid[joints] + np.pi, TWO_PI) - np.pi
        vd = np.maximum(np.abs(d) - H[joints], 0.0)
        parts.append(np.sum(np.maximum(vc * vc - vd * vd, 0.0), axis=-1))
    a, b = close[:, 0], close[:, 1]
    delta = np.abs(_plain_wrapped(np.ascontiguousarray(q[:, b] - q[:, a])))
    over = np.maximum(delta - travel, 0.0)
    pair = np.sum(over * over, axis=-1)
    s5 = np.sin(theta[..., 4])
    ux, uy = s5 * np.cos(theta[..., 3]), s5 * np.sin(theta[..., 3])
    dot = np.ascontiguousarray(ux[:, a] * ux[:, b] + uy[:, a] * uy[:, b])
    w = np.maximum(ct.WRIST_FLOOR - dot, 0.0) / ct.WRIST_SCALE
    parts.append(np.ascontiguousarray(pair + w * w))
    for part in parts:
        out += np.sum(part, axis=1)
    return out


def _moves_near(rng, travel, shape):
    """Joint moves just under, at and over ``travel``, plus whole turns and +-pi."""
    base = rng.choice([travel, -travel, np.pi, -np.pi, 0.0, 0.5 * travel], size=shape)
    eps = rng.choice([0.0, 1e-13, -1e-13, 1e-12, -1e-12, 1e-9, -1e-9, 1e-3, -1e-3], size=shape)
    turns = TWO_PI * rng.integers(-2, 3, size=shape)
    return base + eps + turns


@pytest.mark.parametrize("seed", range(6))
def test_travel_term_the_same_bits_as_the_plain_expression(seed):
    rng = np.random.default_rng(seed)
    travel = rng.choice([ct.SMOOTH_TRAVEL, 75 * np.pi / 180, 0.3])
    m, n = 5, 12
    close = ct.close_pairs(np.array([(i // 4, i % 4) for i in range(n)]))
    # pose 0 anywhere, each next one a move near the bound from its predecessor, so that every
    # close pair (neighbours in a 3 x 4 grid) sees moves of every kind
    q = np.cumsum(np.concatenate([rng.uniform(-3, 3, (m, 1, 6)), _moves_near(rng, travel, (m, n - 1, 6))], 1), 1)
    q[:, 5] = q[:, 4] + travel  # exactly at the bound
    q[:, 6] = q[:, 5] + np.nextafter(travel, 4.0)
    theta = rng.uniform(-np.pi, np.pi, (m, n, 6))
    lower = np.array([-2.9, -3.3, -2.1, -3.2, -2.1, -6.1])  # narrow, wide and over a turn
    upper = np.array([2.9, 0.8, 2.7, 3.2, 2.1, 6.1])
    margins = rng.uniform(0, 0.05, 6)
    got = ct.motion_penalty(q, theta, lower, upper, margins, close, travel)
    want = _plain_penalty(q, theta, lower, upper, margins, close, travel)
    assert got.tobytes() == want.tobytes()
    assert np.count_nonzero(got) > 0  # the travel term does not vanish everywhere


def test_only_the_travel_term_over_the_bound():
    """Hand-worked: two poses, joint 1 moves by the bound plus 0.1 rad (or that less a whole turn), a
    straight wrist (no wrist term), joints beyond two turns (no chart term): 0.1^2; just under the
    bound: 0.0 exactly."""
    travel = ct.SMOOTH_TRAVEL
    close = np.array([[0, 1]])
    lower, upper = np.full(6, -7.0), np.full(6, 7.0)
    theta = np.zeros((3, 2, 6))
    q = np.zeros((3, 2, 6))
    q[0, 1, 0] = travel + 0.1
    q[1, 1, 0] = travel + 0.1 - TWO_PI
    q[2, 1, 0] = travel - 1e-9
    got = ct.motion_penalty(q, theta, lower, upper, np.zeros(6), close, travel)
    np.testing.assert_allclose(got[:2], 0.01, rtol=1e-9)
    assert got[2] == 0.0
