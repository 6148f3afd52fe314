"""Slices' holes by the nesting of their dotted boundaries (observe/nesting.py, Params.holes)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from scipy import ndimage
from synthetic import torus

from neusoga_warp.model import Model, Params
from neusoga_warp.observe.cloud import observe_cloud
from neusoga_warp.observe.nesting import cut_nested_holes, nested_holes
from neusoga_warp.observe.solidify import solidify
from neusoga_warp.progress import Progress


def dotted_circle(img, c, r, step_px=1.6, rng=None, gap_deg=0.0):
    """Pixels of a dotted circle (one dot every ``step_px`` of arc), an optional gap."""
    n = int(2 * np.pi * r / step_px)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    if rng is not None:
        t = t + rng.uniform(-0.3, 0.3, n) * step_px / r
    keep = (np.degrees(t) % 360) >= gap_deg
    i = np.round(c[0] + r * np.cos(t[keep])).astype(int)
    j = np.round(c[1] + r * np.sin(t[keep])).astype(int)
    img[i, j] = True
    return img


def disc(shape, c, r):
    ii, jj = np.indices(shape)
    return (ii - c[0]) ** 2 + (jj - c[1]) ** 2 <= r * r


def closed(dots):
    sol = solidify(dots)
    return sol, cut_nested_holes(dots, sol.mask, sol.radius)


def test_annulus_gets_its_hole_back():
    dots = np.zeros((200, 200), bool)
    dotted_circle(dots, (100, 100), 80, rng=np.random.default_rng(0))
    dotted_circle(dots, (100, 100), 40, rng=np.random.default_rng(1))
    sol, out = closed(dots)
    truth = disc(dots.shape, (100, 100), 80) & ~disc(dots.shape, (100, 100), 40)
    assert sol.mask[100, 100]  # fill_holes filled the hole (SPEC 6.4 as written)
    assert not out[100, 100]
    iou = (out & truth).sum() / (out | truth).sum()
    assert iou > 0.97, iou  # the annulus within about a pixel of its two circles
    # nothing outside the hole changed
    assert not (out & ~sol.mask).any()


def test_single_boundary_and_thin_wall_unchanged():
    one = dotted_circle(np.zeros((200, 200), bool), (100, 100), 70)
    sol, out = closed(one)
    np.testing.assert_array_equal(out, sol.mask)
    # two boundaries closer than the closing merge into one band: a wall stays filled
    # (nothing to tell it from a solid section's single band), as before
    wall = dotted_circle(np.zeros((200, 200), bool), (100, 100), 70)
    dotted_circle(wall, (100, 100), 68)
    sol, out = closed(wall)
    np.testing.assert_array_equal(out, sol.mask)


def test_island_in_hole_in_annulus():
    dots = np.zeros((240, 240), bool)
    for r in (100, 65, 30):  # depth 1 (solid), 2 (hole), 3 (island: solid again)
        dotted_circle(dots, (120, 120), r)
    _, out = closed(dots)
    assert out[120, 120 + 80]  # the annulus
    assert not out[120, 120 + 48]  # the hole between r = 30 and 65
    assert out[120, 120]  # the island inside the hole


def test_inner_gap_wider_than_the_closing():
    # the inner circle has a 25-degree gap (17 px): the closing at its radius leaves the
    # hole connected to the annulus; the nesting is read again at 2x and 3x the radius
    dots = np.zeros((200, 200), bool)
    dotted_circle(dots, (100, 100), 80)
    dotted_circle(dots, (100, 100), 40, gap_deg=25.0)
    _, out = closed(dots)
    assert not out[100, 100]
    assert out[100, 100 + 60]


def test_nested_holes_needs_two_levels():
    band = np.zeros((50, 50), bool)
    band[10:40, 10:40] = True
    h = nested_holes(np.zeros_like(band), band, 2)
    assert not h.any()


@pytest.mark.parametrize("holes", ["compartments", "nested", "fill"])
def test_torus_z_slices(holes):
    pts, _ = torus(10000, np.random.default_rng(3))
    model, _ = observe_cloud(pts, Params(holes=holes), workers=1)
    st = model.stacks[2]
    two = sum(len(s.rings) == 2 for s in st.sheets)
    # the torus' z-sections through its hole are annuli (an outer ring and a hole);
    # filled, every one is a disc
    if holes != "fill":
        assert two >= len(st.sheets) - 4, [len(s.rings) for s in st.sheets]
    else:
        assert two == 0


def test_old_files_read_as_fill(tmp_path):
    p = Params()
    d = p.to_dict()
    d.pop("holes")
    m = Model.from_dict(
        {
            "format": "neusoga-model",
            "version": 2,
            "transform": {"center": [0, 0, 0], "scale": 1.0},
            "params": d,
            "views": [{"axis": a, "rings": []} for a in range(3)],
            "stacks": [
                {"axis": a, "positions": [0.0], "spacing": 0.1, "sheets": [{"rings": []}]}
                for a in range(3)
            ],
        }
    )
    assert m.params.holes == "fill"
    with pytest.raises(Exception, match="holes must be one of"):
        Params(holes="parity").validate()


def _noisy_circle(img, c, r, step_px, sigma_px, seed):
    """Dots along a circle, each moved radially by N(0, sigma_px)."""
    rng = np.random.default_rng(seed)
    n = int(2 * np.pi * r / step_px)
    t = rng.uniform(0, 2 * np.pi, n)
    rr = r + rng.normal(0.0, sigma_px, n) if sigma_px else np.full(n, float(r))
    i, j = np.round(c[0] + rr * np.cos(t)), np.round(c[1] + rr * np.sin(t))
    img[i.astype(int), j.astype(int)] = True
    return img


def test_inside_of_a_thin_closed_wall_is_a_hole():
    # a cabinet's section: two dotted faces 8 px apart, a dot every ~3.5 px each (at
    # random): the closing merges their bands, and the region they enclose is the
    # wall's inside, not solid
    dots = np.zeros((200, 200), bool)
    _noisy_circle(dots, (100, 100), 70, 3.5, 0.0, 0)
    _noisy_circle(dots, (100, 100), 62, 3.5, 0.0, 1)
    sol, out = closed(dots)
    assert sol.mask[100, 100]  # the closing and the filling made it solid
    ii, jj = np.indices(dots.shape)
    rho = np.hypot(ii - 100, jj - 100)
    assert out[rho < 59].mean() < 0.01  # the inside: open
    wall = (rho >= 63) & (rho <= 69)
    kept = out[wall].sum() / sol.mask[wall].sum()
    assert kept > 0.8, kept  # the wall: as the closing made it (measured 0.87)
    assert not (out & ~sol.mask).any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_noisy_single_boundary_stays_solid(seed):
    # one dotted boundary smeared radially (sigma 2.2 px, the noise table's Gaussian
    # at R = 256): dots all across its band, no empty middle: solid inside
    dots = _noisy_circle(np.zeros((200, 200), bool), (100, 100), 70, 1.2, 2.2, seed)
    sol, out = closed(dots)
    np.testing.assert_array_equal(out, sol.mask)


def test_a_grazing_band_of_dots_stays_solid():
    # a slab across a sloped surface: its dots fill an annulus 10 px wide (one
    # surface), the section inside is solid
    rng = np.random.default_rng(4)
    n = 900
    rho = np.sqrt(rng.uniform(60.0**2, 70.0**2, n))
    t = rng.uniform(0, 2 * np.pi, n)
    dots = np.zeros((200, 200), bool)
    i, j = np.round(100 + rho * np.cos(t)), np.round(100 + rho * np.sin(t))
    dots[i.astype(int), j.astype(int)] = True
    sol, out = closed(dots)
    assert sol.mask[100, 100]
    np.testing.assert_array_equal(out, sol.mask)


def _box_surface(rng, lo, hi, n):
    """n points uniform on the surface of the box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    size = hi - lo
    faces = [(a, s) for a in range(3) for s in (0, 1)]
    area = np.array([np.prod(np.delete(size, a)) for a, _ in faces])
    pick = rng.choice(len(faces), n, p=area / area.sum())
    p = lo + rng.uniform(size=(n, 3)) * size
    for k, (a, s) in enumerate(faces):
        p[pick == k, a] = hi[a] if s else lo[a]
    return p


def _cavity_inside(model, axis, lo, hi, lim=0.5):
    """Mean over a stack's slices within ``lim`` (world) of the centre of the share of
    the points of the box ``[lo, hi]`` (world, across the slices) its sheet calls inside."""
    from neusoga_warp.reference.psps import PLANE_AXES
    from neusoga_warp.reference.sheet import sheet_field

    st = model.stacks[axis]
    u, v = PLANE_AXES[axis]
    g = np.linspace(0.0, 1.0, 15)
    uu, vv = np.meshgrid(lo[u] + g * (hi[u] - lo[u]), lo[v] + g * (hi[v] - lo[v]))
    world = np.zeros((uu.size, 3))
    world[:, u], world[:, v] = uu.ravel(), vv.ravel()
    uv = model.to_normalized(world)[:, [u, v]]
    shares = []
    for alpha, sheet in zip(st.positions, st.sheets, strict=True):
        w = alpha * model.scale + model.center[axis]  # the slice's world position
        if abs(w) > lim or sheet.empty:
            continue
        f = sheet_field(sheet.rings, uv, delta=model.params.delta, n=model.params.n)
        shares.append(float(np.mean(f > 0.5)))
    return float(np.mean(shares))


def test_a_closed_thin_walled_box_keeps_its_cavity(monkeypatch):
    # a cabinet: a box whose walls are 0.04 thick (~7 px at R = 256 in the model's
    # frame), sampled inside and out, 10^4 points: the z-sections are rectangular
    # annuli; the closing merges each wall's two faces, the wall test opens the inside
    import neusoga_warp.observe.nesting as nesting

    rng = np.random.default_rng(0)
    lo, hi, t = np.array([-0.5, -0.4, -0.7]), np.array([0.5, 0.4, 0.7]), 0.04
    outer = _box_surface(rng, lo, hi, 5400)
    inner = _box_surface(rng, lo + t, hi - t, 4600)
    q = np.concatenate([outer, inner])
    m, _ = observe_cloud(q, Params(), workers=1)
    monkeypatch.setattr(nesting, "WALL_MIN_PX", 10**4)  # the wall test off
    m_off, _ = observe_cloud(q, Params(), workers=1)
    # the middle of the cavity, in the middle z-sections
    c_lo, c_hi = np.array([-0.35, -0.25, 0.0]), np.array([0.35, 0.25, 0.0])
    on, off = _cavity_inside(m, 2, c_lo, c_hi), _cavity_inside(m_off, 2, c_lo, c_hi)
    assert off > 0.95, off  # filled, as before
    assert on < 0.2, on  # measured: 0.05 (off: 1.0)


# -- compartments (Params.holes = "compartments") -------------------------------------


def _dotted_segment(img, a, b, step_px, rng):
    """Dots along the segment a -> b, one every ``step_px`` px, jittered by 0.3 px."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(int(np.linalg.norm(b - a) / step_px), 1)
    t = np.linspace(0.0, 1.0, n + 1)
    p = a + t[:, None] * (b - a) + rng.uniform(-0.3, 0.3, (n + 1, 2))
    img[tuple(np.round(p).astype(int).T)] = True


def _shelved_section(two_faces: bool, seed: int = 0, gap: float = 3.0, step: float = 3.0):
    """A 160 x 110 px section of a cabinet with two shelves, a dot every ``step`` px: each
    panel two dotted faces ``gap`` px apart (a panel sampled on both sides), or one
    (a solid whose section holds single surfaces)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((200, 150), bool)
    x0, x1, y0, y1 = 20, 180, 20, 130
    offs = (0.0, gap) if two_faces else (0.0,)
    for o in offs:
        for a, b in (
            ((x0 + o, y0 + o), (x1 - o, y0 + o)),
            ((x1 - o, y0 + o), (x1 - o, y1 - o)),
            ((x1 - o, y1 - o), (x0 + o, y1 - o)),
            ((x0 + o, y1 - o), (x0 + o, y0 + o)),
        ):
            _dotted_segment(img, a, b, step, rng)
    for x in (73, 127):
        for o in offs:
            _dotted_segment(img, (x + o, y0 + gap), (x + o, y1 - gap), step, rng)
    return img


def _cells(dots):
    from neusoga_warp.observe.nesting import compartment_cells

    sol = solidify(dots)
    solid = cut_nested_holes(dots, sol.mask, sol.radius)
    return solid, compartment_cells(dots, solid, sol.radius)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compartments_of_a_panel_section_are_cells_a_shelf_proves(seed):
    # the closing (radius 2) merges each panel's two faces into one band, so the
    # nesting sees depth-1 regions and keeps the section filled
    dots = _shelved_section(two_faces=True, seed=seed)
    solid, found = _cells(dots)
    assert found is not None
    cells, proven = found
    assert solid[100, 75] and solid[50, 75]  # filled: nesting keeps depth-1 regions
    n = ndimage.label(cells)[1]
    assert n == 3, n  # the three compartments, each a cell ...
    np.testing.assert_array_equal(proven, cells)  # ... that a two-faced shelf proves
    for x in (45, 100, 155):  # the middle of each compartment
        assert cells[x, 75]
    assert not (cells & ~solid).any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_solid_section_with_single_surfaces_has_no_proven_cell(seed):
    # the same outline and lines, one face each (a solid built of overlapping parts,
    # as the teapot's handle and body, or a wall made of boxes): nothing is proven
    dots = _shelved_section(two_faces=False, seed=seed)
    _, found = _cells(dots)
    assert found is None or not found[1].any()


def test_carve_cells_opens_a_run_a_shelf_proves_in_two_slices():
    from neusoga_warp.observe.nesting import carve_cells

    cells = np.zeros((12, 30, 30), bool)
    proven = np.zeros_like(cells)
    cells[0:6, 2:10, 2:10] = True  # a run over six slices, proven in two
    proven[[1, 3], 2:10, 2:10] = True
    cells[2:5, 15:25, 15:25] = True  # a run proven in one slice only
    proven[3, 15:25, 15:25] = True
    cells[0:12, 26:29, 2:10] = True  # twelve slices, proven in two (< 25%)
    proven[[4, 5], 26:29, 2:10] = True
    out = carve_cells(cells, proven)
    np.testing.assert_array_equal(out[:, 2:10, 2:10], cells[:, 2:10, 2:10])
    assert not out[:, 15:25, 15:25].any()
    assert not out[:, 26:29, 2:10].any()


def _panel_cabinet(t=0.012, size=(1.0, 0.6, 0.9), shelves=(-0.15, 0.15)):
    """A cabinet of panels ``t`` thick (overlapping boxes, as ModelNet's furniture):
    its outer walls and two shelves, each sampled on both faces."""
    import trimesh

    X, Y, Z = (s / 2 for s in size)
    boxes = [
        ((-X, -Y, -Z), (-X + t, Y, Z)),
        ((X - t, -Y, -Z), (X, Y, Z)),
        ((-X, -Y, -Z), (X, -Y + t, Z)),
        ((-X, Y - t, -Z), (X, Y, Z)),
        ((-X, -Y, -Z), (X, Y, -Z + t)),
        ((-X, -Y, Z - t), (X, Y, Z)),
    ]
    boxes += [((-X, -Y, z - t / 2), (X, Y, z + t / 2)) for z in shelves]
    parts = []
    for lo, hi in boxes:
        lo, hi = np.array(lo), np.array(hi)
        b = trimesh.creation.box(extents=hi - lo)
        b.apply_translation((lo + hi) / 2)
        parts.append(b)
    return trimesh.util.concatenate(parts)


@pytest.mark.slow
def test_a_panel_cabinet_keeps_its_compartments_and_shelves():
    # 10^4 points of a cabinet whose panels are 0.012 thick (~2.8 px at R = 256):
    # "nested" fills it (hull: its shelves lie inside the solid, none within 1% of the
    # diagonal of the surface); "compartments" opens the three compartments, and the
    # shelves' faces come back (measured at 128^3: recall 0.981 within 1%, 0 nested)
    import trimesh
    from scipy.spatial import cKDTree

    from neusoga_warp.backends import get_backend
    from neusoga_warp.pipeline import reconstruct

    t = 0.012
    truth = _panel_cabinet(t)
    pts = np.asarray(trimesh.sample.sample_surface(truth, 10000, seed=0)[0])
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.3], [0.0, 0.0, -0.3]])
    gx, gy = np.meshgrid(np.linspace(-0.4, 0.4, 30), np.linspace(-0.2, 0.2, 15))
    shelf = np.concatenate(
        [
            np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, z)]
            for z in (-0.15 - t / 2, -0.15 + t / 2, 0.15 - t / 2, 0.15 + t / 2)
        ]
    )
    diag = float(np.linalg.norm(truth.bounds[1] - truth.bounds[0]))
    got = {}
    for holes in ("nested", "compartments"):
        res = reconstruct(pts, Params(holes=holes), grid=128)
        assert res.mesh.is_watertight
        f = get_backend("numpy").evaluate_points(res.model, res.model.to_normalized(centres))
        d, _ = cKDTree(trimesh.sample.sample_surface(res.mesh, 100000, seed=1)[0]).query(shelf)
        got[holes] = (f, float(np.mean(d < 0.01 * diag)))
    assert np.all(got["nested"][0] > 0.5), got
    assert np.all(got["compartments"][0] < 0.5), got
    assert got["nested"][1] < 0.05, got
    assert got["compartments"][1] > 0.9, got


@pytest.mark.parametrize("shape", ["torus", "box"])
def test_compartments_leave_solids_alone(shape):
    # a solid's slices hold one boundary per surface: no cell is proven, the rings
    # are those of "nested", bit for bit
    rng = np.random.default_rng(5)
    if shape == "torus":
        pts, _ = torus(10000, rng)
    else:
        pts = _box_surface(rng, [-0.5, -0.3, -0.4], [0.5, 0.3, 0.4], 10000)
    a, _ = observe_cloud(pts, Params(holes="nested"), workers=1)
    b, _ = observe_cloud(pts, Params(holes="compartments"), workers=1)
    assert b.metadata["slices_compartments"] == {"x": 0, "y": 0, "z": 0}
    assert "slices_compartments" not in a.metadata
    for (*_, sa), (*_, sb) in zip(a.all_sheets(), b.all_sheets(), strict=True):
        assert len(sa.rings) == len(sb.rings)
        for ra, rb in zip(sa.rings, sb.rings, strict=True):
            np.testing.assert_array_equal(ra, rb)


@pytest.mark.slow
@pytest.mark.parametrize("bridged", [True, False])
def test_compartments_are_decided_on_whole_stacks_for_any_workers(monkeypatch, bridged):
    # the decision reads every slice of a stack: the same rings for one worker and for
    # two with a stack cut into runs of ~4 slices per pool task, on the bridged route
    # (<= 20k points) and on the one-pass route, which observes again in two passes
    # where compartments open; either way they open (the centres fall outside)
    import trimesh

    import neusoga_warp.observe.cloud as cloud
    import neusoga_warp.observe.cross as cross
    from neusoga_warp.backends import get_backend

    if not bridged:
        monkeypatch.setattr(cross, "CROSS_MAX_POINTS", 0)
    monkeypatch.setattr(cloud, "CHUNK_SLICES", 4)
    pts = np.asarray(trimesh.sample.sample_surface(_panel_cabinet(), 10000, seed=0)[0])
    bar = io.StringIO()
    prog = Progress(1, "observe", enabled=True, stream=bar)
    one, _ = observe_cloud(pts, Params(), workers=1, progress=prog)
    two, _ = observe_cloud(pts, Params(), workers=2)
    for (*_, sa), (*_, sb) in zip(one.all_sheets(), two.all_sheets(), strict=True):
        assert len(sa.rings) == len(sb.rings)
        for ra, rb in zip(sa.rings, sb.rings, strict=True):
            np.testing.assert_array_equal(ra, rb)
    # the bar counts every image once per observation, and ends full
    images = 3 + sum(len(st.sheets) for st in one.stacks)
    assert prog.total == (images if bridged else 2 * images)
    assert prog.done == prog.total
    assert "100.0%" in bar.getvalue()
    assert ("(compartments)" in bar.getvalue()) is (not bridged)
    opened = one.metadata["slices_compartments"]
    assert opened == two.metadata["slices_compartments"]
    assert sum(opened.values()) >= 20, opened  # (measured: x 53, y 28, z 0)
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.3], [0.0, 0.0, -0.3]])
    f = get_backend("numpy").evaluate_points(
        one, one.to_normalized(centres), consensus="intersection"
    )
    assert np.all(f < 0.5), f
