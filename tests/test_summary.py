"""`neusoga inspect`: counts, bounding box, compression numbers."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import load_model, save_model
from neusoga_warp.backends import get_backend
from neusoga_warp.grid import GridSpec
from neusoga_warp.rings import signed_area
from neusoga_warp.tools.summary import format_summary, model_bounds, summarize

FIXTURE = Path(__file__).parent / "fixtures" / "model_synthetic.json"


@pytest.fixture(scope="module")
def model():
    return load_model(FIXTURE)


def test_counts_match_model(model):
    s = summarize(model, model_path=FIXTURE)
    for a, v in enumerate(s["views"]):
        assert v["rings"] == len(model.views[a].rings)
        assert v["control_points"] == model.views[a].n_vertices
    for a, st in enumerate(s["stacks"]):
        stk = model.stacks[a]
        assert st["slices"] == len(stk.sheets)
        assert st["nonempty"] == sum(not sh.empty for sh in stk.sheets)
        assert st["rings"] == sum(len(sh.rings) for sh in stk.sheets)
        assert st["control_points"] == sum(sh.n_vertices for sh in stk.sheets)
    total = sum(sh.n_vertices for _, _, _, sh in model.all_sheets())
    assert s["compression"]["control_points"] == total
    assert s["compression"]["model_bytes"] == FIXTURE.stat().st_size
    # the fixture's top view and inner z slices hold one hole each
    assert s["views"][2]["holes"] == 1
    assert s["stacks"][2]["holes"] == 10


def test_ring_area_orientation():
    sq = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], float)
    np.testing.assert_allclose(signed_area(sq), 2.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(signed_area(sq[::-1]), -2.0, rtol=0, atol=1e-15)


def test_bbox_contains_solid_and_support_excludes_it(model):
    """Field > 0.5 only inside the support box, and the box is tight to ~ a grid cell."""
    be = get_backend("numpy")
    grid = GridSpec.cube(40)
    f = be.evaluate_grid(model, grid)
    pts = grid.points()[f.reshape(-1) > 0.5]
    lo, hi = model_bounds(model, margin=True)
    assert np.all(pts >= lo) and np.all(pts <= hi)
    blo, bhi = model_bounds(model)
    cell = grid.spacing[0]
    # the solid reaches the control box to within one cell plus delta on each side
    np.testing.assert_allclose(pts.min(axis=0), blo, atol=cell + model.params.delta)
    np.testing.assert_allclose(pts.max(axis=0), bhi, atol=cell + model.params.delta)


def test_world_bbox(model):
    s = summarize(model)
    lo, hi = model_bounds(model)
    np.testing.assert_allclose(
        s["bounds"]["box"]["lo"], model.center + model.scale * lo, atol=1e-12
    )
    np.testing.assert_allclose(
        s["bounds"]["box"]["hi"], model.center + model.scale * hi, atol=1e-12
    )
    np.testing.assert_allclose(s["bounds"]["box"]["size"], model.scale * (hi - lo), atol=1e-12)


def test_metadata_points_and_mesh(model, tmp_path):
    import trimesh

    m = load_model(FIXTURE)
    m.metadata = {"n_points": 100000, "mesh_vertices": 5000, "mesh_faces": 10000}
    path = save_model(m, tmp_path / "m.json")
    s = summarize(m, model_path=path)
    c = s["compression"]
    assert c["input"]["points"] == 100000
    assert c["input"]["bytes"] == 12 * 100000
    np.testing.assert_allclose(c["input"]["ratio_bytes"], 1.2e6 / path.stat().st_size, rtol=1e-12)
    assert c["mesh"]["vertices"] == 5000 and c["mesh"]["bytes"] == 12 * 5000 + 13 * 10000
    # --mesh measures a real file instead
    box = trimesh.creation.box()
    box.export(tmp_path / "box.ply")
    s2 = summarize(m, mesh_path=tmp_path / "box.ply")
    assert s2["compression"]["mesh"]["vertices"] == 8
    assert s2["compression"]["mesh"]["faces"] == 12
    assert s2["compression"]["mesh"]["bytes"] == (tmp_path / "box.ply").stat().st_size
    text = format_summary(s2)
    assert "100000 points" in text and "8 vertices, 12 faces" in text


def test_absent_metadata_is_reported(model):
    text = format_summary(summarize(model))
    assert "point count unknown" in text
    assert "pass --mesh" in text


def _run(argv):
    from neusoga_warp.cli import tools as cli_tools

    ap = argparse.ArgumentParser()
    cli_tools.register(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


def test_cli_inspect_text_and_json(capsys):
    assert _run(["inspect", str(FIXTURE)]) == 0
    out = capsys.readouterr().out
    assert "views" in out and "stacks" in out and "bbox" in out
    assert _run(["inspect", str(FIXTURE), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["compression"]["control_points"] == 1448
    assert [v["name"] for v in d["views"]] == ["side", "front", "top"]


def test_cli_missing_mesh_is_one_line_error():
    from neusoga_warp.errors import NeusogaError

    with pytest.raises(NeusogaError, match="no such file"):
        _run(["inspect", str(FIXTURE), "--mesh", "/nonexistent/out.ply"])
