"""The NumPy raster renderer (neusoga_warp.render): coverage, shading, z-buffer, camera."""

import numpy as np
import pytest
import trimesh

from neusoga_warp.render import camera, rasterize, render_mesh, side_by_side

BOX = (np.full(3, -1.0), np.full(3, 1.0))
WHITE = (1.0, 1.0, 1.0)
BLACK = (0.0, 0.0, 0.0)
# face-on view of the +x face: azimuth 0, elevation 0 -> screen right = +y, up = +z
FACE_ON = {"azim": 0.0, "elev": 0.0, "box": BOX, "margin": 0.0}


def cube(edge=1.0, center=(0.0, 0.0, 0.0)):
    return trimesh.creation.box(extents=(edge, edge, edge)).apply_translation(center)


def covered(img, background=255):
    return np.any(img != background, axis=-1)


def test_cube_face_on_covers_its_exact_pixel_square():
    # 200 px over the box [-1, 1] (margin 0): 100 px per unit, so the unit cube's
    # face spans columns and rows 50..149 with its edges on pixel borders
    img = render_mesh(cube(), size=200, **FACE_ON, background=WHITE)
    mask = covered(img)
    rows, cols = np.nonzero(mask)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (50, 149, 50, 149)
    assert mask.sum() == 100 * 100


def test_cube_off_grid_edges_within_one_pixel():
    # shifted by 0.37 px right (+y) and 0.21 px up: the area stays within one
    # pixel row/column of the ideal 100 x 100 (the pixel-centre rule)
    c = cube(center=(0.0, 0.0037, 0.0021))
    mask = covered(render_mesh(c, size=200, **FACE_ON, background=WHITE))
    rows, cols = np.nonzero(mask)
    assert abs(cols.min() - 50.37) <= 1 and abs(cols.max() + 1 - 150.37) <= 1
    assert abs(rows.min() - 49.79) <= 1 and abs(rows.max() + 1 - 149.79) <= 1
    np.testing.assert_allclose(mask.sum(), 100 * 100, atol=2 * 101)  # one px per edge at most


def test_normal_incidence_brightness_is_ambient_plus_diffuse():
    img = render_mesh(
        cube(), size=200, **FACE_ON, ambient=0.2, diffuse=0.6, light=(0, 0, 1), color=WHITE
    )
    # the face normal is the light (a headlight, camera (0, 0, 1)): 0.2 + 0.6 = 0.8
    np.testing.assert_allclose(img[60:140, 60:140].astype(float), 0.8 * 255, atol=1.0)
    # at 60 degrees incidence the diffuse term halves: 0.2 + 0.3
    img = render_mesh(
        cube(),
        size=200,
        **FACE_ON,
        ambient=0.2,
        diffuse=0.6,
        light=(0, np.sin(np.pi / 3), 0.5),
        color=WHITE,
    )
    np.testing.assert_allclose(img[60:140, 60:140].astype(float), 0.5 * 255, atol=1.0)


def test_second_light_adds_its_weight():
    kw = dict(size=100, **FACE_ON, ambient=0.1, diffuse=0.5, light=(0, 0, 1), color=WHITE)
    img = render_mesh(cube(), light2=(0, 0, 1), light2_weight=0.25, **kw)
    np.testing.assert_allclose(img[50, 50].astype(float), 0.85 * 255, atol=1.0)


def test_zbuffer_near_small_cube_occludes_far_big_cube():
    big = cube(1.0, center=(-0.3, 0.0, 0.0))  # far: its +x face at x = 0.2
    small = cube(0.2, center=(0.6, 0.0, 0.0))  # near: in front of it (viewer at +x)
    for meshes in ((big, small), (small, big)):  # face order must not matter
        m = trimesh.util.concatenate(meshes)
        cam = camera(BOX, size=200, azim=0.0, elev=0.0, margin=0.0)
        fbuf, _ = rasterize(m.vertices, m.faces, cam)
        n_first = len(meshes[0].faces)
        is_small = (fbuf >= n_first) if meshes[0] is big else ((fbuf >= 0) & (fbuf < n_first))
        # the small cube covers columns/rows 90..109, the big one 50..149
        assert is_small[90:110, 90:110].all()
        assert is_small.sum() == 20 * 20
        assert (fbuf[50:150, 50:150] >= 0).all()


def test_back_faces_get_the_back_color():
    inside_out = cube()
    inside_out.invert()
    kw = dict(size=200, **FACE_ON, ambient=0.3, diffuse=0.7, light=(0, 0, 1))
    img = render_mesh(inside_out, back_color=(1.0, 0.0, 0.0), color=(0.0, 0.0, 1.0), **kw)
    # seen from behind: the far face (x = -0.5) is the visible one, flipped normal lit fully
    np.testing.assert_allclose(img[100, 100].astype(float), [255, 0, 0], atol=1.0)
    ok = render_mesh(cube(), back_color=(1.0, 0.0, 0.0), color=(0.0, 0.0, 1.0), **kw)
    np.testing.assert_allclose(ok[100, 100].astype(float), [0, 0, 255], atol=1.0)


def test_same_box_gives_the_same_pixel_scale():
    a, b = cube(1.0), cube(0.5)
    wa = covered(render_mesh(a, size=200, **FACE_ON, background=WHITE)).any(axis=0).sum()
    wb = covered(render_mesh(b, size=200, **FACE_ON, background=WHITE)).any(axis=0).sum()
    assert (wa, wb) == (100, 50)
    # any view: one box -> one camera, whatever the mesh
    c1 = camera(BOX, size=256, azim=-60, elev=25)
    c2 = camera(BOX, size=256, azim=-60, elev=25)
    assert c1.scale == c2.scale
    p = np.array([[0.3, -0.2, 0.1]])
    np.testing.assert_allclose(c1.project(p), c2.project(p))
    # the box's corners fit: every projected corner inside the image, margin kept
    lo, hi = BOX
    corners = np.array(
        [[x, y, z] for x in lo[:1].tolist() + hi[:1].tolist() for y in (-1, 1) for z in (-1, 1)]
    )
    xy = c1.project(corners)[:, :2]
    assert xy.min() >= 0.04 * 256 - 1e-9 and xy.max() <= 256 * 0.96 + 1e-9


def test_default_box_is_the_mesh_bounds():
    # without a box the mesh fills the image up to the margin, whatever its size
    for edge in (0.01, 10.0):
        mask = covered(render_mesh(cube(edge), size=100, azim=0, elev=0, margin=0.1))
        np.testing.assert_allclose(mask.any(axis=0).sum(), 80, atol=1)


def test_smooth_shading_sphere_centre_and_rim():
    s = trimesh.creation.icosphere(subdivisions=4)
    # face-on to the box [-1, 1]^3 (the sphere's bounds): radius 201 * 0.92 / 2 px
    kw = dict(size=201, azim=0, elev=0, ambient=0.1, diffuse=0.9, light=(0, 0, 1), color=WHITE)
    img = render_mesh(s, shading="smooth", **kw).astype(float)
    # centre: normal ~ view direction -> 1.0 (interpolated normals: within 1%)
    np.testing.assert_allclose(img[100, 100], 255, atol=0.01 * 255)
    # brightness at distance r from the centre ~ ambient + diffuse sqrt(1 - r^2)
    r = 0.8
    col = round(100.5 + r * 201 * 0.92 / 2 - 0.5)
    np.testing.assert_allclose(img[100, col, 0], 255 * (0.1 + 0.9 * np.sqrt(1 - r**2)), atol=6)
    flat = render_mesh(s, shading="face", **kw).astype(float)
    # face shading: constant per face, so neighbouring pixels either match or jump
    assert np.abs(np.diff(flat[100, 60:140, 0])).max() > 1.0


def test_empty_mesh_and_bad_shading():
    img = render_mesh((np.zeros((0, 3)), np.zeros((0, 3), int)), size=16)
    assert img.shape == (16, 16, 3) and (img == 255).all()
    with pytest.raises(ValueError, match="shading"):
        render_mesh(cube(), shading="phong")


def test_side_by_side_writes_png(tmp_path):
    pytest.importorskip("matplotlib")
    out = side_by_side(
        {"a": cube(), "b": cube(0.5), "none": None},
        tmp_path / "cmp.png",
        size=64,
        views=((-60, 25), (120, 25)),
        title="t",
    )
    import matplotlib.image as mpimg

    img = mpimg.imread(out)
    assert img.shape[1] == 3 * 64 and img.shape[0] > 2 * 64


def test_up_axis_turns_the_picture_upright():
    # a post along y: upright (tall) with up="y", lying (wide) with the default z
    post = trimesh.creation.box(extents=(0.2, 1.6, 0.2))
    box = (np.full(3, -1.0), np.full(3, 1.0))
    for up, tall in (("y", True), ("z", False)):
        mask = covered(render_mesh(post, size=100, azim=0, elev=0, box=box, margin=0, up=up))
        h, w = mask.any(axis=1).sum(), mask.any(axis=0).sum()
        assert (h, w) == ((80, 10) if tall else (10, 80))
    with pytest.raises(ValueError, match="up"):
        render_mesh(post, up="w")


def test_module_cli(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from neusoga_warp.render import main

    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    cube().export(a)
    cube(0.5).export(b)
    out = tmp_path / "cmp.png"
    assert main([str(a), str(b), "-o", str(out), "--size", "64", "--azim", "-60", "120"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main([str(tmp_path / "missing.ply"), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("neusoga: error:")
    assert not (tmp_path / "x.png").exists()
