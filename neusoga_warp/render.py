"""Shaded pictures of triangle meshes in plain NumPy: a z-buffered, Lambert-shaded
orthographic raster (no OpenGL), so that terraces, pits and holes are visible.

    from neusoga_warp.render import render_mesh, side_by_side
    img = render_mesh(mesh, size=512, azim=-60, elev=25)      # (512, 512, 3) uint8
    side_by_side({"ours": a, "poisson": b, "truth": c}, "cmp.png", box=c.bounds)

Camera: orthographic, looking at the centre of ``box`` from the direction
``d = (cos e cos a, cos e sin a, sin e)`` (azimuth ``a`` and elevation ``e`` in
degrees, matplotlib's ``view_init`` convention); screen right ``r = (-sin a,
cos a, 0)``, screen up ``u = d x r``.  The scale fits the eight corners of
``box`` into the image (with ``margin``), so meshes rendered with the same
``box``, size and angles share one camera and one pixel scale.

Raster: a pixel ``(i, j)`` (row, column) is covered by a triangle when its
centre ``(j + 0.5, i + 0.5)`` has barycentric coordinates >= -1e-6 (edges
shared by two triangles leave no cracks); the nearest fragment (largest
``p . d``) wins.  Triangles are grouped by the size of their pixel bounding
box and rasterized in batches, every candidate pixel of a batch at once.

Shading: ``ambient + sum_k w_k max(0, n . L_k)`` times the base colour, the
lights given in camera coordinates (right, up, towards the viewer), so every
view is lit the same way.  ``shading="face"`` uses the face normal (flat: a
staircase of voxel steps shows as it is); ``"smooth"`` interpolates the
area-weighted vertex normals (Gouraud-style per pixel).  A face seen from its
back (normal . d < 0: a hole lets the inside show, or the mesh is inside out)
is lit with its flipped normal in ``back_color`` (reddish).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Camera", "camera", "render_mesh", "side_by_side"]

#: base colours (linear RGB in [0, 1])
FRONT_COLOR = (0.80, 0.82, 0.86)
BACK_COLOR = (0.90, 0.35, 0.30)
BACKGROUND = (1.0, 1.0, 1.0)
#: key light in camera coordinates (right, up, towards the viewer): upper left, in front
KEY_LIGHT = (-0.35, 0.45, 1.0)
#: barycentric tolerance of the coverage test (pixel centres on a shared edge)
_EPS = 1e-6
#: candidate pixels per batch (memory: ~100 bytes each)
_BATCH = 1 << 21


@dataclass(frozen=True)
class Camera:
    """Orthographic camera: world point p -> pixel column ``x``, row ``y``, depth ``z``."""

    right: np.ndarray
    up: np.ndarray
    toward: np.ndarray  # unit vector from the scene towards the viewer
    center: np.ndarray  # screen-plane coordinates (right, up) of the image centre
    scale: float  # pixels per world unit
    width: int
    height: int

    def project(self, p: np.ndarray) -> np.ndarray:
        """(n, 3) world points -> (n, 3): pixel x (columns), pixel y (rows, down), depth."""
        p = np.asarray(p, dtype=np.float64)
        x = (p @ self.right - self.center[0]) * self.scale + self.width / 2
        y = self.height / 2 - (p @ self.up - self.center[1]) * self.scale
        return np.stack([x, y, p @ self.toward], axis=-1)

    def to_world(self, v_cam) -> np.ndarray:
        """A direction in camera coordinates (right, up, towards viewer) -> world."""
        v = np.asarray(v_cam, dtype=np.float64)
        w = v[0] * self.right + v[1] * self.up + v[2] * self.toward
        return w / np.linalg.norm(w)


#: cyclic relabelling that makes world axis ``up`` play the role of z: (x, y, z) -> rows
_UP = {"z": (0, 1, 2), "y": (2, 0, 1), "x": (1, 2, 0)}


def camera(
    box,
    *,
    size=512,
    azim: float = -60.0,
    elev: float = 25.0,
    margin: float = 0.04,
    up: str = "z",
):
    """The camera that fits the axis-aligned ``box = (lo, hi)`` into a square image.

    ``up``: the world axis that points up on screen at elevation 0 (``"y"`` for
    meshes modelled y-up, such as the Stanford bunny); azimuth turns about it.
    """
    if up not in _UP:
        raise ValueError(f"up must be one of x, y, z, not {up!r}")
    lo, hi = (np.asarray(b, dtype=np.float64) for b in box)
    a, e = np.radians(azim), np.radians(elev)
    toward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    # local (x, y, z) -> world: local z along the world axis `up` (a rotation)
    perm = np.eye(3)[list(_UP[up])].T
    toward, right = perm @ toward, perm @ right
    up = np.cross(toward, right)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    su, sv = corners @ right, corners @ up
    center = np.array([(su.min() + su.max()) / 2, (sv.min() + sv.max()) / 2])
    extent = max(su.max() - su.min(), sv.max() - sv.min(), 1e-12)
    scale = size * (1 - 2 * margin) / extent
    return Camera(right, up, toward, center, float(scale), int(size), int(size))


def _arrays(mesh):
    if isinstance(mesh, tuple):
        v, f = mesh
    else:
        v, f = mesh.vertices, mesh.faces
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64).reshape(-1, 3)


def _vertex_normals(v, f, fn_area):
    """Area-weighted vertex normals (``fn_area``: face normals times twice the area)."""
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn_area)
    n = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(n > 0, n, 1.0)


def rasterize(v, f, cam: Camera):
    """Z-buffer of the triangles: (face id, barycentrics (H, W, 3)); face -1 = background."""
    W, H = cam.width, cam.height
    s = cam.project(v)[f]  # (m, 3 vertices, 3: x, y, depth)
    x, y, z = s[..., 0], s[..., 1], s[..., 2]
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    x0 = np.clip(np.ceil(x.min(axis=1) - 0.5), 0, W).astype(np.int64)
    x1 = np.clip(np.floor(x.max(axis=1) - 0.5), -1, W - 1).astype(np.int64)
    y0 = np.clip(np.ceil(y.min(axis=1) - 0.5), 0, H).astype(np.int64)
    y1 = np.clip(np.floor(y.max(axis=1) - 0.5), -1, H - 1).astype(np.int64)
    keep = (np.abs(area2) > 1e-12) & (x1 >= x0) & (y1 >= y0)
    # only triangles that hold a pixel centre go on (most of a fine mesh does not)
    fid = np.nonzero(keep)[0]
    x, y, z, area2 = x[fid], y[fid], z[fid], area2[fid]
    x0, x1, y0, y1 = x0[fid], x1[fid], y0[fid], y1[fid]
    ids = np.arange(len(fid))
    # barycentric weight k of a point (px, py): (A_k px + B_k py + C_k) / area2, from the
    # edge opposite vertex k
    i1, i2 = [1, 2, 0], [2, 0, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        A = (y[:, i1] - y[:, i2]) / area2[:, None]
        B = (x[:, i2] - x[:, i1]) / area2[:, None]
        C = (x[:, i1] * y[:, i2] - x[:, i2] * y[:, i1]) / area2[:, None]
    zbuf = np.full(H * W, -np.inf)
    fbuf = np.full(H * W, -1, dtype=np.int64)
    bary = np.zeros((H * W, 3))
    side = np.maximum(x1 - x0, y1 - y0) + 1
    # buckets of triangles whose pixel box fits in k x k, k = 1, 2, 4, ...
    kb = np.maximum(np.ceil(np.log2(np.maximum(side, 1))).astype(np.int64), 0)
    for b in np.unique(kb):
        k = 1 << int(b)
        tri = ids[kb == b]
        oy, ox = np.divmod(np.arange(k * k), k)
        per = max(1, _BATCH // (k * k))
        for c0 in range(0, len(tri), per):
            t = tri[c0 : c0 + per]
            px = x0[t, None] + ox[None, :]
            py = y0[t, None] + oy[None, :]
            ok = (px <= x1[t, None]) & (py <= y1[t, None])
            ti, ci = np.nonzero(ok)
            tt, px, py = t[ti], px[ti, ci], py[ti, ci]
            cx, cy = px + 0.5, py + 0.5
            w = A[tt] * cx[:, None] + B[tt] * cy[:, None] + C[tt]
            inside = (w >= -_EPS).all(axis=1)
            tt, w, pix = tt[inside], w[inside], (py * W + px)[inside]
            depth = np.einsum("ij,ij->i", w, z[tt])
            # nearest fragment per pixel within the batch, then against the buffer
            order = np.lexsort((-depth, pix))
            pix, depth, tt, w = pix[order], depth[order], tt[order], w[order]
            first = np.ones(len(pix), dtype=bool)
            first[1:] = pix[1:] != pix[:-1]
            pix, depth, tt, w = pix[first], depth[first], tt[first], w[first]
            win = depth > zbuf[pix]
            pix = pix[win]
            zbuf[pix], fbuf[pix], bary[pix] = depth[win], tt[win], w[win]
    fbuf = np.where(fbuf >= 0, fid[np.maximum(fbuf, 0)], -1)
    return fbuf.reshape(H, W), bary.reshape(H, W, 3)


def render_mesh(
    mesh,
    *,
    size: int = 512,
    azim: float = -60.0,
    elev: float = 25.0,
    box=None,
    shading: str = "face",
    ambient: float = 0.22,
    diffuse: float = 0.78,
    light=KEY_LIGHT,
    light2=None,
    light2_weight: float = 0.3,
    color=FRONT_COLOR,
    back_color=BACK_COLOR,
    background=BACKGROUND,
    margin: float = 0.04,
    up: str = "z",
) -> np.ndarray:
    """(size, size, 3) uint8 picture of ``mesh`` (a trimesh or a (vertices, faces) pair).

    ``box``: (lo, hi) the camera fits (default: the mesh's bounds); pass the same
    box to several calls to put their meshes under one camera and scale.
    ``light``/``light2``: directions in camera coordinates (right, up, towards
    the viewer); ``light2`` (optional) adds ``light2_weight * max(0, n . L2)``.
    ``up``: the world axis shown upright (see `camera`).  ``back_color=None``
    draws back faces like front ones (for meshes whose winding is not consistent).
    """
    if shading not in ("face", "smooth"):
        raise ValueError(f"shading must be 'face' or 'smooth', not {shading!r}")
    v, f = _arrays(mesh)
    if box is None:
        box = (v.min(axis=0), v.max(axis=0)) if len(v) else (-np.ones(3), np.ones(3))
    cam = camera(box, size=size, azim=azim, elev=elev, margin=margin, up=up)
    img = np.empty((cam.height, cam.width, 3))
    img[:] = background
    if len(f) == 0:
        return _to_uint8(img)
    fbuf, bary = rasterize(v, f, cam)
    hit = fbuf >= 0
    fid = fbuf[hit]
    cr = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    ln = np.linalg.norm(cr, axis=1, keepdims=True)
    fn = cr / np.where(ln > 0, ln, 1.0)
    front = fn[fid] @ cam.toward >= 0
    if shading == "face":
        n = fn[fid]
    else:
        vn = _vertex_normals(v, f, cr)
        n = np.einsum("pk,pkj->pj", bary[hit], vn[f[fid]])
        nl = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.where(nl > 1e-12, n / np.where(nl > 0, nl, 1.0), fn[fid])
    n = np.where(front[:, None], n, -n)  # a back face is lit as seen: its flipped normal
    inten = ambient + diffuse * np.maximum(n @ cam.to_world(light), 0.0)
    if light2 is not None:
        inten = inten + light2_weight * np.maximum(n @ cam.to_world(light2), 0.0)
    back = color if back_color is None else back_color  # None: two-sided, one colour
    base = np.where(front[:, None], np.asarray(color, float), np.asarray(back, float))
    img[hit] = base * inten[:, None]
    return _to_uint8(img)


def _to_uint8(img):
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def union_box(meshes):
    """(lo, hi) over the vertices of every non-empty mesh, or None."""
    boxes = [_arrays(m)[0] for m in meshes if m is not None]
    boxes = [b for b in boxes if len(b)]
    if not boxes:
        return None
    return np.min([b.min(axis=0) for b in boxes], axis=0), np.max(
        [b.max(axis=0) for b in boxes], axis=0
    )


def side_by_side(
    meshes: dict,
    path,
    *,
    size: int = 320,
    views=((-60.0, 25.0),),
    box=None,
    shading: str = "face",
    title: str | None = None,
    dpi: int = 100,
    **kw,
) -> Path:
    """One PNG: a column per ``{title: mesh}`` (None = "no mesh"), a row per
    (azimuth, elevation) in ``views``; every picture under the same camera
    (``box``, default the union of the meshes' bounds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(meshes)
    if box is None:
        box = union_box(meshes.values())
    ncol, nrow = len(names), len(views)
    head = 0.45 if title else 0.0
    fig = plt.figure(figsize=(ncol * size / dpi, nrow * (size / dpi + 0.3) + head), dpi=dpi)
    for r, (az, el) in enumerate(views):
        for c, name in enumerate(names):
            ax = fig.add_subplot(nrow, ncol, r * ncol + c + 1)
            m = meshes[name]
            if m is None or len(_arrays(m)[1]) == 0:
                img = np.full((size, size, 3), 255, np.uint8)
                label = f"{name} (no mesh)"
            else:
                img = render_mesh(m, size=size, azim=az, elev=el, box=box, shading=shading, **kw)
                label = name
            ax.imshow(img, interpolation="nearest")
            ax.set_axis_off()
            if r == 0:
                ax.set_title(label, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(
        left=0,
        right=1,
        bottom=0,
        top=1 - head / fig.get_figheight() - 0.06 / nrow,
        wspace=0.02,
        hspace=0.08,
    )
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    """``python -m neusoga_warp.render A.ply B.ply ... -o cmp.png``: the meshes
    side by side under one camera (the union of their boxes)."""
    import argparse

    import trimesh

    ap = argparse.ArgumentParser(prog="python -m neusoga_warp.render", description=main.__doc__)
    ap.add_argument("meshes", nargs="+", type=Path)
    ap.add_argument("-o", "--output", type=Path, required=True)
    ap.add_argument("--size", type=int, default=400)
    ap.add_argument("--azim", type=float, nargs="+", default=[-60.0])
    ap.add_argument("--elev", type=float, default=25.0)
    ap.add_argument("--up", choices=("x", "y", "z"), default="z")
    ap.add_argument("--shading", choices=("face", "smooth"), default="face")
    args = ap.parse_args(argv)
    meshes = {}
    for p in args.meshes:
        try:
            m = trimesh.load(p, force="mesh", process=False)
        except Exception as exc:
            print(f"neusoga: error: cannot read {p}: {exc}", file=sys.stderr)
            return 2
        meshes[p.name] = m
    side_by_side(
        meshes,
        args.output,
        size=args.size,
        views=[(a, args.elev) for a in args.azim],
        shading=args.shading,
        up=args.up,
    )
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
