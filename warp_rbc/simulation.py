"""A run: the Model and State of a scene, its force terms and constraints, a solver, the Control
of what changes in time, the coupling of ``solver.mode`` (warp_rbc.coupling), and the outputs
(summary.json, history.csv, cell.usdc, scene.toml, a PNG of the history)."""

from __future__ import annotations

import contextlib
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import measures
from .build import build_constraint_list, build_solver, build_terms
from .control import Control
from .coupling import Stepper, coupling_class
from .errors import InstabilityError
from .interrupts import raise_pending
from .io import OutputFolder, write_resolved_scene
from .launches import counting_launches
from .model import Model
from .optical_term import OpticalTerm
from .recorder import Recorder
from .scene import Scene, check_scene
from .summary import run_summary
from .term import Term


@dataclass
class RunResult:
    summary: dict
    history: dict[str, np.ndarray] = field(default_factory=dict)


class Simulation:
    """A scene's simulation: the membrane under its loads and, when the scene has beams, the
    radiation stress, coupled as ``solver.mode`` says. ``add_term`` takes further force terms
    (:class:`warp_rbc.term.Term`); they enter the solver's stability estimate."""

    def __init__(self, scene: Scene, device: str = "cpu", base_dir: str | Path | None = None,
                 precision: str = "float64"):
        self.scene = scene
        self.base_dir = Path(base_dir) if base_dir is not None else (
            Path(scene.source).parent if scene.source and not scene.source.startswith("<") else None)
        self.device = device
        check_scene(scene, self.base_dir)  # what a run needs (the command line has checked it already)
        self.model = Model.from_scene(scene, device=device, base_dir=self.base_dir, precision=precision)
        if scene.membrane.bending_modulus_pN_um == 0:
            warnings.warn("membrane.bending_modulus_pN_um = 0: without bending the result depends on the mesh "
                          "resolution (docs/physics.md §8)", stacklevel=2)
        self.mode = scene.coupling_mode
        #: the smooth spherical-harmonic extents only where they apply (decided on the rest shape,
        #: docs/physics.md §11), else the vertex extents; the diameters along the pull axis beside them
        self.smooth_measure = measures.smooth_fit_applies(self.model.rest_vertices_um, self.model.faces)
        self.pull_axis = scene.pull_axis
        self.control = Control.of_scene(scene)
        self.terms: list[Term] = build_terms(self.model, scene.source)
        self.constraints = build_constraint_list(self.model)
        self.optics: OpticalTerm | None = OpticalTerm(self.model, scene, device) if scene.beams else None
        self.state = self.model.state()
        self.coupling = coupling_class(self.mode)(self)
        self.extra_terms: list[Term] = [self.optics] if self.optics is not None and self.coupling.traces_in_step else []
        self.stiffness = None
        self.solver = self._build_solver()
        self._stepper: Stepper | None = None
        self._rec: Recorder | None = None
        self.launches: dict = {}

    # ---- API
    @property
    def vertices(self) -> np.ndarray:
        return self.state.vertices_um()

    @property
    def faces(self) -> np.ndarray:
        return self.model.faces

    def optical_forces(self) -> np.ndarray:
        """(V, 3) optical vertex forces (pN) on the current shape (zeros for a scene without beams);
        the load a running simulation holds is not changed."""
        if self.optics is None:
            return np.zeros((self.model.n_vertices, 3))
        return self.optics.tracer.trace(self.vertices).vertex_force_pN

    def add_term(self, term: Term) -> None:
        """A further force term; the solver is built anew, with the term in its stability estimate."""
        self.extra_terms.append(term)
        self.solver = self._build_solver()
        self._stepper = None

    @property
    def all_terms(self) -> list[Term]:
        return self.terms + self.extra_terms

    def _build_solver(self):
        """The solver over all terms (None for a coupling that integrates nothing)."""
        if not self.coupling.integrates:
            return None
        solver, self.stiffness = build_solver(self.model, self.all_terms, self.constraints, self.scene.solver,
                                              self.scene.constraints.mode == "trap", self.scene.source)
        return solver

    @property
    def stepper(self) -> Stepper:
        if self._stepper is None or self._stepper.terms != self.all_terms:
            self._stepper = Stepper(self.model, self.all_terms, self.constraints, self.solver, self.control,
                                    self.coupling.check_every)
        return self._stepper

    @property
    def physical_time(self) -> bool:
        return self.solver is not None and self.solver.physical_time

    @property
    def retraces(self) -> int:
        return self.optics.retraces if self.optics is not None else 0

    def extents(self, x: np.ndarray) -> dict:
        """The shape measures of positions ``x`` (µm): warp_rbc.measures.extents_um with the run's
        choice of measure, and the axial and transverse diameters along the pull axis."""
        return {**measures.extents_um(x, self.smooth_measure), **measures.pull_diameters_um(x, self.pull_axis)}

    def record(self, x: np.ndarray, residual: float, energy: float, force: bool = False):
        """A history row (and USD frame) of the current state; the smooth-fit extents when recorded.
        A safe point for an interrupt whose first raise was dropped (warp_rbc.interrupts)."""
        raise_pending()
        last = self.optics.last if self.optics is not None else None
        return self._rec.row(self.state, x, residual, energy, self.retraces, self.stepper.pressure_Pa(self.state),
                             last.vertex_traction_Pa if last else None, force=force,
                             mode_amplitude=self.coupling.mode_amplitude(x))

    # ---- the run
    def run(self, out_dir: str | Path | None = None, quiet: bool = False) -> RunResult:
        """Run the scene's coupling to its end; write the outputs into ``out_dir`` when given.

        The folder is held for this run alone (warp_rbc.io.OutputFolder: a second live run into
        it is refused; an earlier run's outputs are removed first). history.csv, cell.usdc and
        summary.json are switched together at every checkpoint (warp_rbc.io.CheckpointFiles;
        summary.json ``"partial": true`` until the end), and once more on an interrupt or an
        InstabilityError with ``"stopped"`` saying why, so the three always describe the same
        last step."""
        from . import __version__

        scene, model = self.scene, self.model
        out = Path(out_dir) if out_dir is not None else None
        with contextlib.ExitStack() as hold:
            if out is not None:
                hold.enter_context(OutputFolder(out, "run"))
                write_resolved_scene(out, scene)
            t0 = time.perf_counter()
            rest = self.extents(model.rest_vertices_um)

            def partial() -> dict:
                return {"mode": self.mode, "converged": False, "wall_time_s": time.perf_counter() - t0,
                        "mesh_vertices": model.n_vertices, "mesh_faces": model.n_faces,
                        "initial_diameter_um": rest["major_axis_um"]}

            schedule = self.coupling.schedule
            rec = self._rec = Recorder(scene, model.faces, out, self.physical_time, quiet, __version__,
                                       partial_summary=partial, traction_range_Pa="run",
                                       schedule=schedule.beams if schedule is not None else None,
                                       iteration_of=(lambda: self.coupling.iterations + 1)
                                       if self.mode == "iterative" else None, extents=self.extents)
            with counting_launches() as launches:
                try:
                    info = self.coupling.run()
                except InstabilityError as exc:
                    rec.stop(f"instability: {exc}")
                    raise
                except KeyboardInterrupt:
                    rec.stop("interrupted")
                    raise
                except OSError:  # an output could not be written: the last checkpoint stays, made regular
                    with contextlib.suppress(OSError):
                        rec.finish()
                    raise
            self.launches = launches
            x = self.state.vertices_um()
            energy = self.stepper.elastic_energy(self.state)
            final_ext = self.record(x, info.residual, energy, force=True) or self.extents(x)
            rec.progress.close(None if quiet else f"{'converged' if info.converged else 'not converged'} after "
                                                  f"{self.state.step} steps, {self.retraces} retraces, "
                                                  f"residual {info.residual:.3e}"
                                                  + ("" if info.converged else f" ({info.stopped})"))
            summary = run_summary(self, rest, final_ext, x, info, time.perf_counter() - t0, energy, __version__)
            hist = rec.arrays()
            self.coupling.finish(summary, hist, out)
            summary.update(rec.bookkeeping())
            if out is not None:
                rec.checkpoint(summary=summary)
                rec.finish()
                if scene.output.plots:
                    from .render import run_figures

                    run_figures(out, self, hist, x, rec.usd.traction_range_Pa if rec.usd is not None else None)
            return RunResult(summary=summary, history=hist)
