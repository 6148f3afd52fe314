"""Consensus of views and per-axis volumes (SPEC section 7)."""

from __future__ import annotations

import numpy as np

from .csg import soft_median, soft_min

CONSENSUS_MODES = ("hull", "intersection", "vote")
CONSENSUS_CODES = {name: i for i, name in enumerate(CONSENSUS_MODES)}


def check_consensus(mode: str) -> str:
    if mode not in CONSENSUS_MODES:
        raise ValueError(f"consensus must be one of {', '.join(CONSENSUS_MODES)}, got {mode!r}")
    return mode


def proto(f_side, f_front, f_top, eps: float) -> np.ndarray:
    """Phase I visual hull: softMin(softMin(F_top, F_front), F_side)."""
    return soft_min(soft_min(f_top, f_front, eps), f_side, eps)


def consensus(views, volumes, mode: str, eps: float) -> np.ndarray:
    """Final field from the three views and the three per-axis volumes.

    Parameters
    ----------
    views : 3 arrays (side, front, top) = views along x, y, z
    volumes : 3 arrays (F_x, F_y, F_z); ignored by ``"hull"``
    mode : "hull" | "intersection" | "vote"
    """
    check_consensus(mode)
    f_side, f_front, f_top = views
    if mode == "hull":
        return proto(f_side, f_front, f_top, eps)
    fx, fy, fz = volumes
    if mode == "intersection":
        return soft_min(soft_min(fx, fy, eps), fz, eps)
    return soft_min(soft_median(fx, fy, fz, eps), proto(f_side, f_front, f_top, eps), eps)


def consensus_from_parts(parts: dict, mode: str, eps: float) -> np.ndarray:
    """Consensus of the intermediate fields returned by ``evaluate_grid(parts=True)``.

    Lets one evaluation serve every mode: ``parts`` holds ``side, front, top``
    (views) and ``x, y, z`` (axis volumes).
    """
    return consensus(
        [parts[k] for k in ("side", "front", "top")], [parts[k] for k in ("x", "y", "z")], mode, eps
    )
