"""Symbolic model JSON: exact round trip, versioning, malformed files."""

import json

import numpy as np
import pytest
from conftest import FIXTURES

from neusoga_warp import NeusogaError, load_model, save_model
from neusoga_warp.backends import get_backend
from neusoga_warp.grid import GridSpec
from neusoga_warp.model import FORMAT_VERSION


@pytest.fixture
def model():
    return load_model(FIXTURES / "model_synthetic.json")


def test_round_trip_reproduces_field_exactly(model, tmp_path):
    path = save_model(model, tmp_path / "m.json")
    again = load_model(path)
    be = get_backend("numpy")
    grid = GridSpec.cube(24)
    np.testing.assert_array_equal(be.evaluate_grid(again, grid), be.evaluate_grid(model, grid))
    assert json.loads(path.read_text()) == model.to_dict()
    for a in range(3):
        for r1, r2 in zip(model.views[a].rings, again.views[a].rings, strict=False):
            np.testing.assert_array_equal(r1, r2)


def _write(tmp_path, d):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


def test_newer_version_refused(model, tmp_path):
    d = model.to_dict()
    d["version"] = FORMAT_VERSION + 1
    with pytest.raises(NeusogaError, match="newer than this neusoga-warp"):
        load_model(_write(tmp_path, d))


@pytest.mark.parametrize(
    "mutate, msg",
    [
        (lambda d: d.pop("format"), "not a neusoga model"),
        (lambda d: d.pop("stacks"), "malformed"),
        (lambda d: d["params"].update(n=11), "smoothness order"),
        (lambda d: d["params"].update(bogus=1), "unknown parameters"),
        (lambda d: d["views"][0]["rings"].append([[0, 0], [1, 1]]), "malformed"),
        (lambda d: d["stacks"][0].update(spacing=-1.0), "spacing"),
        (lambda d: d["stacks"][1]["positions"].pop(), "positions"),
    ],
)
def test_malformed_refused(model, tmp_path, mutate, msg):
    d = model.to_dict()
    mutate(d)
    with pytest.raises(NeusogaError, match=msg):
        load_model(_write(tmp_path, d))


def test_not_json(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{nope")
    with pytest.raises(NeusogaError, match="not valid JSON"):
        load_model(p)
    with pytest.raises(NeusogaError, match="cannot read model file"):
        load_model(tmp_path / "missing.json")


def test_files_without_corner_deg_load_with_the_old_default(model, tmp_path):
    """``corner_deg`` changed default (50 -> 75, issue 14 round 15): a file keeps the value
    its rings were fitted with, and one without the key was fitted with 50."""
    from neusoga_warp.model import Params

    assert Params().corner_deg == 75.0
    path = save_model(model, tmp_path / "m.json")
    d = json.loads(path.read_text())
    assert d["params"]["corner_deg"] == model.params.corner_deg == 75.0  # the fixture's own
    del d["params"]["corner_deg"]  # a file written before the key existed
    old = tmp_path / "old.json"
    old.write_text(json.dumps(d))
    assert load_model(old).params.corner_deg == 50.0
    d["params"]["corner_deg"] = 60.0
    old.write_text(json.dumps(d))
    assert load_model(old).params.corner_deg == 60.0
