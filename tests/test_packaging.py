"""``kernels/`` ships inside the package as ``neusoga_warp.kernels`` (one mechanism).

The repository keeps the device code at its top level; the symlink
``neusoga_warp/kernels -> ../kernels`` makes it the subpackage in a source
checkout, an editable install and a wheel alike (pyproject.toml says why).
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_kernels_subpackage_is_the_top_level_folder():
    """From the checkout (PYTHONPATH=repo, whatever is installed) the subpackage is kernels/."""
    link = ROOT / "neusoga_warp" / "kernels"
    assert link.is_symlink() and os.readlink(link) == "../kernels"
    code = "import neusoga_warp.kernels as k, pathlib; print(pathlib.Path(k.__file__).resolve())"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert Path(r.stdout.strip()).parent == (ROOT / "kernels").resolve()


@pytest.mark.slow
def test_wheel_carries_the_kernels(tmp_path):
    """A non-editable build: the wheel has neusoga_warp/kernels/*.py and *.cl, and the
    OpenCL source and Warp kernels load from the unpacked wheel, outside the checkout."""
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = tmp_path.glob("*.whl")
    names = set(zipfile.ZipFile(whl).namelist())
    for f in ("__init__.py", "warp_field.py", "neusoga.cl"):
        assert f"neusoga_warp/kernels/{f}" in names
    site = tmp_path / "site"
    zipfile.ZipFile(whl).extractall(site)
    code = (
        "import neusoga_warp.kernels as k, pathlib, sys\n"
        "from neusoga_warp.backends.opencl_backend import kernel_file_text\n"
        "assert '__kernel' in kernel_file_text()\n"
        "print(pathlib.Path(k.__file__).parent)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(site))
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert Path(r.stdout.strip()) == site / "neusoga_warp" / "kernels"
