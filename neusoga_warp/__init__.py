"""neusoga-warp: point clouds to watertight solids and explainable symbolic models.

Importing the package is cheap: Warp, PyOpenCL, scikit-image and trimesh are
imported only by the functions that need them.  The device code is the
subpackage ``neusoga_warp.kernels``, the repository's top-level ``kernels/``
through the symlink ``neusoga_warp/kernels`` (see pyproject.toml).
"""

from .errors import BackendUnavailable, NeusogaError
from .grid import GridSpec
from .model import Model, Params, Sheet, Stack, load_model, save_model

__version__ = "0.1.0"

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
