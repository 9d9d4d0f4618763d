"""When the dynamic mode retraces (docs/physics.md §10.4).

Between traces the light is a dead load; the error that makes is what a fresh trace would change,
e = ‖F_new − F_old‖ / ‖F_new‖ (F: the optical vertex forces, pN). For the small motions between
traces e grows in proportion to the largest vertex displacement since the last trace, δ (µm):
e ≈ s·δ, with the sensitivity s (1/µm) measured at each retrace as e/δ (the larger of the last
two, for a conservative estimate). The rule retraces at a check when s·δ, extrapolated to the
next step at the present rate of motion (the fastest of the last check interval's, the mean
since the trace, and the last interval between traces': the motion accelerates as an
equilibrium search picks up speed), would pass ``solver.retrace_tolerance``, the checks coming
closer, down to every step, as s·δ nears it; and at the latest every ``solver.retrace_every``
steps (with the tolerance 0, the cadence alone). While s is unmeasured (after the first trace,
and again after the beams change) the next step's check retraces, to measure it. A shape that no
longer moves (δ at most ``still_um``, the settling threshold) is not retraced."""

from __future__ import annotations

import numpy as np


class RetraceRule:
    """The retrace rule above; ``tolerance`` 0 keeps the cadence ``every`` alone. The coupling
    tells it the motion at every check (:meth:`observe`) and the forces at every retrace
    (:meth:`traced`)."""

    def __init__(self, tolerance: float, every: int, still_um: float):
        self.tolerance = float(tolerance)
        self.every = int(every)
        self.still_um = float(still_um)
        self._s: list[float] = []  # measured sensitivities e/δ (1/µm), the last two
        self._moved_um, self._steps = 0.0, 0  # since the last trace, at the last check
        self._rate_um_per_step = 0.0  # the fastest recent rate of δ
        self._interval_rate = 0.0  # δ per step over the last interval between traces
        #: e measured at each retrace after the first (the dead load's error when it was replaced)
        self.errors: list[float] = []

    @property
    def sensitivity_per_um(self) -> float | None:
        return max(self._s) if self._s and self.tolerance > 0 else None

    def observe(self, moved_um: float, steps_since: int) -> None:
        """At a check: the shape moved ``moved_um`` at most in the ``steps_since`` steps since the
        last trace."""
        recent = (moved_um - self._moved_um) / (steps_since - self._steps) if steps_since > self._steps else 0.0
        mean = moved_um / steps_since if steps_since > 0 else 0.0
        self._rate_um_per_step = max(recent, mean, self._interval_rate)
        self._moved_um, self._steps = moved_um, steps_since

    def _predicted(self, steps_ahead: int) -> float:
        return self.sensitivity_per_um * (self._moved_um + steps_ahead * self._rate_um_per_step)

    def due(self) -> bool:
        """Retrace at this check (after :meth:`observe`)?"""
        if self._moved_um <= self.still_um or self._steps <= 0:
            return False
        if self._steps >= self.every:
            return True
        if self.tolerance <= 0:
            return False
        if self.sensitivity_per_um is None:  # measure it at the first check the shape moved
            return True
        return self._predicted(1) > self.tolerance

    def steps_to_next_check(self, check_every: int) -> int:
        """``check_every``, or fewer (down to one) when the predicted s·δ reaches the
        tolerance sooner: the checks come as often as the rule needs them."""
        if self.tolerance <= 0:
            return check_every
        if self.sensitivity_per_um is None:  # the next check measures it
            return 1
        per_step = self.sensitivity_per_um * self._rate_um_per_step
        if per_step <= 0:
            return check_every
        n = (self.tolerance - self._predicted(0)) / per_step
        return int(np.clip(n, 1, check_every))

    def traced(self, before_pN: np.ndarray | None, after_pN: np.ndarray) -> None:
        """At a retrace (after :meth:`observe`): measure e and s from the forces before and after."""
        moved, steps = self._moved_um, self._steps
        self._interval_rate = moved / steps if steps > 0 else 0.0
        self._moved_um, self._steps = 0.0, 0
        if before_pN is None:
            return
        norm = float(np.linalg.norm(after_pN))
        if norm == 0.0:  # dark: nothing to be wrong about
            return
        e = float(np.linalg.norm(after_pN - before_pN)) / norm
        self.errors.append(e)
        if moved > self.still_um:
            self._s = (self._s + [e / moved])[-2:]

    def reset(self) -> None:
        """The beams changed: the sensitivity is measured anew from the next trace on."""
        self._s, self._moved_um, self._steps = [], 0.0, 0
        self._rate_um_per_step = self._interval_rate = 0.0
