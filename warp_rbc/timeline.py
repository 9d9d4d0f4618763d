"""Beam schedules: ``[[trap.timeline]]`` points (DESIGN.md) turned into the trap's separation and
power at any time. A point's ``interpolation`` says how its values are reached from the previous
point: ``"step"`` (at its time) or ``"linear"`` (a ramp over the interval); unset quantities hold
their previous value, and everything holds after the last point. Power 0 switches the light off."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SceneError
from .scene import BeamSpec, TrapSpec, beams_of_trap

QUANTITIES = ("separation_um", "power_mW")


@dataclass(frozen=True)
class BeamTimeline:
    """Knots (t_s, separation_um, power_mW, linear) from t = 0 (the [trap] values) on."""

    trap: TrapSpec
    times_s: np.ndarray
    values: np.ndarray  # (K, 2): separation_um, power_mW reached at each knot
    linear: np.ndarray  # (K,) bool: the interval ending at knot k is a ramp

    @classmethod
    def of_trap(cls, trap: TrapSpec, source: str = "<scene>") -> BeamTimeline:
        times, values, linear = [0.0], [[trap.separation_um, trap.power_mW]], [False]
        for i, p in enumerate(trap.timeline):
            if p.t_s < times[-1]:
                raise SceneError(source, f"trap.timeline[{i}].t_s", f"{p.t_s} s comes before the previous point "
                                 f"({times[-1]} s)", "times in increasing order")
            prev = values[-1]
            values.append([prev[k] if getattr(p, q) is None else float(getattr(p, q)) for k, q in enumerate(QUANTITIES)])
            times.append(float(p.t_s))
            linear.append(p.interpolation == "linear")
        return cls(trap, np.array(times), np.array(values, dtype=np.float64), np.array(linear))

    @property
    def end_s(self) -> float:
        """Time of the last point: the schedule holds from then on."""
        return float(self.times_s[-1])

    def values_at(self, t_s: float) -> tuple[float, float]:
        """(separation_um, power_mW) at ``t_s``."""
        k = int(np.searchsorted(self.times_s, t_s, side="right"))  # knots at or before t: 0..k-1
        if k >= len(self.times_s):
            return tuple(self.values[-1])
        if self.linear[k]:
            t0, t1 = self.times_s[k - 1], self.times_s[k]
            a = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0
            return tuple((1.0 - a) * self.values[k - 1] + a * self.values[k])
        return tuple(self.values[k - 1])

    def beams_at(self, t_s: float) -> tuple[BeamSpec, ...]:
        sep, power = self.values_at(t_s)
        return beams_of_trap(self.trap, separation_um=sep, power_mW=power)

    def next_knot_s(self, t_s: float) -> float | None:
        """The first knot after ``t_s`` (None after the last)."""
        later = self.times_s[self.times_s > t_s + 1e-12]
        return float(later[0]) if len(later) else None

    def ramping(self, t_s: float) -> bool:
        """True inside a linear ramp (values change continuously)."""
        k = int(np.searchsorted(self.times_s, t_s, side="right"))
        return k < len(self.times_s) and bool(self.linear[k])

    def light_off_s(self) -> float | None:
        """Time from which the power stays 0 to the end (the start of a recovery), or None."""
        on = self.values[:, 1] > 0
        if on[-1] or not on.any():
            return None
        k = int(np.flatnonzero(on)[-1]) + 1
        return float(self.times_s[k])
