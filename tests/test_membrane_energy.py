"""Every elastic force is minus the gradient of its energy twin; internal forces carry no net
force or torque; rigid rotations cost nothing (hookean, springs, bending, area terms).

References: the forces are defined as −∂E/∂x of the energies written in kernels/elastic.py and
kernels/bending.py (jax-md's "every force derives from an energy", docs/architecture.md); the checks are
central finite differences of those energies in float64, and Newton's third law / Noether
(translation and rotation invariance of an internal energy ⇒ ΣF = 0, Σx×F = 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from warp_rbc.bending import BendingTerm
from warp_rbc.elastic import GlobalAreaTerm, LocalAreaTerm, MembraneTerm, SpringTerm
from warp_rbc.geometry import icosphere
from warp_rbc.model import Model, State
from warp_rbc.scene import MembraneSpec
from warp_rbc.volume import VolumePenaltyTerm

RHO_UM, EH, NU, KAPPA = 3.554, 15.99, 0.5, 0.2


def _model(level=2, **membrane):
    spec = MembraneSpec(**{"Eh_uN_per_m": EH, "poisson_ratio": NU, "bending_modulus_pN_um": KAPPA, **membrane})
    return Model.build(icosphere(RHO_UM, level), spec, precision="float64")


def _term(name, model):
    return {
        "linear": lambda: MembraneTerm(model, "linear"),
        "hookean": lambda: MembraneTerm(model, "hookean"),
        "skalak": lambda: MembraneTerm(model, "skalak"),
        "springs-linear": lambda: SpringTerm(model),
        "springs-wlc": lambda: SpringTerm(model),
        "local-area": lambda: LocalAreaTerm(model, 30.0),
        "global-area": lambda: GlobalAreaTerm(model, 30.0),
        "bending": lambda: BendingTerm(model, KAPPA),
        "volume-penalty": lambda: VolumePenaltyTerm(model, 5.0),
    }[name]()


TERMS = ["linear", "hookean", "skalak", "springs-linear", "springs-wlc", "local-area", "global-area", "bending", "volume-penalty"]
ROTATION_FREE = ["hookean", "skalak", "springs-linear", "springs-wlc", "local-area", "global-area", "bending", "volume-penalty"]


def _spring_law(name):
    return {"spring_law": "wlc"} if name == "springs-wlc" else {}


def _deformed(model, seed=0, noise=0.05):
    """A smooth stretch plus vertex noise (a fraction of the mean edge) of the rest shape."""
    X = model.rest_vertices_um
    rng = np.random.default_rng(seed)
    x = X * np.array([1.12, 0.95, 0.9]) + 0.1 * np.sin(X[:, [1, 2, 0]])
    return x + noise * model.mean_edge_um * rng.standard_normal(X.shape)


def _forces(term, state):
    state.f.zero_()
    term.apply(state)
    return state.forces_pN()


@pytest.mark.parametrize("name", TERMS)
def test_force_is_minus_energy_gradient(name):
    # reference: central finite difference of the term's own energy, float64, step 1e-6 edge
    model = _model(**_spring_law(name))
    term = _term(name, model)
    x = _deformed(model)
    st = State(model, x)
    f = _forces(term, st)
    h = 1e-6 * model.mean_edge_um
    rng = np.random.default_rng(1)
    for _ in range(3):  # random global directions: every vertex at once
        d = rng.standard_normal(x.shape)
        st.set_positions(x + h * d)
        ep = term.energy(st)
        st.set_positions(x - h * d)
        em = term.energy(st)
        fd = -(ep - em) / (2 * h)
        an = float(np.sum(f * d))
        assert abs(fd - an) <= 1e-4 * abs(an), (name, fd, an)
    # and single coordinates of the most loaded vertices
    worst = np.argsort(-np.linalg.norm(f, axis=1))[:4]
    for i in worst:
        for c in range(3):
            d = np.zeros_like(x)
            d[i, c] = 1.0
            st.set_positions(x + h * d)
            ep = term.energy(st)
            st.set_positions(x - h * d)
            em = term.energy(st)
            fd = -(ep - em) / (2 * h)
            assert abs(fd - f[i, c]) <= 1e-4 * np.linalg.norm(f[i]), (name, i, c, fd, f[i, c])


@pytest.mark.parametrize("name", TERMS)
def test_internal_forces_have_no_net_force_or_torque(name):
    # reference: translation/rotation invariance of the energy (Noether). The linear model is
    # invariant under u → u + ω×X, so its torque vanishes about the rest positions X.
    model = _model(**_spring_law(name))
    term = _term(name, model)
    x = _deformed(model, seed=2)
    f = _forces(term, State(model, x))
    scale = np.abs(f).sum()
    assert scale > 0
    assert np.linalg.norm(f.sum(axis=0)) < 1e-10 * scale
    arm = model.rest_vertices_um if name == "linear" else x
    assert np.linalg.norm(np.cross(arm, f).sum(axis=0)) < 1e-10 * scale * RHO_UM


def _rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.mark.parametrize("name", ROTATION_FREE)
def test_rigid_rotation_of_90_degrees_costs_nothing(name):
    # reference: frame indifference — a rigidly rotated rest shape is stress-free
    model = _model(level=3, **_spring_law(name))
    term = _term(name, model)
    x = (model.rest_vertices_um - 0.3) @ _rotation([1.0, 2.0, -0.5], np.pi / 2).T + np.array([0.7, -1.1, 2.0])
    st = State(model, x)
    f = _forces(term, st)
    assert np.abs(f).max() < 1e-9 * EH * model.mean_edge_um
    assert abs(term.energy(st)) < 1e-12 * EH * model.area0_um2


def test_linear_model_is_not_rotation_invariant():
    # reference: small-strain theory — a finite rotation R produces the spurious strain
    # sym(R − I) ≠ 0, which is why `hookean` (Green strain) is the large-deformation model
    model = _model(level=3)
    x = model.rest_vertices_um @ _rotation([0.0, 0.0, 1.0], np.pi / 2).T
    f = _forces(MembraneTerm(model, "linear"), State(model, x))
    assert np.abs(f).max() > 1e-2 * EH * model.mean_edge_um


def test_linear_model_forces_are_linear_in_displacement():
    # reference: the small-strain energy is quadratic in u = x − X, so f(X + s·u) = s·f(X + u)
    model = _model(level=3)
    term = MembraneTerm(model, "linear")
    u = _deformed(model) - model.rest_vertices_um
    f1 = _forces(term, State(model, model.rest_vertices_um + u))
    f100 = _forces(term, State(model, model.rest_vertices_um + 100 * u))
    assert np.allclose(f100, 100 * f1, rtol=1e-9, atol=1e-9 * np.abs(f100).max())


def test_bending_rest_sphere_carries_no_force_and_curvature_is_one_over_radius():
    # reference: H0 = H(rest) makes the rest shape stress-free; Jülicher's H on a sphere → 1/ρ
    model = _model(level=4)
    term = BendingTerm(model, KAPPA)
    st = State(model)
    f = _forces(term, st)
    assert np.abs(f).max() < 1e-12
    h = term.rest_mean_curvature_per_um
    assert abs(np.average(h, weights=model.vertex_area0_um2) * RHO_UM - 1.0) < 2e-3


def test_bending_energy_and_curvature_match_a_numpy_reference():
    # reference: Jülicher's discretization written out independently on a deformed level-3 shape —
    # A_i = Σ_{faces ∋ i} A_f/3 from the faces, θ_e = atan2((n1 × n2)·ê, n1·n2) from each edge's two
    # faces found by their shared vertices, M_i = ¼ Σ_{e ∋ i} ℓ_e θ_e, E = Σ 2κ (M_i − H0_i A_i)²/A_i
    model = _model(level=3)
    term = BendingTerm(model, KAPPA)
    x = _deformed(model)
    faces = model.faces
    n_face = np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])
    area = np.zeros(len(x))
    np.add.at(area, faces.ravel(), np.repeat(0.5 * np.linalg.norm(n_face, axis=1) / 3.0, 3))
    by_edge = {}
    for f, (i, j, k) in enumerate(faces):
        for a, b in ((i, j), (j, k), (k, i)):
            by_edge.setdefault((min(a, b), max(a, b)), []).append((f, a, b))
    m_int = np.zeros(len(x))
    for (a, b), sides in by_edge.items():
        (f1, a1, b1), (f2, _, _) = sides
        e = x[b1] - x[a1]  # along face f1's winding: its normal, then the neighbour's
        n1, n2 = n_face[f1], n_face[f2]
        theta = np.arctan2(np.cross(n1, n2) @ e / np.linalg.norm(e), n1 @ n2)
        m_int[[a, b]] += 0.25 * np.linalg.norm(e) * theta
    h0 = term.rest_mean_curvature_per_um
    st = State(model, x)
    assert np.allclose(term.mean_curvature_per_um(st), m_int / area, rtol=1e-12, atol=1e-12)
    expected = float(np.sum(2.0 * KAPPA * (m_int - h0 * area) ** 2 / area))
    assert term.energy(st) == pytest.approx(expected, rel=1e-11)


def _skalak_density_reference(lam1, lam2, g, c):
    """W of Skalak et al. (1973) from the principal stretches: I1 = λ1² + λ2² − 2, I2 = λ1²λ2² − 1."""
    i1, i2 = lam1 ** 2 + lam2 ** 2 - 2.0, (lam1 * lam2) ** 2 - 1.0
    return g / 4.0 * (i1 ** 2 + 2.0 * i1 - 2.0 * i2) + g * c / 4.0 * i2 ** 2


@pytest.mark.parametrize("lam1, lam2", [(1.3, 1.0), (1.5, 0.8), (0.7, 0.7), (2.0, 1.1)])
def test_skalak_energy_of_a_homogeneous_stretch(lam1, lam2):
    # reference: the closed form in the principal stretches; a homogeneous stretch of the
    # sphere's coordinates along x, y in the local frame is not homogeneous on a curved mesh, so
    # take a flat closed "pillow": two triangles back to back, stretched in their plane
    from warp_rbc.geometry import Surface

    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    surface = Surface(pts, np.array([[0, 1, 2], [0, 2, 1]], dtype=np.int32))
    spec = MembraneSpec(model="skalak", Eh_uN_per_m=EH, poisson_ratio=0.3, bending_modulus_pN_um=0.0)
    model = Model.build(surface, spec, precision="float64")
    term = MembraneTerm(model, "skalak")
    mu, lam = model.lame_uN_per_m
    st = State(model, pts * np.array([lam1, lam2, 1.0]))
    expected = 2 * 0.5 * _skalak_density_reference(lam1, lam2, mu, lam / (2 * mu))  # two triangles of area ½
    assert term.energy(st) == pytest.approx(expected, rel=1e-12)


def test_skalak_and_st_venant_kirchhoff_agree_at_small_strain():
    # reference: both expand to μ tr(E²) + (λ/2)(tr E)² (G = μ, λ = 2Gc); their difference is
    # cubic in the strain, so the relative difference halves with the amplitude (order 1)
    model = _model(level=2)
    sk, svk = MembraneTerm(model, "skalak"), MembraneTerm(model, "hookean")
    u = _deformed(model, noise=0.02) - model.rest_vertices_um
    rel = []
    for a in (0.02, 0.01, 0.005):
        st = State(model, model.rest_vertices_um + a * u)
        rel.append(abs(sk.energy(st) / svk.energy(st) - 1.0))
    order = np.log2(np.array(rel[:-1]) / np.array(rel[1:]))
    assert rel[-1] < 1e-2 and np.all(np.abs(order - 1.0) < 0.15), (rel, order)
