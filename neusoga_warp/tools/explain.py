"""Why the field has the value it has at a point (``neusoga explain``).

For a world point the explanation lists every term of SPEC 2-7:

* the three view sheets: value, and the contribution of each ring (the
  sheet field is a sum over edges, so the ring contributions add up to the
  sheet value); the dominant ring is the one of largest |contribution|;
* the three stacks: the (at most two) non-zero PSPS weights ``B_i(w)``,
  which slice (or empty cap) each belongs to, the slice sheet's value and its
  dominant ring; ``F_a = sum B_i F_i``;
* the consensus steps of SPEC 7 for the chosen mode, each a reference CSG
  operator applied to named earlier values.

`recombine` recomputes the field from the reported terms alone, with the
reference operators: the explanation is checkable, not just descriptive.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .. import reference as ref
from ..errors import NeusogaError
from ..model import AXIS_NAMES, VIEW_NAMES, Model, Sheet
from ..reference.consensus import check_consensus
from ..reference.psps import PLANE_AXES
from ..rings import signed_area

__all__ = ["explain_point", "explain_points", "format_explanation", "recombine"]

#: a ring counts as dominant when its |contribution| is within this of the largest
DOMINANT_TOL = 1e-12

_OPS = {
    "soft_min": ref.soft_min,
    "soft_max": ref.soft_max,
}


def _ring_terms(sheet: Sheet, uv: np.ndarray, delta: float, n: int) -> dict:
    """Sheet value and the non-zero per-ring contributions at one plane point."""
    value = float(ref.sheet_field(sheet.rings, uv[None, :], delta=delta, n=n)[0])
    rings = []
    for k, ring in enumerate(sheet.rings):
        c = float(ref.sheet_field([ring], uv[None, :], delta=delta, n=n)[0])
        if c != 0.0:
            area = signed_area(ring)
            rings.append(
                {
                    "ring": k,
                    "contribution": c,
                    "vertices": len(ring),
                    "role": "outer" if area > 0 else "hole",
                }
            )
    big = max((abs(r["contribution"]) for r in rings), default=0.0)
    dominant = [
        r["ring"] for r in rings if big > 0 and abs(r["contribution"]) >= big - DOMINANT_TOL
    ]
    return {"value": value, "rings": rings, "dominant": dominant}


def _step(steps: list, name: str, op: str, args: list[str], values: dict, eps: float) -> None:
    vals = [values[a] for a in args]
    if op == "soft_median":
        # softMedian(A,B,C) = softMax(softMin(A,B), softMin(softMax(A,B), C)) (SPEC 3):
        # spelled out so every intermediate value is visible.
        a, b, c = args
        _step(steps, f"{name}.min_ab", "soft_min", [a, b], values, eps)
        _step(steps, f"{name}.max_ab", "soft_max", [a, b], values, eps)
        _step(steps, f"{name}.min_maxab_c", "soft_min", [f"{name}.max_ab", c], values, eps)
        _step(steps, name, "soft_max", [f"{name}.min_ab", f"{name}.min_maxab_c"], values, eps)
        return
    v = float(_OPS[op](*vals, eps))
    values[name] = v
    steps.append(
        {
            "name": name,
            "op": op,
            "args": list(args),
            "arg_values": [float(x) for x in vals],
            "value": v,
        }
    )


def _consensus_steps(values: dict, mode: str, eps: float) -> list[dict]:
    """SPEC 7 as a list of named operator applications; the last one is 'field'."""
    steps: list[dict] = []
    # the visual hull is shown in every mode (for "intersection" it is
    # information only: the field does not use it)
    _step(steps, "proto.top_front", "soft_min", ["top", "front"], values, eps)
    _step(steps, "proto", "soft_min", ["proto.top_front", "side"], values, eps)
    if mode == "hull":
        values["field"] = values["proto"]
        steps.append(
            {
                "name": "field",
                "op": "identity",
                "args": ["proto"],
                "arg_values": [values["proto"]],
                "value": values["proto"],
            }
        )
    elif mode == "intersection":
        _step(steps, "intersection.xy", "soft_min", ["x", "y"], values, eps)
        _step(steps, "field", "soft_min", ["intersection.xy", "z"], values, eps)
    else:
        _step(steps, "median", "soft_median", ["x", "y", "z"], values, eps)
        _step(steps, "field", "soft_min", ["median", "proto"], values, eps)
    return steps


def _limiting_chain(steps: list[dict]) -> list[str]:
    """Follow the final value down: at a softMin the smaller argument, at a softMax the larger.

    A tie (equal arguments: the blend itself sets the value) is shown as
    ``a=b`` and followed through the first argument.
    """
    by_name = {s["name"]: s for s in steps}
    chain = ["field"]
    cur = by_name["field"]
    while True:
        if cur["op"] == "identity":
            nxt = label = cur["args"][0]
        else:
            vals = cur["arg_values"]
            pick = int(np.argmin(vals)) if cur["op"] == "soft_min" else int(np.argmax(vals))
            nxt = cur["args"][pick]
            tied = [
                a for a, v in zip(cur["args"], vals, strict=True) if abs(v - vals[pick]) <= 1e-12
            ]
            label = "=".join(tied) if len(tied) > 1 else nxt
        chain.append(label)
        if nxt not in by_name:
            return chain
        cur = by_name[nxt]


def explain_point(model: Model, point, *, consensus: str | None = None) -> dict:
    """Every term of the field at one world point (a JSON-ready dict).

    Parameters
    ----------
    point : (3,) float, world coordinates
        (mapped by `Model.to_normalized`; the slice ``position`` values are
        coordinates along the model's frame axes, world axes unless the
        model was built with ``frame="pca"``)
    consensus : str, optional
        Overrides ``model.params.consensus``.
    """
    mode = consensus or model.params.consensus
    try:
        check_consensus(mode)
    except ValueError as exc:
        raise NeusogaError(str(exc)) from None
    p = np.asarray(point, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise NeusogaError(f"a point needs 3 finite world coordinates, got {point!r}")
    prm = model.params
    q = model.to_normalized(p)
    values: dict[str, float] = {}

    views = []
    for a, sheet in enumerate(model.views):
        ua, va = PLANE_AXES[a]
        uv = q[[ua, va]]
        t = _ring_terms(sheet, uv, prm.delta, prm.n)
        values[VIEW_NAMES[a]] = t["value"]
        views.append(
            {
                "name": VIEW_NAMES[a],
                "axis": a,
                "plane": AXIS_NAMES[ua] + AXIS_NAMES[va],
                "uv": uv.tolist(),
                **t,
            }
        )

    stacks = []
    for st in model.stacks:
        a = st.axis
        ua, va = PLANE_AXES[a]
        uv = q[[ua, va]]
        w = q[a]
        B = ref.psps_weights([w], st.positions, st.spacing, tau=prm.tau, n=prm.psps_n)[0]
        support = ref.psps_support([w], st.positions, st.spacing, tau=prm.tau, n=prm.psps_n)[0]
        K = len(st.sheets)
        terms = []
        for i in support:
            i = int(i)
            if i < 0:
                continue
            if i == 0 or i == K + 1:
                alpha = st.positions[0] - st.spacing if i == 0 else st.positions[-1] + st.spacing
                terms.append(
                    {
                        "basis": i,
                        "slice": None,
                        "cap": True,
                        "position": float(model.center[a] + model.scale * alpha),
                        "weight": float(B[i]),
                        "value": 0.0,
                        "rings": [],
                        "dominant": [],
                    }
                )
                continue
            t = _ring_terms(st.sheets[i - 1], uv, prm.delta, prm.n)
            terms.append(
                {
                    "basis": i,
                    "slice": i - 1,
                    "cap": False,
                    "position": float(model.center[a] + model.scale * st.positions[i - 1]),
                    "weight": float(B[i]),
                    **t,
                }
            )
        value = float(sum(tm["weight"] * tm["value"] for tm in terms))
        values[AXIS_NAMES[a]] = value
        stacks.append(
            {
                "axis": AXIS_NAMES[a],
                "w": float(w),
                "uv": uv.tolist(),
                "terms": terms,
                "value": value,
            }
        )

    steps = _consensus_steps(values, mode, prm.eps)
    field = values["field"]
    return {
        "point": p.tolist(),
        "normalized": q.tolist(),
        "consensus": mode,
        "eps": prm.eps,
        "delta": prm.delta,
        "n": prm.n,
        "psps_n": prm.psps_n,
        "tau": prm.tau,
        "views": views,
        "stacks": stacks,
        "steps": steps,
        "field": field,
        "inside": bool(field > 0.5),
        "limiting": _limiting_chain(steps),
    }


def explain_points(model: Model, points, *, consensus: str | None = None) -> list[dict]:
    """`explain_point` for each row of a (p, 3) array of world points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return [explain_point(model, x, consensus=consensus) for x in pts]


def recombine(expl: dict) -> float:
    """Recompute the field from the reported terms only, with the reference operators.

    View values are the sums of their ring contributions, stack values the
    sums of weight * slice value (slice values again from rings), and the
    consensus replays ``steps`` by operator and argument names.
    """
    eps = expl["eps"]
    values: dict[str, float] = {}
    for v in expl["views"]:
        values[v["name"]] = math.fsum(r["contribution"] for r in v["rings"])
    for st in expl["stacks"]:
        total = 0.0
        for t in st["terms"]:
            fi = 0.0 if t["cap"] else math.fsum(r["contribution"] for r in t["rings"])
            total += t["weight"] * fi
        values[st["axis"]] = total
    for s in expl["steps"]:
        args = [values[a] for a in s["args"]]
        if s["op"] == "identity":
            values[s["name"]] = args[0]
        else:
            values[s["name"]] = float(_OPS[s["op"]](*args, eps))
    return values["field"]


def _f(x: float) -> str:
    return f"{x:.6f}"


def _rings_text(t: dict) -> str:
    if not t["rings"]:
        return "no ring reaches this point"
    parts = []
    for r in sorted(t["rings"], key=lambda r: -abs(r["contribution"]))[:3]:
        star = "*" if r["ring"] in t["dominant"] else ""
        parts.append(
            f"ring {r['ring']}{star} ({r['role']}, {r['vertices']} v) {r['contribution']:+.6f}"
        )
    more = len(t["rings"]) - 3
    return "; ".join(parts) + (f"; +{more} more" if more > 0 else "")


def format_explanation(e: dict) -> str:
    """The text report of one `explain_point` result."""
    p = e["point"]
    q = e["normalized"]
    lines = [
        f"point ({', '.join(f'{x:.6g}' for x in p)})  "
        f"normalized ({', '.join(f'{x:.4f}' for x in q)})",
        f"  field {_f(e['field'])}  -> {'INSIDE' if e['inside'] else 'outside'} (level 0.5), "
        f"consensus={e['consensus']} eps={e['eps']:g}",
        f"  limited by: {' <- '.join(e['limiting'])}",
        "  views (sheet value = sum of ring contributions; * = dominant ring)",
    ]
    for v in e["views"]:
        lines.append(f"    {v['name']:<6} F({v['plane']}) = {_f(v['value'])}   {_rings_text(v)}")
    lines.append("  stacks (F_a = sum B_i(w) F_i)")
    for st in e["stacks"]:
        lines.append(f"    {st['axis']}  F_{st['axis']} = {_f(st['value'])}   w = {st['w']:.4f}")
        for t in st["terms"]:
            if t["cap"]:
                lines.append(
                    f"         B_{t['basis']} = {_f(t['weight'])}  empty cap at "
                    f"{st['axis']}={t['position']:.6g} (value 0)"
                )
            else:
                lines.append(
                    f"         B_{t['basis']} = {_f(t['weight'])}  slice {t['slice']} at "
                    f"{st['axis']}={t['position']:.6g}: F = {_f(t['value'])}   {_rings_text(t)}"
                )
    lines.append("  consensus steps")
    for s in e["steps"]:
        args = ", ".join(f"{a}={x:.6f}" for a, x in zip(s["args"], s["arg_values"], strict=True))
        lines.append(f"    {s['name']:<22} = {s['op']}({args}) = {_f(s['value'])}")
    return "\n".join(lines)


def to_json(expls: list[dict]) -> str:
    return json.dumps(expls, indent=2)
