"""neusoga-warp: point clouds to watertight solids and explainable symbolic models.

Importing the package is cheap: Warp, PyOpenCL, scikit-image and trimesh are
imported only by the functions that need them.
"""

import importlib.util as _ilu
import sys as _sys
from pathlib import Path as _Path

from .errors import BackendUnavailable, NeusogaError
from .grid import GridSpec
from .model import Model, Params, Sheet, Stack, load_model, save_model

__version__ = "0.1.0"


def _bind_source_kernels() -> None:
    """Make ``neusoga_warp.kernels`` importable from a source checkout.

    The device code lives in the repository's top-level ``kernels/``; an
    installed package carries it as ``neusoga_warp/kernels`` (pyproject
    package-dir mapping).  When the package is imported straight from the
    checkout (``python -c`` or ``python -m`` in the repository root) that
    folder is not inside the package, so bind it here.  Cheap: the kernels'
    ``__init__`` is empty and imports neither Warp nor OpenCL.
    """
    here = _Path(__file__).resolve().parent
    src = here.parent / "kernels"
    if (here / "kernels").is_dir() or not (src / "__init__.py").is_file():
        return
    name = f"{__name__}.kernels"
    if name in _sys.modules:
        return
    spec = _ilu.spec_from_file_location(
        name, src / "__init__.py", submodule_search_locations=[str(src)]
    )
    mod = _ilu.module_from_spec(spec)
    _sys.modules[name] = mod
    spec.loader.exec_module(mod)


_bind_source_kernels()

__all__ = [
    "BackendUnavailable",
    "GridSpec",
    "Model",
    "NeusogaError",
    "Params",
    "Sheet",
    "Stack",
    "__version__",
    "load_model",
    "save_model",
]
