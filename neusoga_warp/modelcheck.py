"""Everything `model.load_model` reads is checked here first (issue 16).

`read_model_file` returns the parsed JSON document of a model file, or
raises `NeusogaError` with one line naming the file and the first bad field,
e.g. ``model file x.json: stacks[1].positions[0] is NaN``.  Checked:

* the file: a regular file of at most `MAX_BYTES`, UTF-8 text, JSON that
  Python can parse (nesting beyond the parser's recursion limit and integer
  literals over Python's 4,300-digit limit are refused, not raised);
* the document: the format tag, an integer version 1..`FORMAT_VERSION`;
* ``transform``: ``center`` 3 finite numbers, ``|center| <= MAX_WORLD``,
  ``0 < scale <= MAX_WORLD / MAX_COORD`` (so every world point of the model,
  ``center + scale * q``, stays finite), ``rotation`` (optional) a finite 3x3;
* ``params`` an object of known parameters, each valid (`Params.validate`);
* ``views``: 3 objects with distinct ``axis`` 0, 1, 2;
* ``stacks``: 3 objects with distinct ``axis`` 0, 1, 2, ``positions`` a
  non-empty list of finite numbers, strictly increasing, ``spacing`` finite
  and > 0, as many ``sheets`` as positions;
* every ring: a list of at least 3 ``[u, v]`` pairs of finite numbers with
  ``|u|, |v| <= MAX_COORD``, or (format 2) a base64 string of integer pairs
  read with ``rings_encoding`` (``origin``, ``unit`` in (0, 1], ``dtype``
  ``<i2``/``<i4``) to the same bounds;
* ``metadata`` (optional): an object nested at most `MAX_DEPTH` deep.

Coordinates are normalized: the model's domain is ``[-1, 1]^3``, so
`MAX_COORD` = 1e6 is far outside anything a reconstruction or an edit makes,
and far inside what the evaluators' float32/float64 arithmetic can square
and difference without overflow (a ring vertex at 1e308 crashed packed.py).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from .errors import NeusogaError

#: largest model file read (a 256-raster, 64-slice model is a few MB)
MAX_BYTES = 512 * 2**20
#: largest |coordinate| of a ring vertex or slice position (normalized units)
MAX_COORD = 1e6
#: largest |center| and scale * MAX_COORD (world units)
MAX_WORLD = 1e300
#: deepest nesting of the metadata object
MAX_DEPTH = 64


class _Bad(Exception):
    """A field that fails its check: ``field`` and what is wrong."""

    def __init__(self, field: str, what: str):
        super().__init__(f"{field} {what}")


def read_model_file(path, *, format_name: str, format_version: int) -> dict:
    """The checked JSON document of the model file ``path`` (see the module doc)."""
    path = Path(path)
    src = f"model file {os.fspath(path)}"
    try:
        st = path.stat()
    except OSError as exc:
        raise NeusogaError(f"cannot read {src}: {exc.strerror or exc}") from None
    if not path.is_file():
        raise NeusogaError(f"cannot read {src}: not a regular file")
    if st.st_size > MAX_BYTES:
        raise NeusogaError(
            f"{src}: {st.st_size} bytes is over the {MAX_BYTES // 2**20} MiB model file limit"
        )
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise NeusogaError(f"cannot read {src}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise NeusogaError(
            f"{src}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
        ) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise NeusogaError(f"{src}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except RecursionError:
        raise NeusogaError(f"{src}: JSON nested too deeply to parse") from None
    except ValueError as exc:  # e.g. an integer literal over 4,300 digits
        raise NeusogaError(f"{src}: unreadable JSON value ({str(exc).split(';')[0]})") from None
    try:
        check_document(doc, format_name, format_version)
    except _Bad as exc:
        raise NeusogaError(f"{src}: {exc}") from None
    return doc


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _number(x, name: str) -> float:
    if not _is_num(x):
        raise _Bad(name, f"is not a number ({type(x).__name__})")
    try:
        v = float(x)
    except OverflowError:
        raise _Bad(name, "is out of range") from None
    if math.isnan(v):
        raise _Bad(name, "is NaN")
    if math.isinf(v):
        raise _Bad(name, "is infinite")
    return v


def _obj(x, name: str) -> dict:
    if not isinstance(x, dict):
        raise _Bad(name, f"must be an object, got {type(x).__name__}")
    return x


def _list(x, name: str) -> list:
    if not isinstance(x, list):
        raise _Bad(name, f"must be a list, got {type(x).__name__}")
    return x


def _key(d: dict, key: str, name: str):
    if key not in d:
        raise _Bad(f"{name}.{key}" if name else key, "is missing")
    return d[key]


def _depth(x, limit: int) -> int:
    """Nesting depth of ``x`` (iterative), stopping once past ``limit``."""
    stack, deepest = [(x, 1)], 0
    while stack:
        v, d = stack.pop()
        if isinstance(v, (dict, list)):
            deepest = max(deepest, d)
            if deepest > limit:
                return deepest
            stack.extend((c, d + 1) for c in (v.values() if isinstance(v, dict) else v))
    return deepest


def check_document(doc, format_name: str, format_version: int) -> None:
    """Raise `_Bad` for the first field of ``doc`` that fails its check."""
    if not isinstance(doc, dict) or doc.get("format") != format_name:
        raise _Bad("format", f"is not {format_name!r}: not a neusoga model file")
    ver = _key(doc, "version", "")
    if not isinstance(ver, int) or isinstance(ver, bool):
        raise _Bad("version", f"must be an integer, got {ver!r}"[:80])
    if ver < 1:
        raise _Bad("version", f"{ver} is not a model format version")
    if ver > format_version:
        raise _Bad(
            "version",
            f"{ver} is newer than this neusoga-warp supports ({format_version}); "
            "upgrade the package",
        )
    _check_transform(_obj(_key(doc, "transform", ""), "transform"))
    enc = _check_encoding(doc.get("rings_encoding"))
    _check_params(_obj(_key(doc, "params", ""), "params"))
    views = _list(_key(doc, "views", ""), "views")
    _axes(views, "views")
    for i, v in enumerate(views):
        _check_rings(_key(v, "rings", f"views[{i}]"), f"views[{i}].rings", enc)
    stacks = _list(_key(doc, "stacks", ""), "stacks")
    _axes(stacks, "stacks")
    for i, s in enumerate(stacks):
        _check_stack(s, f"stacks[{i}]", enc)
    if "metadata" in doc:
        md = _obj(doc["metadata"], "metadata")
        if _depth(md, MAX_DEPTH) > MAX_DEPTH:
            raise _Bad("metadata", f"is nested more than {MAX_DEPTH} deep")


def _check_params(pd: dict) -> None:
    """Each parameter on its own against `Params.validate` (the others at their defaults)."""
    from dataclasses import fields

    from .model import Params

    unknown = sorted(set(pd) - {f.name for f in fields(Params)})
    if unknown:
        raise _Bad("params", f"holds unknown parameters {unknown}")
    for k, v in pd.items():
        try:
            Params(**{k: v}).validate()
        except NeusogaError as exc:
            raise _Bad(f"params.{k}", f"is invalid: {exc}") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise _Bad(f"params.{k}", f"is invalid ({type(exc).__name__}: {exc})") from None


def _axes(items: list, name: str) -> None:
    if len(items) != 3:
        raise _Bad(name, f"must hold 3 entries (x, y, z), got {len(items)}")
    seen = []
    for i, it in enumerate(items):
        ax = _key(_obj(it, f"{name}[{i}]"), "axis", f"{name}[{i}]")
        if not isinstance(ax, int) or isinstance(ax, bool) or ax not in (0, 1, 2):
            raise _Bad(f"{name}[{i}].axis", f"must be 0, 1 or 2, got {ax!r}"[:80])
        if ax in seen:
            raise _Bad(f"{name}[{i}].axis", f"{ax} appears twice")
        seen.append(ax)


def _check_transform(tr: dict) -> None:
    c = _list(_key(tr, "center", "transform"), "transform.center")
    if len(c) != 3:
        raise _Bad("transform.center", f"must hold 3 numbers, got {len(c)}")
    for a, x in enumerate(c):
        if abs(_number(x, f"transform.center[{a}]")) > MAX_WORLD:
            raise _Bad(f"transform.center[{a}]", f"is beyond +-{MAX_WORLD:g}")
    s = _number(_key(tr, "scale", "transform"), "transform.scale")
    if not 0 < s <= MAX_WORLD / MAX_COORD:
        raise _Bad("transform.scale", f"must be in (0, {MAX_WORLD / MAX_COORD:g}], got {s:g}")
    if tr.get("rotation") is not None:
        rot = _list(tr["rotation"], "transform.rotation")
        if len(rot) != 3:
            raise _Bad("transform.rotation", "must be a 3x3 matrix")
        for i, row in enumerate(rot):
            row = _list(row, f"transform.rotation[{i}]")
            if len(row) != 3:
                raise _Bad(f"transform.rotation[{i}]", "must hold 3 numbers")
            for j, x in enumerate(row):
                _number(x, f"transform.rotation[{i}][{j}]")


def _check_stack(s: dict, name: str, enc) -> None:
    pos = _list(_key(s, "positions", name), f"{name}.positions")
    if not pos:
        raise _Bad(f"{name}.positions", "is empty")
    vals = [_number(x, f"{name}.positions[{i}]") for i, x in enumerate(pos)]
    for i, v in enumerate(vals):
        if abs(v) > MAX_COORD:
            raise _Bad(f"{name}.positions[{i}]", f"is beyond +-{MAX_COORD:g}")
        if i and not v > vals[i - 1]:
            raise _Bad(f"{name}.positions[{i}]", "is not greater than the one before (unsorted)")
    sp = _number(_key(s, "spacing", name), f"{name}.spacing")
    if not 0 < sp <= 2 * MAX_COORD:
        raise _Bad(f"{name}.spacing", f"must be > 0, got {sp:g}")
    sheets = _list(_key(s, "sheets", name), f"{name}.sheets")
    if len(sheets) != len(pos):
        raise _Bad(f"{name}.sheets", f"holds {len(sheets)} sheets for {len(pos)} positions")
    for k, sh in enumerate(sheets):
        nm = f"{name}.sheets[{k}]"
        _check_rings(_key(_obj(sh, nm), "rings", nm), f"{nm}.rings", enc)


def _check_encoding(e):
    """``rings_encoding`` (format 2: rings stored as base64 integers): (origin, unit, dtype)."""
    if e is None:
        return None
    e = _obj(e, "rings_encoding")
    dtype = _key(e, "dtype", "rings_encoding")
    if dtype not in ("<i2", "<i4"):
        raise _Bad("rings_encoding.dtype", f"must be '<i2' or '<i4', got {dtype!r}"[:80])
    origin = _number(_key(e, "origin", "rings_encoding"), "rings_encoding.origin")
    unit = _number(_key(e, "unit", "rings_encoding"), "rings_encoding.unit")
    if abs(origin) > MAX_COORD:
        raise _Bad("rings_encoding.origin", f"is beyond +-{MAX_COORD:g}")
    if not 0 < unit <= 1:
        raise _Bad("rings_encoding.unit", f"must be in (0, 1], got {unit:g}")
    return origin, unit, dtype


def _decode_ring(ring: str, nm: str, enc) -> np.ndarray:
    import base64
    import binascii

    if enc is None:
        raise _Bad(nm, "is a string but the file has no rings_encoding")
    origin, unit, dtype = enc
    try:
        raw = base64.b64decode(ring, validate=True)
    except (binascii.Error, ValueError):
        raise _Bad(nm, "is not valid base64") from None
    size = np.dtype(dtype).itemsize
    if len(raw) % (2 * size):
        raise _Bad(nm, f"holds {len(raw)} bytes, not whole [u, v] pairs of {dtype}")
    k = np.frombuffer(raw, dtype=dtype).astype(np.float64).reshape(-1, 2)
    if len(k) < 3:
        raise _Bad(nm, f"has {len(k)} vertices; a ring needs at least 3")
    return origin + k * unit


def _check_rings(rings, name: str, enc=None) -> None:
    for r, ring in enumerate(_list(rings, name)):
        nm = f"{name}[{r}]"
        if isinstance(ring, str):
            a = _decode_ring(ring, nm, enc)
            bad = np.abs(a) > MAX_COORD
            if bad.any():
                j, c = (int(t) for t in np.argwhere(bad)[0])
                raise _Bad(f"{nm}[{j}][{c}]", f"= {a[j, c]:.3g} is beyond +-{MAX_COORD:g}")
            continue
        ring = _list(ring, nm)
        if len(ring) < 3:
            raise _Bad(nm, f"has {len(ring)} vertices; a ring needs at least 3")
        try:
            a = np.array(ring, dtype=np.float64)
            ok = a.ndim == 2 and a.shape[1] == 2
        except (TypeError, ValueError, OverflowError):
            ok = False
        if not ok:
            for j, p in enumerate(ring):
                if not isinstance(p, list) or len(p) != 2:
                    raise _Bad(f"{nm}[{j}]", "must be a [u, v] pair")
                for c, x in enumerate(p):
                    _number(x, f"{nm}[{j}][{c}]")
            raise _Bad(nm, "is not a list of [u, v] pairs")  # pragma: no cover
        if not all(type(x) is float or type(x) is int for p in ring for x in p):
            for j, p in enumerate(ring):
                for c, x in enumerate(p):
                    _number(x, f"{nm}[{j}][{c}]")
        bad = ~np.isfinite(a) | (np.abs(a) > MAX_COORD)
        if bad.any():
            j, c = (int(t) for t in np.argwhere(bad)[0])
            v = a[j, c]
            what = "is NaN" if np.isnan(v) else "is infinite" if np.isinf(v) else None
            raise _Bad(f"{nm}[{j}][{c}]", what or f"= {v:.3g} is beyond +-{MAX_COORD:g}")
