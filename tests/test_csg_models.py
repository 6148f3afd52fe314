"""CSG of two saved models on a common world grid, against the reference operators."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import load_model, save_model
from neusoga_warp import reference as ref
from neusoga_warp.backends import get_backend
from neusoga_warp.errors import NeusogaError
from neusoga_warp.tools.csg import csg, csg_grid
from neusoga_warp.tools.summary import model_bounds

FIXTURE = Path(__file__).parent / "fixtures" / "model_synthetic.json"
G = 36  # small grid: the reference backend on 2 cores


@pytest.fixture(scope="module")
def models():
    a = load_model(FIXTURE)
    b = load_model(FIXTURE)
    # B: the same solid, shifted by 1.2 along x and 0.5 along z, and 20% smaller
    b.center = a.center + np.array([1.2, 0.0, 0.5])
    b.scale = 0.8 * a.scale
    return a, b


@pytest.fixture(scope="module")
def results(models):
    a, b = models
    return {op: csg(op, a, b, resolution=G) for op in ("union", "intersection", "difference")}


def test_grid_covers_both_models(models):
    a, b = models
    g = csg_grid([a, b], G)
    lo = np.asarray(g.origin)
    hi = lo + np.asarray(g.spacing) * np.asarray(g.shape)
    assert max(g.shape) == G
    np.testing.assert_allclose(g.spacing, g.spacing[0], rtol=0, atol=0)  # cubic cells
    for m in (a, b):
        blo, bhi = model_bounds(m, margin=True)
        assert np.all(m.to_world(blo) >= lo + g.spacing[0])  # at least a cell of margin
        assert np.all(m.to_world(bhi) <= hi - g.spacing[0])


@pytest.mark.parametrize("op", ["union", "intersection", "difference"])
def test_field_matches_reference_operators(models, results, op):
    """Volume = reference operator on the two models' reference fields at the world samples."""
    a, b = models
    res = results[op]
    assert res.eps == a.params.eps
    pts = res.grid.points()
    be = get_backend("numpy")
    fa = be.evaluate_points(a, a.to_normalized(pts))
    fb = be.evaluate_points(b, b.to_normalized(pts))
    eps = a.params.eps
    want = {
        "union": ref.soft_max(fa, fb, eps),
        "intersection": ref.soft_min(fa, fb, eps),
        "difference": ref.soft_min(fa, ref.complement(fb), eps),
    }[op]
    # float32 storage of values in about [-0.1, 1.1]: 1e-6 covers its rounding
    np.testing.assert_allclose(res.volume.reshape(-1), want, rtol=0, atol=1e-6)
    assert res.volume.dtype == np.float32 and res.volume.shape == res.grid.shape


def test_meshes_are_consistent(models, results):
    """Closed meshes; union >= each >= intersection; inclusion-exclusion within 5%."""
    from neusoga_warp.mesh import mesh_from_field

    a, b = models
    vol = {op: r.mesh.volume for op, r in results.items()}
    for r in results.values():
        assert r.mesh.is_watertight and r.mesh.volume > 0
    g = results["union"].grid
    be = get_backend("numpy")
    single = {}
    for name, m in (("a", a), ("b", b)):
        from neusoga_warp.tools.csg import model_grid

        f = be.evaluate_grid(m, model_grid(m, g))
        single[name] = mesh_from_field(f, g, np.zeros(3), 1.0).volume
    assert vol["union"] > max(single.values())
    assert vol["intersection"] < min(single.values())
    assert vol["difference"] < single["a"]
    # |A u B| + |A n B| = |A| + |B| and |A - B| = |A| - |A n B|, up to the soft blending
    # near A = B and the coarse grid (G = 36): measured 0.02% and 1.4%, tolerances 1% and 3%
    np.testing.assert_allclose(
        vol["union"] + vol["intersection"], single["a"] + single["b"], rtol=0.01
    )
    np.testing.assert_allclose(vol["difference"], single["a"] - vol["intersection"], rtol=0.03)


def test_mesh_in_world_coordinates(models, results):
    a, b = models
    lo = np.minimum(*[m.to_world(model_bounds(m)[0]) for m in (a, b)])
    hi = np.maximum(*[m.to_world(model_bounds(m)[1]) for m in (a, b)])
    bb = results["union"].mesh.bounds
    cell = results["union"].grid.spacing[0]
    np.testing.assert_allclose(bb[0], lo, atol=1.5 * cell)
    np.testing.assert_allclose(bb[1], hi, atol=1.5 * cell)


def test_eps_override_and_errors(models):
    a, b = models
    r = csg("union", a, b, resolution=8, eps=0.05, mesh=False)
    assert r.eps == 0.05 and r.mesh is None
    with pytest.raises(NeusogaError, match="unknown CSG"):
        csg("xor", a, b, resolution=8)
    with pytest.raises(NeusogaError, match="resolution"):
        csg("union", a, b, resolution=1)


def test_cli_csg(models, results, tmp_path, capsys):
    from neusoga_warp.cli import tools as cli_tools

    a, b = models
    pa, pb = save_model(a, tmp_path / "a.json"), save_model(b, tmp_path / "b.json")
    ap = argparse.ArgumentParser()
    cli_tools.register(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(
        [
            "csg",
            "difference",
            str(pa),
            str(pb),
            "-o",
            str(tmp_path / "d.ply"),
            "--grid",
            str(G),
            "--npy",
            str(tmp_path / "d.npy"),
        ]
    )
    assert args.func(args) == 0
    vol = np.load(tmp_path / "d.npy")
    np.testing.assert_array_equal(vol, results["difference"].volume)
    side = json.loads((tmp_path / "d.npy.json").read_text())
    assert side["grid"]["shape"] == list(results["difference"].grid.shape)
    import trimesh

    mesh = trimesh.load(tmp_path / "d.ply")
    np.testing.assert_allclose(mesh.volume, results["difference"].mesh.volume, rtol=1e-6)
    bad = ap.parse_args(["csg", "union", str(pa), str(pb), "-o", str(tmp_path / "x.xyz")])
    with pytest.raises(NeusogaError, match="unknown format"):
        bad.func(bad)
    none = ap.parse_args(["csg", "union", str(pa), str(pb)])
    with pytest.raises(NeusogaError, match=r"-o OUT\.ply"):
        none.func(none)
