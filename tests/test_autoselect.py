"""consensus="auto": the mode whose surface fits the input points best (neusoga_warp.autoselect).

The choice is checked on fields whose right answer is known (two spheres,
points on one of them), then end to end: build_model resolves it, the scores
are kept in the metadata, an unresolved model refuses to evaluate, and a
saved model re-evaluates with the chosen mode without the points.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from neusoga_warp import autoselect
from neusoga_warp.autoselect import (
    CANDIDATES,
    RECHECK_F,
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
        # with the unit normals of the faces drawn: trimesh's face normals of its faces
        got, nrm = surface_samples(mesh, 5000 + k, seed=0, normals=True)
        want, face = trimesh.sample.sample_surface(mesh, 5000 + k, seed=0)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_allclose(nrm, mesh.face_normals[face], rtol=0, atol=1e-12)


def test_point_normals_are_the_local_planes():
    from neusoga_warp.autoselect import point_normals

    pts = sphere_points(4000, 0.5, seed=2)
    n = point_normals(pts)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # the radial direction, up to sign: 12 neighbours span ~0.05 of a 0.5 sphere
    cos = np.abs((n * pts).sum(axis=1)) / np.linalg.norm(pts, axis=1)
    assert np.median(cos) > 0.999 and cos.min() > 0.99


def test_fine_score_measures_to_the_planes_not_the_points():
    """A surface exactly on a sparse cloud's surface is half a spacing from the nearest
    point between the points: point to point it fails half the tolerance where that is
    below the spacing; point to plane it scores ~1, and a surface offset by 0.7 ``tol``
    still scores 0."""
    import trimesh
    from scipy.spatial import cKDTree

    from neusoga_warp.autoselect import fit_to_points

    # a 1 x 1 square sampled on a 0.05 lattice: every point of it within tol = 0.04 of
    # one, but only half of it within tol / 2 (pi 0.02^2 / 0.05^2)
    g = np.arange(0.025, 1.0, 0.05)
    pts = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    pts = np.c_[pts, np.zeros(len(pts))]
    sq = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    tol = 0.04
    on = fit_to_points(sq, pts, tol, samples=20000)
    d, _ = cKDTree(pts).query(surface_samples(sq, 20000, seed=0))
    assert 0.45 < (d <= 0.5 * tol).mean() < 0.55  # point to point: half miss tol / 2
    assert on["fscore"] > 0.999
    assert on["fscore_fine"] > 0.999
    up = trimesh.Trimesh(sq.vertices + np.array([0.0, 0.0, 0.7 * tol]), sq.faces)
    assert fit_to_points(up, pts, tol, samples=20000)["fscore_fine"] == 0.0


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
    zero = {"precision": 0.0, "recall": 0.0, "fscore": 0.0, "fscore_fine": 0.0}
    assert scores["intersection"] == zero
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
    assert best > 0.95 and auto[auto["chosen"]]["fscore"] >= best - autoselect.NEAR_F
    # the finer F only for a near tie (`needs_fine`), and there at most about the F
    near = autoselect.needs_fine(auto, thin_walled=autoselect.thin_walled(model))
    assert [m for m in CANDIDATES if "fscore_fine" in auto[m]] == near
    assert all(0.0 <= auto[m]["fscore_fine"] <= auto[m]["fscore"] + 0.05 for m in near)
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
        # (F, F at half the tolerance) of vote, intersection, hull
        (((0.950, 0.97), (0.9545, 0.97), (0.90, 0.50)), "vote"),  # a near tie, equal finer
        (((0.950, 0.97), (0.9555, 0.90), (0.90, 0.50)), "intersection"),  # a lead past NEAR_F
        (((0.950, 0.90), (0.9545, 0.96), (0.90, 0.99)), "intersection"),  # closer, finer
        (((0.9545, 0.95), (0.950, 0.98), (0.90, 0.99)), "intersection"),  # hull is not near
        (((0.950, 0.971), (0.952, 0.973), (0.951, 0.975)), "vote"),  # within TIE_FINE finer
        (((0.950, 0.969), (0.952, 0.973), (0.951, 0.975)), "intersection"),  # vote is not
        (((0.90, 0.90), (0.952, 0.96), (0.951, 0.975)), "hull"),  # vote is not near
    ],
)
def test_near_ties_are_decided_at_the_finer_tolerance(fs, chosen, monkeypatch):
    from neusoga_warp import autoselect

    assert (autoselect.NEAR_F, autoselect.FINE_TOL, autoselect.TIE_FINE) == (0.005, 0.5, 0.005)
    # each candidate gets its own ball; the mocked score reads which one it was
    # handed (candidates are scored in threads, in no fixed order)
    radius = dict(zip(CANDIDATES, (0.5, 0.4, 0.3), strict=True))

    normals_made = []

    class Fit:
        def __init__(self, f, fine):
            self.f, self.f_fine = f, fine

        def score(self):
            return {"precision": 1, "recall": 1, "fscore": self.f}

        def fine(self, normals):
            assert normals.shape == (500, 3)
            return self.f_fine

    def measure(mesh, *a, **k):
        r = float(np.linalg.norm(mesh.vertices, axis=1).mean())
        mode = min(CANDIDATES, key=lambda m: abs(radius[m] - r))
        return Fit(*fs[CANDIDATES.index(mode)])

    def normals(points, tree=None):
        normals_made.append(len(points))
        return np.zeros((len(points), 3))

    monkeypatch.setattr(autoselect, "measure_fit", measure)
    monkeypatch.setattr(autoselect, "point_normals", normals)
    grid = GridSpec.cube(24)
    mode, scores, _, _ = choose_consensus(
        UNIT, sphere_points(500, 0.5), lambda m: ball_field(grid, radius[m]), grid
    )
    assert [scores[m]["fscore"] for m in CANDIDATES] == [f for f, _ in fs]
    # the finer F is measured (and the points' normals made, once) for a near tie only
    near = [m for m, (f, _) in zip(CANDIDATES, fs, strict=True) if f >= max(fs)[0] - 0.005]
    fine = {m: scores[m]["fscore_fine"] for m in CANDIDATES if "fscore_fine" in scores[m]}
    if len(near) > 1:
        assert fine == {m: fs[CANDIDATES.index(m)][1] for m in near} and normals_made == [500]
    else:
        assert fine == {} and normals_made == []
    assert mode == chosen
    # the rule alone, and on scores written before the finer F (the F at tol for both)
    assert autoselect.pick(scores) == chosen
    old = {m: {"fscore": f} for m, (f, _) in zip(CANDIDATES, fs, strict=True)}
    top = max(f for f, _ in fs)
    assert autoselect.pick(old) == next(
        m for m, (f, _) in zip(CANDIDATES, fs, strict=True) if f >= top - autoselect.NEAR_F
    )


def test_pick_on_measured_scores():
    """`pick` on the scores the choice measured (10^4 points, 128^3; F, and F at half the
    tolerance to the points' planes, of vote / intersection / hull) where the finer F
    decides."""
    from neusoga_warp.autoselect import pick, thin_walled

    def sc(*fs):
        return {
            m: {"fscore": f, "fscore_fine": g} for m, (f, g) in zip(CANDIDATES, fs, strict=True)
        }

    # a thin disk (thin-walled): intersection leads by 0.003 at 1%, vote lies closer
    # (hull closer still, by less than TIE_FINE)
    disk = sc((0.9943, 0.9610), (0.9976, 0.9483), (0.9936, 0.9636))
    assert pick(disk, thin_walled=True) == pick(disk) == "vote"
    # plate_holes with Gaussian noise (thick): intersection is closer by 0.025
    plate = sc((0.9982, 0.9366), (0.9996, 0.9614), (0.9128, 0.4347))
    assert pick(plate) == "intersection"
    # chair_0001 (thin-walled): the 1% F alone picks vote, and vote stays
    chair = sc((0.9922, 0.8932), (0.9918, 0.9581), (0.5015, 0.4258))
    assert pick(chair) == "intersection" and pick(chair, thin_walled=True) == "vote"
    # the bathtub: intersection by 0.055 at 1%, whatever the finer F
    tub = sc((0.9072, 0.99), (0.9624, 0.905), (0.6118, 0.5712))
    assert pick(tub) == pick(tub, thin_walled=True) == "intersection"
    meta = SimpleNamespace(metadata={"delta_auto": {"thin_share": 0.407}})
    assert thin_walled(meta) and not thin_walled(SimpleNamespace(metadata={}))


def test_fine_score_is_the_f_at_half_the_tolerance():
    """``fscore_fine`` is the F at ``FINE_TOL * tol`` (to the points' planes): a surface
    off the points by 0.7 tol scores 1 at tol and 0 at half of it."""
    from neusoga_warp.autoselect import fit_to_points

    pts = sphere_points(3000, 0.5, seed=1)  # spacing ~0.03: every sample within tol / 2
    tol = 0.08
    on = fit_to_points(trimesh.creation.icosphere(4, 0.5), pts, tol, samples=4000)
    off = fit_to_points(trimesh.creation.icosphere(4, 0.5 + 0.7 * tol), pts, tol, samples=4000)
    assert on["fscore_fine"] > 0.97 and off["fscore"] > 0.97
    assert off["fscore_fine"] < 0.05


def test_hull_is_compared_again_on_a_finer_grid_only_for_thin_walls():
    from neusoga_warp.autoselect import RECHECK_F, THIN_SELECT_GRID, recheck_grid
    from neusoga_warp.observe.fit import THIN_SHARE

    def model(thin, raster=256):
        return SimpleNamespace(
            params=Params(raster=raster), metadata={"delta_auto": {"thin_share": thin}}
        )

    thin = THIN_SHARE[1]
    assert recheck_grid(model(thin), "hull", 128) == 256
    assert recheck_grid(model(thin, raster=1024), "hull", 128) == THIN_SELECT_GRID
    assert recheck_grid(model(thin), "vote", 128) is None  # a slice mode's win stands ...
    assert recheck_grid(model(thin), "vote", 128, RECHECK_F) is None
    # ... unless it covers the points poorly (walls broken up on the coarse grid)
    assert recheck_grid(model(thin), "vote", 128, RECHECK_F - 0.01) == 256
    assert recheck_grid(model(thin), "intersection", 128, 0.5) == 256
    assert recheck_grid(model(0.5 * thin), "vote", 128, 0.5) is None  # not thin-walled
    assert recheck_grid(model(0.5 * thin), "hull", 128) is None  # not thin-walled
    assert recheck_grid(model(thin, raster=128), "hull", 128) is None  # nothing finer
    assert recheck_grid(SimpleNamespace(params=Params(), metadata={}), "hull", 128) is None


@pytest.mark.slow
def test_open_bin_is_not_closed_by_the_hull():
    # an open-top box of single panels: on 128^3 the slice modes' 3 px walls break up,
    # so hull (which closes the top) wins or the best F is low; compared again on
    # 256^3, a slice mode wins clearly
    import trimesh

    from neusoga_warp.io import sample_mesh

    b = trimesh.creation.box(extents=(1.0, 0.7, 0.5))
    bin_ = trimesh.Trimesh(b.vertices, b.faces[b.face_normals[:, 2] < 0.9], process=False)
    pts = sample_mesh(bin_, 10000, seed=0)
    model = build_model(pts, workers=1)
    auto = model.metadata["consensus_auto"]
    assert auto["coarse"]["grid"] == [128, 128, 128]
    coarse = {m: auto["coarse"][m]["fscore"] for m in CANDIDATES}
    assert max(coarse, key=coarse.get) == "hull" or max(coarse.values()) < RECHECK_F
    assert auto["grid"] == [256, 256, 256]
    assert auto["chosen"] != "hull"
    assert auto[auto["chosen"]]["fscore"] > auto["hull"]["fscore"] + 0.05


def test_point_normals_are_the_least_principal_axes():
    """`point_normals` (closed-form eigenvalue, cross products) against ``np.linalg.eigh`` of
    the same covariances: random clouds, a plane, degenerate neighbourhoods (a line, a
    cube's corners: equal eigenvalues go to eigh) and a flat, far-off, rotated patch."""
    from scipy.spatial import cKDTree

    from neusoga_warp.autoselect import NORMAL_K, _least_axis, point_normals

    rng = np.random.default_rng(5)

    def eigh_normals(p):
        _, j = cKDTree(p).query(p, k=NORMAL_K)
        nb = p[j] - p[j].mean(axis=1, keepdims=True)
        return np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))[1][:, :, 0]

    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    patch = np.c_[rng.random((400, 2)), 1e-4 * rng.normal(size=400)] @ rot.T + 1e3
    for p in (rng.normal(size=(2000, 3)), sphere_points(3000, 0.5), patch):
        got, want = point_normals(p), eigh_normals(p)
        # the same axis as eigh's, up to sign, component by component (so unit length too)
        sign = np.sign(np.einsum("ij,ij->i", got, want))[:, None]
        assert np.abs(got - sign * want).max() < 1e-4
    plane = np.c_[rng.random((500, 2)), np.zeros(500)]
    assert np.abs(point_normals(plane)[:, 2]).min() > 1 - 1e-12
    # equal smaller eigenvalues, where every cross product vanishes (the closed form alone
    # would return the zero vector): a line along x (least eigenvalue 0, any axis in the
    # y-z plane) and a cube's corners (2 I: any axis); the result is still a unit
    # eigenvector of the least eigenvalue
    for m, least in ((np.diag([1.0, 0.0, 0.0]), 0.0), (np.eye(3) * 2.0, 2.0)):
        a, b, c, d, e, f = (
            np.array([m[i, j]]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
        )
        got = _least_axis(a, b, c, d, e, f)[0]
        assert abs(np.linalg.norm(got) - 1.0) < 1e-12
        assert np.abs(m @ got - least * got).max() < 1e-12
