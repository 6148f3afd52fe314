"""Slices K from the number of points (Params.slices = 0, model.auto_slices)."""

from __future__ import annotations

import math

import numpy as np
from synthetic import sphere

from neusoga_warp.model import Model, Params, Sheet, Stack, auto_slices
from neusoga_warp.observe.cloud import observe_cloud


def test_auto_slices_values():
    # K = 64 (n / 10^4)^0.4 clipped to [24, 64]: SPEC 6.3's 64 from 10^4 points on
    assert auto_slices(10_000) == 64 and auto_slices(10**7) == 64
    assert auto_slices(3_000) == 40  # round(64 * 0.3^0.4) = round(39.6)
    assert auto_slices(1_000) == 25 and auto_slices(10) == 24
    ks = [auto_slices(n) for n in range(500, 20_000, 250)]
    assert ks == sorted(ks)  # monotone in n


def test_observation_resolves_and_records_slices():
    pts, _ = sphere(3000, np.random.default_rng(0))
    model, kept = observe_cloud(pts, Params(), workers=1)
    assert model.params.slices == auto_slices(len(kept)) == 40
    assert model.metadata["slices_auto"] == {"n_points": len(kept), "slices": 40}
    # SPEC 6.3: K_a = max(1, ceil((hi - lo) K / 2)) on each axis; the sphere spans
    # [-1/1.1, 1/1.1] in every axis of the normalized domain
    for st in model.stacks:
        assert len(st.sheets) == math.ceil((2 / 1.1) * 40 / 2 - 1e-9)
    fixed, _ = observe_cloud(pts, Params(slices=64), workers=1)
    assert fixed.params.slices == 64 and "slices_auto" not in fixed.metadata


def test_hand_made_model_gets_spec_default():
    empty = [Sheet([]) for _ in range(3)]
    stacks = [Stack(axis=a, positions=[0.0], spacing=0.1, sheets=[Sheet([])]) for a in range(3)]
    m = Model(center=np.zeros(3), scale=1.0, params=Params(), views=empty, stacks=stacks)
    assert m.params.slices == 64
