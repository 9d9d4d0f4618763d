"""What a run leaves behind while it runs: history rows and USD frames, and at every checkpoint
(``output.checkpoint_every`` rows), on an interrupt, an instability and at the end the three
files that describe one moment — ``history.csv``, ``cell.usdc`` and ``summary.json`` — switched
together (:class:`warp_rbc.io.CheckpointFiles`: one rename), so that they agree on the last
recorded step whatever stops the run, kill -9 included. Between checkpoints summary.json is marked ``"partial": true`` and holds
what is known (the last row, why the run stopped when it did)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import measures
from .interrupts import deferred_signals
from .io import CheckpointFiles, csv_text, json_text, text_writer
from .progress import Progress

#: ``mode_amplitude``: the shape's displacement from rest projected on its displacement at the
#: last change of the Control (1 at the change, 0 at rest; NaN before any change), see
#: :meth:`warp_rbc.coupling.base.Coupling.mode_amplitude`
#: ``axial_diameter_um`` / ``transverse_diameter_um``: the extent along the pull axis (a beads
#: load's, else x) and the widest extent across it (warp_rbc.measures.pull_diameters_um)
HISTORY_COLUMNS = ["step", "time_s", "major_axis_um", "minor_axis_um", "z_extent_um", "volume_um3", "residual",
                   "retraces", "pressure_Pa", "elastic_energy_pN_um", "mode_amplitude", "axial_diameter_um",
                   "transverse_diameter_um"]

FRAMES_PER_SECOND = 24.0
#: radius (µm) of the surface disc the quoted peak traction is averaged over (area π r² ≈ 3.1 µm²)
TRACTION_SMOOTHING_RADIUS_UM = 1.0


def smoothed_traction_Pa(vertices_um: np.ndarray, faces: np.ndarray, vertex_traction_Pa: np.ndarray,
                         radius_um: float = TRACTION_SMOOTHING_RADIUS_UM) -> np.ndarray:
    """(V,) the outward normal traction (Pa) averaged over the surface within ``radius_um`` of each
    vertex: Σ_j T_j A_j / Σ_j A_j over the vertices j closer than the radius (T_j A_j is the
    normal force on vertex j, A_j its barycentric area), i.e. the normal force on the disc over its
    area. At the shipped ray counts a single vertex gets a few rays, so the per-vertex maximum is
    ray-sampling noise; the disc holds hundreds of rays."""
    from scipy.spatial import cKDTree

    from .geometry import vertex_normals_areas

    x = np.asarray(vertices_um, dtype=float)
    t = np.asarray(vertex_traction_Pa, dtype=float)
    _, area = vertex_normals_areas(x, np.asarray(faces))
    pairs = cKDTree(x).query_pairs(radius_um, output_type="ndarray")  # i < j within the radius
    n = len(x)
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])  # both ways, and each vertex itself
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    force = t * area
    return np.bincount(i, weights=force[j], minlength=n) / np.bincount(i, weights=area[j], minlength=n)


class Recorder:
    """History rows (every ``output.frame_every`` steps — in physical time every frame_every ×
    the shortest step taken, :meth:`_row_due` — and whenever forced) and, when
    ``output.usd``, one USD frame per row. USD time code = the row's index (equilibrium runs) or
    physical time × ``FRAMES_PER_SECOND`` × ``output.slow_motion`` (time-resolved runs; the stage
    has ``timeCodesPerSecond`` = ``FRAMES_PER_SECOND``, so a viewer plays one simulated second in
    ``slow_motion`` seconds). ``partial_summary()`` gives the run's summary keys while it runs;
    ``beams_at(time_s)`` the beams of the schedule at a time (USD beam samples)."""

    def __init__(self, scene, faces: np.ndarray, out_dir: Path | None, physical_time: bool, quiet: bool,
                 version: str, partial_summary=None, traction_range_Pa=None, schedule=None,
                 force_tolerance: float | None = None, iteration_of=None, extents=None):
        #: the shape measure of each row: ``extents(x)`` → the dict of warp_rbc.measures.extents_um
        #: (with the pull diameters); the smooth fit by default
        self.extents = extents or measures.smooth_extents_um
        self.out = out_dir
        self.faces = faces
        self.physical_time = physical_time
        self.frame_every = scene.output.frame_every
        self.checkpoint_every = scene.output.checkpoint_every
        self.codes_per_sim_second = FRAMES_PER_SECOND * scene.output.slow_motion
        self.history: dict[str, list] = {k: [] for k in HISTORY_COLUMNS}
        tolerance = scene.solver.force_tolerance if force_tolerance is None else force_tolerance
        duration = scene.solver.duration_s if physical_time and scene.solver.duration_s > 0 else None
        self.progress = Progress(scene.solver.max_steps, quiet=quiet, tolerance=tolerance, duration_s=duration)
        self.partial_summary = partial_summary
        self.iteration_of = iteration_of  # () -> the iterative loop's iteration (None: not iterative)
        self.version = version
        self.scene = scene
        self._last_step: int | None = None
        self._last_time_s = 0.0
        #: (step, time) of the last call, the shortest step between calls (physical time)
        self._seen: tuple[int, float] | None = None
        self._dt_min: float | None = None
        self.usd = None
        if out_dir is not None and scene.output.usd:
            from .usd_export import UsdRecorder

            self.usd = UsdRecorder(out_dir / "cell.usdc", faces, scene.beams, scene.to_dict(), version,
                                   time_codes_per_second=FRAMES_PER_SECOND, frames_per_second=FRAMES_PER_SECOND,
                                   traction_range_Pa=traction_range_Pa)
            if schedule is not None and physical_time:
                self.usd.set_beam_schedule(schedule, self.codes_per_sim_second)
        self.files = None
        if out_dir is not None:  # the three files of a checkpoint, switched together
            self.files = CheckpointFiles(out_dir, ["history.csv"] + (["cell.usdc"] if self.usd is not None else [])
                                         + ["summary.json"])

    @property
    def rows(self) -> int:
        return len(self.history["step"])

    def time_code(self, state) -> float:
        return state.time_s * self.codes_per_sim_second if self.physical_time else float(self.rows - 1)

    def row(self, state, x: np.ndarray, residual: float, energy: float, retraces: int, pressure_Pa,
            traction_Pa=None, force: bool = False, mode_amplitude: float | None = None) -> dict | None:
        """Record the state if ``frame_every`` steps have passed since the last row (or ``force``);
        returns the row's extents when it recorded."""
        if self._last_step is not None and state.step == self._last_step:
            return None
        if not force and self._last_step is not None and not self._row_due(state):
            return None
        ext = self.extents(x)
        values = [state.step, state.time_s if self.physical_time else np.nan, ext["major_axis_um"],
                  ext["minor_axis_um"], ext["z_extent_um"], measures.volume_um3(x, self.faces), residual, retraces,
                  pressure_Pa, energy, mode_amplitude, ext.get("axial_diameter_um"),
                  ext.get("transverse_diameter_um")]
        with deferred_signals():  # a row and its USD frame, or neither
            for k, v in zip(HISTORY_COLUMNS, values):
                self.history[k].append(np.nan if v is None else v)
            self._last_step, self._last_time_s = state.step, state.time_s
            if self.usd is not None:
                self.usd.add_frame(self.time_code(state), x, traction_Pa)
        if self.rows % self.checkpoint_every == 0:
            self.checkpoint()
        self.progress.update(state.step, residual, ext["major_axis_um"],
                             time_s=state.time_s if self.physical_time else None,
                             iteration=self.iteration_of() if self.iteration_of is not None else None)
        return ext

    def _row_due(self, state) -> bool:
        """``frame_every`` steps since the last row; in physical time, ``frame_every`` × the
        shortest step met so far (s) since it — the same rows in a run of one step length, and
        the same cadence in simulated time once the step grows (the viscous step's recovery
        stride, docs/physics.md §9.3), so a recovery curve stays as finely resolved."""
        if self._seen is not None and state.step > self._seen[0]:
            dt = (state.time_s - self._seen[1]) / (state.step - self._seen[0])
            self._dt_min = dt if self._dt_min is None else min(self._dt_min, dt)
        self._seen = (state.step, state.time_s)
        if not self.physical_time or self._dt_min is None:
            return state.step - self._last_step >= self.frame_every
        return state.time_s - self._last_time_s >= self.frame_every * self._dt_min * (1.0 - 1e-6)

    def last_row(self) -> dict:
        return {k: (self.history[k][-1] if self.history[k] else None) for k in HISTORY_COLUMNS}

    def bookkeeping(self) -> dict:
        """What summary.json says of the files beside it: rows, USD frames, the last time code."""
        usd = self.usd
        return {"history_rows": self.rows, "usd_frames": len(usd.time_codes) if usd is not None else 0,
                "last_time_code": usd.time_codes[-1] if usd is not None and usd.time_codes else None}

    def interim_summary(self, stopped: str | None = None) -> dict:
        """summary.json while the run goes on (or after it stopped early): ``"partial": true``, the
        last recorded row, why it stopped (None: still running)."""
        last = self.last_row()
        out = {"partial": True, "stopped": stopped, "steps": last["step"],
               "sim_time_s": last["time_s"] if self.physical_time else None,
               **{k: last[k] for k in ("major_axis_um", "minor_axis_um", "z_extent_um", "volume_um3", "residual",
                                       "retraces")},
               **self.bookkeeping()}
        if self.partial_summary is not None:
            out.update(self.partial_summary())
        out.update({"warp_rbc_version": self.version, "scene": self.scene.to_dict()})
        return out

    def checkpoint(self, summary: dict | None = None, stopped: str | None = None) -> None:
        """history.csv, cell.usdc and summary.json (``summary``, else the interim one) together."""
        if self.out is None:
            return
        summary = summary if summary is not None else self.interim_summary(stopped)
        rows = list(zip(*[self.history[k] for k in HISTORY_COLUMNS]))
        items = [("history.csv", text_writer(csv_text(HISTORY_COLUMNS, rows)))]
        if self.usd is not None:
            items.append(("cell.usdc", self.usd.writer()))
        items.append(("summary.json", text_writer(json_text(summary))))
        self.files.write(items)

    def finish(self) -> None:
        """The checkpoint's files as regular files (at the end, on an interrupt or an instability)."""
        if self.files is not None:
            self.files.finish()

    def stop(self, stopped: str) -> None:
        """A run cut short (``stopped`` says why): the progress closed, a last checkpoint that
        says so, its files made regular."""
        self.progress.close()
        self.checkpoint(stopped=stopped)
        self.finish()

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in self.history.items()}
