"""`neusoga explain`: the reported terms recombine to the field value."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import load_model
from neusoga_warp import reference as ref
from neusoga_warp.backends import get_backend
from neusoga_warp.tools.explain import explain_point, explain_points, format_explanation, recombine

FIXTURE = Path(__file__).parent / "fixtures" / "model_synthetic.json"
MODES = ("hull", "intersection", "vote")


@pytest.fixture(scope="module")
def model():
    return load_model(FIXTURE)


@pytest.fixture(scope="module")
def world_points(model):
    """Random points over the model's domain plus points near the surface (where terms mix)."""
    rng = np.random.default_rng(1234)
    q = rng.uniform(-0.85, 0.85, size=(40, 3))
    # radial points crossing the fixture's outer surface (radius ~0.7) and hole (~0.3)
    d = rng.normal(size=(20, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    q = np.concatenate([q, d * rng.uniform(0.25, 0.75, size=(20, 1)), [[0, 0, 0.1], [0.7, 0, 0]]])
    return model.to_world(q)


@pytest.mark.parametrize("mode", MODES)
def test_field_matches_backend(model, world_points, mode):
    """The explained field equals evaluate_points of the reference backend (1e-6)."""
    be = get_backend("numpy")
    want = be.evaluate_points(model, model.to_normalized(world_points), consensus=mode, parts=True)
    ex = explain_points(model, world_points, consensus=mode)
    got = {k: np.array([e[k] for e in ex]) for k in ("field",)}
    np.testing.assert_allclose(got["field"], want["field"], rtol=0, atol=1e-6)
    for a, name in enumerate(("side", "front", "top")):
        np.testing.assert_allclose(
            [e["views"][a]["value"] for e in ex], want[name], rtol=0, atol=1e-6
        )
    for a, name in enumerate("xyz"):
        np.testing.assert_allclose(
            [e["stacks"][a]["value"] for e in ex], want[name], rtol=0, atol=1e-6
        )


@pytest.mark.parametrize("mode", MODES)
def test_terms_recombine(model, world_points, mode):
    """Field recomputed from the reported terms alone, with the reference operators (1e-6)."""
    for e in explain_points(model, world_points, consensus=mode):
        np.testing.assert_allclose(recombine(e), e["field"], rtol=0, atol=1e-6)
        # rings sum to the sheet value (the sheet field is a sum over edges)
        for v in e["views"]:
            np.testing.assert_allclose(
                sum(r["contribution"] for r in v["rings"]), v["value"], rtol=0, atol=1e-12
            )
        for st in e["stacks"]:
            assert len(st["terms"]) <= 2
            ws = [t["weight"] for t in st["terms"]]
            assert all(w > 0 for w in ws)
            np.testing.assert_allclose(
                sum(t["weight"] * t["value"] for t in st["terms"]), st["value"], rtol=0, atol=1e-12
            )


def test_consensus_steps_by_hand(model, world_points):
    """The vote steps are SPEC 7 written out; check them with the reference operators."""
    eps = model.params.eps
    for e in explain_points(model, world_points[:10], consensus="vote"):
        V = {v["name"]: v["value"] for v in e["views"]}
        S = {s["axis"]: s["value"] for s in e["stacks"]}
        proto = ref.soft_min(ref.soft_min(V["top"], V["front"], eps), V["side"], eps)
        med = ref.soft_median(S["x"], S["y"], S["z"], eps)
        steps = {s["name"]: s["value"] for s in e["steps"]}
        np.testing.assert_allclose(steps["proto"], proto, rtol=0, atol=1e-12)
        np.testing.assert_allclose(steps["median"], med, rtol=0, atol=1e-12)
        np.testing.assert_allclose(e["field"], ref.soft_min(med, proto, eps), rtol=0, atol=1e-12)


def test_psps_weights_reported(model):
    """Weights and slice indices are psps_weights/psps_support at w."""
    st = model.stacks[2]
    w = st.positions[3] + 0.3 * st.spacing
    p = model.to_world([0.5, 0.0, w])
    e = explain_point(model, p)
    terms = e["stacks"][2]["terms"]
    sup = ref.psps_support(
        [w], st.positions, st.spacing, tau=model.params.tau, n=model.params.psps_n
    )[0]
    B = ref.psps_weights(
        [w], st.positions, st.spacing, tau=model.params.tau, n=model.params.psps_n
    )[0]
    assert [t["basis"] for t in terms] == [int(i) for i in sup if i >= 0]
    assert [t["slice"] for t in terms] == [3, 4]
    np.testing.assert_allclose([t["weight"] for t in terms], B[[4, 5]], rtol=0, atol=0)
    np.testing.assert_allclose(sum(t["weight"] for t in terms), 1.0, rtol=0, atol=1e-12)


def test_dominant_ring_inside_hole(model):
    """At the centre of the top view's hole the outer ring gives +1 and the hole -1."""
    e = explain_point(model, model.to_world([0.0, 0.0, 0.1]))
    top = e["views"][2]
    contrib = {r["ring"]: r["contribution"] for r in top["rings"]}
    np.testing.assert_allclose(contrib[0], 1.0, atol=1e-12)
    np.testing.assert_allclose(contrib[1], -1.0, atol=1e-12)
    assert top["dominant"] == [0, 1]
    assert e["inside"] is False
    assert e["limiting"][-1] == "top"


def test_caps_at_stack_end(model):
    st = model.stacks[0]
    w = st.positions[-1] + 0.5 * st.spacing + 0.01  # past the last knot: the cap takes weight
    e = explain_point(model, model.to_world([w, 0.0, 0.0]))
    terms = e["stacks"][0]["terms"]
    assert terms[-1]["cap"] is True and terms[-1]["value"] == 0.0
    np.testing.assert_allclose(recombine(e), e["field"], rtol=0, atol=1e-6)


def _run(argv):
    from neusoga_warp.cli import tools as cli_tools

    ap = argparse.ArgumentParser()
    cli_tools.register(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


def test_cli_explain(model, capsys):
    c = model.center
    assert (
        _run(["explain", str(FIXTURE), "--at", *map(str, c), "--at", "1.5", "-2", "0.5", "--json"])
        == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert len(res) == 2
    want = get_backend("numpy").evaluate_points(model, model.to_normalized([c, [1.5, -2, 0.5]]))
    np.testing.assert_allclose([r["field"] for r in res], want, rtol=0, atol=1e-6)
    assert _run(["explain", str(FIXTURE), "--at", "1.5", "-2", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "consensus steps" in out and "B_" in out
    assert format_explanation(res[1]).splitlines()[0].startswith("point (1.5, -2, 0.5)")


def test_bad_point_is_user_error(model):
    from neusoga_warp.errors import NeusogaError

    with pytest.raises(NeusogaError, match="3 finite"):
        explain_point(model, [0.0, np.nan, 1.0])
    with pytest.raises(NeusogaError, match="consensus"):
        explain_point(model, [0.0, 0.0, 1.0], consensus="median")


def test_pipeline_model_recombines(shared_data):
    """On a model built from a real mesh (torus, coarse parameters) the terms still add up."""
    from neusoga_warp.io import sample_mesh
    from neusoga_warp.model import Params
    from neusoga_warp.pipeline import build_model

    pts = sample_mesh(shared_data / "torus.STL", 8000, seed=0)
    model = build_model(pts, Params(raster=64, slices=16))
    rng = np.random.default_rng(1234)
    q = rng.uniform(-0.9, 0.9, size=(30, 3))
    world = model.to_world(q)
    want = get_backend("numpy").evaluate_points(model, q)
    ex = explain_points(model, world)
    np.testing.assert_allclose([e["field"] for e in ex], want, rtol=0, atol=1e-6)
    for e in ex:
        np.testing.assert_allclose(recombine(e), e["field"], rtol=0, atol=1e-6)
