"""Output files written atomically, never through a link.

Every result file (``episodes.csv``, ``summary.md``, ``manifest.json``, traces, plots,
replays) is written to a fresh temporary file in the target folder (``mkstemp``: created
with ``O_EXCL``, so a planted link is never opened) and renamed over the target with
``os.replace``. A reader sees the old file or the new one, never half of one, and a
symlink at the target is replaced by the file instead of having its target overwritten.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator


@contextlib.contextmanager
def atomic_writer(path: str | Path, mode: str = "w", newline: str | None = None) -> Iterator[IO]:
    """``with atomic_writer(p, "wb") as f: ...``: the file appears at ``p`` on success
    only (a failure leaves ``p`` as it was and no temporary behind). The new file gets
    the permissions the umask gives a new file (mkstemp alone would make it 0600)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        text = {} if "b" in mode else {"encoding": "utf-8", "newline": newline}
        with os.fdopen(fd, mode, **text) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_writer(path, "w") as f:
        f.write(text)


def save_figure(fig, path: str | Path, dpi: int) -> Path:
    """A matplotlib figure written atomically (format from the suffix), its folder
    created when missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_writer(path, "wb") as f:
        fig.savefig(f, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    return path


def real_dir(path: str | Path) -> Path:
    """``path`` as a real folder of ours: a link there is removed (not followed) and the
    folder created."""
    path = Path(path)
    if path.is_symlink():
        path.unlink()
    path.mkdir(parents=True, exist_ok=True)
    return path


def check_writable_dir(path: str | Path, what: str = "--out") -> Path:
    """Create ``path`` and prove that a file can be written there, before any work is
    done; raises ``OSError`` with the folder and the reason otherwise."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"{what} = {str(path)!r} exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path, prefix=".write-check.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise PermissionError(f"{what} = {str(path)!r} is not writable: "
                              f"{e.strerror or e}") from e
    return path
