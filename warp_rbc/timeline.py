"""Beam schedules: ``[[trap.timeline]]`` points (docs/scenes.md) turned into the trap's separation,
power and centre (the midpoint of the foci) at any time. A point's ``interpolation`` says how its
values are reached from the previous point: ``"step"`` (at its time) or ``"linear"`` (a ramp over
the interval); unset quantities hold their previous value, and everything holds after the last
point. Power 0 switches the light off."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import BeamSpec, TrapSpec, beams_of_trap, check_timeline_order


@dataclass(frozen=True)
class BeamTimeline:
    """Knots (t_s, separation_um, power_mW, center_um, linear) from t = 0 (the [trap] values) on."""

    trap: TrapSpec
    times_s: np.ndarray
    values: np.ndarray  # (K, 5): separation_um, power_mW, centre x, y, z (µm) reached at each knot
    linear: np.ndarray  # (K,) bool: the interval ending at knot k is a ramp

    @classmethod
    def of_trap(cls, trap: TrapSpec, source: str = "<scene>") -> BeamTimeline:
        check_timeline_order(trap, source)  # the loader's check, for a trap built in code
        times, values, linear = [0.0], [[trap.separation_um, trap.power_mW, *trap.center_um]], [False]
        for p in trap.timeline:
            prev = values[-1]
            sep = prev[0] if p.separation_um is None else p.separation_um
            power = prev[1] if p.power_mW is None else p.power_mW
            center = prev[2:] if p.center_um is None else list(p.center_um)
            values.append([sep, power, *center])
            times.append(float(p.t_s))
            linear.append(p.interpolation == "linear")
        return cls(trap, np.array(times), np.array(values, dtype=np.float64), np.array(linear))

    @property
    def end_s(self) -> float:
        """Time of the last point: the schedule holds from then on."""
        return float(self.times_s[-1])

    def _row(self, t_s: float) -> np.ndarray:
        k = int(np.searchsorted(self.times_s, t_s, side="right"))  # knots at or before t: 0..k-1
        if k >= len(self.times_s):
            return self.values[-1]
        if self.linear[k]:
            t0, t1 = self.times_s[k - 1], self.times_s[k]
            a = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0
            return (1.0 - a) * self.values[k - 1] + a * self.values[k]
        return self.values[k - 1]

    def values_at(self, t_s: float) -> tuple[float, float, tuple[float, float, float]]:
        """(separation_um, power_mW, center_um) at ``t_s``."""
        row = self._row(t_s)
        return float(row[0]), float(row[1]), tuple(float(v) for v in row[2:])

    def beams_at(self, t_s: float) -> tuple[BeamSpec, ...]:
        sep, power, center = self.values_at(t_s)
        return beams_of_trap(self.trap, separation_um=sep, power_mW=power, center_um=center)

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
