"""Solvers (kernels in ``warp_rbc.kernels.integrate``): they only integrate ``state.f``.

- ``fire``: FIRE 2.0 (Guénolé et al. 2020) on a semi-implicit Euler step; equilibrium only (its
  time is not physical).
- ``damped``: m dv/dt = f − γv with the fluid's mass and the local viscous drag of the Model
  (physical units), semi-implicit Euler with the drag implicit.
- ``overdamped``: γ dx/dt = f (Reynolds ≪ 1, PHYSICS.md §6), forward Euler.

Time step: :func:`estimate_stiffness` measures the largest eigenvalue ω²_max of M⁻¹K (K the
tangent stiffness of all force terms on the rest shape) by power iteration on finite-difference
products K·u; the stability limits are 2/ω_max (semi-implicit Euler), (b + √(b² + 4ω²))/ω²
with b = γ/m (implicit drag) and 2b/ω² (overdamped). ``dt_s = "auto"`` takes ``AUTO_SAFETY`` × the
limit; an explicit dt above the limit is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import SceneError
from .kernels import integrate as K
from .model import Model, State, launch_cmd, stiffness_times

AUTO_SAFETY = 0.5
#: the power-iteration estimate approaches ω²_max from below; the limit uses this margin on it
POWER_MARGIN = 1.1


@dataclass(frozen=True)
class StiffnessEstimate:
    omega2_max: float          # largest eigenvalue of M⁻¹K (1/s²)
    damping_rate_min: float    # smallest γ/m (1/s)
    iterations: int

    def limit_s(self, integrator: str) -> float:
        """The explicit stability limit of ``integrator`` (s)."""
        w2 = self.omega2_max * POWER_MARGIN
        b = self.damping_rate_min
        if integrator == "fire":
            return 2.0 / np.sqrt(w2)
        if integrator == "damped":
            return (b + np.sqrt(b * b + 4.0 * w2)) / w2
        if integrator == "overdamped":
            return 2.0 * b / w2
        raise ValueError(integrator)


def largest_eigenvalue(apply_k, solve_b, b_norm2, u: np.ndarray, iterations: int) -> float:
    """The largest eigenvalue of B⁻¹K (K symmetric, B symmetric positive definite) by power
    iteration: the largest Rayleigh quotient u·Ku / u·Bu met. ``apply_k(u)`` = K u,
    ``solve_b(k)`` = B⁻¹ k, ``b_norm2(u)`` = u·Bu."""
    lam = 0.0
    for _ in range(iterations):
        u = u / np.abs(u).max()
        k = apply_k(u)
        lam = max(lam, float(np.vdot(u, k)) / max(b_norm2(u), 1e-300))
        u = solve_b(k)
        if not np.any(u):
            break
    return lam


def estimate_stiffness(model: Model, terms, iterations: int = 80, seed: int = 0,
                       positions_um: np.ndarray | None = None) -> StiffnessEstimate:
    """Power iteration for the largest eigenvalue of M⁻¹K at ``positions_um`` (default: rest)."""
    x0 = model.rest_vertices_um if positions_um is None else np.asarray(positions_um, dtype=np.float64)
    st = State(model, x0)
    mass = model.mass_np[:, None]
    lam = largest_eigenvalue(lambda u: stiffness_times(st, terms, x0, u), lambda k: k / mass,
                             lambda u: float(np.sum(mass * u * u)),
                             np.random.default_rng(seed).standard_normal(x0.shape), iterations)
    rate = model.drag_np / model.mass_np
    return StiffnessEstimate(omega2_max=max(lam, 1e-300), damping_rate_min=float(rate.min()), iterations=iterations)


class Solver:
    """Base: ``step(state)`` advances x and v from the forces in ``state.f``."""

    name = "solver"
    physical_time = False

    def __init__(self, model: Model, dt_s: float, limit_s: float):
        self.model = model
        self.dt0_s = float(dt_s)
        self.limit_s = float(limit_s)
        self.ctrl = wp.zeros(8, dtype=wp.float64, device=model.device)
        self._programs = {}
        self.reset()

    def reset(self) -> None:
        c = np.zeros(8)
        c[K.DT] = self.dt0_s
        self.ctrl.assign(c)

    @property
    def dt_s(self) -> float:
        return float(self.ctrl.numpy()[K.DT])

    def step(self, state: State) -> None:
        prog = self._programs.get(id(state))
        if prog is None or prog[0] is not state:
            prog = self._programs[id(state)] = (state, self._record(state))
        for call in prog[1]:
            call()
        state.step += 1
        if self.physical_time:
            state.time_s += self.dt0_s

    def _record(self, state):  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> dict:
        return {"name": self.name, "dt_s": self.dt0_s, "stability_limit_s": self.limit_s}


class FireSolver(Solver):
    """FIRE 2.0: N_delay = 20, f_inc = 1.1, f_dec = 0.5, α_start = 0.25, f_α = 0.99,
    dt_max = half the stability limit (steps closer to the limit keep the stiffest modes ringing,
    and the restarts they trigger stall the slow modes), dt_min = 0.02 dt0."""

    name = "fire"
    N_DELAY, F_INC, F_DEC, ALPHA_START, F_ALPHA = 20, 1.1, 0.5, 0.25, 0.99

    def __init__(self, model, dt_s, limit_s, dt_max_s: float | None = None):
        self.params = wp.array(np.array([dt_max_s or max(0.5 * limit_s, dt_s), 0.02 * dt_s, self.N_DELAY, self.F_INC,
                                         self.F_DEC, self.ALPHA_START, self.F_ALPHA, 0.0]),
                               dtype=wp.float64, device=model.device)
        self.sums = wp.zeros(4, dtype=wp.float64, device=model.device)
        super().__init__(model, dt_s, limit_s)

    def reset(self):
        c = np.zeros(8)
        c[K.DT] = self.dt0_s
        c[K.ALPHA] = self.ALPHA_START
        self.ctrl.assign(c)

    def _record(self, state):
        m = self.model
        n = m.n_vertices
        return [self.sums.zero_,
                launch_cmd(K.fire_reduce, n, [state.f, state.v, self.sums], m.device),
                launch_cmd(K.fire_control, 1, [self.sums, self.params, self.ctrl], m.device),
                launch_cmd(K.fire_update, n, [state.f, m.inv_mass, self.ctrl, state.x, state.v], m.device)]


class DampedSolver(Solver):
    name = "damped"
    physical_time = True

    def _record(self, state):
        m = self.model
        return [launch_cmd(K.damped_update, m.n_vertices, [state.f, m.inv_mass, m.damping_rate, self.ctrl, state.x,
                                                           state.v], m.device)]


class OverdampedSolver(Solver):
    name = "overdamped"
    physical_time = True

    def _record(self, state):
        m = self.model
        return [launch_cmd(K.overdamped_update, m.n_vertices, [state.f, m.inv_drag, self.ctrl, state.x, state.v],
                           m.device)]


SOLVERS = {"fire": FireSolver, "damped": DampedSolver, "overdamped": OverdampedSolver}


def make_solver(model: Model, integrator: str, dt_s: float | str, estimate: StiffnessEstimate,
                source: str = "<scene>", check_limit: bool = True) -> Solver:
    """The solver with dt = AUTO_SAFETY × limit for ``"auto"``; an explicit dt above the stability
    limit raises SceneError on ``solver.dt_s`` (``check_limit=False`` skips that check, for tests
    that force a blow-up)."""
    if integrator in ("damped", "overdamped") and estimate.damping_rate_min <= 0:
        raise SceneError(source, "medium.viscosity_mPa_s", f"the {integrator} integrator needs a viscous drag "
                         "(medium + cytosol viscosity is 0)", "a viscosity > 0")
    limit = estimate.limit_s(integrator)
    if dt_s == "auto":
        dt = AUTO_SAFETY * limit
    else:
        dt = float(dt_s)
        if check_limit and dt > limit:
            raise SceneError(source, "solver.dt_s", f"{dt:.4g} s is above the stability limit {limit:.4g} s of the "
                             f"{integrator} integrator on this mesh", f'dt_s <= {limit:.4g} or "auto"')
    return SOLVERS[integrator](model, dt, limit)
