"""``neusoga bench`` on a tiny configuration: structure and sanity of the JSON; no timing limits."""

import argparse
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import benchmark
from neusoga_warp.benchmark import best_backend, parse_bench_id

REPO = Path(__file__).resolve().parents[1]

# the tiny end-to-end configuration both the in-process and the CLI test run
TINY = ["--mesh", "torus:builtin", "--points", "2000", "--grids", "32"]
ONE_RUN = ["--repeat", "1", "--warmup", "0", "--no-open3d", "--workers", "1"]


def test_tiny_suite_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = benchmark.main(
        [
            *TINY,
            *["--backends", "numpy", "warp-cpu-1", "nonexistent-backend"],
            *["--backend-grids", "16"],
            *ONE_RUN,
            *["--json", str(out), "--quiet"],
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
        # the write floor, measured in the same process, and the field's multiple of it
        assert r["floor_fill_s"] > 0 and r["floor_fresh_s"] > 0
        assert r["x_floor_fill"] == pytest.approx(r["median_s"] / r["floor_fill_s"], rel=1e-12)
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


def test_best_backend():
    rows = [
        {"status": "ok", "backend": "numpy", "grid": 64, "median_s": 0.1},
        {"status": "ok", "backend": "a", "grid": 64, "median_s": 0.5},
        {"status": "ok", "backend": "a", "grid": 128, "median_s": 2.0},
        {"status": "ok", "backend": "b", "grid": 128, "median_s": 1.0},
    ]
    assert best_backend(rows) == "b"


def test_bench_ids():
    assert parse_bench_id("numpy") == ("numpy", None, None, "separable")
    assert parse_bench_id("warp-cpu") == ("warp", "cpu", None, "separable")
    assert parse_bench_id("warp-cpu-3-direct") == ("warp", "cpu", 3, "direct")
    assert parse_bench_id("warp-cuda") == ("warp", "cuda", None, "separable")
    for bad in ("warp", "warp-cpu-0", "warp-cuda-2", "warp-gpu", "cuda", "numpy-direct"):
        with pytest.raises(ValueError, match="unknown bench backend"):
            parse_bench_id(bad)
    bes, skipped = benchmark.make_backends(["numpy", "warp-tpu"])
    assert list(bes) == ["numpy"] and list(skipped) == ["warp-tpu"]


def test_bench_backends_script_uses_the_suite(tmp_path, capsys):
    """bench/bench_backends.py on the fixture model: rows of `run_backends`, memmap run."""
    spec = importlib.util.spec_from_file_location(
        "bench_backends", REPO / "bench/bench_backends.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "bb.json"
    argv = ["--grids", "12", "--backends", "numpy", "warp-cpu-1", "bogus", "--meshes"]
    argv += ["--repeat", "2", "--numpy-repeat", "1", "--memmap", "16"]
    argv += ["--memmap-dir", str(tmp_path), "--out", str(out)]
    assert script.main(argv) == 0
    assert "| model_synthetic | 12^3 | numpy |" in capsys.readouterr().out
    res = json.loads(out.read_text())
    assert res["schema"] == script.SCHEMA_VERSION and "bogus" in res["skipped"]
    ok = {r["backend"]: r for r in res["rows"] if r.get("status") == "ok"}
    assert set(ok) == {"numpy", "warp-cpu-1"}
    assert len(ok["numpy"]["times_s"]) == 1 and len(ok["warp-cpu-1"]["times_s"]) == 2
    assert ok["warp-cpu-1"]["model"] == "model_synthetic"
    assert ok["warp-cpu-1"]["model_edges"] > 0
    # float32 kernel against the float64 reference (SPEC 9: atol 1e-4)
    assert ok["warp-cpu-1"]["max_abs_diff_vs_numpy"] <= 1e-4
    mm = res["memmap"]
    assert mm["backend"] == "warp-cpu-1" and mm["grid"] == 16
    assert "seconds" in mm  # recorded (its size is bench/'s)
    assert mm["file_gib"] * 2**30 >= 16**3 * 4  # the .npy holds the float32 volume


def test_cli_bench_end_to_end_exits_cleanly(tmp_path):
    """`neusoga bench` as a user runs it: the command line wraps every command in one
    output transaction, and the end-to-end run's scratch export (into a temporary
    folder it removes) must not be deferred to the end of it (it was: exit 2 with
    'No such file or directory' after the JSON was written)."""
    import subprocess
    import sys

    out = tmp_path / "e2e.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "neusoga_warp",
            "bench",
            *TINY,
            "--skip-backends",
            *ONE_RUN,
            *["--json", str(out)],
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=REPO,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(out.read_text())["e2e"], "no end-to-end rows"


def test_quality_script_out_stem_keeps_dots(tmp_path):
    """bench/quality.py's ``--out`` is a stem: ``q_delta1.5`` writes ``q_delta1.5.md``, not
    ``q_delta1.md`` (``Path.with_suffix`` took ``.5`` for a suffix, and two runs whose
    names differed after the dot overwrote each other's results)."""
    spec = importlib.util.spec_from_file_location("quality_script", REPO / "bench/quality.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.out_stem(Path("r/q_delta1.5")) == Path("r/q_delta1.5")
    assert script.out_stem(Path("r/q.json")) == Path("r/q")
    assert script.out_stem(Path("r/q.md")) == Path("r/q")
    saved = REPO / "bench/results/issue14/quality_round14_furniture.json"
    (tmp_path / "q_delta1.5.json").write_text(saved.read_text())
    assert script.main(["--render", "--out", str(tmp_path / "q_delta1.5")]) == 0
    md = (tmp_path / "q_delta1.5.md").read_text()
    assert not (tmp_path / "q_delta1.md").exists()
    # the table rebuilt from the rows: the cabinet's auto row as checked in
    assert "| fur_cabinet | 0.701 | 0.977 | 0.979 | 0.977 (i) |" in md


def test_param_cost_script_runs_both_settings(tmp_path, capsys):
    """bench/param_cost.py: the defaults and the given parameter, alternating, end to end."""
    import trimesh

    spec = importlib.util.spec_from_file_location("param_cost", REPO / "bench/param_cost.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    mesh = tmp_path / "sphere.ply"
    trimesh.creation.icosphere(subdivisions=3).export(mesh)
    out = tmp_path / "cost.json"
    argv = ["--mesh", str(mesh), "--points", "800", "--grid", "24", "--repeat", "2"]
    assert script.main([*argv, "--param", "corner_deg=50", "--json", str(out)]) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["points"] == 800
    assert set(row["seconds"]) == {"defaults", "corner_deg=50"}
    assert [len(v) for v in row["seconds"].values()] == [2, 2]  # two rounds recorded each
    assert "difference (defaults - other)" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        script.main([*argv, "--param", "no_such_field=1"])
    assert script.parse_params(["cross_px=0"]).cross_px == 0
