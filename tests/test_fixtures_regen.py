"""The fixture script regenerates every checked-in fixture: bit for bit, or within
REGEN_ATOL where NumPy's release rounds a last bit differently."""

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent / "fixtures" / "make_fixtures.py"
sys.path.insert(0, str(SCRIPT.parent))

from make_fixtures import REGEN_ATOL, compare  # noqa: E402


@pytest.mark.slow
def test_fixtures_regenerate(shared_data):
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--check"], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "DIFFERENT" not in r.stdout
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(("same", "close"))]
    assert len(lines) >= 8, r.stdout
    # the pipeline's snapshot models are JSON of integer-coded rings: bit for bit
    assert any(ln.startswith("same") and ln.endswith("model_torus.json") for ln in lines), r.stdout


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def test_compare_accepts_last_bit_differences_and_nothing_more():
    a = np.linspace(0, 1, 11)
    assert compare("x.npz", _npz(a=a), _npz(a=a)) == ("same", True)
    verdict, ok = compare("x.npz", _npz(a=a + 1e-16), _npz(a=a))
    assert ok and verdict.startswith("close")
    verdict, ok = compare("x.npz", _npz(a=a + 10 * REGEN_ATOL), _npz(a=a))
    assert not ok and verdict.startswith("DIFFERENT")
    assert not compare("x.npz", _npz(a=a[:-1]), _npz(a=a))[1]  # shape
    assert not compare("x.npz", _npz(k=np.arange(3) + 1), _npz(k=np.arange(3)))[1]  # integers
    assert not compare("x.npz", _npz(b=a), _npz(a=a))[1]  # names
    j = {"n": 3, "v": [0.25, 0.5], "s": "vote"}
    close = json.dumps({**j, "v": [0.25 + 1e-15, 0.5]}).encode()
    assert compare("x.json", close, json.dumps(j).encode())[1]
    for bad in ({**j, "n": 4}, {**j, "s": "hull"}, {**j, "v": [0.25]}, {**j, "v": [0.26, 0.5]}):
        assert not compare("x.json", json.dumps(bad).encode(), json.dumps(j).encode())[1]
    assert compare("x.npz", _npz(a=a), None) == ("DIFFERENT (missing)", False)
