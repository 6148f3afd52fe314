"""SPEC 6.1: centre and scale the cloud into [-1/1.1, 1/1.1]^3 inside the domain [-1, 1]^3."""

from __future__ import annotations

import numpy as np

MARGIN = 1.1


def normalize(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Return ``(q, c, s)`` with ``q = (p - c) / s``.

    ``c = (min + max) / 2``, ``s = 1.1 * max((max - min) / 2)``.

    Parameters
    ----------
    points : (n, 3) float, validated (finite, non-degenerate)

    Returns
    -------
    q : (n, 3) float64, c : (3,) float64, s : float
    """
    p = np.asarray(points, dtype=np.float64)
    # column by column (a reduction along axis 0 of an (n, 3) array is ~3x slower)
    lo = np.array([p[:, k].min() for k in range(p.shape[1])])
    hi = np.array([p[:, k].max() for k in range(p.shape[1])])
    c = (lo + hi) / 2.0
    s = MARGIN * float(np.max((hi - lo) / 2.0))
    q = p - c  # one (n, 3) array, divided in place: the same values as (p - c) / s
    q /= s
    return q, c, s


def pca_frame(points: np.ndarray) -> np.ndarray:
    """Rotation ``R`` (3, 3) whose rows are the cloud's principal axes (``Params.frame="pca"``).

    Convention (deterministic for a given cloud):

    * the rows are eigenvectors of the covariance of the points (about their
      mean, ``numpy.linalg.eigh``), in order of decreasing variance: frame
      axis x is the direction of largest spread, z of least;
    * rows 0 and 1 are signed so that their entry of largest magnitude is
      positive (the first such entry on an exact tie);
    * row 2 is ``row0 x row1``, so ``det R = +1`` (a proper rotation; its
      sign is not free).

    The frame coordinates of a point are ``p @ R.T``.  A sign from the entry
    of largest magnitude (rather than, say, the skew) does not flip between
    two samplings of a symmetric object.
    """
    p = np.asarray(points, dtype=np.float64)
    d = p - p.mean(axis=0)
    cov = d.T @ d / max(len(p), 1)
    w, v = np.linalg.eigh(cov)  # ascending eigenvalues, eigenvectors in columns
    axes = v[:, np.argsort(-w, kind="stable")].T.copy()
    for k in (0, 1):
        if axes[k, np.argmax(np.abs(axes[k]))] < 0:
            axes[k] = -axes[k]
    # eigh's vectors are orthonormal to ~1e-16; one Gram-Schmidt pass keeps them so
    axes[0] /= np.linalg.norm(axes[0])
    axes[1] -= axes[0] * (axes[0] @ axes[1])
    axes[1] /= np.linalg.norm(axes[1])
    axes[2] = np.cross(axes[0], axes[1])
    return axes
