"""The forward cable model's running sum (no stagger) against the crossing-by-crossing sum."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm.model.cables import joint_angles_to_cable_lengths
from scdm.scene.cable_geometry import CableGeometry


def _by_crossings(angles: np.ndarray, geometry: CableGeometry) -> np.ndarray:
    """Eq. (1)'s chain, cable by cable: |R(alpha, beta) b - a| summed over the joints it crosses."""
    n = angles.shape[0]
    phi = geometry.hole_angles(n)
    r, h1, h2 = geometry.radius, geometry.h_before, geometry.h_after
    out = np.zeros(3 * n)
    for s in range(n):
        for k in range(3):
            y, z = r * math.cos(phi[s, k]), r * math.sin(phi[s, k])
            for j in range(s + 1):
                alpha, beta = angles[j]
                rz = np.array(
                    [
                        [math.cos(alpha), -math.sin(alpha), 0.0],
                        [math.sin(alpha), math.cos(alpha), 0.0],
                        [0.0, 0.0, 1.0],
                    ]
                )
                ry = np.array(
                    [
                        [math.cos(beta), 0.0, math.sin(beta)],
                        [0.0, 1.0, 0.0],
                        [-math.sin(beta), 0.0, math.cos(beta)],
                    ]
                )
                out[3 * s + k] += np.linalg.norm(rz @ ry @ [h2, y, z] - np.array([-h1, y, z]))
    return out


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 14),
    seed=st.integers(0, 2**31),
    offset=st.floats(-180.0, 180.0),
    stagger=st.sampled_from([0.0, 7.5, -40.0]),
)
def test_lengths_equal_the_crossing_by_crossing_sum(
    n: int, seed: int, offset: float, stagger: float
) -> None:
    geometry = dataclasses.replace(CableGeometry(), offset_deg=offset, stagger_deg=stagger)
    angles = np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 2))
    fast = joint_angles_to_cable_lengths(angles, geometry=geometry)
    np.testing.assert_allclose(fast, _by_crossings(angles, geometry), rtol=0, atol=1e-9)
    batch = joint_angles_to_cable_lengths(np.stack([angles, -angles]), geometry=geometry)
    np.testing.assert_array_equal(batch[0], fast)
