"""CSG inequalities and PSPS basis properties (SPEC 3, 4), by property-based tests."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neusoga_warp import reference as ref
from neusoga_warp.model import Sheet, Stack

fields_ = st.floats(-2, 3, allow_nan=False)
radius = st.floats(1e-3, 1.0)


@settings(max_examples=500, deadline=None)
@given(fields_, fields_, fields_, radius)
def test_soft_ops_bounds(a, b, c, eps):
    # S_abs >= |d| => softMin <= min and softMax >= max (tolerance: float64 rounding)
    assert float(ref.s_abs(a - b, eps)) >= abs(a - b) - 1e-12
    assert float(ref.soft_min(a, b, eps)) <= min(a, b) + 1e-12
    assert float(ref.soft_max(a, b, eps)) >= max(a, b) - 1e-12
    # blending only within eps of the kink: exactly min / max farther away
    if abs(a - b) >= eps:
        assert float(ref.soft_min(a, b, eps)) == pytest.approx(min(a, b), abs=1e-12)
    med = float(ref.soft_median(a, b, c, eps))
    assert np.isfinite(med)


def test_s_abs_is_c1_at_radius():
    a = 0.2
    for d0 in (a, -a):
        h = 1e-7
        left, mid, right = ref.s_abs([d0 - h, d0, d0 + h], a)
        assert mid == pytest.approx(abs(d0), abs=1e-15)
        np.testing.assert_allclose((right - left) / (2 * h), np.sign(d0), atol=1e-6)


def test_soft_median_is_a_vote():
    # far from the blend radius the soft median equals the plain median
    # (all pairwise differences of the intermediate values are >= 0.1 > eps)
    A, B, C = np.array([0.9, 0.1, 0.8]), np.array([0.7, 0.8, 0.2]), np.array([0.2, 0.3, 0.5])
    np.testing.assert_allclose(ref.soft_median(A, B, C, 0.05), [0.7, 0.3, 0.5], atol=1e-12)


def test_complement():
    np.testing.assert_array_equal(ref.complement([0.0, 0.25, 1.0]), [1.0, 0.75, 0.0])


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 12),
    st.floats(0.01, 0.5),
    st.floats(-1, 1),
    st.floats(0.05, 1.0),
    st.integers(1, 8),
    st.lists(st.floats(-3, 3), min_size=1, max_size=20),
)
def test_psps_partition_of_unity(K, spacing, first, tau, n, ws):
    pos = first + spacing * np.arange(K)
    B = ref.psps_weights(np.array(ws), pos, spacing, tau=tau, n=n)
    assert B.shape == (len(ws), K + 2)
    assert np.all(B >= -1e-15)
    np.testing.assert_allclose(B.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.all((B > 0).sum(axis=1) <= 2)  # SPEC 4: at most two non-zero with tau <= 1


def test_psps_plateau_and_caps():
    pos = np.array([0.0, 0.1, 0.2])
    B = ref.psps_weights(np.array([0.0, 0.1, 0.2, -0.3, 0.5]), pos, 0.1, tau=0.5, n=2)
    # at a slice position with tau < 1 the basis is exactly that slice's (plateau)
    np.testing.assert_array_equal(B[:3, 1:4], np.eye(3))
    np.testing.assert_array_equal(B[3], [1, 0, 0, 0, 0])  # below: the empty cap
    np.testing.assert_array_equal(B[4], [0, 0, 0, 0, 1])  # above: the empty cap


def test_stack_field_reproduces_slices_on_plateau():
    square = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    st_ = Stack(
        axis=2, positions=[0.0, 0.1], spacing=0.1, sheets=[Sheet([square]), Sheet([square * 0.5])]
    )
    pts = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [0.4, 0.0, 0.1], [0.0, 0.0, 0.05]])
    f = ref.stack_field(st_, pts, delta=0.01, n=2, tau=0.5)
    # slice 1 at w=0: inside; slice 2 at w=0.1 is half size: (0.4, 0) outside
    # w=0.05 is the knot: mean of both slices at (0,0) = 1
    np.testing.assert_allclose(f, [1.0, 1.0, 0.0, 1.0], atol=1e-12)
