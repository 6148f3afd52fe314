"""Issue 16: no silent corruption, no orphaned processes, no half-written outputs.

Each test names the finding it covers (F1..F7 in the issue's order).
"""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from neusoga_warp.errors import NeusogaError
from neusoga_warp.mesh import export_mesh


def run(*args, env=None, timeout=600):
    """The CLI in a subprocess: (rc, stdout, stderr)."""
    r = subprocess.run(
        [sys.executable, "-m", "neusoga_warp", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    return r.returncode, r.stdout, r.stderr


def one_line(stderr: str, needle: str) -> str:
    """stderr is exactly one line, ``neusoga: error: ...`` containing ``needle``."""
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("neusoga: error: "), stderr
    assert needle.lower() in lines[0].lower(), stderr
    return lines[0]


# -- F1: outputs keep the precision of their input ---------------------------


def _torus(offset=0.0, scale=1.0):
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=48)
    return trimesh.Trimesh(m.vertices * scale + offset, m.faces, process=False)


def _edge_median(m) -> float:
    e = m.vertices[m.faces[:, [1, 2, 0]]] - m.vertices[m.faces]
    return float(np.median(np.linalg.norm(e, axis=2)))


@pytest.mark.parametrize("ext", [".ply", ".obj", ".off"])
def test_f1_offset_5e6_round_trip_keeps_vertices(tmp_path, ext):
    m = _torus(offset=5e6)
    voxel = _edge_median(m)
    path = export_mesh(m, tmp_path / f"t{ext}")
    back = trimesh.load(path, process=False)
    # float32 at 5e6 rounds by up to 0.25 (a third of this torus's edges) and
    # merged about half the vertices; the file must hold them to 1e-3 voxel
    assert len(back.vertices) == len(m.vertices)
    assert len(np.unique(np.asarray(back.vertices), axis=0)) == len(m.vertices)
    err = np.max(np.abs(np.asarray(back.vertices, dtype=np.float64) - m.vertices))
    assert err < 1e-3 * voxel, (err, voxel)


@pytest.mark.parametrize("ext", [".stl", ".glb"])
def test_f1_float32_formats_refused_with_figure(tmp_path, ext):
    m = _torus(offset=5e6)
    with pytest.raises(
        NeusogaError, match=r"float32 would move vertices by up to .*% of the voxel"
    ):
        export_mesh(m, tmp_path / f"t{ext}")
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_f1_scale_1e39_no_inf(tmp_path):
    m = _torus(scale=1e39)
    back = trimesh.load(export_mesh(m, tmp_path / "t.ply"), process=False)
    assert np.all(np.isfinite(back.vertices))
    # double coordinates: bit-exact
    np.testing.assert_array_equal(np.asarray(back.vertices), m.vertices)
    with pytest.raises(NeusogaError, match="overflow float32"):
        export_mesh(m, tmp_path / "t.stl")
    assert not (tmp_path / "t.stl").exists()


def test_f1_near_origin_ply_stays_float32(tmp_path):
    # no loss at the origin: the usual float32 PLY (smaller, byte-identical to before)
    m = _torus()
    path = export_mesh(m, tmp_path / "t.ply")
    assert b"property float x" in path.read_bytes()[:400]
    np.testing.assert_allclose(trimesh.load(path).vertices, m.vertices, atol=1e-6)


def test_f1_cli_reconstruct_at_offset(tmp_path):
    t = _torus()
    pts, _ = trimesh.sample.sample_surface(t, 6000, seed=7)
    pts = pts + np.array([5e6, -3e6, 2e6])
    np.save(tmp_path / "t.npy", pts)
    common = ["--grid", 32, "--raster", 64, "--slices", 16, "--backend", "numpy", "-q"]
    rc, _, err = run("reconstruct", tmp_path / "t.npy", "-o", tmp_path / "t.ply", *common)
    assert rc == 0, err
    back = trimesh.load(tmp_path / "t.ply", process=False)
    assert back.is_watertight
    assert len(np.unique(np.asarray(back.vertices), axis=0)) == len(back.vertices)
    rc, _, err = run("reconstruct", tmp_path / "t.npy", "-o", tmp_path / "t.stl", *common)
    assert rc == 2
    one_line(err, "float32 would move vertices")
    assert not (tmp_path / "t.stl").exists()


# -- F4: load_model checks everything it reads --------------------------------

MODEL = Path(__file__).parent / "fixtures" / "model_torus.json"


def _doc():
    """The fixture model's document with every ring as a list of [u, v] floats.

    Format 2 may store a ring as base64 integers; rings as float lists are the
    same format's other form (edited rings), which the mutations below edit.
    """
    from neusoga_warp.model import RingEncoding

    d = json.loads(MODEL.read_text())
    enc = RingEncoding.from_dict(d.get("rings_encoding"))

    def floats(rings):
        return [r if isinstance(r, list) else enc.decode(r).tolist() for r in rings]

    for v in d["views"]:
        v["rings"] = floats(v["rings"])
    for st in d["stacks"]:
        for sh in st["sheets"]:
            sh["rings"] = floats(sh["rings"])
    return d


def _single_nan_position(d):
    st = d["stacks"][1]
    st["positions"], st["sheets"] = [float("nan")], st["sheets"][:1]


BAD_MODELS = {
    # name: (mutation of the document or raw bytes, the field the message names)
    "nan_single_position": (_single_nan_position, "stacks[1].positions[0] is NaN"),
    "vertex_1e308": (
        lambda d: d["stacks"][0]["sheets"][2]["rings"][0][1].__setitem__(0, 1e308),
        "stacks[0].sheets[2].rings[0][1][0] = 1e+308 is beyond",
    ),
    "vertex_inf": (
        lambda d: d["views"][2]["rings"][0][0].__setitem__(1, float("inf")),
        "views[2].rings[0][0][1] is infinite",
    ),
    "unsorted": (
        lambda d: d["stacks"][2].__setitem__("positions", d["stacks"][2]["positions"][::-1]),
        "stacks[2].positions[1] is not greater",
    ),
    "ring_of_two": (
        lambda d: d["views"][0]["rings"][0].__delitem__(slice(2, None)),
        "views[0].rings[0] has 2 vertices",
    ),
    "string_vertex": (
        lambda d: d["views"][1]["rings"][0][3].__setitem__(0, "0.5"),
        "views[1].rings[0][3][0] is not a number",
    ),
    "count_mismatch": (
        lambda d: d["stacks"][0]["sheets"].pop(),
        "stacks[0].sheets holds 29 sheets for 30 positions",
    ),
    "scale_nan": (lambda d: d["transform"].__setitem__("scale", float("nan")), "transform.scale"),
    "center_huge": (
        lambda d: d["transform"]["center"].__setitem__(2, 1e308),
        "transform.center[2] is beyond",
    ),
    "param_nan": (lambda d: d["params"].__setitem__("eps", float("nan")), "params.eps is invalid"),
    "param_unknown": (
        lambda d: d["params"].__setitem__("zeta", 1),
        "params holds unknown parameters ['zeta']",
    ),
    "version_0": (lambda d: d.__setitem__("version", 0), "version 0 is not"),
    "version_true": (lambda d: d.__setitem__("version", True), "version must be an integer"),
    "two_views": (lambda d: d["views"].pop(), "views must hold 3 entries"),
    "axis_twice": (lambda d: d["stacks"][2].__setitem__("axis", 1), "stacks[2].axis 1 appears"),
    "metadata_deep": (
        lambda d: d.__setitem__("metadata", json.loads('{"a":' * 100 + "1" + "}" * 100)),
        "metadata is nested more than",
    ),
}


def _write_bad(tmp_path, name):
    mutate, _ = BAD_MODELS[name]
    d = _doc()
    mutate(d)
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(d))  # allow_nan: NaN/Infinity literals, as a careless writer makes
    return p


@pytest.mark.parametrize("name", sorted(BAD_MODELS))
def test_f4_bad_field_named(tmp_path, name):
    from neusoga_warp.model import load_model

    p = _write_bad(tmp_path, name)
    with pytest.raises(NeusogaError) as ei:
        load_model(p)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"model file {p}: "), msg
    assert BAD_MODELS[name][1] in msg, msg


RAW_BAD = {
    "latin1": (lambda: b'{"format": "neusoga-model", "name": "caf\xe9"}', "not UTF-8"),
    "deep": (lambda: b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
    "digits": (
        lambda: re.sub(rb'"version":\d+', b'"version":' + b"7" * 5000, MODEL.read_bytes(), count=1),
        "4300 digits",
    ),
}


@pytest.mark.parametrize("name", sorted(RAW_BAD))
def test_f4_unparseable_one_line(tmp_path, name):
    from neusoga_warp.model import load_model

    data, needle = RAW_BAD[name]
    p = tmp_path / f"{name}.json"
    p.write_bytes(data())
    with pytest.raises(NeusogaError, match=needle):
        load_model(p)


@pytest.mark.parametrize(
    "name", ["latin1", "deep", "digits", "nan_single_position", "vertex_1e308"]
)
def test_f4_cli_evaluate_one_line(tmp_path, name):
    if name in RAW_BAD:
        p = tmp_path / f"{name}.json"
        p.write_bytes(RAW_BAD[name][0]())
    else:
        p = _write_bad(tmp_path, name)
    out = tmp_path / "o.npy"
    rc, _, err = run("evaluate", p, "-o", out, "--grid", 16, "--backend", "numpy", "-q")
    assert rc == 2, err
    one_line(err, str(p))
    assert not out.exists()


def test_f4_good_model_still_loads():
    from neusoga_warp.model import load_model

    m = load_model(MODEL)
    assert [len(s.positions) for s in m.stacks] == [len(s["positions"]) for s in _doc()["stacks"]]


# -- F6: degenerate clouds judged along their own principal axes ---------------


def _rotation(seed=3):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q


def test_f6_tilted_plane_refused():
    from neusoga_warp.io import validate_points

    rng = np.random.default_rng(11)
    p = np.c_[rng.uniform(-1, 1, (3000, 2)), np.zeros(3000)] @ _rotation() + [5e6, 1e3, -7]
    with pytest.raises(NeusogaError, match="lie in a plane"):
        validate_points(p, "tilted")


def test_f6_diagonal_line_refused():
    from neusoga_warp.io import validate_points

    t = np.random.default_rng(12).uniform(-3, 3, 2000)
    with pytest.raises(NeusogaError, match="lie on a line"):
        validate_points(np.outer(t, [1.0, 2.0, -0.5]) + 1.0, "line")


def test_f6_thin_tilted_solid_accepted():
    from neusoga_warp.io import principal_extents, validate_points

    # a 2 x 2 x 0.002 plate (thickness 1e-3 of its extent), tilted: a real solid
    rng = np.random.default_rng(13)
    p = rng.uniform(-1, 1, (3000, 3)) * [1, 1, 1e-3]
    p = p @ _rotation()
    out = validate_points(p, "plate")
    assert out.shape == p.shape
    ext = principal_extents(p)
    # PCA finds the plate's own axes: thickness 2e-3 (to the sampling), not the world's ~1
    np.testing.assert_allclose(ext[2], 2e-3, rtol=0.05)


def test_f6_cli_tilted_plane_one_line(tmp_path):
    rng = np.random.default_rng(14)
    p = np.c_[rng.uniform(-1, 1, (3000, 2)), np.zeros(3000)] @ _rotation()
    np.save(tmp_path / "plane.npy", p)
    rc, _, err = run("reconstruct", tmp_path / "plane.npy", "-o", tmp_path / "o.ply", "-q")
    assert rc == 2
    one_line(err, "coplanar")
    assert not (tmp_path / "o.ply").exists()


# -- F7: the smaller findings ----------------------------------------------------


def test_f7_complex_npy_refused(tmp_path):
    from neusoga_warp.io import load_points

    p = np.random.default_rng(15).normal(size=(100, 3)) * (1 + 1j)
    np.save(tmp_path / "c.npy", p)
    with pytest.raises(NeusogaError, match="complex"):
        load_points(tmp_path / "c.npy")


def _ascii_ply(path, pts, declared):
    head = (
        f"ply\nformat ascii 1.0\nelement vertex {declared}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    path.write_text(head + "".join(f"{x} {y} {z}\n" for x, y, z in pts))


def test_f7_truncated_ascii_ply_refused(tmp_path):
    from neusoga_warp.io import load_points

    pts = np.random.default_rng(16).normal(size=(4000, 3))
    _ascii_ply(tmp_path / "t.ply", pts[:3990], 4000)
    with pytest.raises(NeusogaError, match=r"truncated.*4000 vertex.*holds 3990"):
        load_points(tmp_path / "t.ply")
    _ascii_ply(tmp_path / "ok.ply", pts, 4000)  # the complete file still reads
    assert load_points(tmp_path / "ok.ply").shape == (4000, 3)


def test_f7_truncated_binary_ply_refused(tmp_path):
    from neusoga_warp.io import load_points

    pc = trimesh.PointCloud(np.random.default_rng(17).normal(size=(500, 3)))
    pc.export(tmp_path / "b.ply")
    data = (tmp_path / "b.ply").read_bytes()
    (tmp_path / "t.ply").write_bytes(data[:-120])
    with pytest.raises(NeusogaError, match="truncated"):
        load_points(tmp_path / "t.ply")
    assert load_points(tmp_path / "b.ply").shape == (500, 3)


def test_f7_negative_seed_one_line(tmp_path):
    trimesh.creation.box().export(tmp_path / "b.stl")
    rc, _, err = run(
        "reconstruct", tmp_path / "b.stl", "--sample", 500, "--seed", -1, "-o", tmp_path / "o.ply"
    )
    assert rc == 2
    one_line(err, "--seed")


def test_f7_sample_on_point_cloud_refused(tmp_path):
    from neusoga_warp.io import load_points

    p = np.random.default_rng(18).normal(size=(200, 3))
    np.save(tmp_path / "p.npy", p)
    np.savetxt(tmp_path / "p.xyz", p)
    trimesh.PointCloud(p).export(tmp_path / "p.ply")
    for name in ("p.npy", "p.xyz", "p.ply"):
        with pytest.raises(NeusogaError, match="is a point cloud: --sample applies to mesh"):
            load_points(tmp_path / name, sample=100, strict_sample=True)
        assert load_points(tmp_path / name).shape == (200, 3)
        # the API default (a batch over meshes and clouds): sample applies to meshes only
        np.testing.assert_array_equal(
            load_points(tmp_path / name, sample=100), load_points(tmp_path / name)
        )
    rc, _, err = run("reconstruct", tmp_path / "p.npy", "--sample", 100, "-o", tmp_path / "o.ply")
    assert rc == 2
    one_line(err, "is a point cloud: --sample applies to mesh")


def test_f7_grid_refused_before_reading(tmp_path):
    # the grid check comes first: a missing input is not even opened
    rc, _, err = run(
        "reconstruct", tmp_path / "absent.npy", "-o", tmp_path / "o.ply", "--grid", 100000
    )
    assert rc == 2
    one_line(err, "100000x100000x100000 float32 grid needs")


def test_f7_output_equal_to_input_refused(tmp_path):
    pts = np.random.default_rng(19).normal(size=(500, 3))
    trimesh.PointCloud(pts).export(tmp_path / "p.ply")
    before = (tmp_path / "p.ply").read_bytes()
    rc, _, err = run("reconstruct", tmp_path / "p.ply", "-o", tmp_path / "p.ply")
    assert rc == 2
    one_line(err, "it is the input")
    assert (tmp_path / "p.ply").read_bytes() == before
    rc, _, err = run("evaluate", MODEL, "-o", tmp_path / "o.ply", "--grid", 8)  # control
    assert rc == 0, err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["evaluate", "--grid", "x"], "invalid int value"),
        (["nosuchcommand"], "invalid choice"),
        (["reconstruct", "in.npy"], "required: -o/--output"),
        (["evaluate", str(MODEL), "-o", "o.ply", "--grid", "1"], ">= 2"),
        (["reconstruct", "absent.xyz", "-o", "o.ply", "--backend", "warp"], "no such file"),
        (["evaluate", str(MODEL), "-o", "no/such/dir/o.ply", "--grid", "8"], "does not exist"),
    ],
)
def test_f7_stderr_exactly_one_line(tmp_path, argv, needle):
    r = subprocess.run(
        [sys.executable, "-m", "neusoga_warp", *argv],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert r.returncode == 2
    # no usage banner, no Warp CUDA-driver line: one line
    one_line(r.stderr, needle)


def test_f7_warp_cuda_line_silenced(tmp_path):
    pytest.importorskip("warp")
    rc, _, err = run("evaluate", MODEL, "-o", tmp_path / "o.ply", "--grid", 8, "--backend", "warp")
    assert rc == 0, err
    assert "CUDA" not in err, err  # Warp prints its driver line at init on a CPU-only machine
    assert len(err.splitlines()) == 1 and err.startswith("wrote "), err


# -- F2: no worker outlives its parent ------------------------------------------


@pytest.fixture(scope="module")
def big_sphere(tmp_path_factory):
    rng = np.random.default_rng(20)
    p = rng.normal(size=(60_000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    d = tmp_path_factory.mktemp("big")
    np.save(d / "sphere.npy", p)
    return d / "sphere.npy"


def _alive(procs):
    import psutil

    out = []
    for pr in procs:
        try:
            if pr.status() != psutil.STATUS_ZOMBIE:
                out.append(pr.pid)
        except psutil.NoSuchProcess:
            pass
    return out


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_f2_workers_die_with_parent(tmp_path, big_sphere, sig):
    import os
    import signal
    import time

    psutil = pytest.importorskip("psutil")
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "NEUSOGA_WORKERS": "2"}
    proc = subprocess.Popen(
        [*map(str, [sys.executable, "-m", "neusoga_warp", "reconstruct", big_sphere, "-o",
                    out / "s.ply", "--model", out / "s.json", "--grid", 48, "--backend",
                    "numpy", "-q"])],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    parent = psutil.Process(proc.pid)
    workers = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        workers = parent.children(recursive=True)
        if len(workers) >= 2:
            break
        time.sleep(0.05)
    assert len(workers) >= 2, "the observation pool never started"
    time.sleep(0.3)  # inside the pool's work
    assert _alive(workers), "the pool ended before the signal"
    proc.send_signal(getattr(signal, sig))
    try:
        # an orphaned worker holds the stderr pipe open: communicate() would hang
        _, err = proc.communicate(timeout=30)
        rc, err = proc.returncode, err.decode()
        deadline = time.monotonic() + 5  # PDEATHSIG is immediate; the watchdog polls 0.5 s
        while _alive(workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _alive(workers) == [], f"workers survived {sig}"
    finally:
        for w in workers:  # a failing run must not leave them behind either
            with contextlib.suppress(psutil.NoSuchProcess):
                w.kill()
    assert list(out.iterdir()) == []  # no output, no staged file
    if sig == "SIGTERM":
        assert rc == 128 + signal.SIGTERM
        one_line(err, "terminated by SIGTERM")


def test_f5_sigterm_during_npy_leaves_nothing(tmp_path):
    import os
    import signal
    import time

    out = tmp_path / "v.npy"
    proc = subprocess.Popen(
        [*map(str, [sys.executable, "-m", "neusoga_warp", "evaluate", MODEL, "-o", out,
                    "--grid", 400, "--backend", "numpy", "-q"])],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if any(".neusoga-tmp-" in p.name for p in tmp_path.iterdir()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "finished before the signal: make the grid larger"
    staged = [p.name for p in tmp_path.iterdir()]
    assert staged and all(n.startswith(".v.npy.neusoga-tmp-") for n in staged), staged
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert list(tmp_path.iterdir()) == []
    assert os.path.exists(MODEL)


def test_f5_stale_temp_cleaned_by_next_run(tmp_path):
    # a staged file of a killed run: its pid is dead (a finished child's)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".o.ply.neusoga-tmp-{dead.pid}-1.ply"
    stale.write_bytes(b"half a mesh")
    live = tmp_path / f".x.ply.neusoga-tmp-{1}-1.ply"  # pid 1 lives: another run's, kept
    live.write_bytes(b"in progress")
    other = tmp_path / ".o.ply.tmp"  # not ours: kept
    other.write_bytes(b"x")
    rc, _, err = run("evaluate", MODEL, "-o", tmp_path / "o.ply", "--grid", 8, "-q")
    assert rc == 0, err
    assert not stale.exists()
    assert live.exists() and other.exists() and (tmp_path / "o.ply").exists()


# -- F3 / F5: full disk, multi-output commands all-or-nothing ----------------------


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs (root only; skipped where it cannot be mounted)."""
    import os

    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                       capture_output=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
        os.rmdir(mnt)


def _fill(folder, leave: int):
    """Fill the file system of ``folder`` up to ``leave`` free bytes."""
    import shutil

    free = shutil.disk_usage(folder).free
    with open(folder / "filler", "wb") as f:
        f.write(b"\0" * max(0, free - leave))


def test_f3_full_disk_model_write_fails_mesh_not_left(tmp_path, small_disk):
    # sizes of the two outputs, measured on a normal disk first
    args = ["--grid", 40, "--raster", 64, "--slices", 16, "--backend", "numpy", "-q"]
    pts = np.random.default_rng(21).normal(size=(3000, 3))
    np.save(tmp_path / "p.npy", pts / np.linalg.norm(pts, axis=1, keepdims=True))
    rc, _, err = run("reconstruct", tmp_path / "p.npy", "-o", tmp_path / "m.ply", "--model",
                     tmp_path / "m.json", *args)  # fmt: skip
    assert rc == 0, err
    mesh_b, model_b = (tmp_path / "m.ply").stat().st_size, (tmp_path / "m.json").stat().st_size
    # room for the mesh, not for the model as well
    _fill(small_disk, mesh_b + model_b // 2)
    rc, _, err = run("reconstruct", tmp_path / "p.npy", "-o", small_disk / "m.ply", "--model",
                     small_disk / "m.json", *args)  # fmt: skip
    assert rc == 2
    one_line(err, "No space left on device")
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]  # no mesh, no staged file


def test_f3_npy_larger_than_free_space_refused(tmp_path, small_disk):
    rc, _, err = run("evaluate", MODEL, "-o", small_disk / "v.npy", "--grid", 100)
    assert rc == 2
    one_line(err, "needs 3.8 MiB")
    assert list(small_disk.iterdir()) == []
    rc, _, err = run("evaluate", MODEL, "-o", tmp_path / "v.npy", "--grid", 20000)
    assert rc == 2
    one_line(err, "TiB")


def test_f3_enospc_mid_write_is_one_line(small_disk):
    _fill(small_disk, 20_000)
    m = _torus()
    big = trimesh.Trimesh(*trimesh.remesh.subdivide(m.vertices, m.faces), process=False)
    with pytest.raises(NeusogaError, match="No space left on device"):
        export_mesh(big, small_disk / "t.obj")
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]


def test_f5_export_bad_dxf_leaves_no_svg(tmp_path):
    rc, _, err = run("export", MODEL, "--svg", tmp_path / "svgdir", "--dxf",
                     tmp_path / "missing" / "x.dxf")  # fmt: skip
    assert rc == 2
    one_line(err, "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_f5_export_failing_late_removes_everything(tmp_path):
    # the DXF destination is a folder named x.dxf: passes nothing early, fails on rename
    (tmp_path / "x.dxf").mkdir()
    rc, _, err = run("export", MODEL, "--svg", tmp_path / "a" / "b", "--bspline",
                     tmp_path / "s.json", "--dxf", tmp_path / "x.dxf")  # fmt: skip
    assert rc == 2, err
    one_line(err, "is a directory")
    assert [p.name for p in tmp_path.iterdir()] == ["x.dxf"]
    assert list((tmp_path / "x.dxf").iterdir()) == []


def test_f5_csg_bad_output_checked_before_work(tmp_path):
    rc, _, err = run("csg", "union", MODEL, MODEL, "--npy", tmp_path / "v.npy", "-o",
                     tmp_path / "missing" / "u.ply", "--grid", 16)  # fmt: skip
    assert rc == 2
    one_line(err, "does not exist")
    assert list(tmp_path.iterdir()) == []
    rc, _, err = run("csg", "union", MODEL, MODEL, "--npy", tmp_path / "v.npy", "-o",
                     tmp_path / "u.ply", "--grid", 16)  # fmt: skip
    assert rc == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["u.ply", "v.npy", "v.npy.json"]


def test_f5_report_missing_folder_refused_before_work(tmp_path):
    pytest.importorskip("matplotlib")
    pts = np.random.default_rng(22).normal(size=(300, 3))
    np.save(tmp_path / "p.npy", pts)
    rc, _, err = run("report", tmp_path / "p.npy", "-o", tmp_path / "no" / "r.png")
    assert rc == 2
    one_line(err, "does not exist")
    assert [p.name for p in tmp_path.iterdir()] == ["p.npy"]


def test_f4_encoded_rings_checked():
    # format 2 (issue 15) may store a ring as base64 integers k: value = origin + k * unit
    import base64

    from neusoga_warp.modelcheck import _Bad, check_document

    d = _doc()
    d["version"] = 2
    unit = 2.0**-12
    d["rings_encoding"] = {"origin": -1.0, "unit": unit, "dtype": "<i2"}
    ring = np.asarray(d["views"][0]["rings"][0])
    k = np.round((ring + 1.0) / unit).astype("<i2")
    d["views"][0]["rings"][0] = base64.b64encode(k.tobytes()).decode()
    check_document(d, "neusoga-model", 2)  # a good encoded ring passes
    d["views"][0]["rings"][0] = base64.b64encode(k[:2].tobytes()).decode()
    with pytest.raises(_Bad, match=r"views\[0\].rings\[0\] has 2 vertices"):
        check_document(d, "neusoga-model", 2)
    d["views"][0]["rings"][0] = "not base64!"
    with pytest.raises(_Bad, match="not valid base64"):
        check_document(d, "neusoga-model", 2)
    d["rings_encoding"]["unit"] = float("nan")
    with pytest.raises(_Bad, match=r"rings_encoding\.unit is NaN"):
        check_document(d, "neusoga-model", 2)
