"""PyBullet's own console output, silenced at its source.

The C extension prints ``pybullet build time: ...`` to stderr when it is imported and
``argv[0]=`` to stdout at every DIRECT connect (one line per env, interleaved with the
bench's progress bar). Both are written by C code to the process's file descriptors 1
and 2, so they are silenced there, for the duration of the import and the connect only.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

_LIBC = None


def _flush_c_stdio() -> None:
    global _LIBC
    try:
        if _LIBC is None:
            _LIBC = ctypes.CDLL(None)
        _LIBC.fflush(None)
    except (OSError, AttributeError):   # pragma: no cover - no libc (not Linux/macOS)
        pass


@contextlib.contextmanager
def quiet_c_output():
    """File descriptors 1 and 2 point at /dev/null inside the block (Python's own
    ``sys.stdout``/``sys.stderr`` are flushed first; C stdio is flushed before the restore)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):
            pass
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:                     # no such descriptors (an embedded interpreter)
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


with quiet_c_output():
    import pybullet  # noqa: E402,F401  (the first import prints its build time)
