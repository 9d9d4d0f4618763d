"""Progress of a long run, driven by what ends it: the residual against its tolerance (the bar
fills as log(r₀/r)/log(r₀/tol), r₀ the first residual), the simulated time against
``solver.duration_s`` in a time-resolved study (the bar is the time then), the iteration of the
iterative loop, the step and the major axis. On a terminal one updating line; elsewhere (CI,
pipes) plain lines at a modest interval — never carriage returns; nothing when quiet."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

BAR_WIDTH = 24


def convergence_fraction(residual: float | None, first: float | None, tolerance: float | None) -> float:
    """0 at the first residual, 1 at the tolerance, on a log scale (0 when unknown)."""
    if residual is None or first is None or not tolerance or tolerance <= 0:
        return 0.0
    if not (math.isfinite(residual) and math.isfinite(first)) or residual <= 0:
        return 1.0 if residual == 0 else 0.0
    if residual <= tolerance:
        return 1.0
    if first <= tolerance:
        return 0.0
    return min(max(math.log(first / residual) / math.log(first / tolerance), 0.0), 1.0)


class Progress:
    def __init__(self, total_steps: int, quiet: bool = False, stream: TextIO | None = None,
                 interval_s: float | None = None, label: str = "relax", tolerance: float | None = None,
                 duration_s: float | None = None):
        self.total = max(int(total_steps), 1)
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s if interval_s is not None else (0.2 if self.tty else 5.0)
        self.label = label
        self.tolerance = tolerance
        self.duration_s = duration_s
        self._first: float | None = None
        self._last = -1e300
        self._width = 0

    def fraction(self, residual: float | None, time_s: float | None) -> float:
        if self.duration_s and time_s is not None:
            return min(max(time_s / self.duration_s, 0.0), 1.0)
        return convergence_fraction(residual, self._first, self.tolerance)

    def line(self, step: int, residual: float | None = None, major_axis_um: float | None = None,
             time_s: float | None = None, iteration: int | None = None) -> str:
        parts = [f"step {step}"]
        if iteration is not None:
            parts.append(f"iteration {iteration}")
        if time_s is not None:
            parts.append(f"t = {time_s:.4g} s" + (f" / {self.duration_s:.4g} s" if self.duration_s else ""))
        if residual is not None:
            tol = f" / tolerance {self.tolerance:.1e}" if self.tolerance else ""
            parts.append(f"residual {residual:.3e}{tol}")
        if major_axis_um is not None:
            parts.append(f"major axis {major_axis_um:.4f} µm")
        return "  ".join(parts)

    def update(self, step: int, residual: float | None = None, major_axis_um: float | None = None,
               force: bool = False, time_s: float | None = None, iteration: int | None = None) -> None:
        if residual is not None and math.isfinite(residual) and (self._first is None or self._first <= 0):
            self._first = residual
        if self.quiet:
            return
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        self._last = now
        text = self.line(step, residual, major_axis_um, time_s, iteration)
        if self.tty:
            n = int(BAR_WIDTH * self.fraction(residual, time_s))
            line = f"{self.label} [{'#' * n}{'-' * (BAR_WIDTH - n)}] {text}"
            pad = " " * max(self._width - len(line), 0)
            self._width = len(line)
            self.stream.write("\r" + line + pad)
        else:
            self.stream.write(f"{self.label}: {text}\n")
        self.stream.flush()

    def close(self, message: str | None = None) -> None:
        if self.quiet:
            return
        if self.tty and self._width:
            self.stream.write("\n")
            self._width = 0
        if message:
            self.stream.write(message + "\n")
        self.stream.flush()
