"""``python -m bench [e2e|backends] ...`` from the repository root.

* ``python -m bench ...`` / ``python -m bench e2e ...``: the full suite of
  ``neusoga bench`` (`neusoga_warp.benchmark`).
* ``python -m bench backends ...``: ``bench/bench_backends.py`` (the backend
  comparison script) with its own options.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "backends":
        import importlib.util

        path = Path(__file__).resolve().parent / "bench_backends.py"
        spec = importlib.util.spec_from_file_location("bench_backends", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod.main(argv[1:])
    if argv and argv[0] == "e2e":
        argv = argv[1:]
    from neusoga_warp.benchmark import main as bench_main

    return bench_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
