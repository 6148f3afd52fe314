"""How often the coarse consensus choice differs from the full one, and by how much F.

    PYTHONPATH=. python bench/consensus_choice.py --points 10000 --conditions clean \\
        --out bench/results/consensus_choice.json

Issue 15: `neusoga_warp.autoselect` used to mesh and score every candidate
mode at 256^3 ("full": 100k surface samples per candidate, every point up to
200k); it now meshes the candidates on the `select_grid` (128^3 for the
default raster) and only the winner at the output grid.  For every shape of
bench/quality.py (``../shared/data`` and the synthetic solids) and condition,
one observation is made, then:

* ``full``: the choice as before (candidates from one ``parts`` evaluation at
  256^3, meshed and scored there);
* each variant ``G/samples``: the candidates evaluated at ``G^3``, meshed
  there, scored with ``samples`` surface samples against at most ``samples``
  points (stride);
* ``F``: F-score at 1% of the ground truth's diagonal of each mode's 256^3
  mesh against the ground truth (bench/quality.py's metric), so a different
  choice is priced by the F it gives up.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))

VARIANTS = ((128, 100_000), (128, 30_000), (96, 30_000), (64, 30_000))


def main() -> None:
    from quality import all_shape_names, load_truths, make_points

    from neusoga_warp import reference as ref
    from neusoga_warp.autoselect import CANDIDATES, choose_consensus
    from neusoga_warp.backends import get_backend
    from neusoga_warp.grid import GridSpec
    from neusoga_warp.metrics import compare_meshes
    from neusoga_warp.model import Params
    from neusoga_warp.observe.outliers import outlier_mask
    from neusoga_warp.pipeline import build_model

    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--shapes", nargs="+", default=None)
    ap.add_argument("--points", type=int, default=10_000)
    ap.add_argument("--conditions", nargs="+", default=["clean"])
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/consensus_choice.json")
    ap.add_argument("--summarize", type=Path, help="only print the table of a saved JSON")
    a = ap.parse_args()
    if a.summarize:
        print(summary(json.loads(a.summarize.read_text())["rows"]))
        return
    names = a.shapes or all_shape_names(a.data)
    truths = load_truths(names, a.data)
    be = get_backend(a.backend)
    rows = []
    for cond in a.conditions:
        for name in names:
            truth, inside = truths[name]
            pts = make_points(truth, a.points, cond, seed=0)
            params = Params()
            model = build_model(pts, params, resolve=False, workers=1)
            kept = pts[~outlier_mask(pts, k=params.outlier_k, ratio=params.outlier_ratio)]
            g = GridSpec.cube(256)
            parts = be.evaluate_grid(model, g, consensus="vote", parts=True)

            def combine(mode, parts=parts, model=model):
                return ref.consensus_from_parts(parts, mode, model.params.eps)

            t0 = time.process_time()
            full, sc, _, meshes = choose_consensus(model, kept, combine, g)
            row = {
                "shape": name,
                "condition": cond,
                "full": full,
                "full_scores": {m: sc[m]["fscore"] for m in CANDIDATES},
                "full_cpu_s": time.process_time() - t0,
                "F": {},
            }
            for m in CANDIDATES:
                r = compare_meshes(meshes[m], truth, iou_resolution=None, truth_inside=inside)
                row["F"][m] = r["fscore"]["0.01"]
            for G, s in VARIANTS:
                gc = GridSpec.cube(G)
                t0 = time.process_time()
                mode, scv, _, _ = choose_consensus(
                    model,
                    kept,
                    lambda m, gc=gc, model=model: be.evaluate_grid(model, gc, consensus=m),
                    gc,
                    samples=s,
                    max_points=s,
                )
                row[f"{G}/{s}"] = mode
                row[f"{G}/{s}_scores"] = {m: scv[m]["fscore"] for m in CANDIDATES}
                row[f"{G}/{s}_cpu_s"] = time.process_time() - t0
            rows.append(row)
            print(
                f"{cond:<10} {name:<16} full {full:<12} "
                + " ".join(f"{G}/{s}:{row[f'{G}/{s}']}" for G, s in VARIANTS)
                + "  F "
                + " ".join(f"{m[:4]}={row['F'][m]:.3f}" for m in CANDIDATES),
                flush=True,
            )
            a.out.write_text(json.dumps({"argv": sys.argv, "rows": rows}, indent=1))
            del parts, meshes
    print(summary(rows))


def _pick(scores: dict, tie: float) -> str:
    """The earliest candidate within ``tie`` of the best F (autoselect's rule at issue 15)."""
    from neusoga_warp.autoselect import CANDIDATES

    top = max(scores[m] for m in CANDIDATES)
    return next(m for m in CANDIDATES if scores[m] >= top - tie)


#: autoselect's tie margin when this comparison was made (issue 15); the choice has since
#: decided near ties at half the tolerance (`neusoga_warp.autoselect.pick`), which these
#: stored scores (F at the tolerance only) cannot replay
TIE_F = 0.002


def summary(rows) -> str:
    """Agreement with ``full`` (as it chose: no tie margin) of every variant, with no tie
    margin and with `TIE_F` applied to the variant's own scores."""

    lines = ["| variant | tie margin | same choice | F given up where different | CPU s (median) |"]
    lines.append("| --- | --- | --- | --- | --- |")
    for G, s in VARIANTS:
        k = f"{G}/{s}"
        cpu = np.median([r[f"{k}_cpu_s"] for r in rows])
        for tie in (0.0, TIE_F):
            ch = [_pick(r[f"{k}_scores"], tie) for r in rows]
            diff = [(r, c) for r, c in zip(rows, ch, strict=True) if c != r["full"]]
            loss = ", ".join(f"{r['shape']} {r['F'][r['full']] - r['F'][c]:+.4f}" for r, c in diff)
            same = f"{len(rows) - len(diff)}/{len(rows)}"
            lines.append(f"| {k} | {tie:g} | {same} | {loss or '-'} | {cpu:.3f} |")
    full_cpu = np.median([r["full_cpu_s"] for r in rows])
    lines.append(f"| full (256/100000) | 0 | {len(rows)}/{len(rows)} | - | {full_cpu:.3f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
