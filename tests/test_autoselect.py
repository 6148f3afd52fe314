"""consensus="auto": the mode whose surface fits the input points best (neusoga_warp.autoselect).

The choice is checked on fields whose right answer is known (two spheres,
points on one of them), then end to end: build_model resolves it, the scores
are kept in the metadata, an unresolved model refuses to evaluate, and a
saved model re-evaluates with the chosen mode without the points.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from neusoga_warp.autoselect import (
    CANDIDATES,
    choose_consensus,
    fit_to_points,
    score_tolerance,
    select_grid,
    surface_samples,
)
from neusoga_warp.backends import get_backend
from neusoga_warp.errors import NeusogaError
from neusoga_warp.grid import GridSpec
from neusoga_warp.model import Model, Params
from neusoga_warp.pipeline import build_model, resolve_consensus


def sphere_points(n, radius=1.0, seed=0):
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return radius * p / np.linalg.norm(p, axis=1, keepdims=True)


def ball_field(grid: GridSpec, radius: float) -> np.ndarray:
    """A smooth 0..1 field, 0.5 on the sphere of ``radius`` (normalized units)."""
    r = np.linalg.norm(grid.points(), axis=1).reshape(grid.shape)
    return (1.0 / (1.0 + np.exp((r - radius) / 0.02))).astype(np.float32)


UNIT = SimpleNamespace(center=np.zeros(3), scale=1.0, rotation=np.eye(3), metadata={})


def test_select_grid_follows_the_raster():
    assert [select_grid(Params(raster=r)) for r in (16, 32, 64, 96, 128, 256, 512)] == [
        64,
        64,
        64,
        96,
        128,
        128,
        128,
    ]


def test_tolerance_is_one_percent_or_the_spacing():
    dense = sphere_points(20000)
    tol = score_tolerance(UNIT, dense)
    # bounding box of the unit sphere: diagonal 2 sqrt(3) (sampled: within 1%)
    assert tol == pytest.approx(0.01 * 2 * np.sqrt(3), rel=0.01)
    sparse = sphere_points(300)
    # 300 points on area 4 pi: median spacing ~ 0.5 sqrt(4 pi / 300) ~ 0.1
    tol_s = score_tolerance(UNIT, sparse)
    assert 0.15 < tol_s < 0.4
    assert tol_s > 5 * tol


def test_fit_to_points_tells_the_right_surface():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    # 5000 points on area pi: spacing ~0.013, so a tolerance of 0.03 covers the surface
    on = fit_to_points(mesh, sphere_points(5000, 0.5), tol=0.03)
    assert on["precision"] > 0.98 and on["recall"] > 0.98 and on["fscore"] > 0.98
    off = fit_to_points(mesh, sphere_points(5000, 0.6), tol=0.03)
    assert off["fscore"] < 0.01


def test_surface_samples_are_trimeshs():
    """The sampler of the scores draws trimesh's ``sample_surface`` samples bit for bit
    (so the choice is what it was with trimesh's), on meshes of uneven face areas."""
    import trimesh

    for k, mesh in enumerate(
        [trimesh.creation.icosphere(subdivisions=3), trimesh.creation.box((1, 2, 0.1))]
    ):
        mesh = trimesh.Trimesh(mesh.vertices * [1.0, 0.3, 2.0], mesh.faces, process=False)
        for seed in (0, 3):
            want = trimesh.sample.sample_surface(mesh, 5000 + k, seed=seed)[0]
            np.testing.assert_array_equal(surface_samples(mesh, 5000 + k, seed=seed), want)


def test_fit_to_points_counts_a_point_exactly_at_tol():
    """The searches stop at ``tol`` (distance_upper_bound) yet a distance equal to it
    still counts, as ``d <= tol`` did with the full search."""
    import trimesh

    mesh = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
    # 0.5 above one of the surface samples (z = 0): its distance is exactly 0.5
    pts = surface_samples(mesh, 2000, seed=0)[:1] + np.array([0.0, 0.0, 0.5])
    assert fit_to_points(mesh, pts, tol=0.5, samples=2000)["recall"] == 1.0
    assert fit_to_points(mesh, pts, tol=0.4999, samples=2000)["recall"] == 0.0


@pytest.mark.parametrize("truth", CANDIDATES)
def test_choice_goes_to_the_candidate_on_the_points(truth):
    grid = GridSpec.cube(64)
    # the right candidate has the sphere of the points, the others one 0.1 or 0.2 smaller
    others = iter((0.4, 0.3))
    radii = {m: 0.5 if m == truth else next(others) for m in CANDIDATES}
    calls = []

    def evaluate(mode):
        calls.append(mode)
        return ball_field(grid, radii[mode])

    mode, scores, fields, meshes = choose_consensus(UNIT, sphere_points(4000, 0.5), evaluate, grid)
    assert mode == truth
    assert calls == list(CANDIDATES)
    assert scores[truth]["fscore"] > 0.95
    assert all(scores[m]["fscore"] < 0.2 for m in CANDIDATES if m != truth)
    assert scores["grid"] == [64, 64, 64] and scores["tol"] > 0
    assert meshes[truth].is_watertight and fields[truth].shape == grid.shape


def test_candidate_without_surface_scores_zero_and_ties_go_first():
    grid = GridSpec.cube(32)
    pts = sphere_points(2000, 0.5)

    def empty_intersection(mode):
        return ball_field(grid, 0.5) if mode == "vote" else np.zeros(grid.shape, np.float32)

    mode, scores, _, meshes = choose_consensus(UNIT, pts, empty_intersection, grid)
    assert mode == "vote" and meshes["intersection"] is None and meshes["hull"] is None
    assert scores["intersection"] == {"precision": 0.0, "recall": 0.0, "fscore": 0.0}
    # identical fields: the tie goes to the first candidate
    mode, scores, _, _ = choose_consensus(UNIT, pts, lambda m: ball_field(grid, 0.5), grid)
    assert mode == CANDIDATES[0] == "vote"
    assert len({scores[m]["fscore"] for m in CANDIDATES}) == 1


@pytest.fixture(scope="module")
def cloud():
    # a sphere of radius 2 off the origin: the model's normalization is exercised
    return sphere_points(6000, 2.0, seed=3) + np.array([1.0, -0.5, 3.0])


def test_build_model_resolves_auto(cloud, tmp_path):
    from neusoga_warp.model import load_model, save_model

    params = Params(raster=64, slices=16)
    assert params.consensus == "auto" == Params().consensus
    model = build_model(cloud, params, backend="numpy", workers=1)
    auto = model.metadata["consensus_auto"]
    assert model.params.consensus == auto["chosen"] in CANDIDATES
    assert auto["candidates"] == list(CANDIDATES) and auto["grid"] == [64, 64, 64]
    best = max(auto[m]["fscore"] for m in CANDIDATES)
    assert auto[auto["chosen"]]["fscore"] == best > 0.95
    # 1% of the cloud's diagonal (4 sqrt(3)), or 2.5 spacings of these 6000 points
    # on area 16 pi (median nearest neighbour ~0.045): the larger, ~0.11
    assert auto["tol"] >= 0.04 * np.sqrt(3) * 0.99
    assert auto["tol"] == pytest.approx(0.11, rel=0.15)
    # saved and loaded: the concrete mode, no points needed to evaluate
    save_model(model, tmp_path / "m.json")
    loaded = load_model(tmp_path / "m.json")
    assert loaded.params.consensus == model.params.consensus
    assert loaded.metadata["consensus_auto"]["chosen"] == auto["chosen"]
    be = get_backend("numpy")
    g = GridSpec.cube(24)
    np.testing.assert_array_equal(be.evaluate_grid(loaded, g), be.evaluate_grid(model, g))
    # `neusoga inspect` says what was chosen and why
    from neusoga_warp.tools.summary import format_summary, summarize

    text = format_summary(summarize(loaded))
    assert f"consensus auto chose {auto['chosen']}" in text
    assert f"{auto['chosen']} {auto[auto['chosen']]['fscore']:.3f}" in text


def test_unresolved_auto_refuses_to_evaluate_then_resolves(cloud):
    params = Params(raster=48, slices=16)
    model = build_model(cloud, params, workers=1, resolve=False)
    assert model.params.consensus == "auto" and "consensus_auto" not in model.metadata
    be = get_backend("numpy")
    with pytest.raises(NeusogaError, match="'auto', not yet chosen"):
        be.evaluate_grid(model, GridSpec.cube(8))
    with pytest.raises(NeusogaError, match="auto"):
        be.evaluate_points(model, np.zeros((1, 3)))
    # an explicit mode still evaluates it
    assert be.evaluate_grid(model, GridSpec.cube(8), consensus="vote").shape == (8, 8, 8)
    grid, field, mesh = resolve_consensus(model, cloud, be)
    assert model.params.consensus in CANDIDATES
    assert grid.shape == (64, 64, 64) and field.shape == grid.shape and mesh.is_watertight
    resolved = build_model(cloud, params, backend=be, workers=1)
    assert resolved.params.consensus == model.params.consensus
    assert resolved.metadata["consensus_auto"] == model.metadata["consensus_auto"]
    # nothing to choose any more
    assert resolve_consensus(model, cloud, be) == (None, None, None)


def test_unresolved_auto_round_trips_through_json():
    model = Model.from_dict(
        build_model(sphere_points(3000), Params(raster=32, slices=8), resolve=False).to_dict()
    )
    assert model.params.consensus == "auto"
    with pytest.raises(NeusogaError, match="resolve_consensus"):
        get_backend("numpy").evaluate_grid(model, GridSpec.cube(8))


def test_scoring_a_stride_widens_the_tolerance_with_it():
    # the candidates are scored against a stride of the points, and the tolerance's
    # spacing term is that stride's: a sparse stride does not fault the right surface
    grid = GridSpec.cube(48)
    pts = sphere_points(4000, 0.5, seed=5)
    _, full, _, _ = choose_consensus(UNIT, pts, lambda m: ball_field(grid, 0.5), grid)
    _, strided, _, _ = choose_consensus(
        UNIT, pts, lambda m: ball_field(grid, 0.5), grid, max_points=500, samples=2000
    )
    assert full["tol"] == score_tolerance(UNIT, pts)
    assert strided["tol"] == score_tolerance(UNIT, pts[::8]) > full["tol"]
    # the right surface fits either way: F within 3% of 1 (48^3, 2000 samples)
    assert min(full["vote"]["fscore"], strided["vote"]["fscore"]) > 0.97


@pytest.mark.parametrize(
    ("fs", "chosen"),
    [
        ((0.950, 0.9515, 0.9), "vote"),  # a lead under TIE_F is noise: the earlier wins
        ((0.950, 0.9525, 0.9), "intersection"),  # over it: the better wins
        ((0.90, 0.9515, 0.953), "intersection"),  # the earliest within TIE_F of the best
    ],
)
def test_near_ties_go_to_the_earlier_candidate(fs, chosen, monkeypatch):
    from neusoga_warp import autoselect

    assert autoselect.TIE_F == 0.002
    # each candidate gets its own ball; the mocked score reads which one it was
    # handed (candidates are scored in threads, in no fixed order)
    radius = dict(zip(CANDIDATES, (0.5, 0.4, 0.3), strict=True))

    def score(mesh, *a, **k):
        r = float(np.linalg.norm(mesh.vertices, axis=1).mean())
        mode = min(CANDIDATES, key=lambda m: abs(radius[m] - r))
        return {"precision": 1, "recall": 1, "fscore": fs[CANDIDATES.index(mode)]}

    monkeypatch.setattr(autoselect, "fit_to_points", score)
    grid = GridSpec.cube(24)
    mode, scores, _, _ = choose_consensus(
        UNIT, sphere_points(500, 0.5), lambda m: ball_field(grid, radius[m]), grid
    )
    assert [scores[m]["fscore"] for m in CANDIDATES] == list(fs)
    assert mode == chosen


def test_hull_is_compared_again_on_a_finer_grid_only_for_thin_walls():
    from neusoga_warp.autoselect import THIN_SELECT_GRID, recheck_grid
    from neusoga_warp.observe.fit import THIN_SHARE

    def model(thin, raster=256):
        return SimpleNamespace(
            params=Params(raster=raster), metadata={"delta_auto": {"thin_share": thin}}
        )

    thin = THIN_SHARE[1]
    assert recheck_grid(model(thin), "hull", 128) == 256
    assert recheck_grid(model(thin, raster=1024), "hull", 128) == THIN_SELECT_GRID
    assert recheck_grid(model(thin), "vote", 128) is None  # only a hull win is suspect
    assert recheck_grid(model(0.5 * thin), "hull", 128) is None  # not thin-walled
    assert recheck_grid(model(thin, raster=128), "hull", 128) is None  # nothing finer
    assert recheck_grid(SimpleNamespace(params=Params(), metadata={}), "hull", 128) is None


@pytest.mark.slow
def test_open_bin_is_not_closed_by_the_hull():
    # an open-top box of single panels: on 128^3 the slice modes' 3 px walls break up
    # and hull (which closes the top) wins; compared again on 256^3, a slice mode wins
    import trimesh

    from neusoga_warp.io import sample_mesh

    b = trimesh.creation.box(extents=(1.0, 0.7, 0.5))
    bin_ = trimesh.Trimesh(b.vertices, b.faces[b.face_normals[:, 2] < 0.9], process=False)
    pts = sample_mesh(bin_, 10000, seed=0)
    model = build_model(pts, workers=1)
    auto = model.metadata["consensus_auto"]
    assert auto["coarse"]["grid"] == [128, 128, 128]
    coarse = {m: auto["coarse"][m]["fscore"] for m in CANDIDATES}
    assert max(coarse, key=coarse.get) == "hull"
    assert auto["grid"] == [256, 256, 256]
    assert auto["chosen"] != "hull"
    assert auto[auto["chosen"]]["fscore"] > auto["hull"]["fscore"] + 0.05
