"""CAD exports read back: SVG (xml.etree), DXF (ezdxf), B-splines (geomdl) to 1e-9."""

from __future__ import annotations

import argparse
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import load_model
from neusoga_warp.errors import NeusogaError
from neusoga_warp.model import AXIS_NAMES
from neusoga_warp.tools.cad import (
    closed_bspline,
    export_bspline_json,
    export_dxf,
    export_svg,
    iter_sheets,
    world_rings,
)

FIXTURE = Path(__file__).parent / "fixtures" / "model_synthetic.json"
SVG_NS = "{http://www.w3.org/2000/svg}"
ATOL = 1e-9  # every export writes shortest-repr floats; 1e-9 is the contract


@pytest.fixture(scope="module")
def model():
    return load_model(FIXTURE)


def _parse_path(d: str) -> list[np.ndarray]:
    rings = []
    for sub in re.findall(r"M([^MZ]*)Z", d):
        nums = [float(t) for t in sub.replace("L", " ").split()]
        rings.append(np.array(nums).reshape(-1, 2))
    return rings


def _svg_groups(path: Path) -> dict:
    root = ET.parse(path).getroot()
    assert root.tag == SVG_NS + "svg"
    out = {}
    for g in root.findall(SVG_NS + "g"):
        paths = g.findall(SVG_NS + "path")
        assert len(paths) == 1 and paths[0].get("fill-rule") == "evenodd"
        assert g.get("transform") == "scale(1 -1)"
        out[g.get("id")] = (g, _parse_path(paths[0].get("d")))
    return out


def _check_rings(got, want):
    assert [len(r) for r in got] == [len(r) for r in want]
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=ATOL)


def test_svg_file_round_trip(model, tmp_path):
    (p,) = export_svg(model, tmp_path / "model.svg")
    groups = _svg_groups(p)
    refs = iter_sheets(model)
    assert list(groups) == [r.name for r in refs]
    for ref in refs:
        g, rings = groups[ref.name]
        _check_rings(rings, world_rings(model, ref.axis, ref.sheet))
        assert g.get("data-axis") == AXIS_NAMES[ref.axis]
        if ref.kind == "slice":
            assert g.get("style") == "display:none"  # one file: section layers start hidden
            np.testing.assert_allclose(
                float(g.get("data-position")), ref.position, rtol=0, atol=ATOL
            )


def test_svg_directory(model, tmp_path):
    written = export_svg(model, tmp_path / "svg")
    names = sorted(p.name for p in written)
    assert names == [
        "sections_x.svg",
        "sections_y.svg",
        "sections_z.svg",
        "view_front.svg",
        "view_side.svg",
        "view_top.svg",
    ]
    groups = _svg_groups(tmp_path / "svg" / "sections_z.svg")
    st = model.stacks[2]
    assert len(groups) == len(st.sheets)
    for i, sheet in enumerate(st.sheets):
        g, rings = groups[f"slice-z-{i:03d}"]
        np.testing.assert_allclose(
            float(g.get("data-position")),
            model.center[2] + model.scale * st.positions[i],
            atol=ATOL,
        )
        _check_rings(rings, world_rings(model, 2, sheet))
    g, rings = _svg_groups(tmp_path / "svg" / "view_top.svg")["view-top"]
    assert len(rings) == 2  # outer + hole in one path: evenodd shows the hole
    _check_rings(rings, world_rings(model, 2, model.views[2]))


def test_dxf_round_trip(model, tmp_path):
    ezdxf = pytest.importorskip("ezdxf")
    export_dxf(model, tmp_path / "m.dxf", splines=True, degree=3)
    doc = ezdxf.readfile(tmp_path / "m.dxf")
    msp = doc.modelspace()
    for ref in iter_sheets(model):
        want = world_rings(model, ref.axis, ref.sheet)
        pls = msp.query(f'LWPOLYLINE[layer=="{ref.layer}"]')
        got = [np.array(list(pl.get_points("xy"))) for pl in pls]
        assert all(pl.closed for pl in pls)
        _check_rings(got, want)
        layer = doc.layers.get(ref.layer)
        if ref.kind == "slice":
            assert f"position {ref.position!r}" in layer.description
            for pl in pls:
                tags = pl.get_xdata("NEUSOGA")
                assert tags[0].value == "slice" and tags[3].value == ref.index
                np.testing.assert_allclose(tags[5].value, ref.position, rtol=0, atol=ATOL)
        sps = msp.query(f'SPLINE[layer=="{ref.layer}_BSPLINE"]')
        assert len(sps) == len(want)
        for sp, ring in zip(sps, want, strict=True):
            assert sp.closed and sp.dxf.degree == 3
            cp = np.array(sp.control_points)[:, :2]
            ctrl, _ = closed_bspline(ring, 3)
            np.testing.assert_allclose(cp, ctrl, rtol=0, atol=ATOL)


def test_bspline_json_round_trip(model, tmp_path):
    exchange = pytest.importorskip("geomdl.exchange")
    path = export_bspline_json(model, tmp_path / "rings.json", degree=3)
    curves = exchange.import_json(path)
    refs = iter_sheets(model)
    want = [(ref, k, r) for ref in refs for k, r in enumerate(ref.rings3d())]
    assert len(curves) == len(want)
    for crv, (ref, k, r3) in zip(curves, want, strict=True):
        assert crv.name == f"{ref.name}-r{k}"
        assert crv.degree == 3
        ctrl = np.array(crv.ctrlpts)
        assert len(ctrl) == len(r3) + 3  # ring + `degree` wrapped vertices
        np.testing.assert_allclose(ctrl[: len(r3)], r3, rtol=0, atol=ATOL)
        np.testing.assert_allclose(ctrl[len(r3) :], r3[:3], rtol=0, atol=ATOL)
        kv = np.array(crv.knotvector)
        np.testing.assert_allclose(np.diff(kv), 1.0 / (len(kv) - 1), rtol=0, atol=1e-12)
        # in its plane: a slice ring at its position
        if ref.kind == "slice":
            np.testing.assert_allclose(ctrl[:, ref.axis], ref.position, rtol=0, atol=ATOL)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_closed_bspline_is_periodic(degree):
    """The curve closes with C^(degree-1) continuity; degree 1 is the polygon itself."""
    BSpline = pytest.importorskip("geomdl.BSpline")
    rng = np.random.default_rng(1234)
    t = np.sort(rng.uniform(0, 2 * np.pi, 9))
    ring = np.stack([np.cos(t), 0.6 * np.sin(t)], axis=1)
    ctrl, knots = closed_bspline(ring, degree)
    crv = BSpline.Curve()
    crv.degree = degree
    crv.ctrlpts = ctrl.tolist()
    crv.knotvector = knots.tolist()
    a, b = knots[degree], knots[len(ring) + degree]
    da = np.array(crv.derivatives(a, order=degree - 1))
    db = np.array(crv.derivatives(b, order=degree - 1))
    np.testing.assert_allclose(da, db, rtol=0, atol=1e-9)
    if degree == 1:  # the curve passes through every vertex at the knots
        pts = np.array([crv.evaluate_single(float(knots[1 + j])) for j in range(len(ring))])
        np.testing.assert_allclose(pts, ring, rtol=0, atol=1e-12)


def test_missing_optional_dependency_hint(model, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ezdxf", None)  # import ezdxf -> ImportError
    with pytest.raises(NeusogaError, match=r"neusoga-warp\[cad\]"):
        export_dxf(model, tmp_path / "m.dxf")
    assert not (tmp_path / "m.dxf").exists()


def test_cli_export(tmp_path, capsys):
    from neusoga_warp.cli import tools as cli_tools

    ap = argparse.ArgumentParser()
    cli_tools.register(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(
        [
            "export",
            str(FIXTURE),
            "--svg",
            str(tmp_path / "svg"),
            "--dxf",
            str(tmp_path / "m.dxf"),
            "--bspline",
            str(tmp_path / "b.json"),
            "--which",
            "views",
        ]
    )
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert out.count("wrote") == 5  # 3 view SVGs, DXF, JSON
    assert (tmp_path / "m.dxf").is_file() and (tmp_path / "b.json").is_file()
    args = ap.parse_args(["export", str(FIXTURE)])
    with pytest.raises(NeusogaError, match="nothing to export"):
        args.func(args)
