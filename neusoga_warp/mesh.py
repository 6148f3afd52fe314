"""Meshing (SPEC 8): marching cubes on the padded grid, outward faces, world coordinates.

Three marching-cubes implementations behind one function:

* ``"vtk"``: VTK's flying edges (``vtkFlyingEdges3D``, the ``[fast]``
  extra); the fastest on a CPU, used by ``auto`` whenever ``vtk`` imports
  (256^3 bunny field: 0.13 s against scikit-image's 0.63 s, 512^3: 0.59 s
  against 2.58 s, on the shared 2-core development machine; README
  "Marching cubes").
* ``"skimage"``: scikit-image's Lewiner marching cubes (single-threaded C),
  the reference the tests compare the others with, and the fallback when
  ``vtk`` is not installed.
* ``"warp"``: Warp's ``IsoSurfaceMarchingCubes`` (classic tables, consistent
  face decisions, watertight); the choice when a CUDA device is given.

Either runs on x-slabs of the padded volume when the volume is larger than
the memory budget.  Adjacent slabs share one layer of samples; the vertices
on a shared layer are produced by both slabs with bit-identical positions
(they interpolate the same two samples), and are welded by exact position,
so a chunked mesh has the same vertices and faces as the one-shot mesh and
stays watertight.

The mesh is built with ``process=False``: marching cubes already shares its
vertices, and trimesh's tolerance-based merge (1e-8 in world units) fuses
distinct vertices that lie closer than that near a grid node, which makes
edges non-manifold on small models.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from .errors import NeusogaError
from .grid import GridSpec, default_max_memory
from .io import atomic_path
from .memstat import big_empty

MESH_FORMATS = {".ply", ".stl", ".obj", ".off", ".glb"}
MC_METHODS = ("auto", "vtk", "skimage", "warp")
#: field-value gap kept between any sample and the level (see `_padded_slab`)
LEVEL_GAP = 1e-3
#: bytes per voxel of one marching-cubes slab: the padded float32 copy plus
#: the implementation's working arrays (measured: skimage ~2x the input,
#: Warp ~13 int32 per node for the edge/vertex/face index arrays)
MC_BYTES_PER_VOXEL = {"skimage": 12, "vtk": 8, "warp": 64}
#: x-planes of the volume padded and nudged at a time (`_padded_slab`): small reused
#: temporaries (a fresh large one costs more in page faults than the arithmetic)
PAD_PLANES = 4
#: default bytes of one marching-cubes slab when no ``max_memory`` is given: larger
#: slabs are no faster (the slab buffer is reused, the weld is cheap) and only raise
#: the peak (10^7 points at 1024^3, README)
MC_DEFAULT_SLAB_BYTES = 1 << 30
#: padded planes below which `_padded_slab` runs in one thread
PAD_THREAD_MIN = 64


def vtk_available() -> bool:
    """True when VTK's flying edges can be imported (the ``[fast]`` extra)."""
    try:
        import vtkmodules.vtkFiltersCore  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_method(method: str = "auto", device: str | None = None) -> str:
    """The marching cubes ``method="auto"`` runs: Warp's on a CUDA ``device``, else VTK's
    flying edges when installed, else scikit-image's; a named method is returned as is."""
    if method not in MC_METHODS:
        raise NeusogaError(f"unknown marching-cubes method {method!r}; use one of {MC_METHODS}")
    if method != "auto":
        if method == "vtk" and not vtk_available():
            raise NeusogaError(
                "marching-cubes method 'vtk' needs VTK: pip install 'neusoga-warp[fast]' (or vtk)"
            )
        return method
    if device is not None and str(device).startswith("cuda"):
        return "warp"
    return "vtk" if vtk_available() else "skimage"


def signed_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume of a closed triangle mesh, positive for outward faces
    (divergence theorem, sum of ``det(a, b, c) / 6``); a tenth of trimesh's
    ``volume`` cost, which integrates every mass property.  Coordinates are
    gathered axis by axis (rows of ``(3, n)`` arrays): half the time of
    ``(n, 3)`` rows and ``np.cross``."""
    if len(faces) == 0:
        return 0.0
    vt = np.ascontiguousarray(np.asarray(verts, dtype=np.float64).T)
    ft = np.asarray(faces).T
    a, b, c = (vt.take(ft[k], axis=1) for k in range(3))
    det = a[0] * (b[1] * c[2] - b[2] * c[1])
    det += a[1] * (b[2] * c[0] - b[0] * c[2])
    det += a[2] * (b[0] * c[1] - b[1] * c[0])
    return float(det.sum()) / 6.0


def mesh_from_field(
    volume: np.ndarray,
    grid: GridSpec,
    center,
    scale: float,
    *,
    level: float = 0.5,
    method: str = "auto",
    device: str | None = None,
    max_memory: int | None = None,
    rotation=None,
):
    """Triangle mesh of ``{F > level}`` in world coordinates ``(center + scale * q) @ rotation``.

    The volume is padded with one layer of 0 so the surface closes at the
    grid boundary; faces are oriented outward (positive volume).  Pass a
    model's ``center, scale, rotation=model.rotation`` (`Model` defines the
    map); ``rotation`` None or the identity gives ``center + scale * q``
    exactly, with no matrix product.

    Parameters
    ----------
    volume : (nx, ny, nz) float, C order [x, y, z], samples of ``grid``
    rotation : (3, 3) float, optional
        Rows: the model frame's axes in world coordinates (``Model.rotation``).
    method : {"auto", "vtk", "skimage", "warp"}
        ``auto``: Warp on a CUDA ``device``, else VTK's flying edges when
        installed, else scikit-image (`resolve_method`).
    device : str, optional
        Warp device for ``method="warp"`` (default ``cuda`` when present, else ``cpu``).
    max_memory : int, optional
        Bytes of working memory for one slab (default: a quarter of available
        memory, 256 MiB..4 GiB); a larger volume is meshed slab by slab.

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh

    vol = np.asarray(volume)
    if vol.shape != grid.shape:
        raise NeusogaError(f"volume shape {vol.shape} does not match grid {grid.shape}")
    method = resolve_method(method, device)
    vmax = None
    if vol.size == 0 or method != "vtk":  # (flying edges meshes a field with no surface)
        vmax = float(np.nanmax(vol)) if vol.size else 0.0
    if vmax is None or vmax > level:
        verts, faces = marching_cubes_chunked(
            vol, level, method=method, device=device, max_memory=max_memory
        )
    if vmax is None and len(faces) == 0:  # no surface: a pass over the field says why
        vmax = float(np.nanmax(vol))
    if not (vmax is None or vmax > level):
        raise NeusogaError(
            f"the field never exceeds {level} (max {vmax:.3g}): the reconstruction has no surface"
        )
    # padded index i -> sample i - 1 at origin + (i - 1 + 0.5) * spacing
    sp = np.asarray(grid.spacing)
    q = verts * sp + (np.asarray(grid.origin) - 0.5 * sp)
    world = np.asarray(center, dtype=np.float64) + float(scale) * q
    if rotation is not None:
        rot = np.asarray(rotation, dtype=np.float64)
        if rot.shape != (3, 3):
            raise NeusogaError(f"rotation must be a 3x3 matrix, got shape {rot.shape}")
        if not np.array_equal(rot, np.eye(3)):
            world = world @ rot  # a rotation keeps the orientation: no face flip
    if signed_volume(verts, faces) < 0:  # index coordinates: same sign as world ones
        faces = np.ascontiguousarray(faces[:, ::-1])
    return trimesh.Trimesh(vertices=world, faces=faces, process=False)


def _padded_slab(
    vol: np.ndarray, a: int, b: int, level: float, out: np.ndarray | None = None
) -> np.ndarray:
    """Padded planes [a, b] (inclusive) of ``vol`` (one layer of 0 around it), float32.

    Samples within `LEVEL_GAP` of the level are moved to ``level -+ LEVEL_GAP``
    (those at or below the level down, those above it up: no sample changes
    side).  Every interpolated vertex then lies at least ~LEVEL_GAP of a cell
    from any grid node, so two vertices never share a position: no degenerate
    triangles, and the vertices of a shared slab layer are welded by exact
    position without ambiguity.  The surface moves by at most ~LEVEL_GAP / |dF|
    of a cell (|dF| the difference of the two samples; 1e-3 cell for a sharp edge).

    ``out``: a float32 buffer of at least ``b - a + 1`` padded planes to fill (its
    leading planes are returned); the chunked marching cubes reuses one for every
    slab.  Large slabs are filled by two threads (NumPy releases the GIL) unless
    `_threads` is 1.
    """
    nx, ny, nz = vol.shape
    m = b - a + 1
    if out is None or out.shape[0] < m or out.shape[1:] != (ny + 2, nz + 2):
        out = big_empty((m, ny + 2, nz + 2))  # huge pages from 1 GiB on (memstat)
    out = out[:m]
    s0, s1 = max(a - 1, 0), min(b - 1, nx - 1)  # padded plane i is sample plane i - 1
    lo, hi = s0 + 1 - a, s1 + 2 - a  # out planes holding samples: [lo, hi)
    out[:lo] = 0
    out[max(hi, lo) :] = 0
    if hi > lo:
        out[lo:hi, 0] = 0
        out[lo:hi, -1] = 0
        out[lo:hi, 1:-1, 0] = 0
        out[lo:hi, 1:-1, -1] = 0
    lv, gap = np.float32(level), np.float32(LEVEL_GAP)
    # the zero padding needs a look only when it is near the level itself
    whole = abs(lv) < gap

    def fill(i0: int, i1: int) -> None:
        """Planes [i0, i1) of ``out``: copy the samples, nudge, a few planes at a time."""
        buf = mask = None
        for i in range(i0, i1, PAD_PLANES):
            j = min(i + PAD_PLANES, i1)
            k0, k1 = max(i, lo), min(j, hi)
            if k1 > k0:
                out[k0:k1, 1:-1, 1:-1] = vol[s0 + k0 - lo : s0 + k1 - lo]
            s = out[i:j] if whole else out[i:j, 1:-1, 1:-1]
            if not whole and k1 <= k0:
                continue  # only padding here, far from the level
            if buf is None:
                buf = np.empty((PAD_PLANES, *s.shape[1:]), np.float32)
                mask = np.empty(buf.shape, bool)
            t, near = buf[: j - i], mask[: j - i]
            np.subtract(s, lv, out=t)  # |s - lv| < gap, as float32, with no temporaries
            np.abs(t, out=t)
            np.less(t, gap, out=near)
            if near.any():
                vals = s[near]
                s[near] = np.where(vals > lv, lv + gap, lv - gap)

    if m < PAD_THREAD_MIN or _threads() < 2:
        fill(0, m)
    else:
        from concurrent.futures import ThreadPoolExecutor

        half = m // 2
        with ThreadPoolExecutor(2) as ex:
            for f in [ex.submit(fill, 0, half), ex.submit(fill, half, m)]:
                f.result()
    return out


def _mc_skimage(slab: np.ndarray, level: float, x0: int):
    from skimage.measure import marching_cubes

    verts, faces, _, _ = marching_cubes(slab, level=level, allow_degenerate=True)
    v = verts.astype(np.float64)
    v[:, 0] += x0
    # scikit-image winds faces for gradient descent (inside low); ours is inside high
    return v, np.ascontiguousarray(faces[:, ::-1], dtype=np.int64)


def _mc_vtk(slab: np.ndarray, level: float, x0: int):
    from vtkmodules.util.numpy_support import numpy_to_vtk, vtk_to_numpy
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D

    nx, ny, nz = slab.shape
    img = vtkImageData()
    img.SetDimensions(nz, ny, nx)  # VTK runs x fastest: our z is its x
    flat = np.ascontiguousarray(slab).ravel()
    img.GetPointData().SetScalars(numpy_to_vtk(flat, deep=False))
    _vtk_smp_threads()
    fe = vtkFlyingEdges3D()
    fe.SetInputData(img)
    fe.SetValue(0, float(level))
    fe.ComputeNormalsOff()
    fe.ComputeGradientsOff()
    fe.ComputeScalarsOff()
    fe.Update()
    out = fe.GetOutput()
    if out.GetNumberOfPoints() == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    v = vtk_to_numpy(out.GetPoints().GetData())[:, ::-1].astype(np.float64)
    v[:, 0] += x0
    f = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    del flat  # the image borrowed its memory until here
    # reversing the axes mirrors the mesh: VTK's outward faces come back inward
    return v, np.ascontiguousarray(f[:, ::-1], dtype=np.int64)


def _threads() -> int:
    """Threads for meshing: the observation's worker count (``NEUSOGA_WORKERS``, else
    the usable cores; 1 on an oversubscribed machine keeps everything on one core)."""
    from .observe.cloud import default_workers

    return default_workers()


def _vtk_smp_threads() -> None:
    """Let VTK's filters use `_threads` cores: its wheels start on the ``Sequential``
    SMP backend; flying edges on ``STDThread`` gives the same mesh, array for array
    (tests/test_mesh_threads.py).  A backend chosen through VTK's own
    ``VTK_SMP_BACKEND_IN_USE`` is left as it is."""
    import os

    from vtkmodules.vtkCommonCore import vtkSMPTools

    if "VTK_SMP_BACKEND_IN_USE" in os.environ:
        return
    n = _threads()
    want = "STDThread" if n > 1 else "Sequential"
    if vtkSMPTools.GetBackend() != want:
        vtkSMPTools.SetBackend(want)
    if n > 1:
        vtkSMPTools.Initialize(n)


def _mc_warp(slab: np.ndarray, level: float, x0: int, device: str | None):
    import warp as wp
    import warp.geometry  # registers wp.geometry

    wp.config.quiet = True
    dev = device or ("cuda" if wp.is_cuda_available() else "cpu")
    field = wp.array(slab, dtype=wp.float32, device=dev)
    nx, ny, nz = slab.shape
    # global index coordinates: a shared layer has the same coordinates in
    # both slabs, so its vertices come out bit-identical
    lower = wp.vec3(float(x0), 0.0, 0.0)
    upper = wp.vec3(float(x0 + nx - 1), float(ny - 1), float(nz - 1))
    mc = wp.geometry.IsoSurfaceMarchingCubes
    verts, tris = mc.extract(field, level, lower=lower, upper=upper)
    v = verts.numpy().astype(np.float64)  # .numpy() synchronises the device
    f = tris.numpy().reshape(-1, 3).astype(np.int64)
    # Warp counts F >= level as inside and winds faces inward
    return v, np.ascontiguousarray(f[:, ::-1])


def _slab_rows(shape, budget: int, bytes_per_voxel: int) -> int:
    """Padded x-planes per slab (>= 2) that fit the budget."""
    plane = (shape[1] + 2) * (shape[2] + 2)
    return int(max(2, budget // max(plane * bytes_per_voxel, 1)))


def _weld(keys_a: np.ndarray, idx_a: np.ndarray, keys_b: np.ndarray) -> np.ndarray:
    """For each row of ``keys_b``, the entry of ``idx_a`` with the identical row (or -1)."""
    if len(keys_b) == 0 or len(keys_a) == 0:
        return np.full(len(keys_b), -1, np.int64)
    va = np.ascontiguousarray(keys_a).view(np.dtype((np.void, keys_a.itemsize * 3))).ravel()
    vb = np.ascontiguousarray(keys_b).view(np.dtype((np.void, keys_b.itemsize * 3))).ravel()
    order = np.argsort(va, kind="stable")
    sa = va[order]
    pos = np.minimum(np.searchsorted(sa, vb), len(sa) - 1)
    hit = sa[pos] == vb
    return np.where(hit, idx_a[order[pos]], -1)


def marching_cubes_chunked(
    volume: np.ndarray,
    level: float = 0.5,
    *,
    method: str = "skimage",
    device: str | None = None,
    max_memory: int | None = None,
):
    """Marching cubes of the 1-padded volume, slab by slab, welded into one mesh.

    Parameters
    ----------
    volume : (nx, ny, nz) float, unpadded samples

    Returns
    -------
    verts : (v, 3) float64, padded index coordinates
    faces : (f, 3) int64, outward for ``{F > level}``
    """
    if method not in ("skimage", "vtk", "warp"):
        raise NeusogaError(f"unknown marching-cubes method {method!r}")
    vol = np.asarray(volume)
    npad = vol.shape[0] + 2
    budget = int(max_memory or min(default_max_memory(), MC_DEFAULT_SLAB_BYTES))
    rows = min(npad, _slab_rows(vol.shape, budget, MC_BYTES_PER_VOXEL[method]))
    # one slab buffer for every slab (no fresh pages per slab), and between calls the
    # one a previous call of this plane size left (`_take_spare`)
    buf = first = _take_spare(vol.shape, rows)
    all_v, all_f = [], []
    n_total = 0
    seam = None  # (positions, global indices) of the vertices near the shared plane
    a = 0
    while True:
        b = min(a + rows - 1, npad - 1)
        slab = _padded_slab(vol, a, b, level, out=buf)
        if buf is None:
            buf = first = slab  # the first slab has the most planes (only the last is shorter)
        # (flying edges returns nothing for a slab no surface crosses: no passes to check)
        if method != "vtk" and not slab.min() < level < slab.max():
            v, f = np.zeros((0, 3)), np.zeros((0, 3), np.int64)  # no surface crosses it
        elif method == "skimage":
            v, f = _mc_skimage(slab, level, a)
        elif method == "vtk":
            v, f = _mc_vtk(slab, level, a)
        else:
            v, f = _mc_warp(slab, level, a, device)
        del slab
        if seam is None or not len(v):  # the first slab, or no surface: nothing to weld
            to_global = np.arange(n_total, n_total + len(v))
            all_v.append(v)
            all_f.append(f)
        else:
            # the vertices of the shared plane a, produced by both slabs from
            # the same two samples: identical positions, weld them
            to_global = np.empty(len(v), np.int64)
            new = np.ones(len(v), bool)
            on = np.flatnonzero(np.abs(v[:, 0] - a) <= 0.5)
            match = _weld(seam[0], seam[1], v[on])
            hit = on[match >= 0]
            to_global[hit] = match[match >= 0]
            new[hit] = False
            to_global[new] = np.arange(n_total, n_total + int(new.sum()))
            all_v.append(v[new])
            all_f.append(to_global[f])
        n_total += len(all_v[-1])
        if b >= npad - 1:
            break
        on = np.flatnonzero(np.abs(v[:, 0] - b) <= 0.5)
        seam = (v[on], to_global[on])
        a = b  # the next slab starts at this slab's last plane
    _keep_spare(first)  # nothing returned refers to it (vertices and faces are copies)
    if len(all_v) == 1:  # one slab: its arrays as they are, no copies
        return all_v[0], all_f[0]
    return np.concatenate(all_v), np.concatenate(all_f)


#: padded-slab buffers kept between marching-cubes calls, at most this many bytes in all
SPARE_MAX_BYTES = 256 << 20
_SPARE: dict[tuple[int, int], np.ndarray] = {}  # by plane shape, the most recent last
_SPARE_LOCK = threading.Lock()


def _take_spare(shape, rows: int) -> np.ndarray | None:
    """The buffer a previous `marching_cubes_chunked` left for planes of this volume's
    size, if it holds a slab of ``rows`` padded planes (and no other call holds it).

    Writing a fresh 68 MB slab (256^3) costs its page faults, and in a process that
    has been allocating (the pipeline) those of a huge-page-advised mapping (NumPy
    advises from 4 MiB) stall on memory compaction: `_padded_slab` of the 256^3
    bunny field took 0.011 s alone and 0.038-0.107 s in six of eight builds of the
    pipeline.  A reused buffer faults nothing; the next call overwrites every plane
    it reads (`_padded_slab` fills the padding too).
    """
    tail = (shape[1] + 2, shape[2] + 2)
    with _SPARE_LOCK:
        buf = _SPARE.get(tail)
        if buf is not None and buf.shape[0] >= rows:
            return _SPARE.pop(tail)
    return None


def _keep_spare(buf: np.ndarray | None) -> None:
    """Keep ``buf`` for the next call with its plane size; the oldest others go first
    beyond `SPARE_MAX_BYTES` (a larger buffer is not kept)."""
    if buf is None or buf.nbytes > SPARE_MAX_BYTES:
        return
    with _SPARE_LOCK:
        _SPARE.pop(buf.shape[1:], None)
        _SPARE[buf.shape[1:]] = buf
        while sum(b.nbytes for b in _SPARE.values()) > SPARE_MAX_BYTES:
            _SPARE.pop(next(iter(_SPARE)))


def release_spare() -> None:
    """Free the padded-slab buffers kept between marching-cubes calls."""
    with _SPARE_LOCK:
        _SPARE.clear()


def mesh_stats(mesh) -> dict:
    return {
        "vertices": len(mesh.vertices),
        "faces": len(mesh.faces),
        "watertight": bool(mesh.is_watertight),
        "volume": float(mesh.volume),
        "area": float(mesh.area),
    }


def export_mesh(mesh, path, *, voxel: float | None = None) -> Path:
    """Write a mesh by extension (PLY, STL, OBJ, OFF, GLB), atomically, keeping its precision.

    ``voxel``: the output's voxel size in world units (default: the median
    edge length).  PLY switches to double coordinates, and STL/GLB are
    refused, where float32 would move a vertex by more than 1% of it
    (`meshio`).
    """
    from .meshio import write_mesh

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in MESH_FORMATS:
        raise NeusogaError(
            f"cannot write mesh {path}: unknown format {ext or '(none)'}; use one of "
            + ", ".join(sorted(MESH_FORMATS))
        )
    with atomic_path(path) as tmp:
        write_mesh(mesh, tmp, ext, path, voxel=voxel)
    return path
