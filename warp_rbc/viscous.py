"""Physical dissipation, taken implicitly: the finite-strain Kelvin–Voigt membrane and the drag
of the fluids (docs/physics.md §6, §9.2).

Viscous force f_v = −τ K_v(x) v − Γ v, with
- τ = η_m/μ the retardation time (η_m = ``membrane.viscosity_pN_s_per_um``, μ = Eh/(2(1+ν)));
- K_v(x) = J(x)ᵀ W J(x): J(x) the Jacobian of each mirrored term's own strain measure on the
  current shape — the Green strain of each triangle (``hookean``), the length of each spring,
  the area of each local area spring, the curvature measure M_i − H0_i A_i of each vertex
  (bending) — and W the elastic law's tangent in those measures at rest (A0·(2(μ+λ), 2μ, 4μ)
  on the triangle's dilation, normal-difference and shear strains; k_e; K_a/A0; 4κ/A_i).
  The viscous stress is τ × the elastic tangent × the strain rate J v: a rigid motion of any
  shape has J v = 0 and dissipates nothing, and at the stress-free rest shape K_v = K₀, the
  tangent stiffness, so every mode of the linearized membrane relaxes with τ (docs/physics.md
  §9.2). The ``linear`` law is geometrically linear: its J is the rest shape's (K_v = K₀ at
  any shape; not frame-indifferent, like its elasticity);
- Γ the local drag of the fluids, γ_i = 3η A_i/(2R) per vertex (area A_i, equivalent radius R):
  the medium's sums to the Stokes drag 6πη_medium R of the cell moving as a whole; the cytosol's
  gets the same share with its rigid-translation part removed (a rank-3 correction).

The step (docs/physics.md §9.3), linearised implicit with the mirrored elastic forces taken
half-implicitly (θ = ½, a Padé (1,1) step on every Kelvin–Voigt mode):
    (M/dt + (τ + θ dt) K_v(x) + Γ) v⁺ = M v/dt + f(x) + p g,   x⁺ = x + dt v⁺,
f the elastic, bending, optical and load forces at x, M the numerical mass (the enclosed fluid's
× ``solver.mass_scale``; ``overdamped`` takes M = 0), p the interior pressure (the multiplier
that keeps g·v⁺ = 0, g = ∂V/∂x). The system of the current shape is solved by conjugate
gradients preconditioned with a Cholesky factor of the same operator on an earlier shape (block
Cholesky in the band order, warp_rbc.band_cholesky, held in float32), deflated on the current
shape's rigid motions and on the last RECYCLED_STEPS steps' solutions (the step's velocity turns
slowly, so their Galerkin solution holds the soft modes the lagged factor misses), factorised
anew when the solve needs more than REFACTOR_ITERATIONS iterations. While the loads hold still
(after a change, until the next: the light steady, the light off, no ramp) the step grows,
RECOVERY_DELAY_TAU × τ after the change, to τ/STEPS_PER_RETARDATION_RECOVERY
(:meth:`ViscousSolver.recovery_stride`). Unknowns are the
coordinates the pole constraint leaves free. In the floating trap the net optical force follows
the trap stiffness K_trap (3×3, measured) between retraces and that spring is implicit:
f_trap = F(x_trace) − K_trap (x̄ − x̄_trace), x̄ the area-weighted centroid.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import warp as wp
from scipy.sparse.linalg import splu

from .band_cholesky import MIN_BLOCK, BandCholesky, band_order, bandwidth
from .bending import BendingTerm
from .constraints import RigidMotionConstraint
from .elastic import LocalAreaTerm, MembraneTerm, SpringTerm
from .errors import InstabilityError
from .integrate import AUTO_SAFETY, Solver, choose_dt, largest_eigenvalue
from .kernels import strain_rates as KS
from .launches import launch
from .model import Model, State
from .term import stiffness_times
from .volume import VolumeConstraint

#: time steps per retardation time τ when dt is "auto": the θ = ½ step gives a mode of rate 1/τ
#: the factor (1 − dt/2τ)/(1 + dt/2τ) per step, e^(−dt/τ) to (dt/τ)³/12 — the apparent τ is
#: (dt/τ)²/12 = 0.013 % short at dt = τ/25 (the step decays a little faster); the light and the
#: loads that are not mirrored stay explicit (a dead load between retraces), and τ/25 keeps a
#: creep under light monotone (tests/test_viscous.py, a step in the traps' separation) where
#: τ/10 overshoots
STEPS_PER_RETARDATION = 25
#: time steps per τ while the loads hold still (from RECOVERY_DELAY_TAU after a change until the
#: next; the light retraced at the same simulated-time cadence): the step grows to an integer
#: multiple of the nominal one, at most τ/5 — an apparent τ (dt/τ)²/12 = 0.33 % short
STEPS_PER_RETARDATION_RECOVERY = 5
#: the stride starts this many τ after a change of the loads: the prestressed shape's fast modes
#: (rates above 5/τ, which a step of τ/5 would not resolve) decay at the nominal step first, by
#: e⁻⁵ at least — a start after a discontinuity in the manner of Rannacher's for Crank–Nicolson
RECOVERY_DELAY_TAU = 1.0
#: STEPS_PER_RETARDATION for a floating cell (``constraints.mode = "trap"``): its translation in the trap
#: relaxes in γ/k_trap ≈ 2–10 ms (dual trap, 1 mPa·s), faster than τ/10, and each retrace is a
#: Newton step on the position that needs the shape to change little in between
STEPS_PER_RETARDATION_FLOATING = 50
#: implicit share of the mirrored elastic forces (the Crank–Nicolson weight)
THETA = 0.5
#: terms with a local strain measure that the viscous law mirrors (the global area and volume
#: terms are rank-one couplings of all vertices and carry no viscosity)
MIRRORED_TERMS = (MembraneTerm, SpringTerm, LocalAreaTerm, BendingTerm)
#: regularization of the viscous operator, relative to its mean diagonal (rigid modes of a free
#: cell without drag)
REGULARIZATION = 1e-10
#: relative residual of the conjugate-gradient solve of the current shape's system: a solve far
#: finer than the step it serves buys nothing. The θ = ½ step's own error on a mode of rate 1/τ is
#: (dt/τ)³/12 of its amplitude a step (5 × 10⁻⁶ at τ/25, 7 × 10⁻⁴ at τ/5); on
#: ``scenes/relaxation.toml`` a residual of 10⁻⁴ moves the recorded major axis by at most
#: 2 × 10⁻⁶ µm and τ by < 10⁻⁴ ms from a 10⁻⁸ solve's (the step's own error against τ/25 throughout:
#: 7 × 10⁻⁴ µm), in 70 iterations and 3 factorisations against 151 and 5 at 10⁻⁶
CG_TOLERANCE = 1e-4
#: a solve that needs more iterations than this factorises the current shape's operator
REFACTOR_ITERATIONS = 4
#: conjugate-gradient iterations before a solve gives up and factorises the current operator
CG_MAX_ITERATIONS = 40
#: precision in which the lagged factor is held where it only preconditions the conjugate-gradient
#: solve (K_v changes with the shape): computed in float64, held in float32 it halves the memory
#: a solve reads; the solve still reaches CG_TOLERANCE on the float64 operator. Where the factor
#: is the solve itself (K_v constant: the ``linear`` law alone) it is float64
PRECONDITIONER_DTYPE = np.float32
#: the band factor is used while it holds at most this many entries (float64: 8 bytes each;
#: level 4 holds 7.4 M), SuperLU beyond
BAND_ENTRIES_LIMIT = 40_000_000
#: previous steps whose solutions (velocity and volume-gradient response) deflate the solve: the
#: step's velocity turns slowly, so the Galerkin solution on their span is most of the new one
RECYCLED_STEPS = 4


def retardation_time_s(model: Model) -> float:
    """τ = η_m/μ (s), μ = Eh/(2(1+ν)) the 2D shear modulus (docs/physics.md §5, §6)."""
    return model.membrane.viscosity_pN_s_per_um / model.lame_uN_per_m[0]


class StrainRates:
    """The strain measures of the mirrored terms, their Jacobian J(x) (sparse, measures × 3V) and
    the elastic tangent W at rest in them (docs/physics.md §9.2): K_v(x) = Jᵀ W J, the strain
    rates J v, the viscous force −τ K_v v and the dissipation τ (Jv)ᵀ W (Jv).

    Measures: per triangle (``linear``/``hookean``) the Green strain as e_a = (E₀₀+E₁₁)/√2,
    e_b = (E₀₀−E₁₁)/√2, E₀₁ with weights A0·(2(μ+λ), 2μ, 4μ) (the Hessian of A0[μ tr E² +
    (λ/2)(tr E)²]); per spring its length (k_e); per local area spring the triangle area
    (K_a/A0); per vertex the bending measure s_i = M_i − H0_i A_i (4κ/A_i at rest: the
    Hessian of 2κ s_i²/A_i at s = 0). Every measure is invariant under rigid motions, so
    J(x)(ω × x + c) = 0 on any shape; the ``linear`` law's J is the rest shape's."""

    def __init__(self, model: Model, terms):
        self.model = model
        X = model.rest_vertices_um
        self.n = n = model.n_vertices
        faces = np.asarray(model.faces, dtype=np.int64)
        edges = np.asarray(model.edges, dtype=np.int64)
        opp = np.asarray(model.edge_opposite, dtype=np.int64)
        self._faces, self._edges, self._opp = faces, edges, opp
        self._dm = model.arrays.face_dm_inv.numpy().astype(np.float64)
        #: the Jacobian is host data of the solve: its kernels run on the CPU
        self._device = dev = "cpu"
        self._rest = wp.array(np.asarray(X, dtype=np.float64), dtype=wp.vec3d, device=dev)
        self._wfaces = wp.array(faces.astype(np.int32), dtype=wp.vec3i, device=dev)
        self._wedges = wp.array(edges.astype(np.int32), dtype=wp.vec2i, device=dev)
        self._wopp = wp.array(opp.astype(np.int32), dtype=wp.vec2i, device=dev)
        self._wdm = wp.array(self._dm, dtype=wp.mat22d, device=dev)
        self._blocks = []   # (kind, first entry, extra kernel input)
        rows, verts, weights = [], [], []
        offset = 0  # measures (rows) so far
        entry = 0   # entries (row, vertex) so far
        self.constant = True
        self._linear_rows = None
        for t in terms:
            if isinstance(t, MembraneTerm):
                nf = len(faces)
                mu, lam = (float(v) for v in model.lame_uN_per_m)
                a0 = model.face_area0_um2
                r = offset + 3 * np.arange(nf)[:, None] + np.arange(3)[None, :]     # (F, 3 measures)
                rows.append(np.repeat(r, 3, axis=1).ravel())                         # measure-major, 3 vertices each
                verts.append(np.tile(faces, (1, 3)).ravel())
                weights.append((a0[:, None] * np.array([2.0 * (mu + lam), 2.0 * mu, 4.0 * mu])[None, :]).ravel())
                self._blocks.append(("cst-linear" if t.name == "linear" else "cst", entry, None))
                if t.name != "linear":
                    self.constant = False
                offset += 3 * nf
                entry += 9 * nf
            elif isinstance(t, SpringTerm):
                ne = len(edges)
                rows.append(np.repeat(offset + np.arange(ne), 2))
                verts.append(edges.ravel())
                weights.append(np.asarray(t.stiffness_pN_per_um, dtype=np.float64))
                self._blocks.append(("spring", entry, None))
                self.constant = False
                offset += ne
                entry += 2 * ne
            elif isinstance(t, LocalAreaTerm):
                nf = len(faces)
                rows.append(np.repeat(offset + np.arange(nf), 3))
                verts.append(faces.ravel())
                weights.append(float(t.modulus) / model.face_area0_um2)
                self._blocks.append(("area", entry, None))
                self.constant = False
                offset += nf
                entry += 3 * nf
            elif isinstance(t, BendingTerm):
                a_v = self._vertex_area(X)
                h0 = np.asarray(t.rest_mean_curvature_per_um, dtype=np.float64)
                quad = np.stack([edges[:, 0], edges[:, 1], opp[:, 0], opp[:, 1]], axis=1)       # (E, 4)
                r_e = np.repeat(edges, 4, axis=1)                                               # rows a,a,a,a,b,b,b,b
                v_e = np.tile(quad, (1, 2))
                r_f = np.repeat(faces, 3, axis=1)                                               # rows i,i,i,j,j,j,k,k,k
                v_f = np.tile(faces, (1, 3))
                rows.append(offset + np.concatenate([r_e.ravel(), r_f.ravel()]))
                verts.append(np.concatenate([v_e.ravel(), v_f.ravel()]))
                weights.append(4.0 * t.kappa_pN_um / a_v)
                self._blocks.append(("bending", entry, wp.array(h0, dtype=wp.float64, device=self._device)))
                self.constant = False
                offset += n
                entry += 8 * len(edges) + 9 * len(faces)
        self.n_measures = offset
        if not rows:
            self.weights = np.zeros(0)
            self._J_const = sp.csr_matrix((0, 3 * n))
            self.constant = True
            return
        row = np.concatenate(rows)
        vert = np.concatenate(verts)
        self.weights = np.concatenate(weights)
        col = (3 * vert[:, None] + np.arange(3)[None, :]).ravel()
        row3 = np.repeat(row, 3)
        key = row3 * (3 * n) + col
        uniq, inverse = np.unique(key, return_inverse=True)
        #: CSR value of each entry coordinate (entry × 3 + coordinate)
        self._slot = wp.array(inverse.astype(np.int32), dtype=wp.int32, device=dev)
        self._indices = (uniq % (3 * n)).astype(np.int32)
        urow = uniq // (3 * n)
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(urow, minlength=offset))]).astype(np.int32)
        self._nnz = len(uniq)
        self._data = wp.zeros(self._nnz, dtype=wp.float64, device=dev)
        # the transpose's pattern, and where each of its values sits in J's
        order = sp.csr_matrix((np.arange(1, self._nnz + 1, dtype=np.float64), self._indices, self._indptr),
                              shape=(offset, 3 * n)).T.tocsr()
        self._transpose = order.data.astype(np.int64) - 1
        self._t_indices, self._t_indptr = order.indices, order.indptr
        self._J_rest = self.jacobian(X, rest=True)

    def _vertex_area(self, x):
        f = self._faces
        a3 = 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1) / 3.0
        return np.bincount(f.ravel(), weights=np.repeat(a3, 3), minlength=self.n)

    def _launch_blocks(self, x: np.ndarray, data) -> None:
        """Every block's entries of J(x) added into ``data`` (kernels/strain_rates.py)."""
        dev = self._device
        xd = wp.array(np.asarray(x, dtype=np.float64), dtype=wp.vec3d, device=dev)
        for kind, base, extra in self._blocks:
            if kind in ("cst", "cst-linear"):
                xx = self._rest if kind == "cst-linear" else xd
                launch(KS.green_strain_jacobian, len(self._faces),
                       [xx, self._wfaces, self._wdm, base, self._slot, data], dev)
            elif kind == "spring":
                launch(KS.spring_length_jacobian, len(self._edges), [xd, self._wedges, base, self._slot, data], dev)
            elif kind == "area":
                launch(KS.area_jacobian, len(self._faces), [xd, self._wfaces, base, self._slot, data], dev)
            elif kind == "bending":
                launch(KS.bending_edge_jacobian, len(self._edges),
                       [xd, self._wedges, self._wopp, base, self._slot, data], dev)
                launch(KS.bending_area_jacobian, len(self._faces),
                       [xd, self._wfaces, extra, base + 8 * len(self._edges), self._slot, data], dev)

    def jacobian(self, x: np.ndarray, rest: bool = False) -> sp.csr_matrix:
        """J(x) (measures × 3V, csr)."""
        if self.n_measures == 0:
            return sp.csr_matrix((0, 3 * self.n))
        if self.constant and not rest and hasattr(self, "_J_rest"):
            return self._J_rest
        self._data.zero_()
        self._launch_blocks(x, self._data)
        return sp.csr_matrix((self._data.numpy().copy(), self._indices, self._indptr),
                             shape=(self.n_measures, 3 * self.n))

    def transpose(self, J: sp.csr_matrix) -> sp.csr_matrix:
        """Jᵀ (3V × measures) as csr, from J's values on the fixed pattern (no sort: products
        with it are row-wise, as fast as with J)."""
        return sp.csr_matrix((J.data[self._transpose], self._t_indices, self._t_indptr),
                             shape=(3 * self.n, self.n_measures))

    def stiffness(self, x: np.ndarray) -> sp.csr_matrix:
        """K_v(x) = Jᵀ W J (pN/µm, 3V × 3V)."""
        J = self.jacobian(x)
        return (self.transpose(J) @ sp.diags(self.weights) @ J).tocsr()

    def force_pN(self, x: np.ndarray, v: np.ndarray, tau_s: float) -> np.ndarray:
        """The viscous force −τ K_v(x) v (pN, (V, 3)) of velocities ``v`` (µm/s)."""
        J = self.jacobian(x)
        return -tau_s * (self.transpose(J) @ (self.weights * (J @ np.ravel(v)))).reshape(-1, 3)

    def dissipation_pN_um_per_s(self, x: np.ndarray, v: np.ndarray, tau_s: float) -> float:
        """τ (Jv)ᵀ W (Jv) (pN·µm/s): the power the viscous force takes from ``v``."""
        r = self.jacobian(x) @ np.ravel(v)
        return float(tau_s * np.sum(self.weights * r * r))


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


class _SuperLU:
    """SuperLU of the sparse matrix ``a`` (minimum-degree ordering of AᵀA + A, symmetric mode) in
    ``dtype``; :meth:`solve` takes and gives float64."""

    def __init__(self, a: sp.spmatrix, dtype=np.float64):
        self.dtype = np.dtype(dtype)
        self._lu = splu(sp.csc_matrix(a, dtype=dtype), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(np.asarray(b, dtype=self.dtype)).astype(np.float64)


class ViscousSolver(Solver):
    """The implicit viscous step of the module docstring. ``integrator``: ``"damped"`` (numerical
    mass) or ``"overdamped"`` (M = 0). Of ``constraints``, the step enforces the volume
    constraint itself (its multiplier is the pressure of the solve) and applies the rigid-motion
    removal again after the solve; the trap spring is the Control's."""

    physical_time = True
    #: the step measures its own stability limit (on its implicit operator): a re-estimate of the
    #: explicit M⁻¹K limit does not apply to it
    measures_own_limit = True

    def __init__(self, model: Model, terms, constraints, integrator: str, dt_s: float | str,
                 source: str = "<scene>", mass_scale: float = 1.0, check_limit: bool = True):
        self.name = integrator
        self.tau_s = retardation_time_s(model)
        self.volume = next((c for c in constraints if isinstance(c, VolumeConstraint)), None)
        #: constraints whose velocity projection follows the solve (the rigid-motion removal of "free")
        self._post = [c for c in constraints if isinstance(c, RigidMotionConstraint)]
        n = model.n_vertices
        self.model = model
        self.T = free_coordinates(model)
        self.Tt = self.T.T.tocsr()
        mirrored = [t for t in terms if isinstance(t, MIRRORED_TERMS)] if self.tau_s > 0 else []
        #: the strain measures of the mirrored terms (no viscous membrane when τ = 0)
        self.rates = StrainRates(model, mirrored)
        self.theta = THETA if self.tau_s > 0 else 0.0
        self.K0 = self.rates.stiffness(model.rest_vertices_um) if self.tau_s > 0 else sp.csr_matrix((3 * n, 3 * n))
        area = model.vertex_area0_um2
        w = area / area.sum()
        per = 1.5e-3 * area / model.equivalent_radius_um  # γ_i per mPa·s (pN·s/µm)
        self.drag_medium_pN_s_per_um = float(per.sum() * model.medium_viscosity_mPa_s)
        self.drag_cytosol_pN_s_per_um = float(per.sum() * model.cell_viscosity_mPa_s)
        self.gamma = np.repeat(per * (model.medium_viscosity_mPa_s + model.cell_viscosity_mPa_s), 3)
        self.mass = np.repeat(model.mass * float(mass_scale), 3) if integrator == "damped" else np.zeros(3 * n)
        self.mass_scale = float(mass_scale) if integrator == "damped" else 0.0
        #: the viscous operator on the rest shape, τK₀ + Γ (pN·s/µm)
        self.C = (self.tau_s * self.K0 + sp.diags(self.gamma)).tocsr()
        self.U = self.T.T @ sp.csr_matrix(
            (np.tile(w, 3), (np.ravel(3 * np.arange(n)[None, :] + np.arange(3)[:, None]), np.repeat(np.arange(3), n))),
            shape=(3 * n, 3)).toarray()
        self.trap_stiffness_pN_per_um = np.zeros((3, 3))
        self._trap_revision = 0
        self._w = w
        self._terms = [t for t in terms if t.has_stiffness]
        self._dt = None
        self.factorizations = 0
        self.cg_iterations = 0
        self.solves = 0
        #: columns of the solves whose deflation-space Galerkin solution met the tolerance, with no
        #: band solve
        self.galerkin_columns = 0
        #: relative residual the conjugate-gradient solve stops at
        self.cg_tolerance = CG_TOLERANCE
        #: steps per τ while the loads hold still (STEPS_PER_RETARDATION_RECOVERY; 0: no longer step)
        self.recovery_steps = STEPS_PER_RETARDATION_RECOVERY
        #: nominal steps (dt0_s) per step: the recovery stride once taken (:meth:`recovery_stride`)
        self.stride = 1
        #: precision of the factor where it preconditions the solve (PRECONDITIONER_DTYPE)
        self.factor_dtype = PRECONDITIONER_DTYPE
        self._refactor = False
        #: steps whose solutions join the rigid motions in the deflation space (0: the rigid motions alone)
        self.recycled_steps = RECYCLED_STEPS
        self._recycled: list[np.ndarray] = []
        self._order, self._banded = None, True  # the band order of the operator's pattern (first factor)
        self._factor(None, model.rest_vertices_um, self.K0)
        limit = self._stability_limit(model)
        steps = STEPS_PER_RETARDATION_FLOATING if model.constraints.mode == "trap" else STEPS_PER_RETARDATION
        dt = choose_dt(dt_s, limit, f"implicit-viscosity {integrator} step", source,
                       cap_s=self.tau_s / steps if self.tau_s > 0 else None, check_limit=check_limit)
        super().__init__(model, dt, limit)
        if self._factor_per_step_length:
            self._factor(dt, model.rest_vertices_um, self.K0)
        else:
            self._take_step_length(dt)

    @property
    def _factor_is_solve(self) -> bool:
        """The factor is the step's solve (K_v constant: the ``linear`` law, or no viscosity), not a
        preconditioner of it."""
        return self.rates.constant or self.tau_s == 0

    @property
    def _factor_per_step_length(self) -> bool:
        """Each step length gets its own factor: where the factor is the solve, or holds M/dt
        (``damped``); else :meth:`_take_step_length` keeps it."""
        return self._factor_is_solve or self.mass_scale > 0

    def _take_step_length(self, dt: float) -> None:
        """A new step length with the factor kept: where the factor only preconditions the solve
        and there is no mass (``overdamped``), the operator of another step length differs from the
        factorised one by θ Δdt K_v — at most θ dt/τ = 10 % of its stiffness at the recovery stride
        — which the conjugate-gradient solve takes up (REFACTOR_ITERATIONS still applies); the
        rank-3 terms follow the new dt."""
        self._dt = dt
        self._update_rank3()

    def limit_of(self, estimate) -> float:
        """The explicit forces' limit this step measured on its own operator (an estimate of
        M⁻¹K alone does not apply to it)."""
        return self.limit_s

    def force_constraints(self, constraints: list) -> list:
        """All but the volume constraint, whose multiplier the solve computes."""
        return [c for c in constraints if c is not self.volume]

    # ---- the linear algebra
    def _stiffness_weight(self, dt: float | None) -> float:
        """τ + θ dt: the factor of K_v in the step's operator (τ alone for the stability estimate)."""
        return self.tau_s + (self.theta * dt if dt else 0.0)

    def _factor(self, dt: float | None, x: np.ndarray, kv: sp.csr_matrix | None = None) -> None:
        """Factor A = Tᵀ(M/dt + (τ + θdt) K_v(x) + Γ)T (+ a tiny multiple of I) and the rank-3
        translation terms: the block Cholesky of warp_rbc.band_cholesky in the band order
        (computed once: the pattern is the mesh's), or SuperLU where the band would hold more
        than BAND_ENTRIES_LIMIT entries; float64 where the factor is the solve (K_v constant),
        else ``factor_dtype`` (a preconditioner)."""
        if kv is None:
            kv = self.rates.stiffness(x) if self.tau_s > 0 else self.K0
        a = self._stiffness_weight(dt) * kv + sp.diags(self.gamma + (self.mass / dt if dt else 0.0))
        a_r = (self.Tt @ a @ self.T).tocsr()
        # a tiny multiple of I only where nothing else holds the rigid modes (no mass: overdamped)
        self._reg = REGULARIZATION * float(np.abs(a_r.diagonal()).mean()) if not (dt and np.all(self.mass > 0)) else 0.0
        a_r = a_r + self._reg * sp.identity(a_r.shape[0], format="csr")
        dtype = np.float64 if self._factor_is_solve else self.factor_dtype
        if self._order is None:
            self._order = band_order(a_r)
            self._banded = a_r.shape[0] * max(bandwidth(a_r, self._order), MIN_BLOCK) * 2 <= BAND_ENTRIES_LIMIT
        self._lu = BandCholesky(a_r, self._order, dtype) if self._banded else _SuperLU(a_r, dtype)
        self._dt = dt
        self._x_factored = np.array(x, dtype=np.float64)
        self._Z = self._lu.solve(self.U)
        self._update_rank3()
        self.factorizations += 1
        self._refactor = False

    def _update_rank3(self) -> None:
        """S = dt·K_trap − γ_cytosol·I (3×3): the implicit trap spring and the cytosol's translation part."""
        k = 0.5 * (self.trap_stiffness_pN_per_um + self.trap_stiffness_pN_per_um.T)
        lam, vec = np.linalg.eigh(k)
        k_psd = (vec * np.maximum(lam, 0.0)) @ vec.T
        self._S = (self._dt or 0.0) * k_psd - self.drag_cytosol_pN_s_per_um * np.eye(3)
        self._Y = np.linalg.inv(np.eye(3) + self._S @ (self.U.T @ self._Z))

    def _solve(self, b: np.ndarray) -> np.ndarray:
        """(A₀ + U S Uᵀ)⁻¹ b by Sherman–Morrison–Woodbury, A₀ the factorised operator."""
        y = self._lu.solve(b)
        return y - self._Z @ (self._Y @ (self._S @ (self.U.T @ y)))

    def operator(self, x: np.ndarray, dt: float):
        """q ↦ (Tᵀ(M/dt + (τ + θdt) K_v(x) + Γ)T + U S Uᵀ + reg) q on the shape ``x`` (reduced
        coordinates, one column or several)."""
        J = self.rates.jacobian(x)
        Jt = self.rates.transpose(J)
        wk = self._stiffness_weight(dt) * self.rates.weights
        diag = self.gamma + self.mass / dt
        T, Tt, U, S, reg = self.T, self.Tt, self.U, self._S, self._reg

        def apply(q):
            v = T @ q
            av = diag[:, None] * v + Jt @ (wk[:, None] * (J @ v)) if v.ndim == 2 else \
                diag * v + Jt @ (wk * (J @ v))
            return Tt @ av + U @ (S @ (U.T @ q)) + reg * q

        return apply

    def solve(self, x: np.ndarray, b: np.ndarray, dt: float) -> np.ndarray:
        """The step's system on the shape ``x`` for the columns of ``b`` (reduced coordinates):
        the factorised operator's solution when K_v does not change with the shape, otherwise
        conjugate gradients to ``cg_tolerance``, preconditioned by the factorised operator
        deflated on the rigid motions and the last ``recycled_steps`` solutions, each column a
        CG of its own: the deflation space's Galerkin solution is taken for a column where it
        meets the tolerance (no band solve), else that column starts from the preconditioner's
        solution and iterates until it converges; more than REFACTOR_ITERATIONS iterations mark
        the operator for factorisation on the next step."""
        self.solves += 1
        if self._factor_is_solve:
            return self._solve(b)
        op = self.operator(x, dt)
        prec, galerkin = self._deflated(op, x)
        tol = self.cg_tolerance * np.maximum(np.linalg.norm(b, axis=0), 1e-300)
        y, r = galerkin(b)  # the deflation space's own solution, its residual without a product with A
        a = np.linalg.norm(r, axis=0) > tol  # the columns still to solve, each a CG of its own
        self.galerkin_columns += int(np.count_nonzero(~a))
        if a.any():
            y[:, a] = prec(b[:, a])
            r[:, a] = b[:, a] - op(y[:, a])
            a = np.linalg.norm(r, axis=0) > tol
        p, rz = np.zeros_like(b), np.zeros(b.shape[1])
        it = 0
        while a.any() and it < CG_MAX_ITERATIONS:
            z = prec(r[:, a])
            rz_new = np.sum(r[:, a] * z, axis=0)
            beta = np.where(rz[a] > 0, rz_new / np.where(rz[a] > 0, rz[a], 1.0), 0.0)  # 0: the first
            p[:, a] = z + beta * p[:, a]
            rz[a] = rz_new
            q = op(p[:, a])
            pq = np.sum(p[:, a] * q, axis=0)
            alpha = np.where(pq > 0, rz_new / np.where(pq > 0, pq, 1.0), 0.0)
            y[:, a] += alpha * p[:, a]
            r[:, a] -= alpha * q
            it += 1
            a = a & (np.linalg.norm(r, axis=0) > tol)
        self.cg_iterations += it
        if it > REFACTOR_ITERATIONS:
            self._refactor = True
        if self.recycled_steps > 0:
            self._recycled = (self._recycled + [y])[-self.recycled_steps:]
        return y

    def _deflated(self, op, x: np.ndarray):
        """The factorised operator P as a preconditioner, deflated on a space R: the rigid motions
        of the current shape (translations, rotations ω × x in the free coordinates), which the
        factorised shape's K_v does not annihilate, and the solutions of the last
        ``recycled_steps`` steps (the soft, nearly isometric modes the step's velocity is made
        of, whose tangent turns with the shape): z = Q r + (I − QA) P⁻¹ (I − AQ) r,
        Q = R (RᵀAR)⁻¹ Rᵀ (the balancing preconditioner, symmetric; exact on R, so a solution
        in R costs no iteration). A is symmetric, so Q A y = R (RᵀAR)⁻¹ (AR)ᵀ y needs no product
        with A beyond AR. Returns the preconditioner and the Galerkin solution on R,
        b ↦ (Q b, b − AR (RᵀAR)⁻¹ Rᵀ b) (the solution and its residual: no solve, no product)."""
        xc = x - x.mean(axis=0)
        modes = np.zeros((len(x), 3, 6))  # (vertex, coordinate, mode): translations, then e_d × xc
        modes[:, [0, 1, 2], [0, 1, 2]] = 1.0
        modes[:, 1, 3], modes[:, 2, 3] = -xc[:, 2], xc[:, 1]
        modes[:, 0, 4], modes[:, 2, 4] = xc[:, 2], -xc[:, 0]
        modes[:, 0, 5], modes[:, 1, 5] = -xc[:, 1], xc[:, 0]
        R = np.column_stack([self.T.T @ modes.reshape(-1, 6), *self._recycled])
        R, tri = np.linalg.qr(R / np.maximum(np.linalg.norm(R, axis=0), 1e-300))
        d = np.abs(np.diag(tri))
        R = R[:, d > 1e-10 * d.max()]   # a recycled solution already in the span adds nothing
        AR = op(R)
        E = R.T @ AR
        Einv = np.linalg.pinv(0.5 * (E + E.T))

        def apply(r):
            y = self._solve(r - AR @ (Einv @ (R.T @ r)))
            return R @ (Einv @ (R.T @ r - AR.T @ y)) + y

        def galerkin(b):
            c = Einv @ (R.T @ b)
            return R @ c, b - AR @ c

        return apply, galerkin

    def _stability_limit(self, model: Model) -> float:
        """2/λ_max of A⁻¹K on the rest shape (s): 2τ where every term with a stiffness is mirrored
        (then K = K₀ on the stress-free rest shape, tests/test_finite_strain_viscosity.py, and
        u·K₀u / u·(τK₀ + Γ)u ≤ 1/τ for every u: a bound, no measurement), else
        :meth:`_power_limit`."""
        if self.tau_s > 0 and all(isinstance(t, MIRRORED_TERMS) for t in self._terms):
            return 2.0 * self.tau_s
        return self._power_limit(model)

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

    def take_dt(self, dt: float | None) -> None:
        """The loop's nominal step ``dt`` (s; the step taken is ``stride`` of them): reported as
        ``dt_s``; the operator is factorised for the step actually taken, in :meth:`step`."""
        if dt is not None:
            self.dt0_s = float(dt)

    @property
    def recovery_delay_s(self) -> float:
        """Time after a change of the loads before the stride starts (s): RECOVERY_DELAY_TAU × τ."""
        return RECOVERY_DELAY_TAU * self.tau_s

    def recovery_stride(self, dt_s: float) -> int:
        """Steps of ``dt_s`` taken as one from now on, while the loads hold still (until their next
        change: docs/physics.md §9.3): as many as fit in τ/STEPS_PER_RETARDATION_RECOVERY and in
        AUTO_SAFETY × the stability limit. The θ = ½ step's apparent τ is (dt/τ)²/12 short on
        every mode; the light, a dead load between traces, is retraced at the same simulated-time
        cadence as at the nominal step."""
        if self.tau_s <= 0 or self.recovery_steps <= 0:
            return 1
        longest = min(self.tau_s / self.recovery_steps, AUTO_SAFETY * self.limit_s)
        self.stride = max(1, int(np.floor(longest / dt_s * (1.0 + 1e-9))))
        return self.stride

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
        x = state.vertices_um()
        dt = float(dt) if dt is not None else self.dt0_s * self.stride
        if self._refactor or (dt != self._dt and self._factor_per_step_length):  # a drifted shape, a new dt
            try:
                self._factor(dt, x)
            except np.linalg.LinAlgError as exc:
                raise InstabilityError(state.step, state.time_s, "the viscous operator is not positive definite on "
                                       f"this shape (non-finite or degenerate triangles): {exc}") from None
        elif dt != self._dt:  # the stride, a backoff: the factor still preconditions
            self._take_step_length(dt)
        self._follow_trap(control)
        f = state.forces_pN()
        center = control.trap_center_um if control is not None else None
        if center is not None:
            f = f - self._w[:, None] * (self.trap_stiffness_pN_per_um @ (self.centroid_um(x) - center))
        rhs = f.ravel()
        if self.mass_scale > 0:
            rhs = rhs + self.mass / dt * state.v.numpy().astype(np.float64).ravel()
        b = self.T.T @ rhs
        if self.volume is not None:
            g = self.volume.gradient_um2(state)
            g_r = self.T.T @ g.ravel()
            sol = self.solve(x, np.column_stack([b, g_r]), dt)
            v_r, y_g = sol[:, 0], sol[:, 1]
            p = -float(g_r @ v_r) / float(g_r @ y_g)
            v_r = v_r + p * y_g
            f = f + p * g
            self.volume.set_pressure(state, p)
        else:
            v_r = self.solve(x, b[:, None], dt)[:, 0]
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
        law = "linear (rest-shape tangent)" if self.rates.constant else "finite-strain (strain-rate Jacobian of the current shape)"
        return {"name": self.name, "dt_s": self.dt0_s, "stability_limit_s": self.limit_s,
                "viscosity": f"Kelvin-Voigt, {law}, implicit (theta = {self.theta:g})",
                "retardation_time_s": self.tau_s,
                "mass_scale": self.mass_scale, "drag_medium_pN_s_per_um": self.drag_medium_pN_s_per_um,
                "drag_cytosol_pN_s_per_um": self.drag_cytosol_pN_s_per_um,
                "stiffness_nonzeros": int(self.K0.nnz), "factorizations": self.factorizations,
                "cg_iterations": self.cg_iterations, "solves": self.solves, "galerkin_columns": self.galerkin_columns,
                "recycled_steps": self.recycled_steps, "recovery_stride": self.stride,
                "recovery_dt_s": self.dt0_s * self.stride}
