"""Observation: points -> normalized cloud -> raster masks -> solid areas -> oriented rings.

SPEC section 6.  NumPy / SciPy / scikit-image only (not a kernel); fully
deterministic: the same cloud and parameters give the same rings, bit for bit.
`observe_cloud` runs all of it on a cloud and returns the observed model.
"""

from .cloud import crop_box, default_workers, mend_stack, observe_cloud
from .contours import mask_to_rings, rings_to_sheet_mask
from .normalize import normalize, pca_frame
from .raster import rasterize, slab_layout
from .solidify import SolidifyResult, solidify

__all__ = [
    "SolidifyResult",
    "crop_box",
    "default_workers",
    "mask_to_rings",
    "mend_stack",
    "normalize",
    "observe_cloud",
    "pca_frame",
    "rasterize",
    "rings_to_sheet_mask",
    "slab_layout",
    "solidify",
]
