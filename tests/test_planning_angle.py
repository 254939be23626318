"""The equivalent planning angle, Eqs. (12)-(21), against joint points."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from scdm.model import (
    auxiliary_angle,
    control_angles,
    planning_angle,
    planning_angle_jet,
    planning_angle_rates,
    planning_angles_from_joints,
    tau_next,
)

turn = st.floats(0.02, np.pi / 3)
vec = st.tuples(*[st.floats(-1, 1)] * 3)


def _control_points(turns, normals, *, check=assume):
    d = [np.array([1.0, 0.0, 0.0])]
    for a, n in zip(turns, normals, strict=True):
        v = np.array(n) - np.dot(n, d[-1]) * d[-1]
        check(np.linalg.norm(v) > 1e-3)
        v /= np.linalg.norm(v)
        d.append(np.cos(a) * d[-1] + np.sin(a) * v)
    return np.cumsum(np.vstack([np.zeros(3), d]), axis=0)


@given(st.floats(0.0, 1.0), turn, turn, vec, vec, st.floats(10.0, 500.0))
def test_analytic_gamma_equals_the_angle_between_links(tau, t1, t2, n1, n2, length):
    c = _control_points([t1, t2], [n1, n2]) * length
    theta = control_angles(c)
    phi = auxiliary_angle(c)[0]
    tau1 = tau_next(tau, np.cos(theta[0]))
    tau2 = tau_next(tau1, np.cos(theta[1]))
    joints = np.array(
        [c[0] + tau * (c[1] - c[0]), c[1] + tau1 * (c[2] - c[1]), c[2] + tau2 * (c[3] - c[2])]
    )
    direct = planning_angles_from_joints(joints)[0]  # Eq. (14) from the joint points
    # Where C_{i+2}C_{i+3} projects onto the line C_{i+1}C_{i+2} (sin phi = |cos theta_{i+1}|),
    # sin(psi_1) is the root of a vanishing difference and carries sqrt(eps) of rounding.
    edge = abs(np.sin(phi) ** 2 - np.cos(theta[1]) ** 2) < 1e-6
    error = abs(planning_angle(tau, theta[0], theta[1], phi) - direct)
    assert error < (1e-7 if edge else 1e-9)


@given(st.floats(0.05, 0.94), st.floats(0.05, 0.5), st.floats(0.05, 0.5), vec, vec)
def test_analytic_derivatives_match_finite_differences(tau, t1, t2, n1, n2):
    c = _control_points([t1, t2], [n1, n2])
    theta, phi = control_angles(c), auxiliary_angle(c)[0]
    assume(0.05 < phi < np.pi - 0.05)
    g = planning_angle_jet(tau, theta[0], theta[1], phi)
    assume(g.v > 0.01)

    def f(x):
        return planning_angle(x, theta[0], theta[1], phi)

    # gamma(tau) has a corner at gamma = 0, so its n-th derivative grows like gamma^(1 - n):
    # the steps follow the local scale of gamma (its distance to the corner, its curvature),
    # and Richardson extrapolation cancels the h^2 error of the central differences.
    scale = min(1.0, g.v / abs(g.d1), np.sqrt(g.v / abs(g.d2)))

    def richardson(diff, h):
        return (4.0 * diff(h / 2) - diff(h)) / 3.0

    d1 = richardson(lambda h: (f(tau + h) - f(tau - h)) / (2 * h), 0.02 * scale)
    d2 = richardson(lambda h: (f(tau + h) - 2 * f(tau) + f(tau - h)) / h**2, 0.1 * scale)
    assert abs(d1 - g.d1) < 1e-6 * max(1.0, abs(g.d1))
    assert abs(d2 - g.d2) < 1e-4 * max(1.0, abs(g.d2))


@given(st.floats(0.05, 0.94), st.floats(0.05, 0.5), st.floats(0.05, 0.5), st.booleans())
def test_derivatives_where_the_projected_line_lies_along_the_middle_line(tau, t1, t2, far):
    """sin phi = |cos theta_{i+1}|: psi_1 is 0 or pi, and gamma must still be smooth in tau."""
    theta_i, theta_next = np.pi - t1, np.pi - t2
    phi = np.arcsin(abs(np.cos(theta_next)))
    phi = np.pi - phi if far else phi
    g = planning_angle_jet(tau, theta_i, theta_next, phi)
    assume(g.v > 0.01)

    def f(x):
        return planning_angle(x, theta_i, theta_next, phi)

    h = 1e-3 * min(1.0, g.v / abs(g.d1))
    d1 = (4.0 * (f(tau + h / 2) - f(tau - h / 2)) / h - (f(tau + h) - f(tau - h)) / (2 * h)) / 3
    assert abs(d1 - g.d1) < 1e-6 * max(1.0, abs(g.d1))


def test_rates_follow_the_chain_rule():
    c = _control_points([0.3, 0.4], [(0, 1, 0), (0, 0.3, 1)], check=bool)
    theta, phi = control_angles(c), auxiliary_angle(c)[0]
    t = np.linspace(0, 1, 2001)
    tau = 0.2 + 0.5 * t**2  # tau(t), so tau-dot = t, tau-ddot = 1
    g = planning_angle(tau, theta[0], theta[1], phi)
    gd, gdd = planning_angle_rates(tau, t, np.ones_like(t), theta[0], theta[1], phi)
    dt = t[1] - t[0]
    assert np.allclose(np.gradient(g, dt)[5:-5], gd[5:-5], atol=1e-5)
    assert np.allclose(np.gradient(np.gradient(g, dt), dt)[10:-10], gdd[10:-10], atol=1e-3)


def test_collinear_control_points_give_phi_a_right_angle():
    c = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [2.0 + np.cos(0.3), np.sin(0.3), 0]])
    phi = auxiliary_angle(c)[0]
    assert phi == np.pi / 2
    theta = control_angles(c)
    for tau in (0.0, 0.3, 0.9):
        tau1 = tau_next(tau, np.cos(theta[0]))
        tau2 = tau_next(tau1, np.cos(theta[1]))
        joints = np.array(
            [c[0] + tau * (c[1] - c[0]), c[1] + tau1 * (c[2] - c[1]), c[2] + tau2 * (c[3] - c[2])]
        )
        direct = planning_angles_from_joints(joints)[0]
        assert abs(planning_angle(tau, theta[0], theta[1], phi) - direct) < 1e-9
