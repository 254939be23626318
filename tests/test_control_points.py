"""The control-point model of Section III-A: Eqs. (5)-(9) and clipping."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from scdm.model import control_angles, dtau_next, dtau_zero, split_path, tau_next, tau_prev

taus = st.floats(0.0, 1.0)
thetas = st.floats(np.pi / 2, 3 * np.pi / 2)


@given(taus, thetas)
def test_recursion_keeps_links_exactly_L(tau, theta):
    # Eq. (6): the link between J_i and J_{i+1} is L in the triangle J_i C_{i+1} J_{i+1}.
    nxt = tau_next(tau, np.cos(theta))
    side = (1 - tau) ** 2 + nxt**2 - 2 * (1 - tau) * nxt * np.cos(theta)
    assert abs(side - 1.0) < 1e-12
    assert -1e-12 <= nxt <= 1 + 1e-12


@given(taus, thetas)
def test_tail_ward_recursion_inverts_eq7(tau, theta):
    c = np.cos(theta)
    assert abs(tau_prev(tau_next(tau, c), c) - tau) < 1e-9


@given(st.floats(0.01, 0.99), thetas)
def test_eq8_is_the_derivative_of_eq7(tau, theta):
    c, h = np.cos(theta), 1e-6
    fd = (tau_next(tau + h, c) - tau_next(tau - h, c)) / (2 * h)
    assert abs(fd - dtau_next(tau, c)) < 1e-6


@given(st.floats(np.pi / 2 + 0.01, 3 * np.pi / 2 - 0.01))
def test_eq9_zero_lies_outside_the_valid_interval(theta):
    zero = dtau_zero(theta)
    assert zero >= 1.0 - 1e-12
    if abs(np.sin(theta)) > 1e-6 and zero < 50:
        assert abs(dtau_next(zero, np.cos(theta))) < 1e-6 or zero > 1


def test_eq5_case_split_follows_the_plane_normals():
    # A planar zig-zag (normals opposed) and a planar arc (normals agree).
    zigzag = np.array([[0, 0, 0], [1, 0, 0], [2, 0.3, 0], [3, 0.3, 0]], float)
    arc = np.array([[0, 0, 0], [1, 0, 0], [2, 0.3, 0], [2.9, 0.8, 0]], float)
    turn = np.pi - np.arctan2(0.3, 1.0)
    assert np.isclose(control_angles(zigzag)[0], turn)
    assert np.isclose(control_angles(arc)[0], 2 * np.pi - turn)
    straight = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], float)
    assert np.allclose(control_angles(straight), np.pi)


@given(st.lists(st.floats(0.01, 7.5), min_size=1, max_size=8))
def test_clipping_splits_every_L_from_the_start(lengths):
    direction = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    steps = np.array([direction[i % 2] * x for i, x in enumerate(lengths)])
    path = np.vstack([[0.0, 0, 0], np.cumsum(steps, axis=0)])
    split, source = split_path(path, 1.0)
    units = np.linalg.norm(np.diff(split, axis=0), axis=1)
    assert (units <= 1.0 + 1e-9).all()
    assert np.isclose(units.sum(), sum(lengths))
    for i, x in enumerate(lengths):  # full units first, the remainder last
        on_line = units[source[1:] == i]
        assert np.allclose(on_line[:-1], 1.0)
        assert np.isclose(on_line[-1], x - np.floor(x * (1 + 1e-12)) or 1.0)
    for p in path:  # every original point is kept bit-exactly
        assert (split == p).all(axis=1).any()
