"""How a command-line run ends: one line on stderr for every failure (issue 16).

* `OneLineParser`: argparse's errors as ``neusoga: error: ...`` (no usage
  banner; ``--help`` still prints the usage).
* `run_command`: the command inside `lifecycle.transaction` (all outputs or
  none) with the SIGTERM/SIGHUP handlers installed; a `NeusogaError`, an
  `OSError` (full disk, I/O error), `MemoryError` or Ctrl-C ends with one line
  and exit 2 (130 for Ctrl-C).  Anything else is a bug: its traceback is kept,
  exit 1.
* `quiet_warp_init`: Warp's native library prints "Warp CUDA warning: Could
  not find or load the NVIDIA CUDA driver" on stderr when it initialises on a
  machine without CUDA.  Warp 1.20 has no ``config.quiet`` (its
  ``config.log_level``, which the backend sets, governs the Python greeting
  only): the line is a C ``fprintf``.  Initialising Warp with file descriptor 2 captured and
  replaying everything but that line keeps the other messages.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import sys
import tempfile
from contextlib import nullcontext

from .errors import NeusogaError

#: native stderr lines dropped when Warp initialises (a CPU-only machine is not an error)
WARP_NOISE = ("Warp CUDA warning: Could not find or load the NVIDIA CUDA driver",)


def error_line(msg: str) -> str:
    """The one line a failure prints: newlines inside the message are flattened."""
    return "neusoga: error: " + " ".join(str(msg).split())


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (sub-parsers inherit the class)."""

    def error(self, message):
        cmd = self.prog.removeprefix("neusoga").strip()
        sys.stderr.write(error_line(f"{cmd + ': ' if cmd else ''}{message}") + "\n")
        sys.exit(2)


@contextlib.contextmanager
def native_stderr_filtered(drop=WARP_NOISE):
    """Capture file descriptor 2 (C and Python writes); replay all lines not in ``drop``."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield
        return
    with tempfile.TemporaryFile() as f:
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            with contextlib.suppress(Exception):
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            f.seek(0)
            text = f.read().decode("utf-8", "replace")
            for line in text.splitlines(keepends=True):
                if not line.startswith(drop):
                    sys.stderr.write(line)
            sys.stderr.flush()


def quiet_warp_init(verbose: bool = False) -> None:
    """Initialise Warp (if installed) the backend's way, without its CUDA-driver line."""
    if importlib.util.find_spec("warp") is None:
        return
    with native_stderr_filtered():
        try:
            from .backends.warp_backend import _ensure_warp

            _ensure_warp(verbose)  # once per process; later calls are no-ops
        except Exception:
            pass


def run_command(func, args) -> int:
    """Run ``func(args)`` as one all-or-nothing command; returns the exit status."""
    from . import lifecycle

    lifecycle.install_signal_handlers()
    # a command that sets ``transactional=False`` (batch: outputs appear one shape at a
    # time) still gets staged files, one-line errors and the SIGTERM cleanup
    txn = lifecycle.transaction() if getattr(args, "transactional", True) else nullcontext()
    try:
        with txn:
            return int(func(args) or 0)
    except NeusogaError as exc:
        msg = str(exc)
    except BrokenPipeError:
        # output piped into e.g. `head`: not an error of ours; silence the
        # interpreter's flush of the closed pipe at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        msg = f"{where}{exc.strerror or exc}"
    except KeyboardInterrupt:
        sys.stderr.write("neusoga: error: interrupted; no output written\n")
        return 130
    except MemoryError:
        msg = "out of memory; use a smaller --grid or --max-memory"
    except RecursionError:
        msg = "input nested too deeply (recursion limit)"
    sys.stderr.write(error_line(msg) + "\n")
    return 2
