"""The equivalent joint planning angle of Section III-B, Eqs. (12)-(21).

gamma_i is the angle between links J_i J_{i+1} and J_{i+1} J_{i+2} (Eq. 14;
NOTES: Eq. 10 as printed is garbled). Eqs. (15)-(20) give it from the four
control parameters (tau_i, theta_i, theta_{i+1}, phi_i) alone, which is what
lets R-SCP reason about angle limits without joint points. The derivatives
that Eq. (21) needs are computed exactly by carrying a second-order jet
(value, d/dtau, d2/dtau2) through the same formulas.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scdm.tolerances import DEGENERATE_RTOL


@dataclasses.dataclass(frozen=True)
class Jet:
    """A value with its first and second derivative with respect to tau_i."""

    v: np.ndarray
    d1: np.ndarray
    d2: np.ndarray

    # Make numpy defer to Jet's reflected operators (ndarray * Jet -> Jet.__rmul__).
    __array_ufunc__ = None

    @staticmethod
    def const(x: np.ndarray | float) -> Jet:
        x = np.asarray(x, dtype=float)
        return Jet(x, np.zeros_like(x), np.zeros_like(x))

    @staticmethod
    def variable(x: np.ndarray | float) -> Jet:
        x = np.asarray(x, dtype=float)
        return Jet(x, np.ones_like(x), np.zeros_like(x))

    def __add__(self, o: Jet | float) -> Jet:
        o = _jet(o)
        return Jet(self.v + o.v, self.d1 + o.d1, self.d2 + o.d2)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.v, -self.d1, -self.d2)

    def __sub__(self, o: Jet | float) -> Jet:
        return self + (-_jet(o))

    def __rsub__(self, o: Jet | float) -> Jet:
        return _jet(o) - self

    def __mul__(self, o: Jet | float) -> Jet:
        o = _jet(o)
        return Jet(
            self.v * o.v,
            self.d1 * o.v + self.v * o.d1,
            self.d2 * o.v + 2.0 * self.d1 * o.d1 + self.v * o.d2,
        )

    __rmul__ = __mul__

    def __truediv__(self, o: Jet | float) -> Jet:
        return self * _jet(o).reciprocal()

    def reciprocal(self) -> Jet:
        r = 1.0 / self.v
        return Jet(r, -self.d1 * r * r, (2.0 * self.d1 * self.d1 * r - self.d2) * r * r)

    def apply(self, f: np.ndarray, f1: np.ndarray, f2: np.ndarray) -> Jet:
        """Chain rule for a scalar function with value f, derivatives f1, f2 at self.v.

        The value never depends on the derivatives, so a singular derivative
        (at the edge of a function's domain) leaves the value intact.
        """
        with np.errstate(invalid="ignore", over="ignore"):
            return Jet(f, f1 * self.d1, f2 * self.d1 * self.d1 + f1 * self.d2)


def _jet(x: Jet | float | np.ndarray) -> Jet:
    return x if isinstance(x, Jet) else Jet.const(x)


def jsqrt(x: Jet) -> Jet:
    r = np.sqrt(np.maximum(x.v, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return x.apply(r, 0.5 / r, -0.25 / (r * r * r))


def jarccos(x: Jet) -> Jet:
    v = np.clip(x.v, -1.0, 1.0)
    s = np.sqrt(1.0 - v * v)
    with np.errstate(divide="ignore", invalid="ignore"):
        return x.apply(np.arccos(v), -1.0 / s, -v / (s * s * s))


def _tau_next(tau: Jet, cos_theta: np.ndarray) -> Jet:
    """Eq. (7) on jets."""
    a = (1.0 - tau) * cos_theta
    return a + jsqrt(2.0 * tau - tau * tau + a * a)


def planning_angle_jet(
    tau: np.ndarray | float,
    theta_i: np.ndarray | float,
    theta_next: np.ndarray | float,
    phi: np.ndarray | float,
    *,
    link_length: float = 1.0,
) -> Jet:
    """gamma_i = f(tau_i | theta_i, theta_{i+1}, phi_i) with its tau-derivatives, Eqs. (12)-(20).

    Args:
        tau: tau_i, where J_i sits on control line C_i C_{i+1}.
        theta_i: control angle at C_{i+1} with the case split of Eq. (5);
            theta_i <= pi means the plane normals n_i, n_{i+1} oppose, so the
            projection of C_{i+2}C_{i+3} falls on the far side of line
            C_{i+1}C_{i+2} from J_i and the angles of Eq. (16) add.
        theta_next: control angle at C_{i+2} (only its cosine matters).
        phi: auxiliary angle of Eq. (13) in [0, pi].
        link_length: L (gamma does not depend on it; kept for clarity).

    Returns:
        A :class:`Jet` of gamma_i (radians) and d gamma/d tau, d2 gamma/d tau2.
    """
    big_l = float(link_length)
    t = Jet.variable(tau)
    ci, cn = np.cos(theta_i), np.cos(theta_next)
    sin_phi, cos_phi = np.sin(phi), np.cos(phi)
    t1 = _tau_next(t, ci)
    t2 = _tau_next(t1, cn)  # tau_{i+2} by Eq. (7), twice
    a = (1.0 - t) * big_l  # |J_i C_{i+1}|
    jc2_sq = a * a + big_l**2 - 2.0 * big_l * a * ci  # Eq. (17)
    jc2 = jsqrt(jc2_sq)
    cos_psi2 = (big_l**2 + jc2_sq - a * a) / (2.0 * big_l * jc2)  # Eq. (18)
    # sin(psi_2) by the law of sines in the same triangle: smooth where arccos is not.
    sin_psi2 = a * np.sqrt(1.0 - ci * ci) / jc2
    b = t2 * big_l  # |C_{i+2} J_{i+2}|
    cos_psi1 = _cos_psi1(cn, sin_phi)  # Eq. (19)
    sin_psi1 = np.sqrt(np.maximum(0.0, 1.0 - cos_psi1 * cos_psi1))
    sign = np.where(np.asarray(theta_i) <= np.pi, 1.0, -1.0)
    cos_psi = cos_psi1 * cos_psi2 - sign * sin_psi1 * sin_psi2  # Eq. (16), both cases
    b_in, b_out = b * sin_phi, b * cos_phi
    jjp_sq = jc2_sq + b_in * b_in - 2.0 * jc2 * b_in * cos_psi  # Eq. (16)
    jj2_sq = jjp_sq + b_out * b_out  # Eq. (15)
    return np.pi - jarccos((2.0 * big_l**2 - jj2_sq) / (2.0 * big_l**2))  # Eq. (14)


def _cos_psi1(cos_theta_next: np.ndarray, sin_phi: np.ndarray) -> np.ndarray:
    """cos(psi_1) of Eq. (19), in the closed form the law of cosines reduces it to.

    psi_1 is the angle at C_{i+2} between C_{i+2}C_{i+1} and the projection of
    the line C_{i+2}C_{i+3} on the plane of C_i, C_{i+1}, C_{i+2}: J'_{i+2}
    only moves along that fixed projected line, so psi_1 does not depend on
    tau_i and its derivatives are zero. Eq. (19) as printed,
    (L^2 + b^2 - |C_{i+1}J'_{i+2}|^2) / (2 L b sin phi), is, with Eq. (20)'s
    |C_{i+1}J'_{i+2}|^2 = L^2 + b^2 - 2 L b cos theta_{i+1}, exactly
    cos theta_{i+1} / sin phi. Evaluating it as printed subtracts nearly equal
    squares that depend on tau, and where the projection lies along
    C_{i+1}C_{i+2} (sin phi = |cos theta_{i+1}|, so |cos psi_1| = 1) the rounding
    becomes a tau-dependent sin(psi_1) of order sqrt(eps), which no derivative
    of the (constant) psi_1 can follow. Where sin phi = 0 the projection is a
    point and psi_1 does not matter (it is multiplied by b sin phi = 0 in Eq. 16).
    """
    safe = np.abs(sin_phi) > DEGENERATE_RTOL
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.asarray(cos_theta_next) / sin_phi
    return np.where(safe, np.clip(cos, -1.0, 1.0), 1.0)


def planning_angle(
    tau: np.ndarray | float,
    theta_i: np.ndarray | float,
    theta_next: np.ndarray | float,
    phi: np.ndarray | float,
) -> np.ndarray:
    """gamma_i from the control parameters (Eq. 12), radians."""
    return planning_angle_jet(tau, theta_i, theta_next, phi).v


def planning_angle_rates(
    tau: np.ndarray,
    tau_dot: np.ndarray,
    tau_ddot: np.ndarray,
    theta_i: np.ndarray | float,
    theta_next: np.ndarray | float,
    phi: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """gamma-dot and gamma-ddot for a moving tau_i, Eq. (21).

    Eq. (21) prints gamma-ddot as f'' * tau-ddot; the chain rule gives
    f'' tau-dot^2 + f' tau-ddot, which is what this returns.
    """
    g = planning_angle_jet(tau, theta_i, theta_next, phi)
    return g.d1 * tau_dot, g.d2 * tau_dot * tau_dot + g.d1 * tau_ddot


def auxiliary_angle(points: np.ndarray) -> np.ndarray:
    """phi_i of Eq. (13) for every run of four control points in (..., K, 3) -> (..., K - 3)."""
    lines = points[..., 1:, :] - points[..., :-1, :]
    normal = np.cross(lines[..., :-2, :], lines[..., 1:-1, :])
    nxt = lines[..., 2:, :]
    norm = np.linalg.norm(normal, axis=-1)
    flat = norm <= DEGENERATE_RTOL * np.linalg.norm(lines[..., :-2, :], axis=-1) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("...i,...i->...", nxt, normal) / (np.linalg.norm(nxt, axis=-1) * norm)
    # Collinear C_i, C_{i+1}, C_{i+2} span no plane; any plane through the line will
    # do, and one containing C_{i+2}C_{i+3} gives phi = pi / 2.
    return np.where(flat, np.pi / 2, np.arccos(np.clip(cos, -1.0, 1.0)))


def planning_angles_from_joints(joints: np.ndarray) -> np.ndarray:
    """gamma at every interior joint from joint points (Eq. 14): (..., N+1, 3) -> (..., N-1)."""
    links = joints[..., 1:, :] - joints[..., :-1, :]
    ax, ay, az = links[..., :-1, 0], links[..., :-1, 1], links[..., :-1, 2]
    bx, by, bz = links[..., 1:, 0], links[..., 1:, 1], links[..., 1:, 2]
    # a x b and a . b by components: np.cross and the norm's reduction were most of the cost.
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    # atan2 of |a x b| and a . b keeps full precision for small angles, unlike arccos.
    return np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), ax * bx + ay * by + az * bz)
