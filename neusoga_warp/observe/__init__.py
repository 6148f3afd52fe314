"""Observation: points -> normalized cloud -> raster masks -> solid areas -> oriented rings.

SPEC section 6.  NumPy / SciPy / scikit-image only (not a kernel); fully
deterministic: the same cloud and parameters give the same rings, bit for bit.
"""

from .contours import mask_to_rings, rings_to_sheet_mask
from .normalize import normalize, pca_frame
from .raster import rasterize, slab_layout
from .solidify import SolidifyResult, solidify

__all__ = [
    "SolidifyResult",
    "mask_to_rings",
    "normalize",
    "pca_frame",
    "rasterize",
    "rings_to_sheet_mask",
    "slab_layout",
    "solidify",
]
