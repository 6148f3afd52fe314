"""Editing a symbolic model: transform or replace rings and sheets.

Every function returns a *new* `Model` (deep copy); the input is never
mutated.  A sheet is addressed by ``(kind, axis, index)``: ``kind`` is
``"view"`` (``index`` ignored, 0) or ``"slice"`` (``index`` 0..K_a-1 in the
stack along ``axis``); ``axis`` is 0/1/2 or "x"/"y"/"z", and a view can also
be named "side"/"front"/"top".

Coordinates.  Transforms take ``coords="world"`` (default: in-plane world
coordinates, e.g. (y, z) for a side view or an x slice) or
``"normalized"`` (the model's own coordinates).  Since the model transform
is a uniform scale plus a translation, a world affine map ``x -> A x + t``
is the normalized map ``q -> A q + (A c + t - c) / s`` with ``c`` the
in-plane centre and ``s`` the scale.  For a model built with
``Params(frame="pca")`` "world" means the model frame (``p @ rotation.T``,
see `Model`): its planes are along the principal axes, not the world's.

Orientation.  A map with negative determinant (a mirror) reverses every
ring it maps so outer rings stay counter-clockwise and holes clockwise
(SPEC 2); otherwise the field would flip sign.

Locality (what an edit can change, exactly):

* slice ``i`` of axis ``a`` enters the field only through ``B_{i+1}(w)``
  (1-based PSPS index), supported on ``(m_i - h, m_{i+1} + h)``, i.e.
  ``|w - alpha_i| < Delta / 2 + h``; outside that slab the field is
  unchanged bit for bit, in every consensus mode;
* a view enters every mode except ``"intersection"`` (there a view edit
  changes nothing at all); in "hull" and "vote" it changes the field only
  through the view value, and an edge of the old or new rings leaves a plane
  point ``(u, v)`` untouched, bit for bit, where its window is 0 (``u``
  outside the edge's u-span widened by ``delta``) or its ``H(d / delta)`` is
  0 (``d <= -delta``: the point lies ``delta`` above the edge's line).
  Where every reaching edge has ``H = 1`` (points below the rings) the
  windows telescope to 0: unchanged up to rounding.  Everything else, the
  prism over the edited rings, may change.
"""

from __future__ import annotations

import copy

import numpy as np

from ..errors import NeusogaError
from ..model import AXIS_NAMES, VIEW_NAMES, Model, Sheet, load_model, save_model
from ..reference.psps import PLANE_AXES
from ..rings import area_centroid, signed_area

__all__ = [
    "add_ring",
    "copy_model",
    "edit_file",
    "get_sheet",
    "remove_ring",
    "replace_ring",
    "replace_sheet",
    "slice_support",
    "transform",
]


def copy_model(model: Model) -> Model:
    """A deep copy: editing it never touches ``model``."""
    return copy.deepcopy(model)


def _axis(kind: str, axis) -> int:
    if isinstance(axis, str):
        key = axis.lower()
        if key in AXIS_NAMES:
            return AXIS_NAMES.index(key)
        if kind == "view" and key in VIEW_NAMES:
            return VIEW_NAMES.index(key)
        raise NeusogaError(f"unknown axis {axis!r}; use 0, 1, 2, x, y, z (or side, front, top)")
    if axis not in (0, 1, 2) or isinstance(axis, bool):
        raise NeusogaError(f"axis must be 0, 1 or 2, got {axis!r}")
    return int(axis)


def _locate(model: Model, kind: str, axis, index: int) -> tuple[str, int, int]:
    if kind not in ("view", "slice"):
        raise NeusogaError(f"sheet kind must be 'view' or 'slice', got {kind!r}")
    a = _axis(kind, axis)
    if kind == "view":
        return kind, a, 0
    K = len(model.stacks[a].sheets)
    if not isinstance(index, (int, np.integer)) or not 0 <= index < K:
        raise NeusogaError(
            f"slice index {index!r} out of range: the {AXIS_NAMES[a]} stack has "
            f"{K} slices (0..{K - 1})"
        )
    return kind, a, int(index)


def get_sheet(model: Model, kind: str, axis, index: int = 0) -> Sheet:
    """The sheet at ``(kind, axis, index)`` (the model's own object: do not mutate)."""
    kind, a, i = _locate(model, kind, axis, index)
    return model.views[a] if kind == "view" else model.stacks[a].sheets[i]


def _set_sheet(model: Model, kind: str, a: int, i: int, sheet: Sheet) -> None:
    if kind == "view":
        model.views[a] = sheet
    else:
        model.stacks[a].sheets[i] = sheet


def _check_ring(ring) -> np.ndarray:
    r = np.asarray(ring, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 2 or len(r) < 3:
        raise NeusogaError(
            f"a ring must be an (m >= 3, 2) array of (u, v) vertices, got shape {r.shape}"
        )
    if not np.all(np.isfinite(r)):
        raise NeusogaError("a ring has a NaN or infinite vertex")
    return r.copy()


def _to_norm_ring(model: Model, a: int, ring: np.ndarray, coords: str) -> np.ndarray:
    if coords == "normalized":
        return ring
    if coords != "world":
        raise NeusogaError(f"coords must be 'world' or 'normalized', got {coords!r}")
    c = model.center[list(PLANE_AXES[a])]
    return (ring - c) / model.scale


def _record(model: Model, what: str) -> None:
    model.metadata = dict(model.metadata)
    model.metadata["edits"] = [*model.metadata.get("edits", []), what]


def _where(kind: str, a: int, i: int) -> str:
    return f"view {VIEW_NAMES[a]}" if kind == "view" else f"slice {AXIS_NAMES[a]}[{i}]"


def replace_sheet(
    model: Model, kind: str, axis, rings, index: int = 0, *, coords: str = "world"
) -> Model:
    """A copy with the sheet at ``(kind, axis, index)`` replaced by ``rings``.

    Parameters
    ----------
    rings : Sheet or sequence of (m, 2) float
        Oriented rings (outer CCW, holes CW), in ``coords`` coordinates;
        an empty sequence empties the sheet.
    """
    kind, a, i = _locate(model, kind, axis, index)
    if isinstance(rings, Sheet):
        rings = rings.rings
    new_rings = [_to_norm_ring(model, a, _check_ring(r), coords) for r in rings]
    out = copy_model(model)
    _set_sheet(out, kind, a, i, Sheet(new_rings))
    _record(out, f"replace {_where(kind, a, i)} ({len(new_rings)} rings)")
    return out


def replace_ring(
    model: Model, kind: str, axis, index: int, ring_index: int, ring, *, coords: str = "world"
) -> Model:
    """A copy with one ring of one sheet replaced by ``ring`` ((m, 2), in ``coords``)."""
    kind, a, i = _locate(model, kind, axis, index)
    sheet = get_sheet(model, kind, a, i)
    _check_ring_index(sheet, ring_index, kind, a, i)
    r = _to_norm_ring(model, a, _check_ring(ring), coords)
    out = copy_model(model)
    rings = [x.copy() for x in sheet.rings]
    rings[ring_index] = r
    _set_sheet(out, kind, a, i, Sheet(rings))
    _record(out, f"replace ring {ring_index} of {_where(kind, a, i)}")
    return out


def add_ring(model: Model, kind: str, axis, index: int, ring, *, coords: str = "world") -> Model:
    """A copy with ``ring`` appended to a sheet (CCW adds material, CW cuts a hole)."""
    kind, a, i = _locate(model, kind, axis, index)
    sheet = get_sheet(model, kind, a, i)
    r = _to_norm_ring(model, a, _check_ring(ring), coords)
    out = copy_model(model)
    _set_sheet(out, kind, a, i, Sheet([*(x.copy() for x in sheet.rings), r]))
    _record(out, f"add ring to {_where(kind, a, i)}")
    return out


def remove_ring(model: Model, kind: str, axis, index: int, ring_index: int) -> Model:
    """A copy with one ring of a sheet removed."""
    kind, a, i = _locate(model, kind, axis, index)
    sheet = get_sheet(model, kind, a, i)
    _check_ring_index(sheet, ring_index, kind, a, i)
    out = copy_model(model)
    _set_sheet(
        out, kind, a, i, Sheet([x.copy() for k, x in enumerate(sheet.rings) if k != ring_index])
    )
    _record(out, f"remove ring {ring_index} of {_where(kind, a, i)}")
    return out


def _check_ring_index(sheet: Sheet, k, kind, a, i) -> None:
    if not isinstance(k, (int, np.integer)) or not 0 <= k < len(sheet.rings):
        raise NeusogaError(
            f"ring index {k!r} out of range: {_where(kind, a, i)} has {len(sheet.rings)} rings"
        )


def _affine(matrix=None, translate=None, scale=None) -> tuple[np.ndarray, np.ndarray, bool]:
    """(A (2, 2), t (2,), about_centroid) from exactly one way of giving a map."""
    given = sum(x is not None for x in (matrix, scale))
    if given > 1:
        raise NeusogaError("give either matrix or scale, not both (translate combines with either)")
    A = np.eye(2)
    t = np.zeros(2)
    about = False
    if matrix is not None:
        M = np.asarray(matrix, dtype=np.float64)
        if M.shape == (2, 2):
            A = M
        elif M.shape in ((2, 3), (3, 3)):
            if M.shape == (3, 3) and not np.allclose(M[2], [0, 0, 1]):
                raise NeusogaError("a 3x3 matrix must be affine (last row 0 0 1)")
            A, t = M[:2, :2], M[:2, 2].copy()
        else:
            raise NeusogaError(f"matrix must be 2x2, 2x3 or 3x3, got shape {M.shape}")
    if scale is not None:
        sc = np.broadcast_to(np.asarray(scale, dtype=np.float64), (2,))
        A = np.diag(sc)
        about = True
    if translate is not None:
        tr = np.asarray(translate, dtype=np.float64).reshape(-1)
        if tr.shape != (2,):
            raise NeusogaError(f"translate needs 2 in-plane values (du, dv), got {tr.shape[0]}")
        t = t + tr
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(t))):
        raise NeusogaError("the transform has NaN or infinite entries")
    if abs(np.linalg.det(A)) < 1e-12:
        raise NeusogaError("the transform is singular (determinant 0): it would flatten the rings")
    return A, t, about


def transform(
    model: Model,
    kind: str,
    axis,
    index: int = 0,
    *,
    matrix=None,
    translate=None,
    scale=None,
    ring: int | None = None,
    coords: str = "world",
) -> Model:
    """A copy with a 2D affine map applied to a sheet (or to one of its rings).

    Parameters
    ----------
    matrix : (2, 2), (2, 3) or (3, 3) float, optional
        ``x -> A x + t`` in ``coords`` coordinates of the plane (about the origin).
    translate : (2,) float, optional
        Added after ``matrix`` / ``scale``.
    scale : float or (2,) float, optional
        Scale about the area centroid of the sheet (or of the ring).
    ring : int, optional
        Transform only this ring (its own centroid for ``scale``).
    """
    kind, a, i = _locate(model, kind, axis, index)
    if coords not in ("world", "normalized"):
        raise NeusogaError(f"coords must be 'world' or 'normalized', got {coords!r}")
    A, t, about = _affine(matrix, translate, scale)
    sheet = get_sheet(model, kind, a, i)
    if ring is not None:
        _check_ring_index(sheet, ring, kind, a, i)
    targets = list(range(len(sheet.rings))) if ring is None else [ring]
    rings = [r.copy() for r in sheet.rings]
    if targets:
        # normalized form of the map: q -> A q + t_n
        t_q = t / model.scale if coords == "world" else t  # a shift in normalized units
        if about:
            # x -> A (x - g) + g + t: the centroid g is the same point in both coordinates
            g = area_centroid([rings[k] for k in targets])
            t_n = g - A @ g + t_q
        elif coords == "world":
            c = model.center[list(PLANE_AXES[a])]
            t_n = (A @ c - c) / model.scale + t_q
        else:
            t_n = t_q
        flip = np.linalg.det(A) < 0
        for k in targets:
            r = rings[k] @ A.T + t_n
            rings[k] = r[::-1].copy() if flip else r
    out = copy_model(model)
    _set_sheet(out, kind, a, i, Sheet(rings))
    what = "scale" if about else "transform"
    _record(out, f"{what} {_where(kind, a, i)}" + ("" if ring is None else f" ring {ring}"))
    return out


def slice_support(model: Model, axis, index: int) -> tuple[float, float]:
    """Open interval of ``w`` (normalized) where slice ``index`` can affect the field.

    ``B_{index+1}`` is supported on ``(m_index - h, m_{index+1} + h)`` (SPEC 4).
    """
    _, a, i = _locate(model, "slice", axis, index)
    st = model.stacks[a]
    h = model.params.tau * st.spacing / 2.0
    alpha = st.positions[i]
    return float(alpha - st.spacing / 2.0 - h), float(alpha + st.spacing / 2.0 + h)


def edit_file(src, dst, fn, *args, **kwargs) -> Model:
    """Load ``src``, apply ``fn(model, *args, **kwargs)`` (an edit of this module), save ``dst``."""
    model = fn(load_model(src), *args, **kwargs)
    save_model(model, dst)
    return model


def ring_orientation_ok(model: Model) -> list[str]:
    """Sheets whose rings do not look like outer CCW rings with CW holes (a hint, not a rule)."""
    bad = []
    for kind, a, i, sheet in model.all_sheets():
        if sheet.rings and sum(signed_area(r) for r in sheet.rings) < 0:
            bad.append(_where(kind, a, i))
    return bad
