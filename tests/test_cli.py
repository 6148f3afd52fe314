"""The command line as a user meets it: runs, bad input gets one line, no partial files."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import FIXTURES

from neusoga_warp.cli import main


def run(*args):
    """Run the CLI in a subprocess; returns (rc, stdout, stderr)."""
    r = subprocess.run(
        [sys.executable, "-m", "neusoga_warp", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    return r.returncode, r.stdout, r.stderr


def one_line_error(stderr: str, needle: str):
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert lines, "no error message"
    assert lines[-1].startswith("neusoga: error:"), stderr
    assert needle.lower() in lines[-1].lower(), stderr
    assert "Traceback" not in stderr, stderr


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    rng = np.random.default_rng(1234)
    p = rng.normal(size=(4000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    d = tmp_path_factory.mktemp("cloud")
    np.save(d / "sphere.npy", p)
    np.savetxt(d / "sphere.xyz", p)
    return d


def test_reconstruct_and_evaluate_round_trip(cloud, tmp_path):
    out, model = tmp_path / "s.ply", tmp_path / "s.json"
    rc, _, err = run(
        "reconstruct",
        cloud / "sphere.xyz",
        "-o",
        out,
        "--model",
        model,
        "--grid",
        48,
        "--raster",
        96,
        "--slices",
        24,
        "--backend",
        "numpy",
    )
    assert rc == 0, err
    import trimesh

    mesh = trimesh.load(out)
    assert mesh.is_watertight and mesh.volume > 0
    # sphere of radius 1: volume 4.19; coarse settings, so within 10%
    assert mesh.volume == pytest.approx(4 / 3 * np.pi, rel=0.10)
    meta = json.loads(model.read_text())["metadata"]
    assert meta["n_points"] == 4000 and meta["backend"] == "numpy:cpu"
    vol = tmp_path / "v.npy"
    rc, _, err = run("evaluate", model, "-o", vol, "--grid", 20, "--backend", "numpy")
    assert rc == 0, err
    v = np.load(vol)
    assert v.shape == (20, 20, 20) and v.dtype == np.float32
    assert v[10, 10, 10] > 0.5 and v[0, 0, 0] < 0.5
    rc, _, err = run(
        "evaluate", model, "-o", tmp_path / "e.stl", "--grid", 24, "--backend", "numpy"
    )
    assert rc == 0, err
    assert trimesh.load(tmp_path / "e.stl").is_watertight


def test_help_shows_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["reconstruct", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # undo argparse line wrapping
    for s in (
        "(default: 2)",
        "(default: 0.2)",
        "(default: 0.75)",
        "(default: 256)",
        "from 10^4 points on) (default: 0)",  # slices: 0 = from the number of points
    ):
        assert s in text


def test_backends_lists_numpy():
    rc, out, err = run("backends")
    assert rc == 0, err
    assert "numpy" in out and "auto ->" in out


BAD_CLOUDS = {
    "empty.xyz": ("", "empty"),
    "one.xyz": ("1 2 3\n", "at least 4"),
    "flat.xyz": ("0 0 0\n1 0 0\n0 1 0\n1 1 0\n0.5 0.5 0\n", "coplanar"),
    "nan.xyz": ("0 0 0\n1 0 0\nnan 1 0\n1 1 1\n0 1 1\n", "nan"),
    "same.xyz": ("1 1 1\n1 1 1\n1 1 1\n1 1 1\n", "same point"),
    "words.xyz": ("0 0 0\n1 x 2\n", "not a number"),
    "cloud.foo": ("0 0 0\n", "unknown format"),
    "bad.ply": ("ply\nthis is not a ply\n", "cannot read"),
}


@pytest.mark.parametrize("name", sorted(BAD_CLOUDS))
def test_bad_input_one_line_and_no_output(tmp_path, name):
    text, needle = BAD_CLOUDS[name]
    src = tmp_path / name
    src.write_text(text)
    out = tmp_path / "out.ply"
    rc, _, err = run("reconstruct", src, "-o", out, "--backend", "numpy")
    assert rc == 2
    one_line_error(err, needle)
    assert not out.exists()
    assert list(tmp_path.glob(".out*")) == []  # no temporary left either


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--n", "9"], "smoothness order"),
        (["--tau", "0"], "tau"),
        (["--eps", "-1"], "eps"),
        (["--gamma", "0.1"], "gamma"),
        (["--raster", "3"], "raster"),
        (["--slices", "-1"], "slices"),
        (["--grid", "1"], "grid"),
        (["--max-memory", "lots"], "memory"),
        (["--sample", "2"], "sample"),
    ],
)
def test_bad_parameters(cloud, tmp_path, args, needle):
    out = tmp_path / "o.ply"
    rc, _, err = run("reconstruct", cloud / "sphere.npy", "-o", out, "--backend", "numpy", *args)
    assert rc == 2
    one_line_error(err, needle)
    assert not out.exists()


def test_missing_input_and_unwritable_output(cloud, tmp_path):
    rc, _, err = run("reconstruct", tmp_path / "nope.xyz", "-o", tmp_path / "o.ply")
    one_line_error(err, "no such file")
    rc, _, err = run("reconstruct", cloud / "sphere.npy", "-o", tmp_path / "missing_dir" / "o.ply")
    assert rc == 2
    one_line_error(err, "does not exist")
    rc, _, err = run("reconstruct", cloud / "sphere.npy", "-o", tmp_path / "o.xyz")
    one_line_error(err, "unknown format")


def test_mesh_input_needs_sample(tmp_path):
    import trimesh

    trimesh.creation.box().export(tmp_path / "b.stl")
    _rc, _, err = run("reconstruct", tmp_path / "b.stl", "-o", tmp_path / "o.ply")
    one_line_error(err, "--sample")


def test_grid_too_large_refused_before_allocating(tmp_path):
    out = tmp_path / "big.ply"
    rc, _, err = run(
        "evaluate",
        FIXTURES / "model_synthetic.json",
        "-o",
        out,
        "--grid",
        6000,
        "--backend",
        "numpy",
    )
    assert rc == 2
    one_line_error(err, "GiB")
    assert not out.exists()


def test_bad_model_file(tmp_path):
    p = tmp_path / "m.json"
    p.write_text('{"format": "neusoga-model", "version": 99}')
    _rc, _, err = run("evaluate", p, "-o", tmp_path / "o.ply")
    one_line_error(err, "newer")


def test_failed_evaluation_leaves_no_npy(tmp_path, monkeypatch):
    """An error in the middle of writing a memory-mapped volume leaves nothing behind."""
    from neusoga_warp.backends.numpy_backend import NumpyBackend

    def boom(*a, **k):
        raise MemoryError

    monkeypatch.setattr(NumpyBackend, "_grid_block", boom)
    out = tmp_path / "v.npy"
    rc = main(
        [
            "evaluate",
            str(FIXTURES / "model_synthetic.json"),
            "-o",
            str(out),
            "--grid",
            "16",
            "--backend",
            "numpy",
            "--quiet",
        ]
    )
    assert rc == 2
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_every_command_is_registered():
    """The command groups are plain imports: a broken one fails, it cannot vanish."""
    import argparse

    from neusoga_warp.cli import build_parser

    [sub] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert set(sub.choices) == {
        "reconstruct",
        "evaluate",
        "backends",
        "inspect",
        "explain",
        "export",
        "csg",
        "report",
        "bench",
        "batch",
        "mesh",
    }


@pytest.mark.parametrize("args", [["--e2e-backend", "warp"], ["--e2e-backend", "cuda-please"]])
def test_bench_unknown_backend_is_one_line(args, tmp_path):
    # refused before any work: no traceback, no JSON written
    rc, _out, err = run("bench", *args, "--skip-backends", "--json", str(tmp_path / "b.json"))
    assert rc == 2
    assert err.strip().count("\n") == 0 and "unknown bench backend" in err
    assert "Traceback" not in err and not (tmp_path / "b.json").exists()
