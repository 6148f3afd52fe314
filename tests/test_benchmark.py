"""``neusoga bench`` on a tiny configuration: structure and sanity of the JSON; no timing limits."""

import argparse
import json

import numpy as np
import pytest

from neusoga_warp import benchmark
from neusoga_warp.benchmark import PeakMemory, best_backend, summarize


def test_tiny_suite_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = benchmark.main(
        [
            "--mesh",
            "torus:builtin",
            "--points",
            "2000",
            "--grids",
            "32",
            "--backends",
            "numpy",
            "warp-cpu-1",
            "nonexistent-backend",
            "--backend-grids",
            "16",
            "--repeat",
            "1",
            "--warmup",
            "0",
            "--no-open3d",
            "--workers",
            "1",
            "--json",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "end to end: 2000 points, 32^3" in text
    res = json.loads(out.read_text())
    assert res["schema"] == benchmark.SCHEMA_VERSION
    m = res["machine"]
    for key in ("cpu", "cores", "memory_gib", "gpus", "versions"):
        assert key in m
    assert m["cores"] >= 1 and m["memory_gib"] > 0
    assert m["versions"]["numpy"] == np.__version__
    assert "nonexistent-backend" in res["backends_skipped"]
    ok = [r for r in res["backends"] if r["status"] == "ok"]
    assert ok and all(r["grid"] == 16 for r in ok)
    for r in ok:
        assert len(r["times_s"]) == 1
        assert r["min_s"] <= r["median_s"] <= r["max_s"]
        assert r["mvoxel_s"] == pytest.approx(16**3 / r["median_s"] / 1e6, rel=1e-9)
        if r["backend"] != "numpy":
            # float32 kernels against the float64 reference (SPEC 9: atol 1e-4)
            assert r["max_abs_diff_vs_numpy"] <= 1e-4
    [e] = res["e2e"]
    assert e["points"] == 2000 and e["grid"] == 32
    assert e["mesh"]["watertight"] is True and e["mesh"]["volume"] > 0
    assert e["mesh"]["faces"] > 100
    stages = e["stages"]
    for name in ("normalize", "marching cubes", "export"):
        assert name in stages
    assert any(k.startswith("field (") for k in stages)
    assert any(k.startswith("slices x: rasterize") for k in stages)
    assert e["peak_rss_mib"] > 0
    assert e["sample_s"] > 0
    assert res["open3d"] == [] and res["comparison"] == []


def test_open3d_peer_tiny():
    if benchmark.open3d_status() is not None:
        pytest.skip(benchmark.open3d_status())
    pts, _ = benchmark.sample_cloud("torus:builtin", 2000)
    row = benchmark.run_open3d(pts, 5, repeat=1, log=lambda *_: None)
    assert row["points"] == 2000 and row["depth"] == 5
    assert set(row["stages"]) == {"estimate_normals", "orient_normals", "poisson"}
    assert row["median_s"] >= row["stages"]["poisson"]["median_s"]
    assert row["mesh"]["triangles"] > 0


def test_cli_registers_bench():
    from neusoga_warp.cli import bench as cli_bench

    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command")
    cli_bench.register(sub)
    args = ap.parse_args(["bench", "--points", "10", "20", "--no-open3d"])
    assert args.points == [10, 20] and args.open3d is False
    assert args.func is cli_bench.cmd_bench


def test_summarize_and_best():
    s = summarize([3.0, 1.0, 2.0])
    assert (s["median_s"], s["min_s"], s["max_s"]) == (2.0, 1.0, 3.0)
    rows = [
        {"status": "ok", "backend": "numpy", "grid": 64, "median_s": 0.1},
        {"status": "ok", "backend": "a", "grid": 64, "median_s": 0.5},
        {"status": "ok", "backend": "a", "grid": 128, "median_s": 2.0},
        {"status": "ok", "backend": "b", "grid": 128, "median_s": 1.0},
    ]
    assert best_backend(rows) == "b"


def test_peak_memory_sees_an_allocation():
    import mmap

    # fresh anonymous pages, touched: numpy's buffer could come from memory an
    # allocator kept resident after an earlier test (then RSS does not grow)
    with PeakMemory() as m:
        a = mmap.mmap(-1, 64 << 20)
        for i in range(0, len(a), 4096):
            a[i] = 1
    a.close()
    if m.peak_mib is None:
        pytest.skip("no RSS measurement on this platform")
    # the high-water mark includes the 64 MiB array (10% for allocator slack)
    assert m.delta_mib >= 64 * 0.9
