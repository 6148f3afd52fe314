"""Shape-preserving CSG operators (SPEC section 3)."""

from __future__ import annotations

import numpy as np


def s_abs(d, a: float) -> np.ndarray:
    """Smoothed |d|: a cubic inside |d| < a, exactly |d| outside; S_abs >= |d|."""
    d = np.asarray(d, dtype=np.float64)
    ad = np.abs(d)
    return np.where(ad < a, d * d / a - ad**3 / (3.0 * a * a) + a / 3.0, ad)


def soft_min(A, B, a: float) -> np.ndarray:
    """Intersection: (A + B - S_abs(A - B, a)) / 2, never above min(A, B)."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    return (A + B - s_abs(A - B, a)) / 2.0


def soft_max(A, B, a: float) -> np.ndarray:
    """Union: (A + B + S_abs(A - B, a)) / 2, never below max(A, B)."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    return (A + B + s_abs(A - B, a)) / 2.0


def complement(A) -> np.ndarray:
    """Complement of a field living in [0, 1]: 1 - A."""
    return 1.0 - np.asarray(A, dtype=np.float64)


def soft_median(A, B, C, a: float) -> np.ndarray:
    """softMax(softMin(A, B), softMin(softMax(A, B), C)): a smooth 2-of-3 vote."""
    return soft_max(soft_min(A, B, a), soft_min(soft_max(A, B, a), C, a), a)
