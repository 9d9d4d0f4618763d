"""Progress reporting of a long run: on a terminal one updating line (steps, residual, major
axis); elsewhere (CI, pipes) plain lines at a modest interval — never carriage returns; nothing
when quiet."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, total_steps: int, quiet: bool = False, stream: TextIO | None = None,
                 interval_s: float | None = None, label: str = "relax"):
        self.total = max(int(total_steps), 1)
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s if interval_s is not None else (0.2 if self.tty else 5.0)
        self.label = label
        self._last = -1e300
        self._width = 0

    def update(self, step: int, residual: float | None = None, major_axis_um: float | None = None,
               force: bool = False) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        self._last = now
        res = "—" if residual is None else f"{residual:.3e}"
        axis = "" if major_axis_um is None else f"  major axis {major_axis_um:.4f} µm"
        if self.tty:
            frac = min(step / self.total, 1.0)
            bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
            line = f"{self.label} [{bar}] step {step}/{self.total}  residual {res}{axis}"
            pad = " " * max(self._width - len(line), 0)
            self._width = len(line)
            self.stream.write("\r" + line + pad)
        else:
            self.stream.write(f"{self.label}: step {step}/{self.total}  residual {res}{axis}\n")
        self.stream.flush()

    def close(self, message: str | None = None) -> None:
        if self.quiet:
            return
        if self.tty and self._width:
            self.stream.write("\n")
        if message:
            self.stream.write(message + "\n")
        self.stream.flush()
