"""Float64 NumPy reference of every formula in SPEC.md.

Simple and obviously right by design: the kernels in ``kernels/`` are proven
against these functions (through the checked-in fixtures), never the other
way round.
"""

from .consensus import CONSENSUS_MODES, consensus, consensus_from_parts
from .csg import complement, s_abs, soft_max, soft_median, soft_min
from .psps import psps_knots, psps_support, psps_weights, stack_field
from .sheet import sheet_edges, sheet_field
from .transition import H, ff_recursive

__all__ = [
    "CONSENSUS_MODES",
    "H",
    "complement",
    "consensus",
    "consensus_from_parts",
    "ff_recursive",
    "psps_knots",
    "psps_support",
    "psps_weights",
    "s_abs",
    "sheet_edges",
    "sheet_field",
    "soft_max",
    "soft_median",
    "soft_min",
    "stack_field",
]
