"""A run: the Model and State of a scene, its force terms (the optics among them) and
constraints, a solver, the coupling modes of DESIGN.md, and the outputs (summary.json,
history.csv, cell.usdc, scene.toml, a PNG of the history).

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
from .analytic import AnalyticResponse, sphere_response
from .bending import BendingTerm
from .constraints import Constraint, RigidMotionConstraint, build_constraints
from .elastic import build_elastic_terms
from .errors import InstabilityError, SceneError
from .integrate import Solver, StiffnessEstimate, estimate_stiffness, make_solver
from .io import atomic_write, atomic_write_json, write_resolved_scene
from .kernels import integrate as KI
from .loads import PointLoadTerm, TractionLoadTerm, build_load_terms
from .model import Model, State, Term, counting_launches, launches_by_term
from .optics import PN_PER_MW, OpticalTerm
from .recorder import HISTORY_COLUMNS, Recorder  # noqa: F401 (HISTORY_COLUMNS: the history contract)
from .scene import Scene, beams_of_trap
from .timeline import BeamTimeline
from .viscous import ViscousSolver
from .volume import VolumeConstraint, VolumePenaltyTerm, build_volume

#: degree of the spherical-harmonic expansion in the analytic mode (capped by the mesh)
ANALYTIC_DEGREE = 40
#: retraces of the iterative mode before it gives up, and the share of max_steps one relaxation gets
MAX_ITERATIONS = 50
ITERATION_SHARE = 40
#: a run stops as unstable when the elastic energy exceeds this × Eh × A0 (≈ 100 % strain everywhere)
ENERGY_RUNAWAY_FACTOR = 1.0
CHECK_EVERY = 20
#: rigid shift (µm) of the finite differences that measure the trap stiffness of a floating cell
TRAP_PROBE_UM = 0.05
PHYSICAL_INTEGRATORS = ("damped", "overdamped")
#: a recovery is fitted once its excursion is below this fraction of the initial one: large
#: excursions recover faster or slower than τ where the membrane and bending are nonlinear
RECOVERY_FIT_FRACTION = float(np.exp(-2.0))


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
    """Volume constraint first (its pressure is computed from the full force, with its gradient
    restricted to the kinematics' directions), then the kinematics."""
    _, vol_constraints = build_volume(model)
    kinematic = build_constraints(model)
    for c in vol_constraints:
        c.others = kinematic
    return vol_constraints + kinematic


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
              on_check=None, retrace=None, chunk=None) -> RelaxInfo:
        """Step until residual < force_tolerance and the relative change of the vertex extents
        between checks < shape_tolerance (checked every ``check_every`` steps), or max_steps.
        ``retrace(state, x, settled)``, when given, is asked at every check whether it renewed a
        load (the optics): a run that would have settled goes on while it says so. ``chunk(state)``,
        when given, caps the steps to the next check (a schedule's next event)."""
        t0 = time.perf_counter()
        for c in self.constraints:
            c.refresh(state)
        prev = measures.vertex_extents_um(state.vertices_um())
        done, res, change, converged = 0, float("inf"), float("inf"), False
        while done < max_steps:
            n = min(self.check_every, max_steps - done)
            if chunk is not None:
                n = max(1, min(n, chunk(state)))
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
            settled = res < force_tolerance and change < shape_tolerance
            if retrace is not None and retrace(state, x, settled):
                continue
            if settled:
                converged = True
                break
        return RelaxInfo(converged, done, res, change, time.perf_counter() - t0)


@dataclass
class RunResult:
    summary: dict
    history: dict[str, np.ndarray] = field(default_factory=dict)


class Simulation:
    """A scene's simulation: the membrane under its loads and, when the scene has beams, the
    radiation stress, coupled as ``solver.mode`` says (DESIGN.md): ``analytic`` (membrane theory
    of the sphere), ``static`` (dead optical load of the rest shape), ``iterative`` (the paper's
    loop: equilibrium, retrace on the deformed mesh, repeat) or ``dynamic`` (retraced while the
    mesh moves). ``add_term`` takes further force terms (objects with ``apply(state)``)."""

    def __init__(self, scene: Scene, device: str = "cpu", base_dir: str | Path | None = None,
                 precision: str = "float64"):
        self.scene = scene
        self.base_dir = Path(base_dir) if base_dir is not None else (
            Path(scene.source).parent if scene.source and not scene.source.startswith("<") else None)
        self.device = device
        self.model = Model.from_scene(scene, device=device, base_dir=self.base_dir, precision=precision)
        m = scene.membrane
        if m.bending_modulus_pN_um == 0:
            warnings.warn("membrane.bending_modulus_pN_um = 0: without bending the result depends on the mesh "
                          "resolution (PHYSICS.md §8)", stacklevel=2)
        self.mode = scene.solver.mode if scene.beams else "equilibrium"
        self.floating = scene.constraints.mode == "trap"
        self.timeline = BeamTimeline.of_trap(scene.trap, scene.source) if scene.trap and scene.trap.timeline else None
        self._check_time_resolved(scene)
        if self.mode == "analytic" and scene.cell.shape != "sphere":
            raise SceneError(scene.source, "solver.mode", "analytic mode is the membrane theory of a sphere",
                             'cell.shape = "sphere", or another mode')
        self.terms: list[Term] = build_terms(self.model, scene.source)
        self.extra_terms: list[Term] = []
        self.optics: OpticalTerm | None = OpticalTerm(self.model, scene, device) if scene.beams else None
        if self.optics is not None and self.mode != "analytic":
            self.extra_terms.append(self.optics)
        self.constraints = build_constraint_list(self.model)
        # membrane theory integrates nothing: no stiffness estimate, no solver
        self.stiffness: StiffnessEstimate | None = None
        self.solver: Solver | None = None
        integrator = scene.solver.integrator
        if self.mode != "analytic" and integrator in PHYSICAL_INTEGRATORS and (
                m.viscosity_pN_s_per_um > 0 or self.floating):
            volume = next((c for c in self.constraints if isinstance(c, VolumeConstraint)), None)
            self.solver = ViscousSolver(self.model, self.terms, integrator, scene.solver.dt_s, scene.source,
                                        mass_scale=scene.solver.mass_scale, volume=volume)
            self.solver.post_constraints = [c for c in self.constraints if isinstance(c, RigidMotionConstraint)]
        elif self.mode != "analytic":
            self.stiffness = estimate_stiffness(self.model, self.terms)
            self.solver = make_solver(self.model, integrator, scene.solver.dt_s, self.stiffness,
                                      source=scene.source)
        self.state = State(self.model)
        self.check_every = min(CHECK_EVERY, scene.solver.retrace_every) if self.mode == "dynamic" else CHECK_EVERY
        self.analytic: AnalyticResponse | None = None
        self.iterations = 0
        self.iteration_extents: list[dict] = []  # smooth-fit extents of each equilibrium of the iterative mode
        self._stepper: Stepper | None = None
        self._beam_values: tuple | None = None  # (separation_um, power_mW) the optics hold now
        self.trap_stiffness_pN_per_um = np.zeros((3, 3))

    @staticmethod
    def _check_time_resolved(scene: Scene) -> None:
        """A floating cell and a beam schedule need physical time with the light retraced."""
        sv, src = scene.solver, scene.source
        physical = sv.mode == "dynamic" and sv.integrator in PHYSICAL_INTEGRATORS
        if scene.constraints.mode == "trap":
            if not scene.beams:
                raise SceneError(src, "constraints.mode", "a cell floating in the trap needs beams",
                                 'a [trap] or [[beams]], or mode = "poles" | "free"')
            if not physical:
                raise SceneError(src, "constraints.mode", "a floating cell moves in physical time under the light "
                                 f"retraced on its moving surface (solver mode {sv.mode!r}, integrator {sv.integrator!r})",
                                 'solver.mode = "dynamic" with integrator = "damped" | "overdamped"')
            if scene.medium.viscosity_mPa_s <= 0:
                raise SceneError(src, "medium.viscosity_mPa_s", "a floating cell needs the medium's Stokes drag",
                                 "a viscosity > 0")
        if scene.trap is not None and scene.trap.timeline and not physical:
            raise SceneError(src, "trap.timeline", f"a beam schedule runs in physical time (solver mode {sv.mode!r}, "
                             f"integrator {sv.integrator!r})",
                             'solver.mode = "dynamic" with integrator = "damped" | "overdamped"')

    # ---- API of DESIGN.md
    @property
    def vertices(self) -> np.ndarray:
        return self.state.vertices_um()

    @property
    def faces(self) -> np.ndarray:
        return self.model.faces_np

    def optical_forces(self) -> np.ndarray:
        """(V, 3) optical vertex forces (pN) on the current shape (zeros for a scene without beams);
        the load a running simulation holds is not changed."""
        if self.optics is None:
            return np.zeros((self.model.n_vertices, 3))
        return self.optics.tracer.trace(self.vertices).vertex_force_pN

    def add_term(self, term: Term) -> None:
        self.extra_terms.append(term)
        self._stepper = None

    @property
    def all_terms(self) -> list[Term]:
        return self.terms + self.extra_terms

    @property
    def stepper(self) -> Stepper:
        if self._stepper is None or self._stepper.terms != self.all_terms:
            self._stepper = Stepper(self.model, self.all_terms, self.constraints, self.solver, self.check_every)
        return self._stepper

    @property
    def physical_time(self) -> bool:
        return self.solver is not None and self.solver.physical_time

    @property
    def retraces(self) -> int:
        return self.optics.retraces if self.optics is not None else 0

    def run(self, out_dir: str | Path | None = None, quiet: bool = False) -> RunResult:
        """Run the scene's mode to equilibrium (or max_steps); write the outputs into ``out_dir``
        (each file atomically, history and USD at every checkpoint) when given."""
        from . import __version__

        scene, model = self.scene, self.model
        out = Path(out_dir) if out_dir is not None else None
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            write_resolved_scene(out, scene)
        t0 = time.perf_counter()
        rest = measures.smooth_extents_um(model.rest_vertices_um)
        rec = Recorder(scene, model.faces_np, out, self.physical_time, quiet, __version__)
        self._rec = rec
        with counting_launches() as launches:
            try:
                if self.mode == "analytic":
                    info = self._run_analytic()
                elif self.mode == "iterative":
                    info = self._run_iterative()
                else:
                    if self.mode in ("static", "dynamic"):
                        followed = self.timeline is not None and self._follow_timeline(self.state)
                        if self.floating and not followed:
                            self._measure_trap(model.rest_vertices_um)
                        # static: the dead load of the rest shape; dynamic: the load of the shape it
                        # starts from (the rest shape, or a warm start's)
                        self._retrace(model.rest_vertices_um if self.mode == "static" else self.state.vertices_um())
                    info = self._relax(dynamic=self.mode == "dynamic")
            except InstabilityError:
                rec.progress.close()
                rec.checkpoint()
                raise
        self.launches = launches
        x = self.state.vertices_um()
        energy = self.stepper.elastic_energy(self.state)
        final_ext = self._record(x, info.residual, energy, force=True) or measures.smooth_extents_um(x)
        rec.progress.close(None if quiet else f"{'converged' if info.converged else 'stopped'} after "
                                              f"{self.state.step} steps, {self.retraces} retraces, "
                                              f"residual {info.residual:.3e}")
        summary = self._summary(rest, final_ext, x, info, time.perf_counter() - t0, energy)
        rec.checkpoint()
        hist = rec.arrays()
        self._relaxation(summary, hist, out)
        if out is not None:
            atomic_write_json(out / "summary.json", summary)
            if scene.output.plots:
                self._write_plot(out / "history.png", hist)
        return RunResult(summary=summary, history=hist)

    # ---- the modes
    def _record(self, x, residual, energy, force=False):
        traction = self.optics.last.vertex_traction_Pa if self.optics is not None and self.optics.last else None
        return self._rec.row(self.state, x, residual, energy, self.retraces, self.stepper.pressure_Pa(self.state),
                             traction, force=force)

    def _retrace(self, x: np.ndarray) -> None:
        """Retrace the light on ``x``; a floating cell's trap spring restarts from there."""
        self.optics.retrace(x)
        if self.floating:
            self.solver.trap_center_um = self.solver.centroid_um(x)

    def _schedule_time_s(self, state: State) -> float:
        """The state's time nudged past round-off, so that a knot reached by stepping counts as passed."""
        return state.time_s + 1e-6 * self.solver.dt0_s

    def _follow_timeline(self, state: State) -> bool:
        """Set the beams the schedule gives at the state's time; True when they changed (a
        floating cell's trap stiffness is measured anew when the separation or power changed)."""
        values = self.timeline.values_at(self._schedule_time_s(state))
        if values == self._beam_values:
            return False
        reshaped = self._beam_values is None or values[:2] != self._beam_values[:2]
        self._beam_values = values
        self.optics.set_beams(beams_of_trap(self.scene.trap, *values))
        if self.floating and reshaped:  # a trap that only moves keeps its stiffness
            self._measure_trap(state.vertices_um())
        return True

    def _measure_trap(self, x: np.ndarray) -> None:
        """K_trap = −∂F/∂c (pN/µm, 3×3): central differences of the net optical force under rigid
        shifts c of the shape by ±TRAP_PROBE_UM (6 traces), for the implicit trap spring."""
        k = np.zeros((3, 3))
        if not self.optics.dark:
            for j in range(3):
                d = np.zeros(3)
                d[j] = TRAP_PROBE_UM
                fp = self.optics.tracer.trace(x + d).net_force_pN
                fm = self.optics.tracer.trace(x - d).net_force_pN
                k[:, j] = -(fp - fm) / (2.0 * TRAP_PROBE_UM)
        self.trap_stiffness_pN_per_um = k
        self.solver.set_trap(k)

    def net_force_rel(self) -> float:
        """|net optical force of the last trace| / (n_medium ΣP/c)."""
        if self.optics is None or self.optics.last is None or self.optics.dark:
            return 0.0
        scale = self.scene.medium.refractive_index * PN_PER_MW * sum(b.power_mW for b in self.optics.tracer.beams)
        return float(np.linalg.norm(self.optics.last.net_force_pN) / scale)

    def _relax(self, dynamic: bool = False, max_steps: int | None = None) -> RelaxInfo:
        """Relax from the current state; ``dynamic``: retrace every ``retrace_every`` steps (or when a
        vertex moved ``retrace_displacement_fraction`` of an edge), and before settling whenever the
        shape moved since the last trace. A beam schedule is followed step-exactly (its knots fall
        on step boundaries) and the run does not settle before its last point; a floating cell
        settles only when the net optical force is below ``net_force_tolerance`` × n_medium ΣP/c."""
        sv, stepper, state = self.scene.solver, self.stepper, self.state
        stepper.assemble(state)
        self._record(state.vertices_um(), stepper.residual(state), stepper.elastic_energy(state), force=True)
        retrace, chunk = None, None
        if dynamic:
            last = {"x": self.state.vertices_um(), "step": self.state.step}
            edge, size = self.model.mean_edge_um, float(np.ptp(self.model.rest_vertices_um, axis=0).max())
            timeline = self.timeline

            def retrace(st, x, settled):
                changed = timeline is not None and self._follow_timeline(st)
                d = x - last["x"]
                if self.floating:  # the trap spring carries the rigid shift between retraces: shape change only
                    d = d - d.mean(axis=0)
                moved = float(np.max(np.linalg.norm(d, axis=1)))
                if changed:
                    due = True
                elif settled:
                    due = moved > sv.shape_tolerance * size or (self.floating and
                                                                self.net_force_rel() > sv.net_force_tolerance)
                elif sv.retrace_displacement_fraction > 0:
                    due = moved > sv.retrace_displacement_fraction * edge
                else:
                    due = st.step - last["step"] >= sv.retrace_every
                if due:
                    self._retrace(x)
                    last["x"], last["step"] = x, st.step
                if changed:
                    self._record(x, stepper.residual(st), stepper.elastic_energy(st), force=True)
                return due or (timeline is not None and self._schedule_time_s(st) < timeline.end_s)

            if timeline is not None:
                def chunk(st):
                    t_next = timeline.next_knot_s(self._schedule_time_s(st))
                    if t_next is None:
                        return stepper.check_every
                    return int(np.ceil((t_next - st.time_s) / self.solver.dt0_s - 1e-6))

        def on_check(st, res, energy, x):
            self._record(x, res, energy)

        budget = sv.max_steps - state.step if max_steps is None else min(max_steps, sv.max_steps - state.step)
        if sv.duration_s > 0 and self.physical_time:  # a time-resolved study of a set length
            budget = min(budget, max(0, int(round((sv.duration_s - state.time_s) / self.solver.dt0_s))))
        return stepper.relax(state, budget, sv.force_tolerance, sv.shape_tolerance, on_check=on_check,
                             retrace=retrace, chunk=chunk)

    def _run_iterative(self) -> RelaxInfo:
        """The paper's loop: trace on a shape, relax to equilibrium under that (dead) load, take the
        next shape to trace on as x + ω (x_eq − x) (each relaxation gets at most
        ``solver.max_steps / ITERATION_SHARE`` steps) — ω = ``solver.relaxation``, or Aitken's
        (Irons–Tuck) dynamic ω — until the extents of the equilibrium and of the traced shape agree
        within ``solver.shape_tolerance`` (major axis and z extent)."""
        sv = self.scene.solver
        x_trace = self.state.vertices_um()  # the rest shape, or a warm start's (a nearby equilibrium)
        aitken = sv.relaxation == "aitken"
        omega = 1.0 if aitken else float(sv.relaxation)
        r_prev = None
        info = RelaxInfo(False, 0, float("inf"), float("inf"), 0.0)
        for k in range(MAX_ITERATIONS):
            self.optics.retrace(x_trace)
            # an equilibrium that is slow to come (a large dead load) gets a share of the budget
            # before the retrace moves the load on; the loop ends only on a settled equilibrium
            info = self._relax(max_steps=max(sv.max_steps // ITERATION_SHARE, 1))
            self.iterations = k + 1
            x_eq = self.state.vertices_um()
            a, b = measures.smooth_extents_um(x_eq), measures.smooth_extents_um(x_trace)
            self.iteration_extents.append({k: a[k] for k in ("major_axis_um", "minor_axis_um", "z_extent_um")})
            change = max(abs(a[key] / b[key] - 1.0) for key in ("major_axis_um", "z_extent_um"))
            if (change < sv.shape_tolerance and info.converged) or self.state.step >= sv.max_steps:
                return RelaxInfo(info.converged and change < sv.shape_tolerance, info.steps, info.residual, change,
                                 info.wall_time_s)
            r = x_eq - x_trace
            if aitken and r_prev is not None:
                dr = r - r_prev
                omega = float(np.clip(-omega * np.vdot(r_prev, dr) / max(np.vdot(dr, dr), 1e-300), 0.05, 2.0))
            x_trace = x_trace + omega * r
            r_prev = r
        return RelaxInfo(False, info.steps, info.residual, change, info.wall_time_s)

    def _run_analytic(self) -> RelaxInfo:
        """Membrane theory of the sphere (PHYSICS.md §5) under the optical forces of the rest mesh
        and the prescribed loads there."""
        t0 = time.perf_counter()
        m, cell, mem = self.model, self.scene.cell, self.scene.membrane
        rest = m.rest_vertices_um
        probe = State(m)
        probe.f.zero_()
        for t in self.terms:
            if isinstance(t, (TractionLoadTerm, PointLoadTerm)):
                t.apply(probe)
        forces = self.optics.retrace(rest).vertex_force_pN + probe.forces_pN()
        self.analytic = sphere_response(rest, forces, cell.radius_um, mem.Eh_uN_per_m, mem.poisson_ratio,
                                        mem.bending_modulus_pN_um, self.scene.volume.mode == "conserved",
                                        degree=ANALYTIC_DEGREE)
        self._record(rest, float("nan"), 0.0, force=True)
        self.state.set_positions(self.analytic.vertices_um)
        self.state.step = 1
        return RelaxInfo(self.analytic.degree_converged is not None, 0, float("nan"), 0.0, time.perf_counter() - t0)

    # ---- outputs
    def _relaxation(self, summary: dict, hist: dict, out: Path | None) -> None:
        """After the light goes off for good: the single-exponential recovery of the major axis
        (warp_rbc.analysis), fitted where its excursion has fallen below RECOVERY_FIT_FRACTION
        of the initial one (the linear regime), into ``summary["relaxation"]``, and relaxation.png."""
        t_off = self.timeline.light_off_s() if self.timeline is not None else None
        if t_off is None:
            return
        from .analysis import fit_relaxation, relaxation_figure

        try:
            fit = fit_relaxation(hist["time_s"], hist["major_axis_um"], t0_s=t_off, column="major_axis_um",
                                 below_fraction=RECOVERY_FIT_FRACTION)
        except ValueError as exc:
            summary["relaxation"] = {"error": str(exc), "t0_s": t_off}
            return
        summary["relaxation"] = fit.to_dict()
        if out is not None and self.scene.output.plots:
            relaxation_figure(hist["time_s"], hist["major_axis_um"], fit, out / "relaxation.png",
                              title=self.scene.title, events_s=self.timeline.times_s[1:])

    def _summary(self, rest: dict, ext: dict, x: np.ndarray, info: RelaxInfo, wall: float, energy: float) -> dict:
        from . import __version__

        scene, model = self.scene, self.model
        vol = measures.volume_um3(x, model.faces_np)
        area = measures.area_um2(x, model.faces_np)
        d0 = rest["major_axis_um"]
        optical = self.optics.last if self.optics is not None else None
        solver = self.solver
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
            "net_optical_force_pN": optical.net_force_pN if optical else [0.0, 0.0, 0.0],
            "net_optical_torque_pN_um": optical.net_torque_pN_um if optical else [0.0, 0.0, 0.0],
            "untraced_power_fraction": optical.untraced_power_fraction if optical else 0.0,
            "peak_traction_Pa": float(optical.vertex_traction_Pa.max()) if optical else 0.0,
            "mode": self.mode, "converged": bool(info.converged), "steps": int(self.state.step),
            "retraces": self.retraces, "iterations": self.iterations if self.mode == "iterative" else None,
            "residual": info.residual, "shape_change": info.shape_change,
            "optics_wall_time_s": self.optics.trace_time_s if self.optics else 0.0,
            "analytic_degree": self.analytic.degree_max if self.analytic else None,
            "analytic_degree_converged": self.analytic.degree_converged if self.analytic else None,
            "sim_time_s": self.state.time_s if self.physical_time else None,
            "wall_time_s": wall, "mesh_vertices": model.n_vertices, "mesh_faces": model.n_faces,
            "rays_per_beam": max((b.rays for b in scene.beams), default=0), "integrator": solver.name if solver else None,
            "dt_s": solver.dt0_s if solver else None, "dt_limit_s": solver.limit_s if solver else None, "elastic_energy_pN_um": energy, "fit_rms_um": ext["fit_rms_um"],
            "precision": model.precision, "terms": terms,
            "launches": launches_by_term(self.launches), "kernel_launches": dict(self.launches),
            "retardation_time_s": getattr(solver, "tau_s", None),
            "trap": self._trap_summary(x) if self.floating else None,
            "term_details": [t.describe() for t in self.all_terms] + [c.describe() for c in self.constraints],
            "warp_rbc_version": __version__, "scene": scene.to_dict(),
        }

    def _trap_summary(self, x: np.ndarray) -> dict:
        """Where a floating cell settled: volume centroid, its offset from the mean focus, the
        residual net optical force (pN and relative to n_medium ΣP/c) and the trap stiffness."""
        from .geometry import volume_centroid_um

        center = volume_centroid_um(x, self.model.faces_np)
        beams = self.optics.tracer.beams
        focus = np.mean([b.focus_um for b in beams], axis=0)
        net = self.optics.last.net_force_pN if self.optics.last is not None else np.zeros(3)
        return {"center_um": center.tolist(), "offset_from_focus_um": (center - focus).tolist(),
                "net_force_pN": np.asarray(net).tolist(), "net_force_rel": self.net_force_rel(),
                "stiffness_pN_per_um": self.trap_stiffness_pN_per_um.tolist()}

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
