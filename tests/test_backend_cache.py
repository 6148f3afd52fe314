"""A kernel backend's prepared model cannot go stale: edits in place are seen.

The prepared tables are cached under a content digest of the model (rings,
stack positions and spacing, n, delta, tau, eps); eps is read from the live
model at every launch.  So evaluating, editing the model in place, and
evaluating again must give exactly what a fresh backend gives.
"""

from __future__ import annotations

import numpy as np
from conftest import load_json_fixture

from neusoga_warp.grid import GridSpec
from neusoga_warp.model import Model, Sheet


def _fresh(backend):
    return type(backend)(backend.device)


def _model() -> Model:
    return Model.from_dict(load_json_fixture("model_synthetic.json"), source="synthetic")


def test_in_place_edits_are_seen(kernel_backend):
    be = kernel_backend
    model = _model()
    grid = GridSpec.cube(24)
    pts = np.random.default_rng(1234).uniform(-0.9, 0.9, (5000, 3))
    before = be.evaluate_grid(model, grid, consensus="vote")
    before_pts = be.evaluate_points(model, pts, consensus="vote")

    # 1. a ring edited in place (the arrays the cache was built from)
    ring = model.stacks[2].sheets[6].rings[0]
    ring *= 0.6
    model.views[0].rings[0][:, 0] += 0.1
    after = be.evaluate_grid(model, grid, consensus="vote")
    fresh = _fresh(be).evaluate_grid(model, grid, consensus="vote")
    np.testing.assert_array_equal(after, fresh)
    assert np.abs(after - before).max() > 0.5  # the edit changed the field
    np.testing.assert_array_equal(
        be.evaluate_points(model, pts, consensus="vote"),
        _fresh(be).evaluate_points(model, pts, consensus="vote"),
    )

    # 2. eps changed on the live parameters
    model.params.eps = 0.05
    after_eps = be.evaluate_points(model, pts, consensus="vote")
    np.testing.assert_array_equal(
        after_eps, _fresh(be).evaluate_points(model, pts, consensus="vote")
    )
    assert np.abs(after_eps - before_pts).max() > 1e-3
    np.testing.assert_array_equal(
        be.evaluate_grid(model, grid, consensus="vote"),
        _fresh(be).evaluate_grid(model, grid, consensus="vote"),
    )

    # 3. delta (from delta_px) changes the tables too
    model.params.delta_px = 3.0
    np.testing.assert_array_equal(
        be.evaluate_grid(model, grid, consensus="intersection"),
        _fresh(be).evaluate_grid(model, grid, consensus="intersection"),
    )


def test_sheet_replaced_in_place(kernel_backend):
    """A sheet swapped for another (what the model tools do) on the same model object."""
    be = kernel_backend
    model = _model()
    grid = GridSpec.cube(20)
    before = be.evaluate_grid(model, grid, consensus="hull")
    model.views[2] = Sheet(model.views[2].rings[:1])  # the top view without its hole
    got = be.evaluate_grid(model, grid, consensus="hull")
    np.testing.assert_array_equal(got, _fresh(be).evaluate_grid(model, grid, consensus="hull"))
    assert np.abs(got - before).max() > 0.5
