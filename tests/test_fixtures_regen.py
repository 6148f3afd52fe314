"""The fixture script regenerates every checked-in fixture bit for bit."""

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent / "fixtures" / "make_fixtures.py"


@pytest.mark.slow
def test_fixtures_regenerate_bit_for_bit(shared_data):
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--check"], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "DIFFERENT" not in r.stdout
    assert r.stdout.count("same") >= 8, r.stdout
