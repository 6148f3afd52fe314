"""Dataset scale on Dask: batch reconstruction and bricked grids.

* `neusoga_warp.dist.batch`: ``run_batch`` -- one reconstruction per shape
  over a ``dask.distributed`` cluster (an in-process ``LocalCluster`` by
  default), resumable, fault tolerant, with a manifest of every shape.
* `neusoga_warp.dist.bricks`: a model's field as a ``dask.array`` of bricks
  written into a chunked Zarr store, and the watertight mesh of such a store
  extracted brick by brick.

Everything here needs the ``[dist]`` extra (dask, distributed, zarr).
Importing this package imports none of them; `require_dist` is called by
every entry point and fails with the install hint.
"""

from __future__ import annotations

from ..errors import NeusogaError

DIST_HINT = 'pip install "neusoga-warp[dist]"'
DIST_MODULES = ("dask", "distributed", "zarr")


def require_dist(what: str = "this command") -> None:
    """Raise `NeusogaError` (one line, with the install hint) unless the [dist] extra is present."""
    import importlib

    for name in DIST_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:
            raise NeusogaError(
                f"{what} needs dask, distributed and zarr ({name} is not installed): {DIST_HINT}"
            ) from None
