"""The benchmark's errors."""

from __future__ import annotations

from pathlib import Path


class BenchError(ValueError):
    """A bad benchmark request (unknown controller, suite, estimator...)."""


class BenchInterrupted(Exception):
    """The run was interrupted (Ctrl-C); the finished episodes are written and the
    manifest says ``interrupted``: ``rollover-gym bench --resume DIR`` completes it."""

    def __init__(self, out: Path, finished: int, total: int):
        super().__init__(f"interrupted: {finished} of {total} episodes finished and written "
                         f"to {out}; complete the run with: rollover-gym bench --resume {out}")
        self.out, self.finished, self.total = out, finished, total
