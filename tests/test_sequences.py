"""Head sliding sequences: the motion request R-SCP time-scales."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm import ScdmError
from scdm.motion.sequences import coil_sequence, head_sequence, uncoil_sequence


@given(
    st.floats(0.0, 3000.0),
    st.floats(0.0, 3000.0),
    st.floats(1.0, 500.0),
    st.sampled_from([0.005, 0.01, 0.02, 0.05]),
)
def test_sequence_moves_at_the_commanded_speed_and_ends_exactly(start, stop, speed, period):
    seq = head_sequence(start=start, stop=stop, speed=speed, period=period)
    h = seq.head_lengths
    assert h[0] == start and h[-1] == stop
    steps = np.diff(h) * (1.0 if stop >= start else -1.0)
    assert (steps >= 0).all()
    assert (steps <= speed * period * (1 + 1e-9)).all()
    # Every step but the last covers exactly speed * period.
    assert np.allclose(steps[:-1], speed * period, rtol=1e-9, atol=1e-9)
    assert len(seq) == math.ceil(abs(stop - start) / (speed * period) * (1 - 1e-12)) + 1
    np.testing.assert_allclose(np.diff(seq.t), period)
    assert seq.direction == int(np.sign(stop - start))


def test_uncoil_and_coil_cover_the_path() -> None:
    up = uncoil_sequence(path_length=1000.0, speed=50.0, period=0.02)
    assert (up.start, up.stop, len(up)) == (0.0, 1000.0, 1001)
    assert up.duration == pytest.approx(20.0)
    down = coil_sequence(path_length=1000.0, speed=50.0, period=0.02)
    assert (down.start, down.stop, down.direction) == (1000.0, 0.0, -1)
    part = coil_sequence(path_length=1000.0, speed=50.0, period=0.02, start=250.0)
    assert (part.start, len(part)) == (250.0, 251)


def test_no_motion_is_one_sample() -> None:
    seq = head_sequence(start=12.5, stop=12.5, speed=10.0, period=0.02)
    assert len(seq) == 1 and seq.duration == 0.0 and seq.direction == 0


@pytest.mark.parametrize(
    ("kwargs", "where"),
    [
        ({"speed": 0.0}, "speed"),
        ({"speed": float("nan")}, "speed"),
        ({"period": -0.02}, "period"),
        ({"start": float("inf")}, "start"),
        ({"stop": 1200.0}, "stop"),
        ({"start": -1.0}, "start"),
    ],
)
def test_bad_requests_name_the_field(kwargs, where) -> None:
    args = {"start": 0.0, "stop": 500.0, "speed": 50.0, "period": 0.02, "path_length": 1000.0}
    args.update(kwargs)
    with pytest.raises(ScdmError) as info:
        head_sequence(**args)
    assert info.value.problems[0].location == where
