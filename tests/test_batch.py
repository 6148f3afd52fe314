"""``run_batch`` on a real LocalCluster (2 worker processes): rows for every shape, a broken
file recorded with its error, resume, a worker killed mid-batch, metrics.

Small clouds (3k points), raster 64, 16 slices, grid 48: a shape takes ~1 s.
"""

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

pytest.importorskip("dask")
pytest.importorskip("distributed")
pytest.importorskip("zarr")

from synthetic import SHAPES

from neusoga_warp.errors import NeusogaError
from neusoga_warp.model import Params

PARAMS = Params(raster=64, slices=16, consensus="intersection")
GRID = 48
BATCH_TIMEOUT = 300  # seconds: a hung batch fails the test instead of hanging CI


@pytest.fixture(scope="module")
def client():
    from neusoga_warp.dist.cluster import connect

    with connect(workers=2, timeout=120) as c:
        yield c


def _clouds(folder, names, n=3000):
    paths = []
    for k, name in enumerate(names):
        pts, _ = SHAPES[name](n, np.random.default_rng(1234 + k))
        p = folder / f"{name}.npy"
        np.save(p, pts)
        paths.append(p)
    return paths


def _box_mesh(path):
    import trimesh

    trimesh.creation.box(extents=(1.2, 0.8, 0.6)).export(path)
    return path


def _manifest(out):
    lines = (out / "manifest.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines]


def test_collect_inputs_and_ids(tmp_path):
    from neusoga_warp.dist.batch import collect_inputs, shape_ids

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for p in ("a/x.npy", "a/y.ply", "b/x.off", "a/notes.md", "a/.hidden.ply"):
        (tmp_path / p).write_text("")
    (tmp_path / "list.csv").write_text("path,label\na/y.ply,1\nb/x.off,2\n")
    (tmp_path / "list.jsonl").write_text('{"path": "a/x.npy"}\n"b/x.off"\n')
    found = collect_inputs([tmp_path / "a", str(tmp_path / "b" / "*.off"), tmp_path / "list.csv"])
    names = [p.relative_to(tmp_path).as_posix() for p in found]
    assert names == ["a/x.npy", "a/y.ply", "b/x.off"]  # deduplicated, in order
    assert collect_inputs(tmp_path / "list.jsonl") == [tmp_path / "a/x.npy", tmp_path / "b/x.off"]
    ids = shape_ids(found)
    assert ids[1] == "y" and ids[0].startswith("x-") and ids[2].startswith("x-")
    assert ids[0] != ids[2] and ids == shape_ids(found)  # stable
    with pytest.raises(NeusogaError, match="no file matches"):
        collect_inputs([str(tmp_path / "*.stl")])
    with pytest.raises(NeusogaError, match="no such file or folder"):
        collect_inputs([str(tmp_path / "nothing")])


def test_batch_rows_errors_resume(client, tmp_path):
    from neusoga_warp.dist.batch import run_batch

    ins = _clouds(tmp_path, ["sphere", "two_boxes"])
    ins.append(_box_mesh(tmp_path / "box.stl"))
    broken = tmp_path / "broken.ply"
    broken.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1 2\n"
    )
    ins.insert(1, broken)
    out = tmp_path / "out"
    auto = Params(raster=64, slices=16)  # consensus auto: chosen per shape
    seen = []
    res = run_batch(
        ins, out, sample=3000, params=auto, grid=GRID, client=client, on_row=seen.append
    )
    assert [r["input"] for r in res.rows] == [str(p) for p in ins]
    assert len(seen) == 4
    bad = res.rows[1]
    assert bad["error"].startswith(f"cannot read {broken}")
    assert "\n" not in bad["error"]
    for r in res.rows[:1] + res.rows[2:]:
        assert r["error"] is None, r
        assert r["watertight"] is True
        assert r["points"] == 3000
        assert r["consensus"] in ("vote", "intersection", "hull")
        assert r["peak_mib"] > 0
        assert r["backend_loads"] == 1  # the worker built its backend once, not per shape
        for k in ("mesh", "model"):
            assert (out / r["outputs"][k]).is_file()
        meta = json.loads((out / r["outputs"]["model"]).read_text())["metadata"]
        assert meta["input"] == r["input"]
    assert res.summary["ok"] == 3 and res.summary["failed"] == 1
    assert list(res.summary["failures"].values()) == [1]
    assert "failures by reason" in res.table()
    rows = _manifest(out)
    assert sorted(r["input"] for r in rows) == sorted(str(p) for p in ins)
    # every worker process compiled its backend exactly once (the plugin), whatever it ran
    states = client.run(_state)
    assert all(s["backend_loads"] == 1 for s in states.values())

    # resume: the three complete shapes are skipped, the broken one runs again
    mtimes = {r["id"]: os.stat(out / r["outputs"]["mesh"]).st_mtime_ns for r in res.rows[::2]}
    res2 = run_batch(ins, out, sample=3000, params=auto, grid=GRID, client=client)
    assert res2.summary["skipped"] == 3 and res2.summary["ran"] == 1
    assert [r["input"] for r in res2.new_rows] == [str(broken)]
    for i, t in mtimes.items():
        assert os.stat(out / "meshes" / f"{i}.ply").st_mtime_ns == t  # not rewritten
    rows = _manifest(out)
    assert len(rows) == 4 and len({r["input"] for r in rows}) == 4  # one row per shape
    # other settings are another result: nothing skipped
    res3 = run_batch(ins[:1], out, sample=3000, params=PARAMS, grid=GRID, client=client)
    assert res3.summary["skipped"] == 0 and res3.rows[0]["consensus"] == "intersection"
    assert len(_manifest(out)) == 4


def _state():
    from neusoga_warp.dist.batch import worker_state

    return worker_state()


def test_batch_metrics_self(client, tmp_path):
    from neusoga_warp.dist.batch import run_batch

    mesh = _box_mesh(tmp_path / "box.stl")
    (cloud,) = _clouds(tmp_path, ["sphere"])
    res = run_batch(
        [mesh, cloud],
        tmp_path / "out",
        sample=3000,
        params=PARAMS,
        grid=GRID,
        client=client,
        metrics="self",
        metric_samples=5000,
    )
    box, sph = res.rows
    assert box["error"] is None and sph["error"] is None
    # a 48^3 reconstruction of a box from 3k points: within 2% of its diagonal nearly everywhere
    assert box["fscore"]["0.02"] > 0.9
    assert 0 < box["chamfer_l1"] < 0.02
    assert "metrics_error" in sph and "fscore" not in sph  # a point cloud is no truth
    assert res.summary["median_fscore"] == pytest.approx(box["fscore"]["0.01"])


def test_batch_survives_a_killed_worker(tmp_path):
    """SIGKILL a worker process mid-shape: Dask reruns the shape, every row is there once."""
    from neusoga_warp.dist.batch import run_batch
    from neusoga_warp.dist.cluster import connect

    names = ["sphere", "box", "torus", "l_block", "two_boxes", "sphere", "box"]
    folder = tmp_path / "in"
    folder.mkdir()
    ins = []
    for k, name in enumerate(names):
        pts, _ = SHAPES[name](3000, np.random.default_rng(k))
        ins.append(folder / f"{name}{k}.npy")
        np.save(ins[-1], pts)
    out = tmp_path / "out"
    first = threading.Event()
    result = {}

    with connect(workers=2, timeout=120) as c:

        def go():
            try:
                result["res"] = run_batch(
                    ins, out, params=PARAMS, grid=GRID, client=c, on_row=lambda r: first.set()
                )
            except BaseException as exc:
                result["exc"] = exc

        th = threading.Thread(target=go, daemon=True)
        th.start()
        assert first.wait(BATCH_TIMEOUT), "no shape finished"
        killed = None
        deadline = time.monotonic() + 60
        while killed is None and time.monotonic() < deadline:
            for pid, running in c.run(_pid_and_running).values():
                if running:  # mid-shape: SIGKILL it, no chance to clean up
                    os.kill(pid, signal.SIGKILL)
                    killed = (pid, running)
                    break
            else:
                time.sleep(0.05)
        assert killed is not None, "no task was running to kill"
        th.join(BATCH_TIMEOUT)
        assert not th.is_alive(), "the batch did not finish after a worker was killed"
        c.wait_for_workers(2, timeout=120)  # the nanny started a new worker process
        assert killed[0] not in c.run(os.getpid).values()
    assert "exc" not in result, result.get("exc")
    res = result["res"]
    assert [r["input"] for r in res.rows] == [str(p) for p in ins]
    assert all(r["error"] is None and r["watertight"] for r in res.rows), res.rows
    rows = _manifest(out)
    assert len(rows) == len(ins) and len({r["input"] for r in rows}) == len(ins)
    # no temporary output a killed write may have left
    leftovers = [p.name for d in ("meshes", "models") for p in (out / d).iterdir()]
    assert sorted(leftovers) == sorted(
        [f"{p.stem}.ply" for p in ins] + [f"{p.stem}.json" for p in ins]
    )


def _pid_and_running(dask_worker):
    return os.getpid(), [ts.key for ts in dask_worker.state.executing]


def test_batch_bad_arguments(tmp_path):
    from neusoga_warp.dist.batch import run_batch

    with pytest.raises(NeusogaError, match="--sample must be"):
        run_batch([tmp_path], tmp_path / "o", sample=2)
    with pytest.raises(NeusogaError, match="not a folder of ground-truth"):
        (tmp_path / "a.npy").write_bytes(b"")
        run_batch([tmp_path / "a.npy"], tmp_path / "o", metrics=tmp_path / "none")


def test_cli_batch_evaluate_zarr_mesh(client, tmp_path, capsys):
    """The three commands against the module's cluster (--scheduler ADDRESS)."""
    import trimesh

    from neusoga_warp.cli import main

    addr = client.scheduler.address
    ins = _clouds(tmp_path, ["torus", "box"])
    out = tmp_path / "out"
    small = ["--grid", str(GRID), "--raster", "64", "--slices", "16", "--consensus", "vote"]
    assert main(["batch", *map(str, ins), "-o", str(out), "--scheduler", addr, *small]) == 0
    table = capsys.readouterr().out
    assert "shapes 2: 2 ok, 0 failed" in table
    rows = _manifest(out)
    assert [r["consensus"] for r in rows] == ["vote", "vote"]

    field = tmp_path / "torus.zarr"
    model = out / "models" / "torus.json"
    argv = ["evaluate", str(model), "--grid", "40", "-o", str(field), "--brick", "16"]
    assert main([*argv, "--scheduler", addr]) == 0
    mesh = tmp_path / "torus.ply"
    assert main(["mesh", str(field), "-o", str(mesh), "--scheduler", addr]) == 0
    m = trimesh.load(mesh, process=False)
    assert m.is_watertight and m.volume > 0
    # the same surface as the one-block mesh of the same model at the same grid
    ref = tmp_path / "ref.ply"
    assert main(["evaluate", str(model), "--grid", "40", "-o", str(ref)]) == 0
    r = trimesh.load(ref, process=False)
    assert len(m.faces) == len(r.faces)
    np.testing.assert_allclose(m.volume, r.volume, rtol=1e-6)  # float32 vertex rounding only
    capsys.readouterr()

    # a failing shape: exit status 3, the batch still wrote its row
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2\n")
    assert main(["batch", str(bad), "-o", str(tmp_path / "o2"), "--scheduler", addr, "-q"]) == 3
    assert "expected at least 3 numbers" in _manifest(tmp_path / "o2")[0]["error"]
    # user errors: one line, exit 2
    assert main(["mesh", str(tmp_path / "none.zarr"), "-o", str(tmp_path / "x.ply")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("neusoga: error: cannot read")
    assert not (tmp_path / "x.ply").exists()


def test_cli_without_dist_extra(tmp_path):
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for argv in (
        ["batch", "x.ply", "-o", str(tmp_path / "o")],
        ["evaluate", "m.json", "-o", str(tmp_path / "f.zarr")],
        ["mesh", str(tmp_path / "f.zarr"), "-o", str(tmp_path / "m.ply")],
    ):
        code = (
            f"import sys; sys.modules['distributed'] = None; sys.path.insert(0, {root!r}); "
            f"from neusoga_warp.cli import main; raise SystemExit(main({argv!r}))"
        )
        r = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
        )
        assert r.returncode == 2, (argv, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and 'pip install "neusoga-warp[dist]"' in lines[0], r.stderr
    assert not list(tmp_path.iterdir())
