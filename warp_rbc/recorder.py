"""What a run leaves behind while it runs: history rows and USD frames, written atomically at
every checkpoint (``output.checkpoint_every`` rows) and at the end, so that an interrupted run
leaves a readable ``history.csv`` and ``cell.usdc`` with everything recorded so far."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import measures
from .io import atomic_write_csv
from .progress import Progress

#: ``mode_amplitude``: the shape's displacement from rest projected on its displacement at the
#: last change of the Control (1 at the change, 0 at rest; NaN before any change), see
#: :meth:`warp_rbc.coupling.base.Coupling.mode_amplitude`
HISTORY_COLUMNS = ["step", "time_s", "major_axis_um", "minor_axis_um", "z_extent_um", "volume_um3", "residual",
                   "retraces", "pressure_Pa", "elastic_energy_pN_um", "mode_amplitude"]

FRAMES_PER_SECOND = 24.0


class Recorder:
    """History rows (every ``output.frame_every`` steps, and whenever forced) and, when
    ``output.usd``, one USD frame per row. USD time code = the row's index (equilibrium runs) or
    physical time × ``FRAMES_PER_SECOND`` × ``output.slow_motion`` (time-resolved runs; the stage
    has ``timeCodesPerSecond`` = ``FRAMES_PER_SECOND``, so a viewer plays one simulated second in
    ``slow_motion`` seconds)."""

    def __init__(self, scene, faces: np.ndarray, out_dir: Path | None, physical_time: bool, quiet: bool,
                 version: str):
        self.out = out_dir
        self.faces = faces
        self.physical_time = physical_time
        self.frame_every = scene.output.frame_every
        self.checkpoint_every = scene.output.checkpoint_every
        self.codes_per_sim_second = FRAMES_PER_SECOND * scene.output.slow_motion
        self.history: dict[str, list] = {k: [] for k in HISTORY_COLUMNS}
        self.progress = Progress(scene.solver.max_steps, quiet=quiet)
        self._last_step: int | None = None
        self.usd = None
        if out_dir is not None and scene.output.usd:
            from .usd_export import UsdRecorder

            self.usd = UsdRecorder(out_dir / "cell.usdc", faces, scene.beams, scene.to_dict(), version,
                                   time_codes_per_second=FRAMES_PER_SECOND, frames_per_second=FRAMES_PER_SECOND)

    @property
    def rows(self) -> int:
        return len(self.history["step"])

    def row(self, state, x: np.ndarray, residual: float, energy: float, retraces: int, pressure_Pa,
            traction_Pa=None, force: bool = False, mode_amplitude: float | None = None) -> dict | None:
        """Record the state if ``frame_every`` steps have passed since the last row (or ``force``);
        returns the smooth-fit extents when it recorded."""
        if self._last_step is not None and state.step == self._last_step:
            return None
        if not force and self._last_step is not None and state.step - self._last_step < self.frame_every:
            return None
        ext = measures.smooth_extents_um(x)
        values = [state.step, state.time_s if self.physical_time else np.nan, ext["major_axis_um"],
                  ext["minor_axis_um"], ext["z_extent_um"], measures.volume_um3(x, self.faces), residual, retraces,
                  pressure_Pa, energy, mode_amplitude]
        for k, v in zip(HISTORY_COLUMNS, values):
            self.history[k].append(np.nan if v is None else v)
        self._last_step = state.step
        if self.usd is not None:
            code = state.time_s * self.codes_per_sim_second if self.physical_time else float(self.rows - 1)
            self.usd.add_frame(code, x, traction_Pa)
        if self.rows % self.checkpoint_every == 0:
            self.checkpoint()
        self.progress.update(state.step, residual, ext["major_axis_um"])
        return ext

    def checkpoint(self) -> None:
        if self.out is None:
            return
        rows = zip(*[self.history[k] for k in HISTORY_COLUMNS])
        atomic_write_csv(self.out / "history.csv", HISTORY_COLUMNS, rows)
        if self.usd is not None and self.usd.time_codes:
            self.usd.save()

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in self.history.items()}
