"""A run: the Model and State of a scene, its force terms and constraints, a solver, and the
outputs of DESIGN.md (summary.json, history.csv, scene.toml, a PNG of the history).

Force assembly is an explicit list of term objects, each with ``apply(state)`` adding into
``state.f`` (elastic ▸ bending ▸ volume ▸ loads ▸ ``extra_terms``), then the constraints'
force projections, then the solver's integration, then the constraints' state projections.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from . import measures
from .bending import BendingTerm
from .constraints import Constraint, build_constraints
from .elastic import build_elastic_terms
from .errors import InstabilityError, SceneError
from .integrate import StiffnessEstimate, Solver, estimate_stiffness, make_solver
from .io import atomic_write, atomic_write_csv, atomic_write_json, write_resolved_scene
from .kernels import integrate as KI
from .loads import build_load_terms
from .model import Model, State, Term
from .progress import Progress
from .scene import Scene
from .volume import VolumeConstraint, VolumePenaltyTerm, build_volume, volume_um3

HISTORY_COLUMNS = ["step", "time_s", "major_axis_um", "minor_axis_um", "z_extent_um", "volume_um3", "residual",
                   "retraces", "pressure_Pa", "elastic_energy_pN_um"]
#: a run stops as unstable when the elastic energy exceeds this × Eh × A0 (≈ 100 % strain everywhere)
ENERGY_RUNAWAY_FACTOR = 1.0
CHECK_EVERY = 20


def build_terms(model: Model, source: str = "<scene>") -> list[Term]:
    """The force terms a scene asks for (only those): elastic, bending if κ > 0, volume penalty,
    prescribed loads."""
    terms = build_elastic_terms(model)
    if model.membrane.bending_modulus_pN_um > 0:
        terms.append(BendingTerm(model, model.membrane.bending_modulus_pN_um))
    vol_terms, _ = build_volume(model)
    terms += vol_terms
    terms += build_load_terms(model, source)
    return terms


def build_constraint_list(model: Model) -> list[Constraint]:
    """Volume constraint first (its pressure is computed from the full force), then kinematics."""
    _, vol_constraints = build_volume(model)
    return vol_constraints + build_constraints(model)


@dataclass
class RelaxInfo:
    converged: bool
    steps: int
    residual: float
    shape_change: float
    wall_time_s: float


class Stepper:
    """One step = zero f → terms → constraint force projections → solver → state projections."""

    def __init__(self, model: Model, terms: list[Term], constraints: list[Constraint], solver: Solver,
                 check_every: int = CHECK_EVERY):
        self.model = model
        self.terms = terms
        self.constraints = constraints
        self.solver = solver
        self.check_every = int(check_every)
        self._health = wp.zeros(2, dtype=wp.int32, device=model.device)
        self._ke = wp.zeros(1, dtype=wp.float64, device=model.device)

    def assemble(self, state: State) -> None:
        state.f.zero_()
        for t in self.terms:
            t.apply(state)
        for c in self.constraints:
            c.project_force(state)

    def step(self, state: State) -> None:
        self.assemble(state)
        self.solver.step(state)
        for c in self.constraints:
            c.project_state(state)

    # ---- measures of a state
    def residual(self, state: State) -> float:
        return measures.force_residual(state.forces_pN(), self.model.membrane.Eh_uN_per_m, self.model.mean_edge_um)

    def elastic_energy(self, state: State) -> float:
        """Σ of the conservative terms' energies (pN·µm)."""
        return float(sum(e for e in (t.energy(state) for t in self.terms) if e is not None))

    def kinetic_energy(self, state: State) -> float:
        self._ke.zero_()
        wp.launch(KI.kinetic_energy, self.model.n_vertices, inputs=[state.v, self.model.mass, self._ke],
                  device=self.model.device)
        return float(self._ke.numpy()[0])

    def pressure_Pa(self, state: State) -> float | None:
        for c in self.constraints:
            if isinstance(c, VolumeConstraint):
                return c.pressure_Pa(state)
        for t in self.terms:
            if isinstance(t, VolumePenaltyTerm):
                return t.pressure_Pa(state)
        return None

    def check_health(self, state: State) -> float:
        """Raise InstabilityError on NaN, inverted triangles or runaway energy; returns the energy."""
        m = self.model
        t_s = state.time_s if self.solver.physical_time else None
        self._health.zero_()
        wp.launch(KI.face_health, m.n_faces, inputs=[state.x, m.faces, m.face_rest_normal, self._health],
                  device=m.device)
        inverted, nonfinite = (int(c) for c in self._health.numpy())
        if nonfinite:
            raise InstabilityError(state.step, t_s, f"non-finite positions (NaN or inf) on {nonfinite} faces")
        if inverted:
            raise InstabilityError(state.step, t_s, f"{inverted} inverted triangles")
        energy = self.elastic_energy(state)
        cap = ENERGY_RUNAWAY_FACTOR * m.membrane.Eh_uN_per_m * m.area0_um2
        if not np.isfinite(energy) or energy > cap:
            raise InstabilityError(state.step, t_s, f"runaway elastic energy {energy:.4g} pN·µm "
                                                    f"(> {cap:.4g} = Eh × rest area)")
        return energy

    def relax(self, state: State, max_steps: int, force_tolerance: float, shape_tolerance: float,
              on_check=None) -> RelaxInfo:
        """Step until residual < force_tolerance and the relative change of the vertex extents
        between checks < shape_tolerance (checked every ``check_every`` steps), or max_steps."""
        t0 = time.perf_counter()
        for c in self.constraints:
            c.refresh(state)
        prev = measures.vertex_extents_um(state.vertices_um())
        done, res, change, converged = 0, float("inf"), float("inf"), False
        while done < max_steps:
            n = min(self.check_every, max_steps - done)
            for _ in range(n):
                self.step(state)
            done += n
            energy = self.check_health(state)
            x = state.vertices_um()
            res = self.residual(state)
            ext = measures.vertex_extents_um(x)
            change = float(np.max(np.abs(ext - prev)) / np.max(ext))
            prev = ext
            if on_check is not None:
                on_check(state, res, energy, x)
            if res < force_tolerance and change < shape_tolerance:
                converged = True
                break
        return RelaxInfo(converged, done, res, change, time.perf_counter() - t0)


@dataclass
class RunResult:
    summary: dict
    history: dict[str, np.ndarray] = field(default_factory=dict)


class Simulation:
    """A scene's membrane simulation. ``extra_terms`` (or :meth:`add_term`) takes further force
    terms (objects with ``apply(state)``), e.g. the optical traction."""

    def __init__(self, scene: Scene, device: str = "cpu", base_dir: str | Path | None = None,
                 precision: str = "float64"):
        if scene.beams:
            raise NotImplementedError("optical coupling")
        self.scene = scene
        self.base_dir = Path(base_dir) if base_dir is not None else (
            Path(scene.source).parent if scene.source and not scene.source.startswith("<") else None)
        self.device = device
        self.model = Model.from_scene(scene, device=device, base_dir=self.base_dir, precision=precision)
        m = scene.membrane
        if m.bending_modulus_pN_um == 0:
            warnings.warn("membrane.bending_modulus_pN_um = 0: without bending the result depends on the mesh "
                          "resolution (PHYSICS.md §8)", stacklevel=2)
        if m.viscosity_pN_s_per_um > 0 and scene.solver.integrator != "fire":
            raise SceneError(scene.source, "membrane.viscosity_pN_s_per_um",
                             "membrane viscosity with a time-resolved integrator is not available yet",
                             "0, or integrator = \"fire\" (equilibrium does not depend on it)")
        self.terms: list[Term] = build_terms(self.model, scene.source)
        self.extra_terms: list[Term] = []
        self.constraints = build_constraint_list(self.model)
        self.stiffness: StiffnessEstimate = estimate_stiffness(self.model, self.terms)
        self.solver = make_solver(self.model, scene.solver.integrator, scene.solver.dt_s, self.stiffness,
                                  source=scene.source)
        self.state = State(self.model)
        self._stepper: Stepper | None = None

    # ---- API of DESIGN.md
    @property
    def vertices(self) -> np.ndarray:
        return self.state.vertices_um()

    @property
    def faces(self) -> np.ndarray:
        return self.model.faces_np

    def add_term(self, term: Term) -> None:
        self.extra_terms.append(term)
        self._stepper = None

    @property
    def all_terms(self) -> list[Term]:
        return self.terms + self.extra_terms

    @property
    def stepper(self) -> Stepper:
        if self._stepper is None or self._stepper.terms != self.all_terms:
            self._stepper = Stepper(self.model, self.all_terms, self.constraints, self.solver)
        return self._stepper

    def run(self, out_dir: str | Path | None = None, quiet: bool = False) -> RunResult:
        """Relax to equilibrium (or max_steps) under the scene's loads; write the outputs into
        ``out_dir`` (each file atomically) when given."""
        scene, model, stepper, state = self.scene, self.model, self.stepper, self.state
        out = Path(out_dir) if out_dir is not None else None
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            write_resolved_scene(out, scene)
        t0 = time.perf_counter()
        rest = measures.smooth_extents_um(model.rest_vertices_um)
        history: dict[str, list] = {k: [] for k in HISTORY_COLUMNS}
        progress = Progress(scene.solver.max_steps, quiet=quiet)
        frame_every, checkpoint_every = scene.output.frame_every, scene.output.checkpoint_every
        last = {"row_step": -10**18, "rows": 0}

        def record(st: State, res: float, energy: float, x: np.ndarray, force: bool = False):
            if not force and st.step - last["row_step"] < frame_every:
                return None
            ext = measures.smooth_extents_um(x)
            row = [st.step, st.time_s if self.solver.physical_time else float("nan"), ext["major_axis_um"],
                   ext["minor_axis_um"], ext["z_extent_um"], measures.volume_um3(x, model.faces_np), res, 0,
                   stepper.pressure_Pa(st), energy]
            for k, val in zip(HISTORY_COLUMNS, row):
                history[k].append(np.nan if val is None else val)
            last["row_step"] = st.step
            last["rows"] += 1
            if out is not None and last["rows"] % checkpoint_every == 0:
                self._write_history(out, history)
            return ext

        def on_check(st, res, energy, x):
            ext = record(st, res, energy, x)
            progress.update(st.step, res, None if ext is None else ext["major_axis_um"])

        x0 = state.vertices_um()
        stepper.assemble(state)
        record(state, stepper.residual(state), stepper.elastic_energy(state), x0, force=True)
        try:
            info = stepper.relax(state, scene.solver.max_steps, scene.solver.force_tolerance,
                                 scene.solver.shape_tolerance, on_check=on_check)
        except InstabilityError:
            progress.close()
            if out is not None:
                self._write_history(out, history)
            raise
        x = state.vertices_um()
        energy = stepper.elastic_energy(state)
        if last["row_step"] != state.step:
            final_ext = record(state, info.residual, energy, x, force=True)
        else:
            final_ext = measures.smooth_extents_um(x)
        progress.close(None if quiet else f"{'converged' if info.converged else 'stopped'} after {info.steps} "
                                          f"steps, residual {info.residual:.3e}")
        wall = time.perf_counter() - t0
        summary = self._summary(rest, final_ext, x, info, wall, energy)
        hist = {k: np.asarray(v, dtype=float) for k, v in history.items()}
        if out is not None:
            self._write_history(out, history)
            atomic_write_json(out / "summary.json", summary)
            if scene.output.plots:
                self._write_plot(out / "history.png", hist)
        return RunResult(summary=summary, history=hist)

    # ---- outputs
    def _summary(self, rest: dict, ext: dict, x: np.ndarray, info: RelaxInfo, wall: float, energy: float) -> dict:
        from . import __version__

        scene, model = self.scene, self.model
        vol = measures.volume_um3(x, model.faces_np)
        area = measures.area_um2(x, model.faces_np)
        d0 = rest["major_axis_um"]
        terms = [t.name for t in self.all_terms] + [c.name for c in self.constraints]
        return {
            "major_axis_um": ext["major_axis_um"], "minor_axis_um": ext["minor_axis_um"],
            "z_extent_um": ext["z_extent_um"],
            "major_axis_vertices_um": ext["major_axis_vertices_um"],
            "minor_axis_vertices_um": ext["minor_axis_vertices_um"],
            "z_extent_vertices_um": ext["z_extent_vertices_um"],
            "initial_diameter_um": d0, "deformation_percent": 100.0 * (ext["major_axis_um"] / d0 - 1.0),
            "volume_um3": vol, "volume_change_rel": vol / model.volume0_um3 - 1.0,
            "area_change_rel": area / model.area0_um2 - 1.0,
            "pressure_Pa": self.stepper.pressure_Pa(self.state),
            "net_optical_force_pN": [0.0, 0.0, 0.0], "untraced_power_fraction": 0.0,
            "mode": scene.solver.mode, "converged": bool(info.converged), "steps": int(self.state.step),
            "retraces": 0, "residual": info.residual, "shape_change": info.shape_change,
            "sim_time_s": self.state.time_s if self.solver.physical_time else None,
            "wall_time_s": wall, "mesh_vertices": model.n_vertices, "mesh_faces": model.n_faces,
            "rays_per_beam": 0, "integrator": self.solver.name, "dt_s": self.solver.dt0_s,
            "dt_limit_s": self.solver.limit_s, "elastic_energy_pN_um": energy, "fit_rms_um": ext["fit_rms_um"],
            "precision": model.precision, "terms": terms,
            "term_details": [t.describe() for t in self.all_terms] + [c.describe() for c in self.constraints],
            "warp_rbc_version": __version__, "scene": scene.to_dict(),
        }

    @staticmethod
    def _write_history(out: Path, history: dict) -> None:
        rows = zip(*[history[k] for k in HISTORY_COLUMNS])
        atomic_write_csv(out / "history.csv", HISTORY_COLUMNS, rows)

    @staticmethod
    def _write_plot(path: Path, hist: dict) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
        ax1.plot(hist["step"], hist["major_axis_um"], "o-", ms=3)
        ax1.set_ylabel("major axis (µm)")
        ax2.semilogy(hist["step"], np.maximum(hist["residual"], 1e-300), "o-", ms=3)
        ax2.set_ylabel("residual")
        ax2.set_xlabel("step")
        fig.tight_layout()
        atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=100))
        plt.close(fig)
