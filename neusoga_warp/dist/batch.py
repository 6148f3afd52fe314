"""``neusoga batch``: one reconstruction per shape, thousands of shapes, on Dask.

    res = run_batch(["ModelNet40/**/*.off"], "out", sample=10000)
    res.summary["failed"], res.rows[0]["fscore"]

Per shape: ``OUT_DIR/meshes/<id>.ply``, ``OUT_DIR/models/<id>.json`` and one
row of ``OUT_DIR/manifest.jsonl`` (input, outputs, points, chosen
consensus, seconds, peak memory, watertight, error).

* **Dask**: every shape is one task (`process_shape`) on a
  ``dask.distributed`` cluster (`neusoga_warp.dist.cluster.connect`: an
  in-process LocalCluster of one process per core by default, or a running
  scheduler).  A worker plugin (`WarmBackend`) loads and compiles the
  backend once per worker process, before its first shape; every shape on
  that worker reuses it (the row's ``backend_loads`` says how many times the
  worker built it: 1).
* **Resumable**: a shape is skipped when its manifest row has no error, was
  made with the same settings (``config``, a hash of parameters, grid,
  sampling, backend and metrics) and both outputs exist.  Outputs are
  written atomically (temporary file, then rename), so an output that
  exists is complete.
* **Fault tolerant**: a shape that fails becomes a row with its one-line
  error, and the batch goes on.  A worker that dies mid-shape is replaced
  by its nanny and Dask reruns the shape elsewhere; the rerun rewrites the
  same outputs atomically.  Only this client writes the manifest, one line
  per finished task, so a shape is never recorded twice; at the end the
  manifest is rewritten (atomically) with one row per input, the newest.
* **Observable**: a progress line on stderr (done / failed / rate), the
  dashboard address, and `BatchResult.table` (counts, median seconds,
  failures by reason).  With ``metrics`` (a folder of ground-truth meshes
  matched by file stem, or ``"self"``: the input mesh) each row also gets the
  F-scores and Chamfer-L1 of `neusoga_warp.metrics.compare_meshes`.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import json
import os
import re
import statistics
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import NeusogaError
from ..io import MESH_EXTS, POINT_EXTS
from . import require_dist

INPUT_EXTS = POINT_EXTS | MESH_EXTS
MANIFEST = "manifest.jsonl"
SUMMARY = "summary.json"
MANIFEST_KEYS = ("path", "input", "file")
DEFAULT_METRIC_SAMPLES = 100_000


# -- inputs ---------------------------------------------------------------------
def _is_manifest(path: Path) -> bool:
    ext = path.suffix.lower()
    if ext == ".jsonl":
        return True
    if ext != ".csv":
        return False
    # a .csv is a point cloud unless its header names a path column
    try:
        with open(path, newline="") as f:
            head = next(csv.reader(f), [])
    except (OSError, UnicodeDecodeError):
        return False
    return any(h.strip().lower() in MANIFEST_KEYS for h in head)


def _read_manifest(path: Path) -> list[Path]:
    base = path.parent
    out = []
    try:
        if path.suffix.lower() == ".jsonl":
            with open(path) as f:
                for lineno, line in enumerate(f, 1):
                    if not line.strip():
                        continue
                    try:
                        row = json.loads(line)
                    except json.JSONDecodeError:
                        raise NeusogaError(f"{path}:{lineno}: not a JSON line") from None
                    val = row if isinstance(row, str) else None
                    if isinstance(row, dict):
                        val = next((row[k] for k in MANIFEST_KEYS if k in row), None)
                    if not isinstance(val, str):
                        raise NeusogaError(
                            f"{path}:{lineno}: expected a path string or an object with one "
                            f"of {', '.join(MANIFEST_KEYS)}"
                        )
                    out.append(val)
        else:
            with open(path, newline="") as f:
                rows = csv.DictReader(f)
                key = next(
                    (h for h in rows.fieldnames or [] if h.strip().lower() in MANIFEST_KEYS), None
                )
                out = [r[key].strip() for r in rows if r.get(key) and r[key].strip()]
    except OSError as exc:
        raise NeusogaError(f"cannot read manifest {path}: {exc.strerror or exc}") from None
    return [(base / p) if not os.path.isabs(p) else Path(p) for p in out]


def collect_inputs(inputs) -> list[Path]:
    """Shape files from files, folders (recursive), globs and manifests, in order, deduplicated.

    Files named directly or in a manifest are kept whatever their extension
    (a bad one fails as that shape's row); folders and globs contribute the
    files with a point-cloud or mesh extension.
    """
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    found: list[Path] = []
    for item in inputs:
        s = os.fspath(item)
        p = Path(s)
        if any(ch in s for ch in "*?["):
            hits = sorted(glob.glob(s, recursive=True))
            if not hits:
                raise NeusogaError(f"no file matches {s}")
            found += [Path(h) for h in hits if Path(h).is_file() and _wanted(Path(h))]
        elif p.is_dir():
            hits = sorted(q for q in p.rglob("*") if q.is_file() and _wanted(q))
            if not hits:
                raise NeusogaError(f"{p}: no point cloud or mesh files in this folder")
            found += hits
        elif p.is_file() and _is_manifest(p):
            found += _read_manifest(p)
        elif p.exists() or p.suffix:
            found.append(p)  # a missing or unreadable file becomes that shape's error row
        else:
            raise NeusogaError(f"no such file or folder: {s}")
    seen, out = set(), []
    for p in found:
        key = os.path.abspath(p)
        if key not in seen:
            seen.add(key)
            out.append(Path(key))
    if not out:
        raise NeusogaError("no input shapes")
    return out


def _wanted(p: Path) -> bool:
    return p.suffix.lower() in INPUT_EXTS and not p.name.startswith(".")


def shape_ids(paths) -> list[str]:
    """One output name per input: its file stem, or stem-<hash of the path> where stems clash."""
    stems = [re.sub(r"[^\w.+-]", "_", Path(p).stem) or "shape" for p in paths]
    count: dict[str, int] = {}
    for s in stems:
        count[s] = count.get(s, 0) + 1
    return [
        s if count[s] == 1 else f"{s}-{hashlib.sha1(os.fspath(p).encode()).hexdigest()[:8]}"
        for s, p in zip(stems, paths, strict=True)
    ]


# -- one shape (runs on a worker) -------------------------------------------------
_STATE = {"backend_loads": 0, "warm_seconds": 0.0, "backend": None}


def worker_backend(name: str = "auto", device: str | None = None):
    """This process's backend, built (and its kernels compiled) on first use only."""
    from ..backends import _cache, get_backend

    fresh = (name, device) not in _cache
    be = get_backend(name, device)
    if fresh:
        _STATE["backend_loads"] += 1
        _STATE["backend"] = be.label
    return be


def warm_backend(name: str = "auto", device: str | None = None) -> dict:
    """Build the backend and run every field kernel once on a tiny model (compiles them)."""
    import numpy as np

    from ..grid import GridSpec
    from ..model import Params
    from ..pipeline import build_model

    t0 = time.perf_counter()
    be = worker_backend(name, device)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (600, 3))
    pts[np.arange(600), rng.integers(0, 3, 600)] = rng.choice([-1.0, 1.0], 600)  # a box surface
    model = build_model(
        pts, Params(raster=16, slices=2, consensus="vote"), workers=1, backend=be, resolve=False
    )
    for mode in ("vote", "intersection", "hull"):
        be.evaluate_grid(model, GridSpec.cube(8), consensus=mode)
    _STATE["warm_seconds"] += time.perf_counter() - t0
    return dict(_STATE)


def worker_state() -> dict:
    return dict(_STATE)


def _one_line(exc: BaseException) -> str:
    from ..errors import NeusogaError

    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, NeusogaError):
        return msg or type(exc).__name__
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def process_shape(task: dict) -> dict:
    """Reconstruct one shape and write its mesh and model; never raises: errors become the row."""
    from ..memstat import peak_rss_mib, reset_peak_rss

    t0 = time.perf_counter()
    row = {
        "input": task["input"],
        "id": task["id"],
        "outputs": {"mesh": task["mesh_rel"], "model": task["model_rel"]},
        "config": task["config"],
        "points": None,
        "consensus": None,
        "seconds": None,
        "peak_mib": None,
        "watertight": None,
        "faces": None,
        "error": None,
        "worker": f"{os.uname().nodename}:{os.getpid()}",
    }
    reset_peak_rss()
    try:
        _reconstruct_into(task, row)
    except MemoryError:
        row["error"] = "out of memory"
    except Exception as exc:  # one bad shape must not stop the batch
        row["error"] = _one_line(exc)
    row["seconds"] = round(time.perf_counter() - t0, 4)
    peak = peak_rss_mib()
    row["peak_mib"] = None if peak is None else round(peak, 1)
    row["backend_loads"] = _STATE["backend_loads"]
    return row


def _reconstruct_into(task: dict, row: dict) -> None:
    from ..io import load_points
    from ..mesh import export_mesh
    from ..model import save_model
    from ..pipeline import reconstruct

    worker_backend(task["backend"], task["device"])  # counts a (re)load of the backend
    points = load_points(task["input"], sample=task["sample"], seed=task["seed"])
    row["points"] = len(points)
    # the same (name, device) as worker_backend: get_backend's cache hands back that instance
    res = reconstruct(
        points,
        task["params"],
        grid=task["grid"],
        backend=task["backend"],
        device=task["device"],
        workers=1,
        max_memory=task.get("max_memory"),
        show_progress=False,
    )
    row["consensus"] = res.model.params.consensus
    row["backend"] = res.backend
    res.model.metadata.update(
        {
            "mesh_vertices": len(res.mesh.vertices),
            "mesh_faces": len(res.mesh.faces),
            "grid": task["grid"],
            "input": task["input"],
        }
    )
    export_mesh(res.mesh, task["mesh"])
    save_model(res.model, task["model"])
    row["watertight"] = bool(res.mesh.is_watertight)
    row["faces"] = len(res.mesh.faces)
    row["volume"] = float(res.mesh.volume) if row["watertight"] else None
    row["reconstruct_seconds"] = round(sum(res.timings.stages.values()), 4)
    if task.get("truth"):
        t1 = time.perf_counter()
        try:
            m = _metrics(res.mesh, task)
            row["fscore"] = m["fscore"]
            row["chamfer_l1"] = m["chamfer_l1"]
            row["iou"] = m.get("iou")
        except Exception as exc:
            row["metrics_error"] = _one_line(exc)
        row["metric_seconds"] = round(time.perf_counter() - t1, 4)
    elif task.get("truth_error"):
        row["metrics_error"] = task["truth_error"]


def _metrics(mesh, task):
    import trimesh

    from ..io import _read_trimesh
    from ..metrics import compare_meshes

    truth = _read_trimesh(Path(task["truth"]))
    if not isinstance(truth, trimesh.Trimesh) or len(truth.faces) == 0:
        raise NeusogaError(f"ground truth {task['truth']} is not a mesh with faces")
    truth = trimesh.Trimesh(truth.vertices, truth.faces, process=True)
    return compare_meshes(mesh, truth, samples=task["metric_samples"], seed=0)


def _warm_plugin(backend, device):
    from distributed import WorkerPlugin

    class WarmBackend(WorkerPlugin):
        """Load and compile the backend once when a worker starts (and on each restarted one)."""

        name = f"neusoga-warm-{backend}-{device}"

        def __init__(self):
            self.backend, self.device = backend, device

        def setup(self, worker):
            try:
                warm_backend(self.backend, self.device)
            except Exception:  # an unusable backend fails each shape with its own message
                pass

    return WarmBackend()


# -- the batch ----------------------------------------------------------------------
@dataclass
class BatchResult:
    rows: list[dict]  # one per input of this batch, in input order
    summary: dict
    out_dir: Path
    manifest: Path
    new_rows: list[dict] = field(default_factory=list)  # the shapes run now (not skipped)

    def table(self) -> str:
        s = self.summary
        lines = [
            f"shapes {s['shapes']}: {s['ok']} ok, {s['failed']} failed, "
            f"{s['skipped']} skipped (complete from an earlier run)",
            f"ran {s['ran']} in {s['wall_seconds']:.1f} s: {s['shapes_per_minute']:.2f} shapes/min "
            f"on {s['workers']} workers (+ {s.get('startup_seconds', 0):.1f} s cluster start)",
        ]
        if s["median_seconds"] is not None:
            lines.append(
                f"seconds per shape: median {s['median_seconds']:.2f}, max {s['max_seconds']:.2f}; "
                f"peak memory median {s['median_peak_mib']:.0f} MiB"
            )
        wt = s.get("watertight")
        if wt is not None:
            lines.append(f"watertight: {wt} of {s['ok']}")
        if s.get("median_fscore") is not None:
            lines.append(
                f"F-score@1% median {s['median_fscore']:.3f}, "
                f"Chamfer-L1 median {s['median_chamfer_l1']:.4f} (truth bbox diagonals)"
            )
        if s["failures"]:
            lines.append("failures by reason:")
            for reason, n in s["failures"].items():
                lines.append(f"  {n:>5}  {reason}")
        return "\n".join(lines)


class _ProgressLine:
    def __init__(self, total: int, skipped: int, enabled: bool | None, stream):
        self.stream = stream or sys.stderr
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = tty if enabled is None else bool(enabled)
        self.tty = tty
        self.total, self.skipped = total, skipped
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, row: dict) -> None:
        self.done += 1
        self.failed += row.get("error") is not None
        self.show()

    def show(self, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        interval = 0.2 if self.tty else 10.0
        if not final and now - self._last < interval and self.done < self.total:
            return
        self._last = now
        el = now - self.t0
        rate = 60.0 * self.done / el if el > 0 else 0.0
        left = self.total - self.done
        eta = f"{left / rate * 60:.0f}s" if rate > 0 and left else "-"
        msg = (
            f"batch: {self.done}/{self.total} done, {self.failed} failed"
            + (f", {self.skipped} skipped" if self.skipped else "")
            + f", {rate:.1f} shapes/min, eta {eta}"
        )
        if self.tty:
            self.stream.write("\r" + msg + ("\n" if final else ""))
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()


def _config(params, grid, sample, seed, backend, device, metrics, metric_samples) -> str:
    d = {
        "params": params.to_dict(),
        "grid": grid,
        "sample": sample,
        "seed": seed,
        "backend": backend,
        "device": device,
        "metrics": metrics,
        "metric_samples": metric_samples if metrics else None,
    }
    return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def read_manifest_rows(path: Path) -> list[dict]:
    """Rows of a manifest.jsonl; a torn last line (a killed client) is ignored."""
    rows = []
    if not path.is_file():
        return rows
    with open(path) as f:
        for line in f:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and "input" in row:
                rows.append(row)
    return rows


def _complete(row: dict | None, config: str, out_dir: Path) -> bool:
    if not row or row.get("error") is not None or row.get("config") != config:
        return False
    outs = row.get("outputs") or {}
    return all((out_dir / outs.get(k, "")).is_file() for k in ("mesh", "model"))


def _truths(metrics, paths, ids):
    """Per input: (truth path or None, error or None)."""
    if metrics is None:
        return [(None, None)] * len(paths)
    if metrics == "self":  # a point-cloud input fails its metrics (not its shape) on the worker
        return [(str(p), None) for p in paths]
    gt = Path(metrics)
    if not gt.is_dir():
        raise NeusogaError(f"--metrics: {gt} is not a folder of ground-truth meshes (or 'self')")
    index: dict[str, list[Path]] = {}
    for q in sorted(gt.rglob("*")):
        if q.is_file() and q.suffix.lower() in MESH_EXTS:
            index.setdefault(q.stem, []).append(q)
    out = []
    for p in paths:
        hits = index.get(p.stem, [])
        if len(hits) == 1:
            out.append((str(hits[0].resolve()), None))
        elif not hits:
            out.append((None, f"no ground truth named {p.stem}.* in {gt}"))
        else:
            out.append((None, f"{len(hits)} ground truths named {p.stem}.* in {gt}"))
    return out


def _reason(row: dict) -> str:
    err = row["error"]
    for s in (row["input"], Path(row["input"]).name):
        err = err.replace(s, "<input>")
    err = re.sub(r"\d+", "N", err)
    return err if len(err) <= 90 else err[:87] + "..."


def _summarize(rows, new_rows, skipped, wall, workers) -> dict:
    ok = [r for r in rows if r.get("error") is None]
    failed = [r for r in rows if r.get("error") is not None]
    secs = [r["seconds"] for r in new_rows if r.get("error") is None and r.get("seconds")]
    peaks = [r["peak_mib"] for r in new_rows if r.get("peak_mib") is not None]
    fs = [r["fscore"]["0.01"] for r in ok if isinstance(r.get("fscore"), dict)]
    ch = [r["chamfer_l1"] for r in ok if r.get("chamfer_l1") is not None]
    reasons: dict[str, int] = {}
    for r in failed:
        k = _reason(r)
        reasons[k] = reasons.get(k, 0) + 1
    return {
        "shapes": len(rows),
        "ok": len(ok),
        "failed": len(failed),
        "skipped": skipped,
        "ran": len(new_rows),
        "workers": workers,
        "wall_seconds": wall,
        "shapes_per_minute": 60.0 * len(new_rows) / wall if wall > 0 else 0.0,
        "median_seconds": statistics.median(secs) if secs else None,
        "max_seconds": max(secs) if secs else None,
        "median_peak_mib": statistics.median(peaks) if peaks else None,
        "watertight": sum(1 for r in ok if r.get("watertight")),
        "median_fscore": statistics.median(fs) if fs else None,
        "median_chamfer_l1": statistics.median(ch) if ch else None,
        "failures": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
    }


def _remove_stale_temps(out_dir: Path, ids) -> None:
    """Temporary files a killed worker left behind (atomic_path's ``.<stem>.XXXX<ext>``)."""
    for sub, ext in (("meshes", None), ("models", ".json")):
        d = out_dir / sub
        for i in ids:
            for q in d.glob(f".{glob.escape(i)}.*"):
                if ext is None or q.suffix == ext:
                    try:
                        q.unlink()
                    except OSError:
                        pass


def run_batch(
    inputs,
    out_dir,
    *,
    sample: int | None = None,
    seed: int = 0,
    params=None,
    grid: int = 256,
    backend: str = "auto",
    device: str | None = None,
    scheduler: str | None = None,
    client=None,
    workers: int | None = None,
    metrics: str | os.PathLike | None = None,
    metric_samples: int = DEFAULT_METRIC_SAMPLES,
    mesh_format: str = ".ply",
    max_memory: int | None = None,
    progress: bool | None = None,
    stream=None,
    log=None,
    on_row=None,
) -> BatchResult:
    """Reconstruct every input shape on Dask; see the module docstring.

    Parameters
    ----------
    inputs : path, glob, folder or manifest (CSV with a path column, or JSONL), or a list
    out_dir : folder for meshes/, models/, manifest.jsonl and summary.json (created)
    sample : surface points sampled from mesh inputs (``--sample``)
    params : Params (defaults when None); grid : output grid resolution G
    max_memory : working-memory budget of each shape's field and mesh (bytes)
    scheduler : address of a running Dask scheduler (default ``DASK_SCHEDULER_ADDRESS``,
        else an in-process LocalCluster of ``workers`` processes); or pass ``client``
    metrics : folder of ground-truth meshes matched by stem, or ``"self"``
    progress : progress line on ``stream`` (default stderr): None = only on a terminal
    log : callable for the one-line cluster/dashboard message (default: stderr when
        progress is shown)
    on_row : callable, receives each row as it is recorded (client side)
    """
    require_dist("neusoga batch")
    from distributed import as_completed

    from ..grid import GridSpec
    from ..io import atomic_write_text
    from ..mesh import MESH_FORMATS
    from ..model import Params
    from .cluster import connect

    params = (params or Params()).validate()
    GridSpec.cube(grid)  # validates the resolution
    if sample is not None and (not isinstance(sample, int) or sample < 4):
        raise NeusogaError(f"--sample must be an integer >= 4, got {sample}")
    ext = mesh_format if mesh_format.startswith(".") else "." + mesh_format
    if ext.lower() not in MESH_FORMATS:
        raise NeusogaError(f"unknown mesh format {mesh_format}; use one of {sorted(MESH_FORMATS)}")
    if metric_samples < 100:
        raise NeusogaError(f"metric samples must be >= 100, got {metric_samples}")
    paths = collect_inputs(inputs)
    ids = shape_ids(paths)
    out_dir = Path(out_dir)
    try:
        for d in (out_dir, out_dir / "meshes", out_dir / "models"):
            d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NeusogaError(f"cannot create {out_dir}: {exc.strerror or exc}") from None
    if not os.access(out_dir, os.W_OK):
        raise NeusogaError(f"cannot write into {out_dir}")
    metrics_key = None if metrics is None else ("self" if metrics == "self" else str(metrics))
    config = _config(params, grid, sample, seed, backend, device, metrics_key, metric_samples)
    truths = _truths(metrics_key, paths, ids)
    manifest = out_dir / MANIFEST
    old = read_manifest_rows(manifest)
    latest = {r["input"]: r for r in old}
    tasks, rows_by_input = [], {}
    for p, i, (truth, terr) in zip(paths, ids, truths, strict=True):
        key = str(p)
        if _complete(latest.get(key), config, out_dir):
            rows_by_input[key] = latest[key]
            continue
        mesh_rel, model_rel = f"meshes/{i}{ext}", f"models/{i}.json"
        tasks.append(
            {
                "input": key,
                "id": i,
                "mesh": str((out_dir / mesh_rel).resolve()),
                "model": str((out_dir / model_rel).resolve()),
                "mesh_rel": mesh_rel,
                "model_rel": model_rel,
                "sample": sample,
                "seed": seed,
                "params": params,
                "grid": grid,
                "backend": backend,
                "device": device,
                "config": config,
                "truth": truth,
                "truth_error": terr,
                "metric_samples": metric_samples,
                "max_memory": max_memory,
            }
        )
    skipped = len(paths) - len(tasks)
    bar = _ProgressLine(len(tasks), skipped, progress, stream)
    if log is None and bar.enabled:
        log = lambda msg: print(msg, file=bar.stream, flush=True)  # noqa: E731
    new_rows: list[dict] = []
    t0 = time.perf_counter()
    n_workers = 0
    if tasks:
        run = uuid.uuid4().hex[:8]
        with connect(scheduler, workers=workers, client=client, log=log) as c:
            c.register_plugin(_warm_plugin(backend, device), name=f"neusoga-warm-{run}")
            n_workers = len(c.nthreads())
            keys = [f"neusoga-shape-{run}-{k}" for k in range(len(tasks))]
            t_submit = time.perf_counter()  # after the cluster started and warmed up
            futs = c.map(process_shape, tasks, key=keys, pure=False)
            task_of = {f.key: t for f, t in zip(futs, tasks, strict=True)}
            fd = os.open(manifest, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o666)
            bar.t0 = t_submit
            try:
                for fut in as_completed(futs):
                    try:
                        row = fut.result()
                    except Exception as exc:  # the task itself failed: a worker died on it
                        t = task_of[fut.key]
                        row = {
                            "input": t["input"],
                            "id": t["id"],
                            "outputs": {"mesh": t["mesh_rel"], "model": t["model_rel"]},
                            "config": config,
                            "error": f"worker lost: {_one_line(exc)}",
                        }
                    fut.release()
                    # one write per row (O_APPEND): a reader sees whole lines
                    os.write(fd, (json.dumps(row) + "\n").encode())
                    os.fsync(fd)
                    rows_by_input[row["input"]] = row
                    new_rows.append(row)
                    bar.update(row)
                    if on_row is not None:
                        on_row(row)
            finally:
                os.close(fd)
                if len(new_rows) == len(tasks):
                    try:
                        c.unregister_worker_plugin(f"neusoga-warm-{run}")
                    except Exception:
                        pass
        _remove_stale_temps(out_dir, ids)
    t_end = time.perf_counter()
    startup = (t_submit - t0) if tasks else 0.0
    wall = (t_end - t_submit) if tasks else 0.0
    bar.show(final=True)
    rows = [rows_by_input[str(p)] for p in paths]
    # one row per input: the newest; inputs of earlier batches stay
    here = {str(p) for p in paths}
    kept = [r for r in old if r["input"] not in here]
    kept = list({r["input"]: r for r in kept}.values())
    atomic_write_text(manifest, "".join(json.dumps(r) + "\n" for r in kept + rows))
    summary = _summarize(rows, new_rows, skipped, wall, n_workers)
    summary["startup_seconds"] = startup  # cluster start, worker warm-up (not in the rate)
    summary["config"] = config
    atomic_write_text(out_dir / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return BatchResult(rows, summary, out_dir, manifest, new_rows)
