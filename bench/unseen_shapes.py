"""Ten more shapes outside ../shared/data, for the consensus choice's near ties (issue 14).

``python bench/unseen_shapes.py OUT_DIR`` writes them as PLY (exact truths,
made with trimesh and NumPy): a thin disk, a thin tilted rod, a long box, a
thin tilted plate, a star prism, a gear, two spheres apart, a bumpy sphere,
an L-bracket of two plates (overlapping boxes: not watertight) and a trefoil
tube.  Then::

    python bench/quality.py --data OUT_DIR --points 10000 --noise clean --grid 256 \\
        --peers none --no-gallery --out /tmp/unseen_quality

None of them was used to choose a default.  On the thin disk and the tilted
plate ``auto`` picks intersection where vote is closer to the truth (README
design notes, "Near ties decided at half the tolerance: tried and reverted").
The prisms are built by hand (``trimesh.creation.extrude_polygon`` needs
shapely, which no extra installs).
"""

from __future__ import annotations

import numpy as np


def shapes() -> dict:
    import trimesh
    from trimesh.transformations import rotation_matrix as R

    out = {}

    def save(name, mesh):
        out[name] = mesh

    def prism(xy, h):
        n = len(xy)
        v = np.vstack([np.c_[xy, np.zeros(n)], np.c_[xy, np.full(n, h)], [[0, 0, 0], [0, 0, h]]])
        c0, c1 = 2 * n, 2 * n + 1
        f = []
        for i in range(n):
            j = (i + 1) % n
            f += [[c0, j, i], [c1, n + i, n + j], [i, j, n + j], [i, n + j, n + i]]
        m = trimesh.Trimesh(v, np.array(f))
        m.fix_normals()
        return m

    def tube(path, r, k=16):
        n = len(path)
        T = np.roll(path, -1, 0) - np.roll(path, 1, 0)
        T /= np.linalg.norm(T, axis=1)[:, None]
        a = np.cross(T, [0.3, 0.5, 0.8])
        a /= np.linalg.norm(a, axis=1)[:, None]
        b = np.cross(T, a)
        ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
        V = (
            path[:, None, :]
            + r
            * (
                np.cos(ang)[None, :, None] * a[:, None, :]
                + np.sin(ang)[None, :, None] * b[:, None, :]
            )
        ).reshape(-1, 3)
        F = []
        for i in range(n):
            for j in range(k):
                p = i * k + j
                q = i * k + (j + 1) % k
                p2 = ((i + 1) % n) * k + j
                q2 = ((i + 1) % n) * k + (j + 1) % k
                F += [[p, q, q2], [p, q2, p2]]
        m = trimesh.Trimesh(V, np.array(F))
        m.fix_normals()
        return m

    save("thin_disk", trimesh.creation.cylinder(radius=1.0, height=0.04, sections=128))
    rod = trimesh.creation.cylinder(radius=0.04, height=2.0, sections=48)
    rod.apply_transform(R(0.5, [1, 0, 0]))
    save("thin_rod", rod)
    save("long_box", trimesh.creation.box(extents=[3.0, 0.3, 0.2]))
    w = trimesh.creation.box(extents=[1.5, 1.2, 0.03])
    w.apply_transform(R(0.35, [1, 0.3, 0]))
    save("tilted_plate", w)
    th = np.linspace(0, 2 * np.pi, 11)[:-1]
    rr = np.where(np.arange(10) % 2 == 0, 1.0, 0.45)
    save("star_prism", prism(np.c_[rr * np.cos(th), rr * np.sin(th)], 0.4))
    th = np.linspace(0, 2 * np.pi, 193)[:-1]
    rr = 1.0 + 0.08 * np.sign(np.sin(24 * th + 1e-3))
    save("gear", prism(np.c_[rr * np.cos(th), rr * np.sin(th)], 0.3))
    a = trimesh.creation.icosphere(3, 0.3)
    b = trimesh.creation.icosphere(3, 0.3)
    b.apply_translation([2.0, 0.5, 0.3])
    save("two_spheres", trimesh.util.concatenate([a, b]))
    s = trimesh.creation.icosphere(5, 1.0)
    v = s.vertices
    s.vertices = (
        v * (1 + 0.12 * np.sin(5 * v[:, 0]) * np.sin(4 * v[:, 1]) * np.sin(3 * v[:, 2]))[:, None]
    )
    save("bumpy_sphere", s)
    p1 = trimesh.creation.box(extents=[1.0, 1.0, 0.05])
    p2 = trimesh.creation.box(extents=[1.0, 0.05, 1.0])
    p2.apply_translation([0, 0.475, 0.475])
    br = trimesh.util.concatenate([p1, p2])
    br.apply_transform(R(0.3, [0, 0, 1]))
    save("bracket", br)
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    path = np.c_[np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t), -np.sin(3 * t)]
    save("knot", tube(path, 0.35))

    return out


def main(argv=None) -> int:
    from heldout_shapes import write_plys

    return write_plys(argv, "unseen_shapes.py", shapes)


if __name__ == "__main__":
    raise SystemExit(main())
