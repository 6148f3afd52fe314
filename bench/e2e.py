"""End-to-end benchmark from the repository: ``python -m bench e2e ...`` or ``python bench/e2e.py``.

A thin wrapper: the suite lives in `neusoga_warp.benchmark` (so an installed
``neusoga bench`` runs the same code); see ``neusoga bench --help``.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    from neusoga_warp.benchmark import main as bench_main

    return bench_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
