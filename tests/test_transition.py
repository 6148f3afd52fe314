"""H(s, n): closed form vs the seed's recursion, symmetry, monotonicity, smoothness."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neusoga_warp.reference import H
from neusoga_warp.reference.transition import H_recursive


@pytest.mark.parametrize("n", range(1, 9))
def test_closed_form_matches_recursion(n):
    # SPEC 1: the recursion is the oracle, exact agreement to 1e-12
    s = np.concatenate([np.linspace(-1.3, 1.3, 261), [-1.0, 1.0, 0.0]])
    rec = np.array([H_recursive(x, n) for x in s])
    np.testing.assert_allclose(H(s, n), rec, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n", range(1, 9))
def test_endpoints_symmetry_monotone(n):
    s = np.linspace(-2, 2, 4001)
    h = H(s, n)
    np.testing.assert_array_equal(h[s <= -1], 0.0)
    np.testing.assert_array_equal(h[s >= 1], 1.0)
    np.testing.assert_allclose(H(-s, n), 1.0 - h, rtol=0, atol=1e-15)
    assert np.all(np.diff(h) >= -1e-15), "H must be monotone"
    assert H(0.0, n) == pytest.approx(0.5, abs=1e-15)


@pytest.mark.parametrize("n", range(2, 9))
def test_continuity_order_at_knots(n):
    """H is C^(n-1): one-sided finite-difference derivatives of every order k <= n-1
    agree at each knot s_j = -1 + 2 j / n (the junctions of the polynomial pieces).

    Differences are taken in t = n (s + 1) / 2 (knots at integers, pieces of unit
    width) with steps 0.02 and 0.01, Richardson-extrapolated, for k <= min(n-1, 4):
    beyond 4th differences the float64 rounding noise (2^k eps / step^k) of the
    evaluated H swamps the comparison, so orders 5..7 (n >= 6) are not checked
    this way.  Tolerance: 5% of the derivative's scale, far below the O(1) jump
    that a function only C^(k-1) shows (test_degree_n_derivative_jumps_at_a_knot)."""

    def one_sided(s0, order, step, sign):
        h = step * 2.0 / n  # in s units
        vals = H(s0 + sign * h * np.arange(order + 1), n)
        return sign**order * np.diff(vals, order)[0] / step**order

    for order in range(1, min(n, 5)):
        step = 0.02
        for j in range(n + 1):
            s0 = -1.0 + 2.0 * j / n
            # Richardson extrapolation: removes the O(step) error of one-sided differences
            d = {
                sg: 2 * one_sided(s0, order, step / 2, sg) - one_sided(s0, order, step, sg)
                for sg in (1, -1)
            }
            scale = max(1.0, abs(d[1]), abs(d[-1]))
            assert abs(d[1] - d[-1]) <= 5e-2 * scale, (n, order, j, d)


def test_degree_n_derivative_jumps_at_a_knot():
    """The n-th derivative is discontinuous at some knot (so C^(n-1) is sharp), n = 2."""
    h = 1e-4
    s0 = -1.0
    d2_right = (H(s0 + 2 * h, 2) - 2 * H(s0 + h, 2) + H(s0, 2)) / h**2
    d2_left = (H(s0, 2) - 2 * H(s0 - h, 2) + H(s0 - 2 * h, 2)) / h**2
    assert d2_left == pytest.approx(0.0, abs=1e-9)
    assert d2_right == pytest.approx(1.0, rel=1e-3)  # H(s,2) = (s+1)^2/2 near -1


@pytest.mark.parametrize("bad", [0, 9, 2.5, -1, True])
def test_bad_order(bad):
    with pytest.raises(ValueError, match="smoothness order"):
        H(0.0, bad)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.integers(1, 8))
def test_range(s, n):
    v = float(H(s, n))
    assert 0.0 <= v <= 1.0
