"""Flat float32 arrays of a model for the kernel backends (Warp, OpenCL).

Built once per model, in NumPy, shared by every kernel backend so that they
read exactly the same data.  Layout:

* sheets are numbered globally: 0, 1, 2 are the views along x, y, z; then
  the slices of the x stack, the y stack, the z stack.
* ``edges`` (E, 4) float32 ``(x0, y0, x1, y1)``: the non-vertical directed
  edges of all sheets, sheet after sheet.
* exact u-pruning (SPEC 2) as CSR bins: every sheet has ``nbins`` bins of
  width ``bin_width`` starting at ``bin_lo``.  An edge is listed in every bin
  its widened span ``[min(x0, x1) - delta, max(x0, x1) + delta]`` touches
  (bin indices clamped to the range).  A point visits only the edges of its
  (clamped) bin; an edge not listed there has W_k = 0 at that point exactly.
  ``bin_start[s * nbins + b] .. bin_start[s * nbins + b + 1]`` index into
  ``bin_edges`` (global edge indices).
* stacks: ``stack_first[a]`` global sheet index of slice 1 of axis a,
  ``stack_count[a]`` K_a, ``stack_m0[a]`` first knot m_0, ``stack_spacing[a]``
  Delta_a, ``stack_h[a]`` = tau * Delta_a / 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Model, Sheet
from .reference.consensus import CONSENSUS_CODES

DEFAULT_BIN_LO = -1.0
DEFAULT_BIN_HI = 1.0


@dataclass
class PackedModel:
    edges: np.ndarray  # (E, 4) float32
    sheet_edge_start: np.ndarray  # (S + 1,) int32
    nbins: int
    bin_lo: float
    bin_width: float
    bin_start: np.ndarray  # (S * nbins + 1,) int32
    bin_edges: np.ndarray  # (B,) int32
    view_sheet: np.ndarray  # (3,) int32
    stack_first: np.ndarray  # (3,) int32
    stack_count: np.ndarray  # (3,) int32
    stack_m0: np.ndarray  # (3,) float32
    stack_spacing: np.ndarray  # (3,) float32
    stack_h: np.ndarray  # (3,) float32
    n: int
    delta: float
    eps: float
    tau: float
    consensus: int

    @property
    def n_sheets(self) -> int:
        return len(self.sheet_edge_start) - 1

    def bin_of(self, u: np.ndarray) -> np.ndarray:
        b = np.floor((np.asarray(u, np.float64) - self.bin_lo) / self.bin_width).astype(np.int64)
        return np.clip(b, 0, self.nbins - 1)

    def mean_edges_per_bin(self) -> float:
        """Average length of a bin's edge list over non-empty sheets (cost of one sheet eval)."""
        counts = np.diff(self.bin_start).reshape(self.n_sheets, self.nbins)
        nonempty = counts.sum(axis=1) > 0
        return float(counts[nonempty].mean()) if nonempty.any() else 0.0

    def nbytes(self) -> int:
        return int(self.edges.nbytes + self.bin_start.nbytes + self.bin_edges.nbytes)


def pack_sheets(
    sheets: list[Sheet],
    delta: float,
    *,
    nbins: int = 128,
    lo: float = DEFAULT_BIN_LO,
    hi: float = DEFAULT_BIN_HI,
):
    """Edges and u-bin CSR arrays for a list of sheets (see module docstring)."""
    width = (hi - lo) / nbins
    edge_parts, starts = [], [0]
    bin_lists: list[np.ndarray] = []
    counts = np.zeros(len(sheets) * nbins, dtype=np.int64)
    for s, sheet in enumerate(sheets):
        e = sheet.edges()
        # an edge that is vertical once rounded to float32 (x0 == x1) has W_k = 0 exactly in
        # the float32 kernels (and would divide by zero there): drop it here
        e32 = e.astype(np.float32)
        e = e[e32[:, 0] != e32[:, 2]]
        base = starts[-1]
        edge_parts.append(e)
        starts.append(base + len(e))
        if len(e) == 0:
            continue
        a = np.floor((np.minimum(e[:, 0], e[:, 2]) - delta - lo) / width).astype(np.int64)
        b = np.floor((np.maximum(e[:, 0], e[:, 2]) + delta - lo) / width).astype(np.int64)
        a = np.clip(a, 0, nbins - 1)
        b = np.clip(b, 0, nbins - 1)
        # (bin, edge) pairs, sorted by bin then edge index: deterministic order
        lens = b - a + 1
        eidx = np.repeat(np.arange(len(e)), lens)
        offs = np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens)
        bins = np.repeat(a, lens) + offs
        order = np.lexsort((eidx, bins))
        bins, eidx = bins[order], eidx[order]
        np.add.at(counts, s * nbins + bins, 1)
        bin_lists.append(np.stack([s * nbins + bins, base + eidx], axis=1))
    edges = np.concatenate(edge_parts) if edge_parts else np.zeros((0, 4))
    pairs = np.concatenate(bin_lists) if bin_lists else np.zeros((0, 2), dtype=np.int64)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    bin_start = np.zeros(len(sheets) * nbins + 1, dtype=np.int64)
    bin_start[1:] = np.cumsum(counts)
    return (
        np.ascontiguousarray(edges, dtype=np.float32).reshape(-1, 4),
        np.asarray(starts, dtype=np.int32),
        np.asarray(bin_start, dtype=np.int32),
        np.ascontiguousarray(pairs[:, 1], dtype=np.int32),
        width,
    )


def pack_model(model: Model, *, nbins: int = 128) -> PackedModel:
    """Flatten a Model into `PackedModel` arrays (deterministic)."""
    p = model.params
    sheets = list(model.views)
    first, count, m0, spacing = [], [], [], []
    for st in model.stacks:
        first.append(len(sheets))
        count.append(len(st.sheets))
        m0.append(st.first_knot)
        spacing.append(st.spacing)
        sheets.extend(st.sheets)
    edges, ses, bs, be, width = pack_sheets(sheets, p.delta, nbins=nbins)
    spacing = np.asarray(spacing, dtype=np.float64)
    return PackedModel(
        edges=edges,
        sheet_edge_start=ses,
        nbins=nbins,
        bin_lo=DEFAULT_BIN_LO,
        bin_width=width,
        bin_start=bs,
        bin_edges=be,
        view_sheet=np.arange(3, dtype=np.int32),
        stack_first=np.asarray(first, dtype=np.int32),
        stack_count=np.asarray(count, dtype=np.int32),
        stack_m0=np.asarray(m0, dtype=np.float32),
        stack_spacing=spacing.astype(np.float32),
        stack_h=(p.tau * spacing / 2.0).astype(np.float32),
        n=int(p.n),
        delta=float(p.delta),
        eps=float(p.eps),
        tau=float(p.tau),
        consensus=CONSENSUS_CODES.get(p.consensus, -1),  # -1: "auto", not yet chosen
    )
