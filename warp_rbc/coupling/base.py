"""The relax loop every coupling shares, and the Coupling base class.

One step = zero ``state.f`` → every term's ``apply`` → the force projections of the constraints
the solver leaves to the loop → ``solver.step(state, control, dt)`` → ``state.step`` and
``state.time_s`` advanced → every constraint's state projection. Every ``check_every`` steps the
loop checks the health of the state (NaN, inverted triangles, runaway energy: InstabilityError),
the residual and the change of the shape, records a history row, and asks the coupling's
``retrace`` hook whether it renewed a load (docs/physics.md §10).
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass

import numpy as np
import warp as wp

from .. import measures
from ..errors import InstabilityError
from ..constraints import Constraint
from ..integrate import AUTO_SAFETY, Solver, StiffnessEstimate, largest_eigenvalue
from ..kernels import integrate as KI
from ..launches import RecordedPasses, capture, launch, launch_cmd
from ..model import Model, State
from ..term import Term, forces_of, stiffness_times
from ..timeline import Schedule
from ..volume import VolumeConstraint, VolumePenaltyTerm

#: a run stops as unstable when the elastic energy exceeds this × Eh × A0 (≈ 100 % strain everywhere)
ENERGY_RUNAWAY_FACTOR = 1.0
#: an unhealthy check restores the last healthy state and halves the step, this many times at most
MAX_BACKOFFS = 6
#: the stability limit is estimated again once a vertex moved this many mean edges since the last
#: estimate; the step is lowered when the new limit leaves less than this margin over it
REESTIMATE_MOVE_EDGES = 0.1
REESTIMATE_MARGIN = 1.4
#: power iterations of a re-estimate, warm-started from the last eigenvector
REESTIMATE_ITERATIONS = 4
#: steps between checks of health, residual and shape
CHECK_EVERY = 20
#: a relaxation without a schedule stops as stalled when its residual has not fallen below
#: STALL_FACTOR × its best value in STALL_CHECKS checks (10 000 steps at CHECK_EVERY): the load
#: or the shape oscillates (a ray count so low that the rays hop between faces as the mesh moves,
#: a narrow cone whose few hits jump) and more steps would not settle it. The shipped scenes
#: halve their residual every few hundred steps.
STALL_CHECKS = 500
STALL_FACTOR = 0.5


@dataclass
class RelaxInfo:
    converged: bool
    steps: int
    residual: float
    shape_change: float
    wall_time_s: float
    #: why it stopped: "converged", "stalled: …", "solver.max_steps …", "solver.duration_s …", …
    reason: str = ""

    @property
    def stopped(self) -> str:
        """The reason, or "converged" / "stopped" when none was given."""
        return self.reason or ("converged" if self.converged else "stopped")


class Stepper:
    """The step and the relax loop over a model's terms, constraints and solver; ``control``
    holds the time-varying inputs the solver reads (None: none)."""

    def __init__(self, model: Model, terms: list, constraints: list, solver, control=None,
                 check_every: int = CHECK_EVERY):
        self.model = model
        self.terms = terms
        self.constraints = constraints
        self.solver = solver
        self.control = control
        self.check_every = int(check_every)
        self._force_constraints = solver.force_constraints(constraints) if solver is not None else list(constraints)
        self._health = wp.zeros(2, dtype=wp.int32, device=model.device)
        self._ke = wp.zeros(1, dtype=wp.float64, device=model.device)
        #: the nominal step (s): the solver's, lowered by backoffs and re-estimates
        self.dt_s = solver.dt0_s if solver is not None else None
        #: steps the loop took back after an unhealthy check (at most ``max_backoffs``), and
        #: re-estimates that lowered the step
        self.max_backoffs = MAX_BACKOFFS
        self.backoffs = 0
        self.reestimates = 0
        self._estimate_x: np.ndarray | None = None
        self._eigvec: np.ndarray | None = None
        self._scratch: State | None = None
        #: replay each step as one Warp graph where every part is device work (False: call the
        #: parts one by one, the same launches)
        self.use_graphs = True
        self._graphs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._passes = RecordedPasses()  # the health check's, per state
        #: nominal steps per step: the solver's recovery stride while nothing changes (from
        #: ``hold``'s time + the solver's delay on; 1 until then); budgets, check intervals and the
        #: retrace cadence stay counted in nominal steps (docs/physics.md §9.3)
        self.stride = 1
        self._stride_from_s: float | None = None
        #: nominal steps taken (each step adds its stride; restored with the state)
        self.nominal_steps = 0

    def assemble(self, state: State) -> None:
        state.f.zero_()
        for t in self.terms:
            t.apply(state)
        for c in self._force_constraints:
            c.project_force(state)

    def step(self, state: State) -> None:
        solver = self.solver
        dt = self.dt_s * self.stride
        graph = self._graph(state) if self.use_graphs else None
        if graph is not None:  # the same calls, in the same order, replayed as one graph
            solver.take_dt(dt)
            graph()
        else:
            self.assemble(state)
            solver.take_dt(self.dt_s)  # the nominal step (a step of ``stride`` of them follows)
            solver.step(state, self.control, dt)
        state.step += 1
        self.nominal_steps += self.stride
        if solver.physical_time:
            state.time_s += dt
        if graph is None:
            for c in self.constraints:
                c.project_state(state)

    def _step_programs(self, state: State) -> list | None:
        """The recorded calls of one step, part by part (terms, force projections, solver, state
        projections); None where a part runs host code of its own (a term or constraint that
        overrides ``apply``/``project_*``, a solver with its own ``step``: the viscous solve)."""
        solver = self.solver
        if solver is None or type(solver).step is not Solver.step:
            return None
        parts = []
        for t in self.terms:
            if type(t).apply is not Term.apply:
                return None
            parts.append(t.program(state))
        for c in self._force_constraints:
            if type(c).project_force is not Constraint.project_force:
                return None
            parts.append(c.program(state, "force"))
        parts.append(solver.program(state))
        for c in self.constraints:
            if type(c).project_state is not Constraint.project_state:
                return None
            parts.append(c.program(state, "state"))
        return parts

    def _graph(self, state: State):
        """One step on ``state`` as one graph (warp_rbc.launches.capture), captured again when a
        part recorded its program anew; None where a part does host work."""
        parts = self._step_programs(state)
        if parts is None:
            return None
        held = self._graphs.get(state)
        if held is None or len(held[0]) != len(parts) or any(a is not b for a, b in zip(held[0], parts)):
            calls = [state.f.zero_] + [c for p in parts for c in p]
            held = self._graphs[state] = (parts, capture(calls, self.model.device))
        return held[1]

    def hold(self, time_s: float, stride: bool = True) -> None:
        """The loads changed at ``time_s``: the nominal step from now on; where they hold still
        until the next change (``stride``; a schedule's next knot, which the loop's steps land on),
        from ``time_s`` + the solver's ``recovery_delay_s`` on steps of its ``recovery_stride``
        nominal steps, where it has them (docs/physics.md §9.3)."""
        self.stride, self._stride_from_s = 1, None
        if stride and hasattr(self.solver, "recovery_stride"):
            self._stride_from_s = time_s + self.solver.recovery_delay_s

    def update_terms(self) -> None:
        """Hand the Control to every term (after a schedule changed it)."""
        for t in self.terms:
            t.update(self.control)

    # ---- measures of a state
    def residual(self, state: State) -> float:
        return measures.force_residual(state.forces_pN(), self.model.membrane.Eh_uN_per_m, self.model.mean_edge_um)

    def elastic_energy(self, state: State) -> float:
        """Σ of the conservative terms' energies (pN·µm)."""
        return float(sum(e for e in (t.energy(state) for t in self.terms) if e is not None))

    def kinetic_energy(self, state: State) -> float:
        self._ke.zero_()
        launch(KI.kinetic_energy, self.model.n_vertices, [state.v, self.model.arrays.mass, self._ke], self.model.device)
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
        self._passes.run(state, "health", lambda: [self._health.zero_, launch_cmd(
            KI.face_health, m.n_faces, [state.x, m.arrays.faces, m.arrays.face_rest_normal, self._health], m.device)])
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

    # ---- a step that follows the state
    def _snapshot(self, state: State):
        return (state.x.numpy().copy(), state.v.numpy().copy(), state.step, state.time_s, self.solver.save(),
                self.nominal_steps)

    def _restore(self, state: State, snap) -> None:
        x, v, state.step, state.time_s, saved, self.nominal_steps = snap
        state.x.assign(x)
        state.v.assign(v)
        self.solver.load(saved)
        for c in self.constraints:
            c.refresh(state)

    def _maybe_reestimate(self, state: State, x: np.ndarray) -> None:
        """Estimate the explicit stability limit again on the current shape once it moved
        REESTIMATE_MOVE_EDGES mean edges since the last estimate (a few power iterations from the
        last eigenvector); lower the step when the limit leaves less than REESTIMATE_MARGIN over
        it. Explicit solvers only (the implicit viscous step measures its own). K·u by forward
        differences from the forces at the shape (within 1e-7 of the central ones' eigenvalue on
        scenes/dual_trap_dynamic.toml, at half the force evaluations)."""
        solver = self.solver
        if not hasattr(solver, "limit_of") or getattr(solver, "measures_own_limit", False):
            return
        if self._estimate_x is None:
            self._estimate_x = x
            return
        moved = float(np.max(np.linalg.norm(x - self._estimate_x, axis=1)))
        if moved < REESTIMATE_MOVE_EDGES * self.model.mean_edge_um:
            return
        self._estimate_x = x
        terms = [t for t in self.terms if t.has_stiffness]
        if self._scratch is None:
            self._scratch = self.model.state(x)
        scratch = self._scratch
        mass = self.model.mass[:, None]
        u0 = self._eigvec if self._eigvec is not None else np.random.default_rng(0).standard_normal(x.shape)
        box: dict = {}

        def solve_b(k):
            box["u"] = k / mass
            return box["u"]

        f0 = forces_of(scratch, terms, x)  # forward differences from it: one force evaluation an iteration
        lam = largest_eigenvalue(lambda u: stiffness_times(scratch, terms, x, u, f0), solve_b,
                                 lambda u: float(np.sum(mass * u * u)), u0, REESTIMATE_ITERATIONS)
        self._eigvec = box.get("u", u0)
        rate = self.model.drag / self.model.mass
        limit = solver.limit_of(StiffnessEstimate(max(lam, 1e-300), float(rate.min()), REESTIMATE_ITERATIONS))
        if limit < REESTIMATE_MARGIN * self.dt_s:
            while self.dt_s > AUTO_SAFETY * limit:  # halvings keep a schedule's knots on step boundaries
                self.dt_s *= 0.5
            self.reestimates += 1

    def _no_equilibrium(self, state: State, exc: InstabilityError) -> InstabilityError:
        """The physical cause when halving the step did not help: the strain the membrane reached."""
        from ..geometry import face_normals_areas

        x = state.vertices_um()
        _, area = face_normals_areas(x, self.model.faces)
        ratio = area / self.model.face_area0_um2
        e = self.model.membrane.Eh_uN_per_m
        if "inverted" in exc.cause:
            why = ("the membrane buckles: triangles fold over under the load's compression (no smooth "
                   f"equilibrium of Eh = {e:g} µN/m with κ = {self.model.membrane.bending_modulus_pN_um:g} pN·µm "
                   "at this resolution)")
        elif ratio.max() > 2.0:
            why = (f"the load stretches the membrane without bound (a triangle's area grew {ratio.max():.2g}-fold): "
                   f"no equilibrium of Eh = {e:g} µN/m under it")
        elif ratio.min() < 0.5:
            why = (f"the load crushes the membrane (a triangle's area fell to {ratio.min():.2g} of its rest value): "
                   f"the surface buckles under it (Eh = {e:g} µN/m)")
        else:
            why = "the membrane's state left the range its elastic law holds"
        return InstabilityError(exc.step, exc.time_s, f"{why}; {exc.cause} with the time step cut "
                                                      f"{2 ** self.backoffs}-fold")

    def relax(self, state: State, max_steps: int, force_tolerance: float, shape_tolerance: float,
              on_check=None, retrace=None, chunk=None, stall_checks: int | None = None) -> RelaxInfo:
        """Step until residual < force_tolerance and the relative change of the vertex extents
        between checks < shape_tolerance (checked every ``check_every`` steps), or max_steps.
        ``retrace(state, x, settled)``, when given, is asked at every check whether it renewed a
        load (the optics): a run that would have settled goes on while it says so. ``chunk(state)``,
        when given, caps the steps to the next check (a schedule's next event).

        An unhealthy check (NaN, inverted triangles, runaway energy) restores the state of the
        last healthy check and halves the step, up to MAX_BACKOFFS times; then the run stops with
        an InstabilityError naming the physical cause. The explicit step is lowered as the shape
        stiffens (:meth:`_maybe_reestimate`). ``stall_checks``: stop (reason "stalled: …") when
        the residual has not fallen below STALL_FACTOR × its best in that many checks."""
        t0 = time.perf_counter()
        for c in self.constraints:
            c.refresh(state)
        prev = measures.vertex_extents_um(state.vertices_um())
        done, res, change, converged = 0, float("inf"), float("inf"), False
        checks, best, best_at, recent = 0, float("inf"), 0, []
        reason = "budget"
        while done < max_steps:
            n = min(self.check_every, max_steps - done)
            if chunk is not None:
                n = max(1, min(n, chunk(state)))
            if self._stride_from_s is not None and state.time_s >= self._stride_from_s - 1e-6 * self.dt_s:
                self.stride, self._stride_from_s = max(1, int(self.solver.recovery_stride(self.dt_s))), None
            snap = self._snapshot(state)
            stride, steps = self.stride, max(1, n // self.stride)  # n nominal steps, in steps of ``stride``
            if n < stride:  # the last nominal steps before a knot or the budget's end: one step of them
                self.stride, steps = n, 1
            for _ in range(steps):
                self.step(state)
            n, self.stride = steps * self.stride, stride
            try:
                energy = self.check_health(state)
            except InstabilityError as exc:
                if self.backoffs >= self.max_backoffs:
                    raise self._no_equilibrium(state, exc) from None
                self._restore(state, snap)
                self.dt_s *= 0.5
                self.backoffs += 1
                continue
            done += n
            x = state.vertices_um()
            self._maybe_reestimate(state, x)
            res = self.residual(state)
            ext = measures.vertex_extents_um(x)
            change = float(np.max(np.abs(ext - prev)) / np.max(ext))
            prev = ext
            if on_check is not None:
                on_check(state, res, energy, x)
            settled = res < force_tolerance and change < shape_tolerance
            checks += 1
            if res < STALL_FACTOR * best or best == float("inf"):
                best, best_at = res, checks
            recent = (recent + [res])[-100:]
            if stall_checks is not None and not settled and checks - best_at >= stall_checks:
                reason = (f"stalled: the residual has not fallen below {STALL_FACTOR:g} × its best ({best:.3g}) in "
                          f"{checks - best_at} checks ({(checks - best_at) * self.check_every} steps); over the last "
                          f"{len(recent)} checks it swings between {min(recent):.3g} and {max(recent):.3g} "
                          f"(an oscillating load or shape)")
                break
            if retrace is not None and retrace(state, x, settled):
                continue
            if settled:
                converged = True
                reason = "converged"
                break
        return RelaxInfo(converged, done, res, change, time.perf_counter() - t0, reason)


class Coupling:
    """How the light (or the loads alone) and the membrane are coupled: one class per
    ``solver.mode`` (warp_rbc.coupling.COUPLINGS). ``run()`` brings ``sim.state`` to its end and
    returns a RelaxInfo; ``summary()`` gives the keys this coupling owns in summary.json;
    ``finish(summary, history, out_dir)`` analyses the history (the recovery after the last load).

    Class attributes: ``traces_in_step`` — the optical term is one of the forces the solver
    integrates; ``integrates`` — the coupling steps a solver at all."""

    name = "coupling"
    traces_in_step = True
    integrates = True

    def __init__(self, sim):
        self.sim = sim
        #: the scene's schedules (beams, loads), written into the Control; None: nothing scheduled
        self.schedule = Schedule.of_scene(sim.scene)
        #: the shape's displacement from rest at the last change of the Control (µm, (V, 3))
        self._u_change: np.ndarray | None = None

    def _shape_displacement_um(self, x: np.ndarray) -> np.ndarray:
        """x − rest (µm, (V, 3)); for a floating cell less its mean translation (the shape alone)."""
        u = x - self.sim.model.rest_vertices_um
        return u - u.mean(axis=0) if self.sim.scene.constraints.mode == "trap" else u

    def mode_amplitude(self, x: np.ndarray) -> float | None:
        """(u·u_c)/(u_c·u_c): the displacement u from rest projected on u_c, the displacement at the
        last change of the Control — 1 at the change, 0 back at rest; None before any change. The
        amplitude of the mode the change set relaxing, which decays as one exponential when the
        physics does (a maximum over the surface, like the major axis, need not)."""
        if self._u_change is None:
            return None
        norm2 = float(np.vdot(self._u_change, self._u_change))
        return float(np.vdot(self._shape_displacement_um(x), self._u_change)) / norm2 if norm2 > 0 else None

    @property
    def check_every(self) -> int:
        return CHECK_EVERY

    def run(self) -> RelaxInfo:  # pragma: no cover - abstract
        raise NotImplementedError

    def summary(self) -> dict:
        return {}

    # ---- the schedule
    def schedule_time_s(self, state) -> float:
        """The state's time nudged past round-off, so that a knot reached by stepping counts as passed."""
        return state.time_s + 1e-6 * self.sim.stepper.dt_s

    def follow_schedule(self, state) -> bool:
        """Write the schedule's values at the state's time into the Control and hand them to the
        terms; True when they changed."""
        changed, reshaped = self.schedule.apply(self.sim.control, self.schedule_time_s(state))
        if changed:
            self._u_change = self._shape_displacement_um(state.vertices_um())
            self.sim.stepper.update_terms()
            self.on_schedule_change(state, reshaped)
            self.sim.stepper.hold(state.time_s, stride=self.holds_still(state))
        return changed

    def holds_still(self, state) -> bool:
        """After a change of the schedule, may the step stride once the loads have held still for
        the solver's delay? (A ramp changes them at every check, so its delay never runs out.) A
        floating cell under light may not (its translation in the trap relaxes faster than the
        stride resolves); once the loads are gone for good, it may."""
        t = self.schedule_time_s(state)
        gone = self.schedule.released_s() is not None and self.schedule.next_knot_s(t) is None
        return gone or self.sim.scene.constraints.mode != "trap"

    def on_schedule_change(self, state, reshaped: bool) -> None:
        """Called when the schedule changed the Control (``reshaped``: the beams' separation or power)."""

    def schedule_chunk(self, state) -> int:
        """Steps to the next knot of the schedule (at most a check interval): knots fall on steps."""
        t_next = self.schedule.next_knot_s(self.schedule_time_s(state))
        if t_next is None:
            return self.sim.stepper.check_every
        return int(np.ceil((t_next - state.time_s) / self.sim.stepper.dt_s - 1e-6))

    def scheduled_check(self, state, x: np.ndarray, changed: bool) -> bool:
        """At a check after the schedule was followed: a row for a change; True while the schedule
        still has points ahead (the run may not settle before its last one)."""
        if changed:
            stepper = self.sim.stepper
            self.sim.record(x, stepper.residual(state), stepper.elastic_energy(state), force=True)
        return self.schedule_time_s(state) < self.schedule.end_s

    def finish(self, summary: dict, history: dict, out_dir) -> None:
        """After the light and every scheduled load are gone for good: the recovery analysis of
        warp_rbc.analysis into ``summary["relaxation"]`` (and relaxation.png)."""
        t_off = self.schedule.released_s() if self.schedule is not None else None
        if t_off is None:
            return
        from ..analysis import recovery_analysis

        events = sorted({float(t) for k in self.schedule.parts for t in k.times_s[1:]})
        figure = out_dir / "relaxation.png" if out_dir is not None and self.sim.scene.output.plots else None
        summary["relaxation"] = recovery_analysis(history, t_off, figure, title=self.sim.scene.title,
                                                  events_s=events)

    # ---- shared pieces
    def retrace(self, x: np.ndarray) -> None:
        """Retrace the light on ``x``."""
        self.sim.optics.retrace(x)

    def relax(self, max_steps: int | None = None, retrace=None, chunk=None) -> RelaxInfo:
        """Relax ``sim.state`` within the scene's step (and, in physical time, duration) budget,
        recording a history row at the start and at each check."""
        sim = self.sim
        sv, stepper, state = sim.scene.solver, sim.stepper, sim.state
        stepper.assemble(state)
        sim.record(state.vertices_um(), stepper.residual(state), stepper.elastic_energy(state), force=True)

        def on_check(st, res, energy, x):
            sim.record(x, res, energy)

        whole = sv.max_steps - state.step
        budget = whole if max_steps is None else min(max_steps, whole)
        limit = (f"solver.max_steps = {sv.max_steps} reached" if budget == whole else
                 f"this relaxation's share of solver.max_steps ({budget} steps) used")
        if sv.duration_s > 0 and sim.physical_time:  # a time-resolved study of a set length
            left = max(0, int(round((sv.duration_s - state.time_s) / stepper.dt_s)))
            if left < budget:
                budget, limit = left, f"solver.duration_s = {sv.duration_s:g} s reached"
        info = stepper.relax(state, budget, sv.force_tolerance, sv.shape_tolerance, on_check=on_check,
                             retrace=retrace, chunk=chunk, stall_checks=STALL_CHECKS if self.schedule is None else None)
        if info.reason == "budget":
            info.reason = limit
        return info
