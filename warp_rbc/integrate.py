"""Explicit solvers (kernels in ``warp_rbc.kernels.integrate``): they only integrate ``state.f``.

The solver contract (every solver, warp_rbc.viscous too): ``step(state, control, dt)`` advances
x and v from the forces assembled in ``state.f`` (the loop in warp_rbc.coupling.base advances
``state.step`` and ``state.time_s``); ``stability_limit()`` is the largest stable dt (s) on the
shape it was estimated on; ``force_constraints(constraints)`` the constraints whose force
projection the loop still applies (a solver that enforces one itself leaves it out); the time
step comes from one rule, :func:`choose_dt`.

- ``fire``: FIRE 2.0 (Guénolé et al. 2020) on a semi-implicit Euler step — a minimizer, for
  equilibrium only (its time is not physical, its step adapts between dt_min and dt_max).
- ``damped``: m dv/dt = f − γv with the fluid's mass and the local viscous drag of the Model
  (physical units), semi-implicit Euler with the drag implicit.
- ``overdamped``: γ dx/dt = f (Reynolds ≪ 1, docs/physics.md §6), forward Euler.

Time step: :func:`estimate_stiffness` measures the largest eigenvalue ω²_max of M⁻¹K (K the
tangent stiffness of all force terms on the rest shape) by Lanczos iteration on finite-difference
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
from .launches import launch_cmd
from .model import Model, State
from .term import forces_of, stiffness_times

AUTO_SAFETY = 0.5
#: the power-iteration and Lanczos estimates approach ω²_max from below; the limit uses this margin on it
POWER_MARGIN = 1.1
#: Lanczos steps of the stability estimate on the rest shape (level 4, scenes/dual_trap_dynamic.toml:
#: ω²_max 2e-5 below the 60-step value; 80 power iterations, the former estimate, stop 1.2e-3 below it)
LANCZOS_ITERATIONS = 20
#: power iterations of the estimate in float32, whose finite-difference products are too noisy for
#: Lanczos (its Ritz values run away: 2000× ω²_max at level 3)
POWER_ITERATIONS = 80


@dataclass(frozen=True)
class StiffnessEstimate:
    omega2_max: float          # largest eigenvalue of M⁻¹K (1/s²)
    damping_rate_min: float    # smallest γ/m (1/s)
    iterations: int

    @property
    def omega2_bound(self) -> float:
        """ω²_max with the margin the power iteration's approach from below needs (1/s²)."""
        return self.omega2_max * POWER_MARGIN

    def limit_s(self, integrator: str) -> float:
        """The explicit stability limit (s) of the solver named ``integrator``."""
        return SOLVERS[integrator].limit_of(self)


def choose_dt(dt_s: float | str, limit_s: float, what: str, source: str = "<scene>", cap_s: float | None = None,
              check_limit: bool = True) -> float:
    """The one time-step rule: ``"auto"`` takes AUTO_SAFETY × the stability limit (and at most
    ``cap_s``, a physical time scale the step must resolve); an explicit dt above the limit is
    refused (SceneError on ``solver.dt_s``; ``check_limit=False`` skips that, for tests that force
    a blow-up). ``what`` names the step in the message. A limit that is 0 or not finite (no drag
    where the step needs one, a stiffness beyond float range) is refused on ``solver.dt_s``."""
    if not (np.isfinite(limit_s) and limit_s > 0):
        raise SceneError(source, "solver.dt_s", f"the {what} has no stable time step on this mesh (stability "
                         f"limit {limit_s:.4g} s: no drag where it needs one, or a stiffness beyond float range)",
                         "a drag > 0 and a membrane modulus within its documented range")
    if dt_s == "auto":
        dt = AUTO_SAFETY * limit_s
        return min(dt, cap_s) if cap_s is not None else dt
    dt = float(dt_s)
    if check_limit and dt > limit_s:
        raise SceneError(source, "solver.dt_s", f"{dt:.4g} s is above the stability limit {limit_s:.4g} s of the "
                         f"{what} on this mesh", f'dt_s <= {limit_s:.4g} or "auto"')
    return dt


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


def lanczos_largest_eigenvalue(apply_k, mass: np.ndarray, u: np.ndarray, iterations: int) -> float:
    """The largest eigenvalue of M⁻¹K (K symmetric, M = diag(``mass``) > 0) by Lanczos iteration
    in the M inner product with full reorthogonalization (Golub & Van Loan, *Matrix Computations*,
    4th ed., §10.1): the largest eigenvalue of the tridiagonal T_k, a lower bound on λ_max that
    converges far faster than power iteration on the near-degenerate top of a mesh's spectrum.
    ``apply_k(u)`` = K u; ``mass`` broadcasts against ``u``; stops early when the Krylov space
    closes (at most dim u steps)."""
    shape = np.shape(u)
    m = np.broadcast_to(mass, shape).ravel()

    def dot_m(a, b):
        return float(np.dot(m * a, b))

    q = np.ravel(u) / np.sqrt(dot_m(np.ravel(u), np.ravel(u)))
    n_max = min(int(iterations), q.size)
    basis = np.empty((n_max, q.size))  # the M-orthonormal Lanczos vectors, row by row
    alpha, beta = [], []
    for k in range(n_max):
        basis[k] = q
        w = np.ravel(apply_k(q.reshape(shape))) / m
        alpha.append(dot_m(q, w))
        done = basis[:k + 1]
        for _ in range(2):  # classical Gram–Schmidt twice: "twice is enough" (Parlett 1980)
            w = w - (done @ (m * w)) @ done
        norm = np.sqrt(dot_m(w, w))
        if not norm > 1e-12 * max(abs(a) for a in alpha):
            break
        beta.append(norm)
        q = w / norm
    n = len(alpha)
    t = np.diag(alpha) + np.diag(beta[:n - 1], 1) + np.diag(beta[:n - 1], -1)
    return float(np.linalg.eigvalsh(t)[-1])


def estimate_stiffness(model: Model, terms, iterations: int | None = None, seed: int = 0,
                       positions_um: np.ndarray | None = None) -> StiffnessEstimate:
    """The largest eigenvalue of M⁻¹K at ``positions_um`` (default: rest): in float64 by
    ``iterations`` (LANCZOS_ITERATIONS) Lanczos steps on K·u by forward differences from the
    forces at the shape (one force evaluation a step); in float32 by power iteration
    (POWER_ITERATIONS) on central differences."""
    x0 = model.rest_vertices_um if positions_um is None else np.asarray(positions_um, dtype=np.float64)
    st = State(model, x0)
    terms = [t for t in terms if t.has_stiffness]
    mass = model.mass[:, None]
    u0 = np.random.default_rng(seed).standard_normal(x0.shape)
    if model.precision == "float64":
        iterations = LANCZOS_ITERATIONS if iterations is None else iterations
        f0 = forces_of(st, terms, x0)
        lam = lanczos_largest_eigenvalue(lambda u: stiffness_times(st, terms, x0, u, f0), mass, u0, iterations)
    else:
        iterations = POWER_ITERATIONS if iterations is None else iterations
        lam = largest_eigenvalue(lambda u: stiffness_times(st, terms, x0, u), lambda k: k / mass,
                                 lambda u: float(np.sum(mass * u * u)), u0, iterations)
    rate = model.drag / model.mass
    return StiffnessEstimate(omega2_max=max(lam, 1e-300), damping_rate_min=float(rate.min()), iterations=iterations)


class Solver:
    """Base of the explicit solvers: a recorded program of kernels per state, dt on the device."""

    name = "solver"
    physical_time = False

    def __init__(self, model: Model, dt_s: float, limit_s: float):
        self.model = model
        self.dt0_s = float(dt_s)
        self.limit_s = float(limit_s)
        self.ctrl = wp.zeros(8, dtype=wp.float64, device=model.device)
        self._programs = {}
        self.reset()

    @staticmethod
    def limit_of(estimate: StiffnessEstimate) -> float:  # pragma: no cover - abstract
        """The stability limit (s) of this integrator for a stiffness estimate."""
        raise NotImplementedError

    def stability_limit(self) -> float:
        return self.limit_s

    def force_constraints(self, constraints: list) -> list:
        return list(constraints)

    def reset(self) -> None:
        c = np.zeros(8)
        c[K.DT] = self.dt0_s
        self.ctrl.assign(c)

    @property
    def dt_s(self) -> float:
        return float(self.ctrl.numpy()[K.DT])

    def step(self, state: State, control=None, dt: float | None = None) -> None:
        """One step of nominal ``dt`` (s; the solver's own dt0 when None). A changed dt is taken
        on (the loop's backoff and re-estimates change it); FIRE adapts its step below it."""
        self.take_dt(dt)
        for call in self.program(state):
            call()

    def take_dt(self, dt: float | None) -> None:
        """Take the nominal step ``dt`` (s) when it differs from the current one (None: keep it)."""
        if dt is not None and dt != self.dt0_s:
            self._set_dt(float(dt))

    def program(self, state: State) -> list:
        """The recorded calls of one step on ``state`` (device work only: the loop may replay
        them as one graph after :meth:`take_dt`)."""
        prog = self._programs.get(id(state))
        if prog is None or prog[0] is not state:
            prog = self._programs[id(state)] = (state, self._record(state))
        return prog[1]

    def _set_dt(self, dt: float) -> None:
        """Take the nominal step ``dt`` (s) from now on."""
        self.dt0_s = dt
        c = self.ctrl.numpy()
        c[K.DT] = dt
        self.ctrl.assign(c)

    def save(self):
        """What :meth:`load` needs to put the solver back (its device-side control values)."""
        return self.ctrl.numpy().copy()

    def load(self, saved) -> None:
        self.ctrl.assign(saved)

    def _record(self, state):  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> dict:
        return {"name": self.name, "dt_s": self.dt0_s, "stability_limit_s": self.limit_s}


class FireSolver(Solver):
    """FIRE 2.0: N_delay = 20, f_inc = 1.1, f_dec = 0.5, α_start = 0.25, f_α = 0.99,
    dt_max = half the stability limit (steps closer to the limit keep the stiffest modes ringing,
    and the restarts they trigger stall the slow modes) or the scene's explicit ``solver.dt_s``,
    dt_min = 0.02 dt0. The nominal dt is dt_max: a new one rescales dt_max, dt_min and the
    current adaptive step together."""

    name = "fire"
    N_DELAY, F_INC, F_DEC, ALPHA_START, F_ALPHA = 20, 1.1, 0.5, 0.25, 0.99

    @staticmethod
    def limit_of(estimate):
        """2/ω_max: semi-implicit Euler."""
        return 2.0 / np.sqrt(estimate.omega2_bound)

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

    def _set_dt(self, dt: float) -> None:
        ratio = dt / self.dt0_s
        p, c = self.params.numpy(), self.ctrl.numpy()
        p[0] *= ratio
        p[1] *= ratio
        c[K.DT] *= ratio
        self.params.assign(p)
        self.ctrl.assign(c)
        self.dt0_s = dt

    def save(self):
        return self.ctrl.numpy().copy(), self.params.numpy().copy(), self.dt0_s

    def load(self, saved) -> None:
        ctrl, params, self.dt0_s = saved
        self.ctrl.assign(ctrl)
        self.params.assign(params)

    def _record(self, state):
        m = self.model
        n = m.n_vertices
        return [self.sums.zero_,
                launch_cmd(K.fire_reduce, n, [state.f, state.v, self.sums], m.device),
                launch_cmd(K.fire_control, 1, [self.sums, self.params, self.ctrl], m.device),
                launch_cmd(K.fire_update, n, [state.f, m.arrays.inv_mass, self.ctrl, state.x, state.v], m.device)]


class DampedSolver(Solver):
    name = "damped"
    physical_time = True

    @staticmethod
    def limit_of(estimate):
        """(b + √(b² + 4ω²))/ω², b = γ/m: semi-implicit Euler with the drag implicit."""
        w2, b = estimate.omega2_bound, estimate.damping_rate_min
        return (b + np.sqrt(b * b + 4.0 * w2)) / w2

    def _record(self, state):
        m = self.model
        return [launch_cmd(K.damped_update, m.n_vertices, [state.f, m.arrays.inv_mass, m.arrays.damping_rate_per_s, self.ctrl, state.x,
                                                           state.v], m.device)]


class OverdampedSolver(Solver):
    name = "overdamped"
    physical_time = True

    @staticmethod
    def limit_of(estimate):
        """2b/ω², b = γ/m: forward Euler on γ dx/dt = f."""
        return 2.0 * estimate.damping_rate_min / estimate.omega2_bound

    def _record(self, state):
        m = self.model
        return [launch_cmd(K.overdamped_update, m.n_vertices, [state.f, m.arrays.inv_drag, self.ctrl, state.x, state.v],
                           m.device)]


SOLVERS = {"fire": FireSolver, "damped": DampedSolver, "overdamped": OverdampedSolver}


def make_solver(model: Model, integrator: str, dt_s: float | str, estimate: StiffnessEstimate,
                source: str = "<scene>", check_limit: bool = True) -> Solver:
    """The explicit solver ``integrator`` with its dt from :func:`choose_dt`."""
    cls = SOLVERS[integrator]
    limit = cls.limit_of(estimate)
    dt = choose_dt(dt_s, limit, f"{integrator} integrator", source, check_limit=check_limit)
    if cls is FireSolver and dt_s != "auto":  # an explicit dt caps FIRE's largest step too
        return FireSolver(model, dt, limit, dt_max_s=dt)
    return cls(model, dt, limit)
