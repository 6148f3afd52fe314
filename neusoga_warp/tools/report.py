"""A one-page figure of a reconstruction, in the spirit of the seed paper's Figure 2.

    neusoga report cloud.ply -o report.png          # or: mesh.stl --sample 10000

Panels: the input points; the three view contours (side, front, top); the
coarse hull (Phase I); a few slice contours per axis with their control
polygons (vertices as dots); the final mesh.  Where a reconstruction went
wrong, the view or slice that caused it is usually visible at a glance: a
ring that did not close, a missing slice, a view that filled a true hole.

Needs matplotlib (the ``[plot]`` extra); rendering is headless (Agg).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import NeusogaError
from ..model import AXIS_NAMES, PLANE_AXES, VIEW_NAMES
from ..rings import signed_area

PLOT_HINT = 'the report needs matplotlib: pip install "neusoga-warp[plot]"'


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise NeusogaError(PLOT_HINT) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rings(ax, sheet, color, lw=1.0, dots=False, label=None):
    for j, r in enumerate(sheet.rings):
        c = np.vstack([r, r[:1]])
        hole = signed_area(r) < 0
        ax.plot(
            c[:, 0],
            c[:, 1],
            "--" if hole else "-",
            color=color,
            lw=lw,
            label=label if j == 0 else None,
        )
        if dots:
            ax.plot(r[:, 0], r[:, 1], ".", color=color, ms=2.5)


def _plane_axes(ax, a, title):
    u, v = PLANE_AXES[a]
    ax.set_aspect("equal")
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_xlabel(AXIS_NAMES[u], labelpad=0)
    ax.set_ylabel(AXIS_NAMES[v], labelpad=0)
    ax.tick_params(labelsize=6)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.2)


def _shaded(ax, mesh, title, lo, hi, model=None):
    from ..metrics import sample_with_normals

    if mesh is None or len(mesh.faces) == 0:
        ax.set_title(title + " (no surface)", fontsize=9)
        ax.set_axis_off()
        return
    p, n = sample_with_normals(mesh, 30000, seed=0)
    light = np.array([0.4, -0.5, 0.77])
    light /= np.linalg.norm(light)
    ax.scatter(
        p[:, 0],
        p[:, 1],
        p[:, 2],
        s=0.5,
        c=0.25 + 0.75 * np.abs(n @ light),
        cmap="gray",
        vmin=0,
        vmax=1,
        depthshade=False,
        linewidths=0,
    )
    _box3d(ax, title, lo, hi)


def _box3d(ax, title, lo, hi):
    ctr, r = (lo + hi) / 2, max((hi - lo).max() / 2, 1e-12)
    ax.set_xlim(ctr[0] - r, ctr[0] + r)
    ax.set_ylim(ctr[1] - r, ctr[1] + r)
    ax.set_zlim(ctr[2] - r, ctr[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=25, azim=-60)
    ax.tick_params(labelsize=5)
    ax.set_title(title, fontsize=9)


def pick_slices(stack, count: int) -> list[int]:
    """Indices of ``count`` non-empty slices spread evenly over the stack."""
    full = [i for i, s in enumerate(stack.sheets) if not s.empty]
    if not full:
        return []
    pos = np.linspace(0, len(full) - 1, min(count, len(full)) + 2)[1:-1]
    return sorted({full[round(p)] for p in pos})


def make_report(
    points,
    output,
    *,
    params=None,
    grid: int = 96,
    backend: str = "auto",
    slices_per_axis: int = 4,
    title: str | None = None,
) -> dict:
    """Reconstruct ``points`` and write the figure to ``output`` (PNG, PDF or SVG).

    Returns a dict of what was drawn (mode, grid, faces, watertight).
    """
    plt = _pyplot()
    from .. import reference as ref
    from ..backends import get_backend
    from ..grid import GridSpec
    from ..mesh import mesh_from_field
    from ..model import Params
    from ..pipeline import build_model

    params = (params or Params()).validate()
    be = get_backend(backend)
    model = build_model(points, params, backend=be)  # consensus "auto" is chosen here
    mode = model.params.consensus
    g = GridSpec.cube(grid)
    parts = be.evaluate_grid(model, g, parts=True)

    def mesh_of(mode):
        try:
            return mesh_from_field(
                ref.consensus_from_parts(parts, mode, params.eps),
                g,
                model.center,
                model.scale,
                rotation=model.rotation,
            )
        except NeusogaError:
            return None

    hull, final = mesh_of("hull"), mesh_of(mode)
    lo, hi = points.min(axis=0), points.max(axis=0)
    fig = plt.figure(figsize=(13, 13))
    fig.suptitle(title or f"NeuSOGA3D reconstruction of {len(points)} points", fontsize=12)
    ax = fig.add_subplot(3, 3, 1, projection="3d")
    sub = points[np.random.default_rng(0).permutation(len(points))[:10000]]
    ax.scatter(sub[:, 0], sub[:, 1], sub[:, 2], s=0.6, c=sub[:, 2], cmap="viridis", linewidths=0)
    _box3d(ax, f"input: {len(points)} points", lo, hi)
    _shaded(
        fig.add_subplot(3, 3, 2, projection="3d"), hull, "coarse hull (Phase I: views only)", lo, hi
    )
    wt = bool(final is not None and final.is_watertight)
    _shaded(
        fig.add_subplot(3, 3, 3, projection="3d"),
        final,
        f"final mesh ({mode}{' (auto)' if params.consensus == 'auto' else ''}; "
        f"{'watertight' if wt else 'NOT watertight'})",
        lo,
        hi,
    )
    q = model.to_normalized(points)
    for a in range(3):
        ax = fig.add_subplot(3, 3, 4 + a)
        uv = q[:, list(PLANE_AXES[a])]
        ax.plot(uv[:, 0], uv[:, 1], ",", color="0.6")
        _rings(ax, model.views[a], "C3", lw=1.2)
        r = model.metadata.get("closing_radius_px", {}).get("views", [None] * 3)[a]
        _plane_axes(
            ax,
            a,
            f"{VIEW_NAMES[a]} view (along {AXIS_NAMES[a]}): "
            f"{len(model.views[a].rings)} rings, closing r={r} px",
        )
    for a, st in enumerate(model.stacks):
        ax = fig.add_subplot(3, 3, 7 + a)
        idx = pick_slices(st, slices_per_axis)
        radii = model.metadata.get("closing_radius_px", {}).get(AXIS_NAMES[a], [])
        empty = sum(s.empty for s in st.sheets)
        for j, i in enumerate(idx):
            rr = radii[i] if i < len(radii) else "?"
            _rings(
                ax,
                st.sheets[i],
                f"C{j}",
                dots=True,
                label=f"{AXIS_NAMES[a]}={st.positions[i]:+.2f} (r={rr})",
            )
        _plane_axes(
            ax,
            a,
            f"slices along {AXIS_NAMES[a]}: {len(st.sheets)} "
            f"({empty} empty); dots = control vertices",
        )
        if idx:
            ax.legend(fontsize=6, loc="upper right")
    fig.text(
        0.5,
        0.005,
        f"normalized coordinates q = ({'R p' if model.rotated else 'p'} - c) / s;"
        " solid: outer rings, "
        "dashed: holes",
        ha="center",
        fontsize=8,
    )
    fig.tight_layout(rect=(0, 0.01, 1, 0.97))
    output = Path(output)
    fig.savefig(output, dpi=100)
    plt.close(fig)
    return {
        "output": str(output),
        "mode": mode,
        "grid": grid,
        "faces": 0 if final is None else len(final.faces),
        "watertight": wt,
    }
