"""Physical dissipation, taken implicitly: Kelvin–Voigt membrane viscosity and the drag of the
fluids (docs/physics.md §6).

Viscous force f_v = −τ K₀ v − Γ v, with
- τ = η_m/μ the retardation time (η_m = ``membrane.viscosity_pN_s_per_um``, μ = Eh/(2(1+ν))) and
  K₀ the tangent stiffness of the membrane's elastic and bending terms on the rest shape (sparse,
  by coloured central differences, Curtis–Powell–Reid 1974): the viscous stress mirrors the
  elastic law (in-plane shear and area rates with the elastic ratio λ/μ, and the bending
  moment's rate), so every mode of the linearized membrane relaxes with the same τ;
- Γ the local drag of the fluids, γ_i = 3η A_i/(2R) per vertex (area A_i, equivalent radius R):
  the medium's sums to the Stokes drag 6πη_medium R of the cell moving as a whole; the cytosol's
  gets the same share with its rigid-translation part removed (a cell that translates does not
  shear its content), a rank-3 correction.

The step (the elastic, bending, optical and load forces f explicit, Gauss–Seidel in the viscous
part):  (M/dt + τK₀ + Γ) v⁺ = M v/dt + f(x) + p g,  x⁺ = x + dt v⁺,  with the numerical mass M
(the enclosed fluid's × ``solver.mass_scale``; ``overdamped`` takes M = 0) and p the interior
pressure, the Lagrange multiplier that keeps g·v⁺ = 0 (g = ∂V/∂x) when the volume is conserved.
Unknowns are the coordinates the pole constraint leaves free. In the floating trap the net
optical force follows the trap stiffness K_trap (3×3, measured) between retraces and that
spring is implicit: f_trap = F(x_trace) − K_trap (x̄ − x̄_trace), x̄ the area-weighted centroid.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .bending import BendingTerm
from .constraints import RigidMotionConstraint
from .elastic import LocalAreaTerm, MembraneTerm, SpringTerm
from .integrate import Solver, choose_dt, largest_eigenvalue
from .model import Model, State
from .term import stiffness_times
from .volume import VolumeConstraint

#: time steps per retardation time τ when dt is "auto" (forward Euler on e^(−t/τ): −1 % in τ)
STEPS_PER_RETARDATION = 50
#: terms with a local Hessian that the viscous law mirrors (the global area and volume terms are
#: rank-one couplings of all vertices and carry no viscosity)
MIRRORED_TERMS = (MembraneTerm, SpringTerm, LocalAreaTerm, BendingTerm)
#: regularization of the viscous operator, relative to its mean diagonal (rigid modes of a free
#: cell without drag)
REGULARIZATION = 1e-10


def retardation_time_s(model: Model) -> float:
    """τ = η_m/μ (s), μ = Eh/(2(1+ν)) the 2D shear modulus (PHYSICS.md §5, §6)."""
    return model.membrane.viscosity_pN_s_per_um / model.lame_uN_per_m[0]


def _color(conflict: sp.csr_matrix, seed: int = 0) -> np.ndarray:
    """A vertex colouring in which no two vertices joined in ``conflict`` share a colour
    (Jones–Plassmann rounds: a vertex takes the smallest free colour once every uncoloured
    neighbour of higher random priority has one)."""
    n = conflict.shape[0]
    prio = np.random.default_rng(seed).permutation(n)
    colors = np.full(n, -1)
    c = conflict.tocoo()
    off = c.row != c.col
    rows, cols = c.row[off], c.col[off]
    while rows.size:
        pending = colors < 0
        blocked = np.zeros(n, dtype=bool)
        blocked[rows[pending[cols] & (prio[cols] > prio[rows])]] = True
        ready = np.flatnonzero(pending & ~blocked)
        slot = np.full(n, -1)
        slot[ready] = np.arange(len(ready))
        used = np.zeros((len(ready), colors.max() + 2), dtype=bool)
        hit = (slot[rows] >= 0) & (colors[cols] >= 0)
        used[slot[rows[hit]], colors[cols[hit]]] = True
        colors[ready] = np.argmin(used, axis=1)
        keep = colors[rows] < 0  # edges of vertices still uncoloured
        rows, cols = rows[keep], cols[keep]
    colors[colors < 0] = 0  # vertices with no conflicts left
    return colors


def sparse_stiffness(model: Model, terms, positions_um: np.ndarray | None = None) -> sp.csr_matrix:
    """K = −∂f/∂x (pN/µm, 3V×3V, symmetrized) of ``terms`` at ``positions_um`` (default: rest).

    Coloured central differences: the Hessian of a term whose energy couples a vertex to its
    1-ring has the sparsity of the distance-2 vertex graph, so vertices 4 or more edges apart
    are perturbed together (one colour), 6 × (number of colours) force evaluations in all."""
    x0 = model.rest_vertices_um if positions_um is None else np.asarray(positions_um, dtype=np.float64)
    n = model.n_vertices
    e = model.edges
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ring = ((adj + adj.T + sp.identity(n)) > 0).astype(np.float64).tocsr()
    pattern = ((ring @ ring) > 0).astype(np.float64).tocsr()
    colors = _color(((pattern @ pattern) > 0).tocsr())
    st = State(model, x0)
    p = pattern.tocoo()
    i, j = p.row, p.col
    rows, cols, vals = [], [], []
    for c in range(colors.max() + 1):
        members = colors == c
        for d in range(3):
            du = np.zeros_like(x0)
            du[members, d] = 1.0
            kcol = stiffness_times(st, terms, x0, du)  # (V, 3): K · (this colour's unit shifts along d)
            sel = members[j]
            for a in range(3):
                rows.append(3 * i[sel] + a)
                cols.append(3 * j[sel] + d)
                vals.append(kcol[i[sel], a])
    k = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * n, 3 * n)).tocsr()
    return (0.5 * (k + k.T)).tocsr()


def free_coordinates(model: Model) -> sp.csr_matrix:
    """T (3V × n): velocities = T · free coordinates; the six pole vertices of the ``poles``
    constraint keep one coordinate, along their axis; otherwise T = I."""
    n = model.n_vertices
    if model.constraints.mode != "poles":
        return sp.identity(3 * n, format="csr")
    pole = np.zeros(n, dtype=bool)
    pole[model.pole_indices] = True
    free = np.flatnonzero(~pole)
    rows = [np.ravel(3 * free[:, None] + np.arange(3))]
    cols = [np.arange(3 * len(free))]
    vals = [np.ones(3 * len(free))]
    for k, (v, axis) in enumerate(zip(model.pole_indices, model.pole_axes)):
        rows.append(3 * v + np.arange(3))
        cols.append(np.full(3, 3 * len(free) + k))
        vals.append(axis)
    return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(3 * n, 3 * len(free) + 6)).tocsr()


class ViscousSolver(Solver):
    """The implicit viscous step of the module docstring. ``integrator``: ``"damped"`` (numerical
    mass) or ``"overdamped"`` (M = 0). Of ``constraints``, the step enforces the volume
    constraint itself (its multiplier is the pressure of the solve) and applies the rigid-motion
    removal again after the solve; the trap spring is the Control's."""

    physical_time = True

    def __init__(self, model: Model, terms, constraints, integrator: str, dt_s: float | str,
                 source: str = "<scene>", mass_scale: float = 1.0, check_limit: bool = True):
        self.name = integrator
        self.tau_s = retardation_time_s(model)
        self.volume = next((c for c in constraints if isinstance(c, VolumeConstraint)), None)
        #: constraints whose velocity projection follows the solve (the rigid-motion removal of "free")
        self._post = [c for c in constraints if isinstance(c, RigidMotionConstraint)]
        n = model.n_vertices
        self.T = free_coordinates(model)
        mirrored = [t for t in terms if isinstance(t, MIRRORED_TERMS)]
        self.K0 = sparse_stiffness(model, mirrored) if self.tau_s > 0 else sp.csr_matrix((3 * n, 3 * n))
        area = model.vertex_area0_um2
        w = area / area.sum()
        per = 1.5e-3 * area / model.equivalent_radius_um  # γ_i per mPa·s (pN·s/µm)
        self.drag_medium_pN_s_per_um = float(per.sum() * model.medium_viscosity_mPa_s)
        self.drag_cytosol_pN_s_per_um = float(per.sum() * model.cell_viscosity_mPa_s)
        gamma = np.repeat(per * (model.medium_viscosity_mPa_s + model.cell_viscosity_mPa_s), 3)
        self.mass = np.repeat(model.mass * float(mass_scale), 3) if integrator == "damped" else np.zeros(3 * n)
        self.mass_scale = float(mass_scale) if integrator == "damped" else 0.0
        self.C = (self.tau_s * self.K0 + sp.diags(gamma)).tocsr()
        self.U = self.T.T @ sp.csr_matrix(
            (np.tile(w, 3), (np.ravel(3 * np.arange(n)[None, :] + np.arange(3)[:, None]), np.repeat(np.arange(3), n))),
            shape=(3 * n, 3)).toarray()
        self.trap_stiffness_pN_per_um = np.zeros((3, 3))
        self._trap_revision = 0
        self._w = w
        self._terms = [t for t in terms if t.has_stiffness]
        self._dt = None
        self._factor(None)
        limit = self._power_limit(model)
        dt = choose_dt(dt_s, limit, f"implicit-viscosity {integrator} step", source,
                       cap_s=self.tau_s / STEPS_PER_RETARDATION if self.tau_s > 0 else None, check_limit=check_limit)
        super().__init__(model, dt, limit)
        self._factor(dt)

    def force_constraints(self, constraints: list) -> list:
        """All but the volume constraint, whose multiplier the solve computes."""
        return [c for c in constraints if c is not self.volume]

    # ---- the linear algebra
    def _factor(self, dt: float | None) -> None:
        """Factor A₀ = Tᵀ(M/dt + C)T (+ a tiny multiple of I) and the rank-3 translation terms."""
        a = self.C + (sp.diags(self.mass / dt) if dt else 0)
        a_r = (self.T.T @ a @ self.T).tocsc()
        reg = REGULARIZATION * float(np.abs(a_r.diagonal()).mean())
        self._lu = splu((a_r + reg * sp.identity(a_r.shape[0], format="csc")).tocsc())
        self._dt = dt
        self._Z = self._lu.solve(self.U)
        self._update_rank3()

    def _update_rank3(self) -> None:
        """S = dt·K_trap − γ_cytosol·I (3×3): the implicit trap spring and the cytosol's translation part."""
        k = 0.5 * (self.trap_stiffness_pN_per_um + self.trap_stiffness_pN_per_um.T)
        lam, vec = np.linalg.eigh(k)
        k_psd = (vec * np.maximum(lam, 0.0)) @ vec.T
        self._S = (self._dt or 0.0) * k_psd - self.drag_cytosol_pN_s_per_um * np.eye(3)
        self._Y = np.linalg.inv(np.eye(3) + self._S @ (self.U.T @ self._Z))

    def _solve(self, b: np.ndarray) -> np.ndarray:
        """(A₀ + U S Uᵀ)⁻¹ b by Sherman–Morrison–Woodbury."""
        y = self._lu.solve(b)
        return y - self._Z @ (self._Y @ (self._S @ (self.U.T @ y)))

    def _power_limit(self, model: Model, iterations: int = 60) -> float:
        """2/λ_max of A⁻¹K (massless A, K the tangent stiffness of all terms on the rest shape),
        by power iteration on finite-difference products K·u: the explicit forces' limit."""
        x0 = model.rest_vertices_um
        st = State(model, x0)

        def ku(u_r):
            return self.T.T @ stiffness_times(st, self._terms, x0, (self.T @ u_r).reshape(-1, 3)).ravel()

        a_r = self.T.T @ self.C @ self.T
        lam = largest_eigenvalue(ku, self._solve, lambda u: float(u @ (a_r @ u)),
                                 np.random.default_rng(0).standard_normal(self.T.shape[1]), iterations)
        return 2.0 / max(lam, 1e-300)

    # ---- the floating trap
    def _follow_trap(self, control) -> None:
        """Take the Control's trap stiffness when it was set anew (the rank-3 update)."""
        if control is not None and control.trap_revision != self._trap_revision:
            self._trap_revision = control.trap_revision
            if not np.array_equal(control.trap_stiffness_pN_per_um, self.trap_stiffness_pN_per_um):
                self.trap_stiffness_pN_per_um = np.array(control.trap_stiffness_pN_per_um, dtype=np.float64)
                self._update_rank3()

    def centroid_um(self, x: np.ndarray) -> np.ndarray:
        """Area-weighted vertex centroid x̄ (µm): the translation the trap spring acts on."""
        return self._w @ x

    # ---- a step
    def step(self, state: State, control=None, dt: float | None = None) -> None:
        m = self.model
        if dt is not None and dt != self.dt0_s:
            self.dt0_s = float(dt)
            self._factor(self.dt0_s)
        dt = self.dt0_s
        self._follow_trap(control)
        f = state.forces_pN()
        x = state.vertices_um()
        center = control.trap_center_um if control is not None else None
        if center is not None:
            f = f - self._w[:, None] * (self.trap_stiffness_pN_per_um @ (self.centroid_um(x) - center))
        rhs = f.ravel()
        if self.mass_scale > 0:
            rhs = rhs + self.mass / dt * state.v.numpy().astype(np.float64).ravel()
        v_r = self._solve(self.T.T @ rhs)
        if self.volume is not None:
            g = self.volume.gradient_um2(state)
            g_r = self.T.T @ g.ravel()
            y_g = self._solve(g_r)
            p = -float(g_r @ v_r) / float(g_r @ y_g)
            v_r = v_r + p * y_g
            f = f + p * g
            self.volume.set_pressure(state, p)
        # the force the step balanced (the residual): with pressure and trap spring, in the free
        # coordinates (T has orthonormal columns: the poles' reactions across their axes drop out)
        f = (self.T @ (self.T.T @ f.ravel())).reshape(-1, 3)
        state.f.assign(f.astype(m.np_dtype))
        v = (self.T @ v_r).reshape(-1, 3)
        state.v.assign(v.astype(m.np_dtype))
        if self._post:
            for c in self._post:
                c.project_force(state)
            v = state.v.numpy().astype(np.float64)
        state.set_positions(x + dt * v)

    def describe(self) -> dict:
        return {"name": self.name, "dt_s": self.dt0_s, "stability_limit_s": self.limit_s,
                "viscosity": "Kelvin-Voigt, implicit", "retardation_time_s": self.tau_s,
                "mass_scale": self.mass_scale, "drag_medium_pN_s_per_um": self.drag_medium_pN_s_per_um,
                "drag_cytosol_pN_s_per_um": self.drag_cytosol_pN_s_per_um,
                "stiffness_nonzeros": int(self.K0.nnz)}
