"""Schedules: ``[[trap.timeline]]`` points turned into the trap's separation, power and centre
(the midpoint of the foci) at any time, and ``[[loads.timeline]]`` points into a load's
amplitude scale (docs/scenes.md). A point's ``interpolation`` says how its values are reached
from the previous point: ``"step"`` (at its time) or ``"linear"`` (a ramp over the interval);
unset quantities hold their previous value, and everything holds after the last point. Power 0
switches the light off. A :class:`Schedule` writes all of them into the run's Control."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import BeamSpec, LoadSpec, TrapSpec, beams_of_trap, check_timeline_order


@dataclass(frozen=True)
class Knots:
    """Values (K, n) reached at times (K,) s from t = 0 on; ``linear[k]``: the interval ending at
    knot k is a ramp."""

    times_s: np.ndarray
    values: np.ndarray
    linear: np.ndarray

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

    def next_knot_s(self, t_s: float) -> float | None:
        """The first knot after ``t_s`` (None after the last)."""
        later = self.times_s[self.times_s > t_s + 1e-12]
        return float(later[0]) if len(later) else None


@dataclass(frozen=True)
class BeamTimeline(Knots):
    """Knots of (separation_um, power_mW, centre x, y, z µm) from the [trap] values at t = 0 on."""

    trap: TrapSpec | None = None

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
        return cls(times_s=np.array(times), values=np.array(values, dtype=np.float64), linear=np.array(linear),
                   trap=trap)

    def values_at(self, t_s: float) -> tuple[float, float, tuple[float, float, float]]:
        """(separation_um, power_mW, center_um) at ``t_s``."""
        row = self._row(t_s)
        return float(row[0]), float(row[1]), tuple(float(v) for v in row[2:])

    def beams_at(self, t_s: float) -> tuple[BeamSpec, ...]:
        sep, power, center = self.values_at(t_s)
        return beams_of_trap(self.trap, separation_um=sep, power_mW=power, center_um=center)

    def light_off_s(self) -> float | None:
        """Time from which the power stays 0 to the end (the start of a recovery), or None."""
        on = self.values[:, 1] > 0
        if on[-1] or not on.any():
            return None
        k = int(np.flatnonzero(on)[-1]) + 1
        return float(self.times_s[k])


@dataclass(frozen=True)
class LoadTimeline(Knots):
    """Knots of one load's amplitude scale (1 at t = 0: the load as the scene gives it)."""

    index: int = 0

    @classmethod
    def of_load(cls, spec: LoadSpec, index: int) -> LoadTimeline:
        times, values, linear = [0.0], [[1.0]], [False]
        for p in spec.timeline:
            values.append([values[-1][0] if p.scale is None else p.scale])
            times.append(float(p.t_s))
            linear.append(p.interpolation == "linear")
        return cls(times_s=np.array(times), values=np.array(values, dtype=np.float64), linear=np.array(linear),
                   index=index)

    def scale_at(self, t_s: float) -> float:
        return float(self._row(t_s)[0])

    def released_s(self) -> float | None:
        """Time from which the scale stays 0 to the end (the start of a recovery), or None."""
        on = self.values[:, 0] != 0
        if on[-1] or not on.any():
            return None
        return float(self.times_s[int(np.flatnonzero(on)[-1]) + 1])


class Schedule:
    """Every schedule of a scene (the beams', each load's), written into a Control by :meth:`apply`."""

    def __init__(self, beams: BeamTimeline | None, loads: list[LoadTimeline]):
        self.beams = beams
        self.loads = loads
        self._beam_values: tuple | None = None  # the beam values the Control holds now

    @classmethod
    def of_scene(cls, scene) -> Schedule | None:
        """None for a scene with nothing scheduled."""
        beams = BeamTimeline.of_trap(scene.trap, scene.source) if scene.trap and scene.trap.timeline else None
        loads = [LoadTimeline.of_load(spec, i) for i, spec in enumerate(scene.loads) if spec.timeline]
        return cls(beams, loads) if beams is not None or loads else None

    @property
    def parts(self) -> list[Knots]:
        return ([self.beams] if self.beams is not None else []) + list(self.loads)

    @property
    def end_s(self) -> float:
        return max(k.end_s for k in self.parts)

    def next_knot_s(self, t_s: float) -> float | None:
        later = [t for t in (k.next_knot_s(t_s) for k in self.parts) if t is not None]
        return min(later) if later else None

    def apply(self, control, t_s: float) -> tuple[bool, bool]:
        """Write the values at ``t_s`` into ``control``: (anything changed, the beams' separation or
        power changed — a reshaped trap)."""
        changed, reshaped = False, False
        if self.beams is not None:
            values = self.beams.values_at(t_s)
            if values != self._beam_values:
                reshaped = self._beam_values is None or values[:2] != self._beam_values[:2]
                self._beam_values = values
                control.set_beams(beams_of_trap(self.beams.trap, *values))
                changed = True
        for load in self.loads:
            before = control.loads_revision
            control.set_load_scale(load.index, load.scale_at(t_s))
            changed = changed or control.loads_revision != before
        return changed, reshaped

    def released_s(self) -> float | None:
        """When the last load on the cell goes for good (light off, every scheduled load at 0): the
        start of its recovery, or None while something still acts at the end."""
        ends = [self.beams.light_off_s()] if self.beams is not None else []
        ends += [load.released_s() for load in self.loads]
        return max(ends) if ends and all(e is not None for e in ends) else None
