"""``neusoga report``: the figure is written, and a missing matplotlib gives the install hint."""

import sys

import numpy as np
import pytest

from neusoga_warp.cli import main
from neusoga_warp.errors import NeusogaError


def sphere_points(n=3000):
    p = np.random.default_rng(1234).normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def test_report_png(tmp_path):
    pytest.importorskip("matplotlib")
    from neusoga_warp.tools.report import make_report

    out = tmp_path / "r.png"
    info = make_report(sphere_points(), out, grid=32, backend="numpy")
    assert out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert info["watertight"] and info["faces"] > 0


def test_pick_slices_spread():
    from neusoga_warp.model import Sheet, Stack

    sq = np.array([[0, 0], [1, 0], [1, 1.0]])
    st = Stack(
        axis=0,
        positions=np.arange(10) * 0.1,
        spacing=0.1,
        sheets=[Sheet([]) if i in (0, 9) else Sheet([sq]) for i in range(10)],
    )
    from neusoga_warp.tools.report import pick_slices

    idx = pick_slices(st, 3)
    assert len(idx) == 3 and all(1 <= i <= 8 for i in idx)


def test_cli_report(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    pts = tmp_path / "p.npy"
    np.save(pts, sphere_points())
    out = tmp_path / "r.png"
    assert main(["report", str(pts), "-o", str(out), "--grid", "24", "--backend", "numpy"]) == 0
    assert out.exists() and "wrote" in capsys.readouterr().out


def test_missing_matplotlib_hint(monkeypatch, tmp_path, capsys):
    from neusoga_warp.tools import report

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import raises ImportError
    with pytest.raises(NeusogaError, match=r"pip install \"neusoga-warp\[plot\]\""):
        report._pyplot()
    pts = tmp_path / "p.npy"
    np.save(pts, sphere_points(100))
    assert main(["report", str(pts), "-o", str(tmp_path / "r.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "neusoga-warp[plot]" in err[0]
