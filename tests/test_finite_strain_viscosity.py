"""The finite-strain Kelvin–Voigt membrane (docs/physics.md §9.2).

References: a frame-indifferent viscous stress is built from the rate of the membrane's own
strain (the Green strain for the hookean and Skalak triangles), so a rigid motion of any shape has zero strain rate, zero viscous force and zero
dissipation, and internal forces of rotation-invariant measures carry no torque (angular
momentum is conserved); at the stress-free rest shape the Gauss–Newton tangent JᵀWJ of a law
equals its Hessian, so every mode of the linearized membrane relaxes with τ = η_m/μ; for the St
Venant–Kirchhoff membrane with the Green-strain-rate viscosity, an affine stretch x = F(t)X of
any amplitude is an exact free solution with λ² − 1 ∝ e^(−t/τ) along each axis (the stress
C(E + τĖ) vanishes on every triangle); the `linear` law is geometrically linear (not expected to
be frame-indifferent).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from warp_rbc.build import build_terms
from warp_rbc.elastic import LocalAreaTerm, MembraneTerm, SpringTerm
from warp_rbc.geometry import icosphere
from warp_rbc.model import Model
from warp_rbc.scene import MembraneSpec, TimelinePoint, load_scene, scene_from_dict
from warp_rbc.simulation import Simulation
from warp_rbc.viscous import MIRRORED_TERMS, StrainRates, ViscousSolver, sparse_stiffness

RADIUS_UM = 3.554
MU_UN_PER_M = 6.0  # Eh = 18 µN/m, ν = 0.5
LAWS = {
    "hookean": {"model": "hookean"},
    "skalak": {"model": "skalak"},
    "springs": {"model": "springs", "area_modulus_uN_per_m": 6.0},
    "springs-wlc": {"model": "springs", "spring_law": "wlc"},
}


def _model(level=2, **membrane):
    spec = MembraneSpec(Eh_uN_per_m=18.0, poisson_ratio=0.5, bending_modulus_pN_um=0.2, viscosity_pN_s_per_um=0.6,
                        **membrane)
    return Model.build(icosphere(RADIUS_UM, level), spec, medium_viscosity_mPa_s=0.0, cell_viscosity_mPa_s=0.0)


def _deformed(model, seed=0):
    """A strongly deformed shape: 20 % stretch along x, 10 % squeeze along y, a random ripple."""
    rng = np.random.default_rng(seed)
    X = model.rest_vertices_um
    return X * np.array([1.2, 0.9, 1.0]) + 0.03 * rng.standard_normal(X.shape)


@pytest.mark.parametrize("law", ["linear", *LAWS])
def test_the_viscous_tangent_at_rest_is_the_elastic_tangent(law):
    # K_v(X) = JᵀWJ against the finite-difference stiffness of the same terms (membrane, local
    # area, bending): the small-strain viscous operator is τ K₀, whatever the law
    m = _model(**({"model": "linear"} if law == "linear" else LAWS[law]))
    terms = [t for t in build_terms(m) if isinstance(t, MIRRORED_TERMS)]
    k_fd = sparse_stiffness(m, terms)
    k_v = StrainRates(m, terms).stiffness(m.rest_vertices_um)
    assert abs(k_v - k_fd).max() < 1e-7 * abs(k_fd).max()


@pytest.mark.parametrize("law", list(LAWS))
def test_a_rigid_motion_of_a_deformed_cell_has_no_viscous_force_and_no_dissipation(law):
    m = _model(**LAWS[law])
    rates = StrainRates(m, [t for t in build_terms(m) if isinstance(t, MIRRORED_TERMS)])
    x = _deformed(m)
    rng = np.random.default_rng(1)
    generic = rng.standard_normal(x.shape)
    scale_f = np.abs(rates.force_pN(x, generic, 0.1)).max() / np.abs(generic).max()
    scale_p = rates.dissipation_pN_um_per_s(x, generic, 0.1) / np.sum(generic ** 2)
    for omega, c in (([0.0, 0.0, 2.0], [0.0, 0.0, 0.0]), ([1.0, -0.5, 0.3], [0.2, 0.1, -0.4])):
        v = np.cross(omega, x) + np.array(c)
        f = rates.force_pN(x, v, 0.1)
        assert np.abs(f).max() < 1e-13 * scale_f * np.abs(v).max()
        assert abs(rates.dissipation_pN_um_per_s(x, v, 0.1)) < 1e-13 * scale_p * np.sum(v ** 2)
        # the rest shape's tangent (the former law, −τK₀v) does brake it: the check can fail
        k0 = rates.stiffness(m.rest_vertices_um)
        assert np.abs(0.1 * (k0 @ v.ravel())).max() > 1e-3 * scale_f * np.abs(v).max()


@pytest.mark.parametrize("law", ["linear", *LAWS])
def test_with_every_stiffness_mirrored_the_stability_limit_is_two_tau_which_the_power_iteration_meets(law):
    # K = K₀ on the rest shape, so u·Ku / u·(τK₀ + Γ)u ≤ 1/τ: the limit 2/λ_max is at least 2τ,
    # taken without measuring; the power iteration on the same operator (with the medium's drag,
    # which only lowers λ) finds it within 1 % from above
    m = Model.build(icosphere(RADIUS_UM, 2), MembraneSpec(Eh_uN_per_m=18.0, poisson_ratio=0.5,
                    bending_modulus_pN_um=0.2, viscosity_pN_s_per_um=0.6,
                    **({"model": "linear"} if law == "linear" else LAWS[law])),
                    medium_viscosity_mPa_s=1.0, cell_viscosity_mPa_s=0.0)
    solver = ViscousSolver(m, build_terms(m), [], "overdamped", "auto")
    assert solver.limit_s == 2.0 * solver.tau_s
    measured = solver._power_limit(m)
    assert 2.0 * solver.tau_s * (1 - 1e-6) <= measured < 2.02 * solver.tau_s


def test_each_column_of_the_solve_meets_the_tolerance_and_one_in_the_recycled_span_needs_no_band_solve():
    # the lagged factor is of the rest shape, the system of a strongly deformed one: conjugate
    # gradients, each column to its own relative residual; a right-hand side whose solution the
    # last step recycled is solved by the deflation space's Galerkin solution alone
    m = Model.build(icosphere(RADIUS_UM, 2), MembraneSpec(Eh_uN_per_m=18.0, poisson_ratio=0.5,
                    bending_modulus_pN_um=0.2, viscosity_pN_s_per_um=0.6), medium_viscosity_mPa_s=1.0,
                    cell_viscosity_mPa_s=0.0)
    solver = ViscousSolver(m, build_terms(m), [], "overdamped", "auto")
    x, dt = _deformed(m), solver.dt0_s
    op = solver.operator(x, dt)
    rng = np.random.default_rng(3)
    n = solver.T.shape[1]
    b = rng.standard_normal((n, 2)) * np.array([1.0, 1e3])  # columns of very different size
    y = solver.solve(x, b, dt)
    rel = np.linalg.norm(op(y) - b, axis=0) / np.linalg.norm(b, axis=0)
    assert np.all(rel <= solver.cg_tolerance) and solver.cg_iterations > 0
    calls = []
    band = solver._lu.solve
    solver._lu.solve = lambda v: calls.append(np.shape(v)) or band(v)
    b2 = np.column_stack([b[:, 0], rng.standard_normal(n)])
    y2 = solver.solve(x, b2, dt)
    rel = np.linalg.norm(op(y2) - b2, axis=0) / np.linalg.norm(b2, axis=0)
    assert np.all(rel <= solver.cg_tolerance)
    assert solver.galerkin_columns == 1 and calls and all(c in ((n,), (n, 1)) for c in calls)  # the new column alone
    assert np.linalg.norm(y2[:, 0] - y[:, 0]) < 1e-3 * np.linalg.norm(y[:, 0])


def test_a_stiffness_that_is_not_mirrored_has_its_limit_measured():
    # the volume penalty stiffens the rest shape beyond τK₀: the power iteration, below 2τ
    sim = Simulation(load_scene("scenes/relaxation.toml", {**QUICK, "cell.mesh_level": 2, "volume.mode": "penalty",
                                                           "volume.bulk_modulus_Pa": 1e3}))
    assert sim.solver.limit_s < 2.0 * sim.solver.tau_s


def test_the_linear_law_keeps_the_rest_tangent():
    # geometrically linear: the strain of the linear law is linear in x, its tangent is K₀ on any
    # shape (and it is not frame-indifferent, as its elasticity is not)
    m = Model.build(icosphere(RADIUS_UM, 2), MembraneSpec(model="linear", Eh_uN_per_m=18.0, poisson_ratio=0.5, bending_modulus_pN_um=0.0,
                                                         viscosity_pN_s_per_um=0.6),
                    medium_viscosity_mPa_s=0.0, cell_viscosity_mPa_s=0.0)
    rates = StrainRates(m, [t for t in build_terms(m) if isinstance(t, MIRRORED_TERMS)])
    assert rates.constant
    x = _deformed(m)
    assert abs(rates.stiffness(x) - rates.stiffness(m.rest_vertices_um)).max() == 0.0


def _numpy_jacobian_entries(m, terms, x):
    """The entries of J(x) (measure row × vertex × coordinate, in StrainRates' pattern order) by
    plain NumPy: the Green strain of each triangle (F = [x1−x0, x2−x0] D), a spring's unit
    vector, a triangle's area gradient ½ n̂ × (opposite edge), and the bending measure
    s_i = Σ ℓθ/4 − H0_i Σ A_f/3 with ∂θ from the two face normals."""
    f, e, o = m.faces, m.edges, m.edge_opposite
    D = m.arrays.face_dm_inv.numpy().astype(np.float64)

    def area_gradients(x):
        p0, p1, p2 = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
        nu = np.cross(p1 - p0, p2 - p0)
        nu /= np.linalg.norm(nu, axis=1)[:, None]
        return 0.5 * np.stack([np.cross(nu, p2 - p1), np.cross(nu, p0 - p2), np.cross(nu, p1 - p0)], axis=1)

    def dot(p, q):
        return np.einsum("ij,ij->i", p, q)[:, None]

    out = []
    for t in terms:
        if isinstance(t, MembraneTerm):
            xx = m.rest_vertices_um if t.name == "linear" else x
            d1, d2 = xx[f[:, 1]] - xx[f[:, 0]], xx[f[:, 2]] - xx[f[:, 0]]
            c0 = d1 * D[:, 0, 0, None] + d2 * D[:, 1, 0, None]
            c1 = d1 * D[:, 0, 1, None] + d2 * D[:, 1, 1, None]
            g00 = (c0 * D[:, 0, 0, None], c0 * D[:, 1, 0, None])
            g11 = (c1 * D[:, 0, 1, None], c1 * D[:, 1, 1, None])
            g01 = (0.5 * (c0 * D[:, 0, 1, None] + c1 * D[:, 0, 0, None]), 0.5 * (c0 * D[:, 1, 1, None] + c1 * D[:, 1, 0, None]))
            ga = [(a + b) / np.sqrt(2) for a, b in zip(g00, g11)]
            gb = [(a - b) / np.sqrt(2) for a, b in zip(g00, g11)]
            rows = [[-(g[0] + g[1]), g[0], g[1]] for g in (ga, gb, g01)]
            out.append(np.stack([v for r in rows for v in r], axis=1).reshape(-1, 3))
        elif isinstance(t, LocalAreaTerm):
            out.append(area_gradients(x).reshape(-1, 3))
        elif isinstance(t, SpringTerm):
            u = x[e[:, 1]] - x[e[:, 0]]
            u /= np.linalg.norm(u, axis=1)[:, None]
            out.append(np.stack([-u, u], axis=1).reshape(-1, 3))
        else:  # bending
            a, b, c, d = x[e[:, 0]], x[e[:, 1]], x[o[:, 0]], x[o[:, 1]]
            ev = b - a
            l = np.linalg.norm(ev, axis=1)
            n1, n2 = np.cross(ev, c - a), np.cross(a - b, d - b)
            th = np.arctan2(dot(np.cross(n1, n2), ev)[:, 0] / l, dot(n1, n2)[:, 0])[:, None]
            eu = ev / l[:, None]
            L1, L2 = n1 * (l / dot(n1, n1)[:, 0])[:, None], n2 * (l / dot(n2, n2)[:, 0])[:, None]
            g = 0.25 * np.stack([-L1 * dot(c - b, eu) - L2 * dot(d - b, eu) - eu * th,
                                 L1 * dot(c - a, eu) + L2 * dot(d - a, eu) + eu * th, -l[:, None] * L1, -l[:, None] * L2], axis=1)
            h0 = np.asarray(t.rest_mean_curvature_per_um)[np.repeat(f, 3, axis=1)] / 3.0
            gf = -h0[:, :, None] * np.tile(area_gradients(x), (1, 3, 1))
            out.append(np.concatenate([np.concatenate([g, g], axis=1).reshape(-1, 3), gf.reshape(-1, 3)]))
    return np.concatenate(out)


@pytest.mark.parametrize("law", ["linear", *LAWS])
def test_the_strain_jacobian_kernels_match_a_numpy_reference(law):
    # kernels/strain_rates.py against the same formulas in NumPy on a strongly deformed shape,
    # assembled by summing each (row, column)'s entries: equal to round-off; Jᵀ is J transposed
    m = _model(**({"model": "linear"} if law == "linear" else LAWS[law]))
    terms = [t for t in build_terms(m) if isinstance(t, MIRRORED_TERMS)]
    rates = StrainRates(m, terms)
    x = _deformed(m)
    entries = _numpy_jacobian_entries(m, terms, x)
    assert entries.shape == (len(rates._slot) // 3, 3)
    ref = np.bincount(rates._slot.numpy(), weights=entries.ravel(), minlength=rates._nnz)
    J = rates.jacobian(x)
    assert np.abs(J.data - ref).max() < 1e-14 * np.abs(ref).max()
    assert abs(rates.transpose(J) - J.T).max() == 0.0


def _angular_momentum(model, x, v):
    xc = x - model.mass @ x / model.mass.sum()
    return np.sum(model.mass[:, None] * np.cross(xc, v), axis=0)


@pytest.mark.parametrize("law", list(LAWS))
def test_a_spinning_deformed_cell_keeps_its_angular_momentum(law):
    # damped (numerical mass), no fluids, no kinematic constraint: elastic and viscous forces are
    # internal, of rotation-invariant measures, so Σ m x × v is conserved by the step exactly
    # (L⁺ = Σ m xₙ × v⁺ and M(v⁺ − v)/dt = f(xₙ) − C(xₙ)v⁺ has no torque about xₙ)
    m = _model(**LAWS[law])
    terms = build_terms(m)
    solver = ViscousSolver(m, terms, [], "damped", "auto", mass_scale=1e6)
    solver.cg_tolerance = 1e-13
    x = _deformed(m)
    state = m.state(x)
    omega = np.array([0.3, 0.4, 2.0])  # rad/s: ω·dt ≈ 0.02 per step
    v0 = np.cross(omega, x - x.mean(axis=0))
    state.v.assign(v0.astype(m.np_dtype))
    l0 = _angular_momentum(m, x, v0)

    def spin(solver, steps=20):
        st = m.state(x)
        st.v.assign(v0.astype(m.np_dtype))
        for _ in range(steps):
            st.f.zero_()
            for t in terms:
                t.apply(st)
            solver.step(st, None, solver.dt0_s)
        return _angular_momentum(m, st.vertices_um(), st.v.numpy().astype(np.float64))

    l_new = spin(solver)
    assert np.linalg.norm(l_new - l0) < 1e-9 * np.linalg.norm(l0)
    # the rest-tangent law (J of the rest shape on every shape) brakes the same spin
    old = ViscousSolver(m, terms, [], "damped", "auto", mass_scale=1e6)
    old.rates.constant = True
    l_old = spin(old)
    assert np.linalg.norm(l_old - l0) > 1e-3 * np.linalg.norm(l0)


# ---------------------------------------------------------------- relaxation in physical time

QUICK = {"cell.mesh_level": 3, "trap.rays_per_beam": 2000, "output.usd": False, "output.plots": False}


def small_strain_run(law: str, tau_s: float):
    """scenes/relaxation.toml at 3 mW (a 0.1 % stretch), no fluid drag, light off
    after 2τ, 5τ of recovery, a row every 5 steps (τ/5)."""
    over = {**QUICK, "membrane.model": law, "membrane.viscosity_pN_s_per_um": tau_s * MU_UN_PER_M,
            "medium.viscosity_mPa_s": 0.0, "cell.viscosity_mPa_s": 0.0, "trap.power_mW": 3.0,
            "solver.retrace_every": 5, "output.frame_every": 5, "solver.duration_s": 7 * tau_s}
    if law == "springs":
        over["membrane.area_modulus_uN_per_m"] = 6.0
    scene = load_scene("scenes/relaxation.toml", over)
    scene = replace(scene, trap=replace(scene.trap, timeline=(TimelinePoint(t_s=2 * tau_s, power_mW=0.0),)))
    return Simulation(scene).run(quiet=True)


@pytest.mark.parametrize("law,tau_s", [("hookean", 0.01), ("hookean", 0.1), ("hookean", 1.0),
                                       ("linear", 0.1), ("springs", 0.1), ("skalak", 0.1),
                                       pytest.param("linear", 0.01, marks=pytest.mark.slow),
                                       pytest.param("linear", 1.0, marks=pytest.mark.slow),
                                       pytest.param("springs", 0.01, marks=pytest.mark.slow),
                                       pytest.param("springs", 1.0, marks=pytest.mark.slow)])
def test_small_strain_mode_amplitude_decays_with_eta_over_mu(law, tau_s):
    # τ = η_m/μ with μ = Eh/(2(1+ν)) of the scene for every law: the spring network's dashpots
    # are τ k_e, so its modes relax with that τ too (its own shear modulus is 3Eh/8, §5.1)
    result = small_strain_run(law, tau_s)
    s, h = result.summary, result.history
    tau_expected = tau_s
    fit = s["relaxation"]
    assert fit["column"] == "mode_amplitude" and fit["t0_s"] == pytest.approx(2 * tau_s, rel=1e-9)
    assert fit["tau_s"][0] == pytest.approx(tau_expected, rel=0.01)
    # over the whole recovery (until the amplitude is 1e-2 of its start) the local decay time
    # −dt/d ln(amplitude), from the test's own differences of the history
    t, a = h["time_s"], h["mode_amplitude"]
    sel = (t >= 2 * tau_s - 1e-12) & (np.abs(a) > 1e-2)
    tl = -np.diff(t[sel]) / np.diff(np.log(a[sel]))
    assert len(tl) >= 10
    assert np.all(np.abs(tl / tau_expected - 1) < 0.01), tl / tau_expected


def test_after_the_light_goes_off_the_step_grows_to_tau_over_5_and_each_mode_decays_by_the_pade_factor():
    # the linear law at small strain, no fluids: every mode of rate 1/τ, so the released
    # amplitude after n steps of h = dt/τ is exactly Π [(1 − h/2)/(1 + h/2)] (the θ = ½ step,
    # docs/physics.md §9.3). One τ after the release (RECOVERY_DELAY_TAU) the step grows from τ/25
    # to τ/5 (the recovery stride: 5 nominal steps), the rows stay τ/5 apart, and the amplitude
    # follows the product of both factors — not e^(−t/τ), from which h = 1/5 departs by
    # (h²/12)(t/τ), > 1 % by 5τ here (the check can fail)
    tau = 0.1
    result = small_strain_run("linear", tau)
    h, s = result.history, result.summary
    assert s["steps"] == 25 + 5 + 25 + 20  # under light τ at τ/25, τ at τ/5; the release, τ at τ/25, 4τ at τ/5
    t, a = h["time_s"], h["mode_amplitude"]
    sel = (t >= 2 * tau - 1e-12) & (np.abs(a) > 1e-2)
    tt = t[sel] - 2 * tau
    assert np.allclose(np.diff(tt), tau / 5, rtol=1e-9) and len(tt) >= 10

    def factor(step):
        return (1 - step / (2 * tau)) / (1 + step / (2 * tau))

    n_fine = np.minimum(tt, tau) / (tau / 25)
    n_coarse = np.maximum(tt - tau, 0.0) / (tau / 5)
    pade = factor(tau / 25) ** n_fine * factor(tau / 5) ** n_coarse
    assert np.abs(a[sel] / pade - 1).max() < 2e-4
    assert np.abs(a[sel] / np.exp(-tt / tau) - 1).max() > 1e-2


def test_under_steady_light_the_creep_takes_the_stride_and_departs_by_the_pade_factors():
    # the linear law at small strain, no fluids, the light on from t = 0 for 2τ: one τ after the
    # light comes on the step grows to τ/5 (docs/physics.md §9.3), the retraces keep their
    # simulated-time cadence (every τ/5), and the creep departs from that of τ/25 throughout by
    # what the Padé factors give a dead load, u = u_eq (1 − Π f): u_eq (f(τ/25)^50 −
    # f(τ/25)^25 f(τ/5)^5) = 5.0 × 10⁻⁴ of u (measured 4.4 × 10⁻⁴: the light is a load that
    # follows the shape, retraced at the same times in both runs). The check can fail: a stride
    # from t = 0, without the delay, departs by u_eq (f(τ/25)^50 − f(τ/5)^10) = 1.0 × 10⁻³ of u
    tau = 0.1
    over = {**QUICK, "membrane.model": "linear", "membrane.viscosity_pN_s_per_um": tau * MU_UN_PER_M,
            "medium.viscosity_mPa_s": 0.0, "cell.viscosity_mPa_s": 0.0, "trap.power_mW": 3.0,
            "solver.retrace_every": 5, "solver.duration_s": 2 * tau}
    runs = []
    for recovery_steps in (5, 0):  # as shipped; τ/25 throughout
        sim = Simulation(load_scene("scenes/relaxation.toml", {**over, "trap.timeline": []}))
        sim.solver.recovery_steps = recovery_steps
        s = sim.run(quiet=True).summary
        runs.append((s, sim.vertices - sim.model.rest_vertices_um))
    (strided, u), (fine, u_fine) = runs
    assert strided["steps"] == 25 + 5 and fine["steps"] == 50
    assert strided["retraces"] == fine["retraces"]

    def factor(step):
        return (1 - step / (2 * tau)) / (1 + step / (2 * tau))

    creep_fine = 1 - factor(tau / 25) ** 50
    expected = (factor(tau / 25) ** 50 - factor(tau / 25) ** 25 * factor(tau / 5) ** 5) / creep_fine
    departure = float(np.vdot(u - u_fine, u_fine) / np.vdot(u_fine, u_fine))
    assert 0.7 * expected < departure < 1.3 * expected


def test_a_ramp_keeps_the_nominal_step_and_the_hold_after_it_strides():
    # a linear ramp of the power changes the load at every check, each a change that restarts
    # the delay: no stride while it runs; its last knot starts a hold, strided one τ later
    # (docs/physics.md §9.3)
    tau = 0.1
    over = {**QUICK, "membrane.model": "linear", "membrane.viscosity_pN_s_per_um": tau * MU_UN_PER_M,
            "medium.viscosity_mPa_s": 0.0, "cell.viscosity_mPa_s": 0.0, "trap.power_mW": 3.0,
            "solver.retrace_every": 5, "solver.duration_s": 4 * tau}
    scene = load_scene("scenes/relaxation.toml", over)
    ramp = (TimelinePoint(t_s=2 * tau, power_mW=6.0, interpolation="linear"),)
    s = Simulation(replace(scene, trap=replace(scene.trap, timeline=ramp))).run(quiet=True).summary
    assert s["steps"] == 50 + 25 + 5  # the ramp's 2τ at τ/25; after it τ at τ/25, τ at τ/5


def test_the_linear_membrane_relaxation_scene_recovers_with_tau_plus_the_drag_correction():
    # scenes/relaxation.toml with the linear membrane and the fluids: the local drag Γ adds to
    # the viscous operator, (τK₀ + Γ)v = −K₀x, so the released displacement u_c decays at first
    # order with τ + u_cᵀΓu_c/u_cᵀK₀u_c (its Rayleigh quotient, docs/physics.md §9.2) — Γ from the
    # drag formula 3ηA_i/(2R) (the cytosol's translation part removed), K₀ by finite differences
    over = {**QUICK, "membrane.model": "linear", "output.frame_every": 5, "solver.duration_s": 1.7}
    scene = load_scene("scenes/relaxation.toml", over)
    sim = Simulation(scene)
    result = sim.run(quiet=True)
    m = sim.model
    u = sim.coupling._u_change.ravel()
    area = m.vertex_area0_um2
    per = 1.5e-3 * area / np.sqrt(area.sum() / (4 * np.pi))
    g_med, g_cyt = per * m.medium_viscosity_mPa_s, per * m.cell_viscosity_mPa_s
    uu = u.reshape(-1, 3)
    shift = (per[:, None] * uu).sum(axis=0) / per.sum()  # the translation the cytosol does not resist
    drag = np.sum(g_med[:, None] * uu ** 2) + np.sum(g_cyt[:, None] * (uu - shift) ** 2)
    terms = [t for t in sim.stepper.terms if isinstance(t, MIRRORED_TERMS)]
    k0 = sparse_stiffness(m, terms)
    tau = 0.7 / MU_UN_PER_M
    tau_expected = tau + drag / float(u @ (k0 @ u))
    fit = result.summary["relaxation"]
    assert fit["column"] == "mode_amplitude"
    assert fit["tau_s"][0] == pytest.approx(tau_expected, rel=0.02)
    assert fit["tau_s"][0] > tau * 1.01  # the drag does lengthen it: the correction is not nothing


def _affine_run(law: str, stretch: float = 1.2, tau_s: float = 0.1, steps: int = 60):
    """A sphere stretched affinely by ``stretch`` along x (no bending, volume free, no fluids,
    poles), released at t = 0; λ along x from the two x poles at every step."""
    mem = {"model": law, "Eh_uN_per_m": 18.0, "poisson_ratio": 0.5, "viscosity_pN_s_per_um": tau_s * MU_UN_PER_M,
           "bending_modulus_pN_um": 0.0}
    if law == "springs":
        mem["area_modulus_uN_per_m"] = 6.0
    scene = scene_from_dict({"cell": {"radius_um": RADIUS_UM, "mesh_level": 3, "viscosity_mPa_s": 0.0},
                             "membrane": mem, "medium": {"viscosity_mPa_s": 0.0}, "volume": {"mode": "free"},
                             "constraints": {"mode": "poles"},
                             "solver": {"integrator": "overdamped", "dt_s": tau_s / 20},
                             "output": {"usd": False, "plots": False}}, check_run=True)
    sim = Simulation(scene)
    m, state = sim.model, sim.state
    X = m.rest_vertices_um - m.center_um
    state.set_positions(m.center_um + X * np.array([stretch, 1.0, 1.0]))
    px, mx = m.pole_indices[0], m.pole_indices[1]
    t, lam = [0.0], []
    for i in range(steps + 1):
        x = state.vertices_um()
        lam.append((x[px, 0] - x[mx, 0]) / (X[px, 0] - X[mx, 0]))
        if i < steps:
            sim.stepper.step(state)
            t.append(state.time_s)
    return np.array(t), np.array(lam)


@pytest.mark.filterwarnings("ignore:membrane.bending_modulus_pN_um = 0")
def test_a_large_affine_stretch_recovers_with_the_green_strain_exponential():
    # hookean (St Venant–Kirchhoff) with the Green-strain-rate viscosity: λ² − 1 ∝ e^(−t/τ) at 20 %
    # stretch (theory: exact); Hochmuth's shape parameter of the same recovery is not one
    # exponential for this law (its local decay time is longer at large stretch)
    t, lam = _affine_run("hookean")
    g = lam ** 2 - 1
    tl = -np.diff(t) / np.diff(np.log(g))
    assert np.all(np.abs(tl / 0.1 - 1) < 0.03), tl
    assert np.all(np.abs(tl / 0.1 - 1) < 0.005)  # measured: within 0.1 %
    # y = g/(g + 2) with g = g₀e^(−t/τ): −dt/d ln y = τ(1 + g/2), 1.22τ at the start
    y = (lam ** 2 - 1) / (lam ** 2 + 1)
    ty = -np.diff(t) / np.diff(np.log(y))
    g_mid = np.sqrt(g[1:] * g[:-1])
    assert np.allclose(ty, 0.1 * (1 + g_mid / 2), rtol=0.01)
    assert ty[0] / 0.1 > 1.2
