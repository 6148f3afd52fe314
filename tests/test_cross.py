"""Gaps of a slice bridged where the other two stacks agree (`observe.cross`)."""

import numpy as np
import pytest

from neusoga_warp.observe import cross


def test_nearest_slices_within_half_a_spacing():
    # R = 8: pixel centres -0.875, -0.625, ..., 0.875
    near = cross.nearest_slices(np.array([-0.5, 0.0, 0.5]), 0.5, 8)
    assert near.tolist() == [-1, 0, 0, 1, 1, 2, 2, -1]
    assert cross.nearest_slices(np.array([]), 0.5, 4).tolist() == [-1] * 4


def _wall(shape=(40, 60), rows=(18, 21), gap=None):
    m = np.zeros(shape, bool)
    m[rows[0] : rows[1], 5:55] = True
    if gap is not None:
        m[:, gap[0] : gap[1]] = False
    return m


def test_a_gap_in_a_wall_is_bridged():
    own = _wall(gap=(25, 35))  # a 3 px wall with a 10 px gap: two parts
    others = _wall()  # the other stacks hold the whole wall
    out = cross.bridge_slice(own, others, reach_px=12)
    assert out is not None
    assert np.array_equal(out, others)  # exactly the gap, nothing else


def test_a_gap_wider_than_the_reach_stays():
    own = _wall(gap=(15, 45))  # 30 px: its middle is 15 px from the wall
    assert cross.bridge_slice(own, _wall(), reach_px=12) is None
    assert cross.bridge_slice(own, _wall(), reach_px=16) is not None


def test_a_sliver_along_the_boundary_is_left_out():
    yy, xx = np.mgrid[:64, :64]
    r = np.hypot(yy - 32, xx - 32)
    own = r < 20
    others = r < 22  # the other stacks' outline 2 px wider all round
    assert cross.bridge_slice(own, others, reach_px=12) is None
    # ... and a dent of the slice's own outline that both others fill: no topology
    # change either
    dent = own & ~((np.abs(yy - 32) < 3) & (xx > 46))
    assert cross.bridge_slice(dent, own, reach_px=12) is None


def _frame(size=40, t=3, gap_at=None, gap=6, origin=5, shape=(60, 60)):
    m = np.zeros(shape, bool)
    o = origin
    m[o : o + size, o : o + size] = True
    m[o + t : o + size - t, o + t : o + size - t] = False
    if gap_at == "top":
        c = o + size // 2
        m[o : o + t, c - gap // 2 : c + gap // 2] = False
    return m


def test_the_last_gap_of_a_hollow_section_closes_it():
    own = _frame(gap_at="top")  # one C-shaped part around a 34 x 34 interior
    out = cross.bridge_slice(own, _frame(), reach_px=12)
    assert out is not None and np.array_equal(out, _frame())
    # the interior stays empty: a hole, not a fill
    assert not out[20:30, 20:30].any()


def test_a_small_loop_is_not_closed():
    # a C around 12 x 12 = 144 px < MIN_NEW_HOLE_PX: closing it would make a bubble
    own = _frame(size=18, gap_at="top", gap=4)
    assert 144 < cross.MIN_NEW_HOLE_PX
    assert cross.bridge_slice(own, _frame(size=18), reach_px=12) is None


def test_a_lid_over_a_compartment_stays_out():
    # an open box (U) whose top the other two stacks filled over: far from its walls
    own = _frame(size=50, t=3, origin=5, shape=(70, 70))
    own[5:8, 5:55] = False  # no top wall
    lid = own.copy()
    lid[5:55, 5:55] = True  # the others: the whole box solid
    assert cross.bridge_slice(own, lid, reach_px=12) is None


def test_others_agree_reads_the_crossing_slices():
    R = 16
    pos = [np.linspace(-0.5, 0.5, 5)] * 3
    sp = [0.25] * 3
    # a solid cube |q| < 0.6 in every stack: each slice's plane is the square
    c = -1.0 + (np.arange(R) + 0.5) * (2.0 / R)
    sq = (np.abs(c)[:, None] < 0.6) & (np.abs(c)[None, :] < 0.6)
    vols = [np.repeat(sq[None], 5, axis=0) for _ in range(3)]
    for a in range(3):
        got = cross.others_agree(vols, pos, sp, R, a, 2)
        # within the stacks' reach (|q| <= 0.5 + half a spacing) and the cube
        reach = np.abs(c) <= 0.625
        want = sq & reach[:, None] & reach[None, :]
        assert np.array_equal(got, want)
    # one stack empty: nothing agrees
    vols[1][:] = False
    assert not cross.others_agree(vols, pos, sp, R, 0, 2).any()
    # ... nor with a stack of no slices at all
    vols[1] = np.zeros((0, R, R), bool)
    pos = [pos[0], np.array([]), pos[2]]
    assert not cross.others_agree(vols, pos, sp, R, 0, 2).any()


@pytest.mark.parametrize("box", [(2, 10, 3, 12)])
def test_others_agree_on_a_box_is_the_crop(box):
    R = 16
    pos = [np.linspace(-0.5, 0.5, 5)] * 3
    rng = np.random.default_rng(0)
    vols = [rng.random((5, R, R)) < 0.7 for _ in range(3)]
    full = cross.others_agree(vols, pos, [0.25] * 3, R, 1, 3)
    part = cross.others_agree(vols, pos, [0.25] * 3, R, 1, 3, box=box)
    assert np.array_equal(part, full[box[0] : box[1], box[2] : box[3]])


def _blobs(rng, shape, p, grow):
    from scipy import ndimage

    m = rng.random(shape) < p
    return ndimage.binary_dilation(m, iterations=grow)


@pytest.mark.parametrize("seed", range(12))
def test_the_vectorized_bridge_is_the_reference(seed):
    rng = np.random.default_rng(seed)
    shape = (48, 56)
    own = _blobs(rng, shape, 0.01, 2)
    # the other stacks: the slice's own solid, grown here and there, with strips
    # across its gaps
    others = own | _blobs(rng, shape, 0.02, 1)
    others[rng.integers(0, 48) : rng.integers(0, 48) + 3, 5:50] = True
    others[5:45, rng.integers(0, 56) : rng.integers(0, 56) + 3] = True
    for reach in (4.0, 12.0):
        ref = cross.bridge_slice_reference(own, others, reach)
        got = cross.bridge_slice(own, others, reach)
        assert (ref is None) == (got is None)
        if ref is not None:
            assert np.array_equal(ref, got)


def test_a_sparse_thin_walled_box_keeps_more_of_its_walls():
    # a cabinet: walls 0.04 thick sampled on both faces, 6,000 points; under the
    # intersection consensus every stack's gaps in a wall seen edge-on are pores.
    # Measured: the share of the walls' mid-surface the field holds inside
    # 0.738 -> 0.855 bridged (10^4 points: 0.834 -> 0.923)
    from test_nesting import _box_surface

    from neusoga_warp.backends import get_backend
    from neusoga_warp.model import Params
    from neusoga_warp.observe import observe_cloud

    rng = np.random.default_rng(0)
    lo, hi, t = np.array([-0.5, -0.4, -0.7]), np.array([0.5, 0.4, 0.7]), 0.04
    q = np.concatenate([_box_surface(rng, lo, hi, 3240), _box_surface(rng, lo + t, hi - t, 2760)])
    mid = _box_surface(np.random.default_rng(1), lo + t / 2, hi - t / 2, 4000)
    be = get_backend("numpy")
    share = {}
    for cp in (0, 12):
        m, _ = observe_cloud(q, Params(consensus="intersection", cross_px=cp), workers=1)
        share[cp] = float(np.mean(be.evaluate_points(m, m.to_normalized(mid)) > 0.5))
        if cp:
            assert sum(m.metadata["slices_bridged"].values()) > 50
    assert share[12] > 0.82 and share[12] > share[0] + 0.08, share


def test_a_dense_cloud_is_not_bridged(monkeypatch):
    # over CROSS_MAX_POINTS the slices are observed as without bridging, bit for bit
    from test_nesting import _box_surface

    import neusoga_warp.observe.cross as cx
    from neusoga_warp.model import Params
    from neusoga_warp.observe import observe_cloud

    rng = np.random.default_rng(0)
    lo, hi, t = np.array([-0.5, -0.4, -0.7]), np.array([0.5, 0.4, 0.7]), 0.04
    q = np.concatenate([_box_surface(rng, lo, hi, 2200), _box_surface(rng, lo + t, hi - t, 1800)])
    monkeypatch.setattr(cx, "CROSS_MAX_POINTS", 3999)
    m, _ = observe_cloud(q, Params(), workers=1)
    off, _ = observe_cloud(q, Params(cross_px=0), workers=1)
    assert "slices_bridged" not in m.metadata
    for st, so in zip(m.stacks, off.stacks, strict=True):
        for a, b in zip(st.sheets, so.sheets, strict=True):
            assert len(a.rings) == len(b.rings)
            for x, y in zip(a.rings, b.rings, strict=True):
                np.testing.assert_array_equal(x, y)
    monkeypatch.setattr(cx, "CROSS_MAX_POINTS", 4000)
    m, _ = observe_cloud(q, Params(), workers=1)
    assert sum(m.metadata["slices_bridged"].values()) > 0


def test_a_part_apart_from_the_slice_is_left_out():
    # a figure-eight (two holes: it would lower the Euler number) near the slice's solid
    # but touching none of it: not a gap
    own = np.zeros((60, 80), bool)
    own[10:50, 5:12] = True
    others = own.copy()
    eight = np.zeros_like(own)
    eight[10:50, 16:76] = True
    eight[14:46, 20:44] = False
    eight[14:46, 48:72] = False
    others |= eight
    assert not (eight & own).any()
    assert cross.bridge_slice_reference(own, others, reach_px=64) is None
    assert cross.bridge_slice(own, others, reach_px=64) is None
