"""Staged outputs, all-or-nothing commands, and no process outliving its parent (issue 16).

Outputs.  Every file neusoga writes goes through `io.atomic_path`, which
creates a *staged* file beside the destination, named
``.<name>.neusoga-tmp-<pid>-<n><suffix>`` (recognisable, and carrying the
writer's pid), and renames it onto the destination when written.  Inside
`transaction()` (the command line runs every command in one) the renames are
deferred to the end of the command: a command with several outputs
(``reconstruct -o --model``, ``export --svg --dxf --bspline``,
``csg -o --npy``) leaves all of them or none.  On any failure, and on
SIGTERM, the staged files (and folders the command created) are removed.
A run killed with SIGKILL cannot clean up: the next run that writes in the
same folder removes the staged files whose pid is no longer alive
(`clean_stale`).

Processes.  `install_signal_handlers` makes SIGTERM (and SIGHUP) in the main
process kill the worker pools registered with `register_pool`, remove the
staged files, print one line and exit 143 (128 + SIGTERM).  `worker_init`
(the pools' initializer) asks Linux for SIGKILL when the parent dies
(``prctl(PR_SET_PDEATHSIG)``) and starts a watchdog thread that exits the
worker when its parent pid changes (the fallback where prctl is missing),
so a SIGKILL to the parent leaves no worker behind either.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import signal
import sys
import threading
import weakref
from pathlib import Path

TMP_TAG = ".neusoga-tmp-"
#: ``.<name>.neusoga-tmp-<pid>-<n><suffix>``
TMP_RE = re.compile(r"^\..*\.neusoga-tmp-(\d+)-\d+[^/]*$")
PR_SET_PDEATHSIG = 1
WATCHDOG_PERIOD = 0.5  # seconds between the worker's parent checks

_lock = threading.RLock()
_counter = 0
_staged: dict[str, Path] = {}  # temp path -> destination (not yet renamed)
_created_dirs: list[Path] = []  # folders a transaction created (removed on rollback if empty)
_pending: list[tuple[str, Path]] | None = None  # deferred renames inside a transaction
_pools: weakref.WeakSet = weakref.WeakSet()
_cleaned: set[str] = set()


def temp_name(dest: Path, suffix: str) -> Path:
    """A fresh staged-file name beside ``dest`` (unique in this process)."""
    global _counter
    with _lock:
        _counter += 1
        n = _counter
    return dest.parent / f".{dest.name}{TMP_TAG}{os.getpid()}-{n}{suffix}"


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def clean_stale(folder: Path) -> list[Path]:
    """Remove staged files in ``folder`` left by runs whose pid is dead; returns them.

    Done once per folder per process (the first write there).
    """
    key = os.path.realpath(folder)
    with _lock:
        if key in _cleaned:
            return []
        _cleaned.add(key)
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        m = TMP_RE.match(name)
        if m and not _pid_alive(int(m.group(1))):
            p = Path(folder) / name
            try:
                if p.is_file() and not p.is_symlink():
                    p.unlink()
                    removed.append(p)
            except OSError:
                pass
    return removed


def stage(tmp: str, dest: Path) -> None:
    with _lock:
        _staged[tmp] = dest


def unstage(tmp: str) -> None:
    with _lock:
        _staged.pop(tmp, None)
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def finish(tmp: str, dest: Path) -> None:
    """Rename ``tmp`` onto ``dest`` now, or at the end of the transaction."""
    with _lock:
        if _pending is not None:
            _pending.append((tmp, dest))
            return
    _rename(tmp, dest)


def _rename(tmp: str, dest: Path) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # staged files are 0600; give the usual mode
    os.replace(tmp, dest)
    with _lock:
        _staged.pop(tmp, None)


def made_dir(path: Path) -> None:
    """Record a folder this command created (removed again if the command fails)."""
    with _lock:
        _created_dirs.append(Path(path))


def remove_staged() -> None:
    """Remove every staged file and every (empty) folder this process created for outputs."""
    with _lock:
        items = list(_staged)
        _staged.clear()
        dirs = list(reversed(_created_dirs))
        _created_dirs.clear()
    for tmp in items:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    for d in dirs:
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def transaction():
    """All outputs written inside appear together at the end, or none of them do."""
    global _pending
    with _lock:
        outer = _pending is not None
        if not outer:
            _pending = []
    if outer:
        yield
        return
    try:
        yield
        with _lock:
            todo, _pending = _pending, None
        for _tmp, dest in todo:
            _check_dest(dest)
        for tmp, dest in todo:
            _rename(tmp, dest)
        with _lock:
            _created_dirs.clear()
    except BaseException:
        with _lock:
            _pending = None
        remove_staged()
        raise


@contextlib.contextmanager
def immediate():
    """Writes inside rename at once, even within a transaction.

    For scratch files a command writes and removes itself (the benchmark's
    timed export into a temporary folder): deferring their rename to the end
    of the command would rename into a folder that no longer exists.
    """
    global _pending
    with _lock:
        saved, _pending = _pending, None
    try:
        yield
    finally:
        with _lock:
            _pending = saved


def _check_dest(dest: Path) -> None:
    from .errors import NeusogaError

    if dest.is_dir():
        raise NeusogaError(f"cannot write {dest}: it is a directory")


# -- processes ------------------------------------------------------------------


def register_pool(executor) -> None:
    """A process pool whose workers `terminate_pools` kills (SIGTERM of the parent)."""
    _pools.add(executor)


def terminate_pools() -> None:
    """SIGKILL every worker process of the registered pools (no waiting on their tasks)."""
    for ex in list(_pools):
        procs = getattr(ex, "_processes", None) or {}
        for p in list(procs.values()):
            with contextlib.suppress(Exception):
                p.kill()
        for p in list(procs.values()):
            with contextlib.suppress(Exception):
                p.join(timeout=2)


def _on_signal(signum, frame):
    terminate_pools()
    remove_staged()
    name = signal.Signals(signum).name
    with contextlib.suppress(Exception):
        sys.stderr.write(f"neusoga: error: terminated by {name}; no output written\n")
        sys.stderr.flush()
    os._exit(128 + signum)


def install_signal_handlers() -> None:
    """SIGTERM / SIGHUP: kill the pools, remove staged files, exit 128 + signal (main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, _on_signal)


def _watchdog(parent: int) -> None:
    import time

    while True:
        time.sleep(WATCHDOG_PERIOD)
        if os.getppid() != parent:
            os._exit(1)


def worker_init(parent: int | None = None) -> None:
    """Initializer of a pool worker: die with the parent, however the parent dies.

    ``parent``: the pid that created the pool (default: the current parent).
    """
    parent = os.getppid() if parent is None else parent
    # the parent's handlers are inherited by fork: a worker must not run them
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    with _lock:
        # a forked worker inherits the parent's staged set: not its files to remove
        _staged.clear()
        _created_dirs.clear()
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watchdog, args=(parent,), daemon=True, name="neusoga-watchdog").start()
