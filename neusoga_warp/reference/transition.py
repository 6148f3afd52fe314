"""Transition function H(s, n) (SPEC section 1)."""

from __future__ import annotations

from math import comb, factorial

import numpy as np

MAX_ORDER = 8


def check_order(n: int) -> int:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or not 1 <= n <= MAX_ORDER:
        raise ValueError(f"smoothness order n must be an integer in 1..{MAX_ORDER}, got {n!r}")
    return int(n)


def _irwin_hall_cdf(t: np.ndarray, n: int) -> np.ndarray:
    """FF(t, n) for 0 <= t <= n/2 by the closed form (alternating sum)."""
    out = np.zeros_like(t)
    for k in range(n // 2 + 1):
        out += (-1) ** k * comb(n, k) * np.maximum(t - k, 0.0) ** n
    return out / factorial(n)


def H(s, n: int = 2) -> np.ndarray:
    """Transition function rising from 0 at s = -1 to 1 at s = +1.

    Parameters
    ----------
    s : array_like float
    n : int, 1..8
        Smoothness order: H is piecewise polynomial of degree n and C^(n-1).

    Returns
    -------
    (same shape as s) float64
    """
    n = check_order(n)
    s = np.asarray(s, dtype=np.float64)
    t = np.clip(n * (s + 1.0) / 2.0, 0.0, float(n))
    lower = t <= n / 2.0
    tp = np.where(lower, t, n - t)  # min(t, n - t), symmetric half
    val = _irwin_hall_cdf(tp, n)
    return np.where(lower, val, 1.0 - val)


def ff_recursive(s: float, n: int) -> float:
    """The seed's recursion FF(s, n) (test oracle only; exponential in n)."""
    if n == 0:
        return 1.0 if s > 0 else (0.5 if s == 0 else 0.0)
    return s / n * ff_recursive(s, n - 1) + (1.0 - s / n) * ff_recursive(s - 1.0, n - 1)


def H_recursive(s: float, n: int) -> float:
    """H(s, n) = FF(n (s + 1) / 2, n) by the recursion (test oracle)."""
    return ff_recursive(n * (s + 1.0) / 2.0, n)
