"""``bench/thinwall_shapes.py``: the truths it writes are what its docstring says."""

import importlib.util
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("thinwall", REPO / "bench/thinwall_shapes.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_thin_shells_are_closed_solids_of_the_stated_thickness():
    shapes = _script().shapes()
    assert set(shapes) == {
        "thin_bowl",
        "thin_lampshade",
        "thin_vase",
        "thin_tent",
        "thin_laptop",
        "thin_plate20",
        "thin_plate35",
        "thin_plate50",
    }
    bowl = shapes["thin_bowl"]
    assert bowl.is_watertight and bowl.volume > 0
    # a hemispherical shell 0.03 thick around radius 1: 2/3 pi (1 - 0.97^3), to 2%
    # (96 sections and 47 profile segments cut a little off the round surface)
    want = 2.0 / 3.0 * np.pi * (1.0 - 0.97**3)
    assert abs(bowl.volume - want) < 0.02 * want, (bowl.volume, want)
    for name in ("thin_lampshade", "thin_vase"):
        assert shapes[name].is_watertight and shapes[name].volume > 0, name
    # the plates: 1.6 x 1.0 x 0.025 boxes turned about (1, 0.6, 0.2), nearly in the xy
    # plane, so they tilt off it by about the angle in their name, and no axis lies in
    # the plate or along its normal
    for deg in (20, 35, 50):
        p = shapes[f"thin_plate{deg}"]
        assert abs(p.volume - 1.6 * 1.0 * 0.025) < 1e-9
        n = p.face_normals[np.argmax(p.area_faces)]
        assert abs(np.degrees(np.arccos(abs(n[2]))) - deg) < 2.0
        assert 0.15 < np.abs(n).min() and np.abs(n).max() < 0.95


def test_the_script_writes_one_ply_per_shape(tmp_path):
    assert _script().main([str(tmp_path)]) == 0
    assert len(list(tmp_path.glob("thin_*.ply"))) == 8
