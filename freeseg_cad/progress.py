"""Progress on stderr: a bar on a terminal, plain lines in a pipe."""

from __future__ import annotations

import sys
import time

from .interrupts import raise_if_interrupted

__all__ = ["Progress", "null_progress"]


class Progress:
    """Callable progress reporter: ``progress("fitting the surface")``.

    On a TTY each stage rewrites one status line (with elapsed time and a bar of stages done);
    in a pipe or file each stage is one plain line, so logs stay readable.
    """

    def __init__(self, stream=None, *, total: int | None = None, enabled: bool = True):
        self.stream = stream or sys.stderr
        self.total = total
        self.done = 0
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, message: str) -> None:
        raise_if_interrupted()  # a stage's end: the run stops here after a Ctrl-C Python dropped
        if not self.enabled:
            return
        self.done += 1
        dt = time.perf_counter() - self.t0
        if self.tty:
            width = 20
            frac = min(self.done / self.total, 1.0) if self.total else 0.0
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            self.stream.write(f"\r\x1b[2K[{bar}] {dt:6.1f} s  {message}")
        else:
            self.stream.write(f"freeseg: {dt:6.1f} s  {message}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def null_progress(message: str) -> None:
    """A progress callback that says nothing."""
