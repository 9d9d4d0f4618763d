"""The membrane solver against linear membrane theory of a sphere (docs/physics.md §5), through fitted
modal amplitudes — never single vertices (docs/physics.md §8).

References (docs/physics.md §5, radius ρ, 2D Young's modulus Eh, Poisson ratio ν, bending κ):
- uniform pressure p, free volume: w = (1−ν)ρ²p/(2Eh);
- Guck's cos² load σ0 cos²θ, free volume: poles w = ρ²σ0/Eh, equator −(1+ν)ρ²σ0/(4Eh);
- Legendre load p_n P_n(cosθ), n ≥ 2, volume conserved: w_n = p_n ρ²(n²+n−1+ν)/[Eh(n−1)(n+2)],
  with bending p_n/w_n = Eh(n−1)(n+2)/[ρ²(n²+n−1+ν)] + κ(n−1)²(n+2)²/ρ⁴;
- spring network: ν = 1/3, Eh as set (warp_rbc/elastic.py, docs/physics.md §5).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import legendre as L

from warp_rbc.geometry import icosphere
from warp_rbc.integrate import estimate_stiffness, make_solver
from warp_rbc.measures import legendre_amplitudes, smooth_extents_um
from warp_rbc.model import Model, State
from warp_rbc.scene import ConstraintsSpec, LoadSpec, MembraneSpec, VolumeSpec
from warp_rbc.build import build_constraint_list, build_terms
from warp_rbc.coupling import Stepper

RHO_UM, EH, NU, KAPPA = 3.554, 15.99, 0.5, 0.2


def solve(level, loads, model="hookean", kappa=0.0, volume="free", constraints="poles", nu=NU, accuracy=1e-5,
          max_steps=60000, **membrane):
    """Relax with FIRE to a residual of ``accuracy`` × the largest vertex load; returns
    (model, state, relax info)."""
    m = Model.build(icosphere(RHO_UM, level),
                    MembraneSpec(model=model, Eh_uN_per_m=EH, poisson_ratio=nu, bending_modulus_pN_um=kappa,
                                 **membrane),
                    VolumeSpec(mode=volume), ConstraintsSpec(mode=constraints), tuple(loads))
    terms = build_terms(m)
    sp = Stepper(m, terms, build_constraint_list(m), make_solver(m, "fire", "auto", estimate_stiffness(m, terms)))
    st = State(m)
    load_scale = max(abs(x.amplitude_Pa) for x in loads) * m.vertex_area0_um2.max()
    tol = accuracy * load_scale / (EH * m.mean_edge_um)
    info = sp.relax(st, max_steps, tol, 1e-10)
    assert info.converged, info
    return m, st, info


def modes(m, st, axis=(0, 0, 1), degree=10):
    return legendre_amplitudes(m.rest_vertices_um, st.vertices_um(), axis=axis, degree=degree)


# ------------------------------------------------------------------------ uniform pressure


@pytest.mark.parametrize("model", ["hookean", "linear"])
def test_uniform_pressure_dilation(model):
    # reference: w = (1−ν)ρ²p/(2Eh) (docs/physics.md §5, n = 0), small p, within 1 %
    p = 1e-4
    m, st, _ = solve(4, [LoadSpec(kind="uniform", amplitude_Pa=p)], model=model)
    w0 = modes(m, st, degree=4)[0]
    theory = (1 - NU) * RHO_UM ** 2 * p / (2 * EH)
    assert w0 == pytest.approx(theory, rel=0.01)


def test_uniform_pressure_dilation_spring_network():
    # reference: the regular-lattice spring network (ν = 1/3): w = ρ²p/(3Eh). On the irregular
    # icosphere lattice the network also relaxes non-affinely, which makes it 0.9 % (level 3) to
    # 1.4 % (level 5) softer than that (documented in warp_rbc/elastic.py); checked at 2 %.
    p = 1e-4
    m, st, _ = solve(4, [LoadSpec(kind="uniform", amplitude_Pa=p)], model="springs", nu=1.0 / 3.0)
    w0 = modes(m, st, degree=4)[0]
    assert w0 == pytest.approx(RHO_UM ** 2 * p / (3 * EH), rel=0.02)


# -------------------------------------------------------------------------------- cos² load


def _pole_equator(a):
    return float(np.sum(a)), float(L.legval(0.0, a))


def test_cos2_poles_and_equator_converge_to_theory():
    # reference: docs/physics.md §5, Guck's load; 2 % at level 5; observed order reported
    s0 = 1e-4
    pole_t = RHO_UM ** 2 * s0 / EH
    eq_t = -(1 + NU) * RHO_UM ** 2 * s0 / (4 * EH)
    errs = {}
    for level in (3, 4, 5):
        m, st, info = solve(level, [LoadSpec(kind="cos2", amplitude_Pa=s0)])
        pole, eq = _pole_equator(modes(m, st))
        errs[level] = (pole / pole_t - 1, eq / eq_t - 1, m.mean_edge_um, info.steps)
    for level, (ep, ee, h, steps) in errs.items():
        print(f"cos2 level {level}: pole error {ep:+.4%}, equator error {ee:+.4%}, h = {h:.4f} µm, {steps} steps")
    for k in (0, 1):
        order = np.log(abs(errs[4][k] / errs[5][k])) / np.log(errs[4][2] / errs[5][2])
        print(f"observed order ({'pole' if k == 0 else 'equator'}, levels 4→5): {order:.2f}")
    assert abs(errs[5][0]) < 0.02 and abs(errs[5][1]) < 0.02
    assert abs(errs[5][0]) < abs(errs[3][0]) and abs(errs[5][1]) < abs(errs[3][1])


def test_cos2_linear_model_scales_exactly_and_hookean_does_not():
    # reference: the small-strain model is linear in the load (its loads act on the reference
    # configuration); St Venant–Kirchhoff stiffens and its follower load turns with the shape
    s0 = 1e-3
    lin = [modes(*solve(4, [LoadSpec(kind="cos2", amplitude_Pa=a)], model="linear")[:2]) for a in (s0, 100 * s0)]
    assert np.allclose(lin[1], 100 * lin[0], rtol=1e-5, atol=1e-5 * np.abs(lin[1]).max())
    pole, eq = _pole_equator(lin[0])
    assert pole == pytest.approx(RHO_UM ** 2 * s0 / EH, rel=0.02)
    # hookean, with bending so that the large load cannot wrinkle the bending-free membrane
    hk = [modes(*solve(4, [LoadSpec(kind="cos2", amplitude_Pa=a)], kappa=KAPPA)[:2]) for a in (s0, 100 * s0)]
    ratio = _pole_equator(hk[1])[0] / (100 * _pole_equator(hk[0])[0])
    print(f"hookean pole response at 100x the load / 100x the small-load response = {ratio:.4f}")
    assert abs(ratio - 1) > 0.03


# ----------------------------------------------------------------------------- Legendre loads


def _legendre_stiffness(n, kappa):
    return EH * (n - 1) * (n + 2) / (RHO_UM ** 2 * (n * n + n - 1 + NU)) + kappa * (n - 1) ** 2 * (n + 2) ** 2 / RHO_UM ** 4


@pytest.mark.parametrize("kappa", [0.0, KAPPA])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_legendre_degree_response(n, kappa):
    # reference: docs/physics.md §5 per-degree stiffness, volume conserved; 3 % at level 5.
    # The linear membrane is the exact counterpart of that theory; rigid motion is removed
    # (`free`), since on the mesh an odd-degree load keeps a small net force.
    amp = 0.01
    m, st, _ = solve(5, [LoadSpec(kind="legendre", amplitude_Pa=amp, degree=n)], model="linear", kappa=kappa,
                     volume="conserved", constraints="free")
    a = modes(m, st)
    w_theory = amp / _legendre_stiffness(n, kappa)
    print(f"Legendre n = {n}, κ = {kappa}: w_n/theory − 1 = {a[n] / w_theory - 1:+.4%}")
    assert a[n] == pytest.approx(w_theory, rel=0.03)
    others = np.delete(a, [n])
    assert np.abs(others).max() < 0.01 * abs(a[n])


# ------------------------------------------------------------------ compression and wrinkling


def _extents(level, kappa, max_steps):
    s0 = 0.3
    m = Model.build(icosphere(RHO_UM, level),
                    MembraneSpec(model="hookean", Eh_uN_per_m=EH, poisson_ratio=NU, bending_modulus_pN_um=kappa),
                    VolumeSpec(mode="conserved"), ConstraintsSpec(mode="poles"), (LoadSpec(kind="cos2", amplitude_Pa=s0),))
    terms = build_terms(m)
    sp = Stepper(m, terms, build_constraint_list(m), make_solver(m, "fire", "auto", estimate_stiffness(m, terms)))
    st = State(m)
    info = sp.relax(st, max_steps, 1e-6, 1e-7)
    e = smooth_extents_um(st.vertices_um())
    return np.array([e["major_axis_um"], e["minor_axis_um"], e["z_extent_um"]]), info, e["fit_rms_um"]


def test_compressed_belt_converges_with_bending_and_report_without():
    # reference: mesh convergence (Cauchy) of the smooth-fit extents; σ0 cos²θ with the volume
    # conserved pulls the poles and compresses the equatorial belt (docs/physics.md §8)
    with_b = {lv: _extents(lv, KAPPA, 20000) for lv in (3, 4, 5)}
    for lv, (e, info, rms) in with_b.items():
        print(f"κ = 0.2, level {lv}: extents x, y, z = {np.round(e, 5)} µm, converged {info.converged}, "
              f"{info.steps} steps, fit rms {rms:.2e} µm")
        assert info.converged
    d34 = np.abs(with_b[4][0] - with_b[3][0]).max()
    d45 = np.abs(with_b[5][0] - with_b[4][0]).max()
    print(f"κ = 0.2: max extent change 3→4 {d34:.2e} µm, 4→5 {d45:.2e} µm")
    assert d45 < d34 and d45 < 1e-3 * with_b[5][0].max()
    without = {lv: _extents(lv, 0.0, 6000) for lv in (3, 4, 5)}
    for lv, (e, info, rms) in without.items():
        print(f"κ = 0, level {lv}: extents x, y, z = {np.round(e, 5)} µm, converged {info.converged} "
              f"(residual {info.residual:.2e}), fit rms {rms:.2e} µm")
