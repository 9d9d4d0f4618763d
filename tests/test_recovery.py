"""Recovery measures (warp_rbc.analysis): the local decay time, Hochmuth's shape parameter, the
recovery analysis of a history and the Kelvin–Voigt creep curve.

References: the Evans–Hochmuth membrane strip, T = (μ/2)(λ² − λ⁻²) + 2η_m ∂(ln λ)/∂t (Evans &
Hochmuth 1976), released (T = 0), has (λ² − 1)/(λ² + 1) ∝ e^(−tμ/η_m) at any stretch
(Hochmuth, Worthy & Evans, Biophys. J. 26, 101 (1979)); here the strip's ODE is integrated by
SciPy, not the closed form. A Kelvin–Voigt body τẏ + y = H(t)·1(t < t_off) creeps as
1 − e^(−t/τ) and recovers as e^(−(t − t_off)/τ); the local decay time of a sum of exponentials is
−y/ẏ, which is what differences of ln y approach.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from warp_rbc.analysis import kelvin_voigt_creep, local_decay_time, recovery_analysis, shape_parameter

MU_UN_PER_M, ETA_PN_S_PER_UM = 6.0, 0.7  # t_c = η_m/μ = 116.7 ms
T_C = ETA_PN_S_PER_UM / MU_UN_PER_M


def test_local_decay_time_of_one_and_of_two_exponentials():
    t = np.linspace(0.0, 1.0, 401)
    mid, tau = local_decay_time(t, 3.0 * np.exp(-t / 0.2))
    assert np.allclose(tau, 0.2, rtol=1e-12) and len(tau) == 400
    y = np.exp(-t / 0.05) + np.exp(-t / 0.3)
    mid, tau = local_decay_time(t, y)
    ym = np.exp(-mid / 0.05) + np.exp(-mid / 0.3)
    dym = -np.exp(-mid / 0.05) / 0.05 - np.exp(-mid / 0.3) / 0.3
    assert np.allclose(tau, -ym / dym, rtol=2e-4)
    assert tau[0] < 0.1 and tau[-1] == pytest.approx(0.3, rel=1e-3)  # the non-exponential recovery shows


def test_local_decay_time_stops_at_the_noise_floor_and_a_sign_change():
    t = np.linspace(0.0, 1.0, 101)
    y = np.exp(-t / 0.1) - 1e-3  # crosses zero at t = 0.69
    mid, tau = local_decay_time(t, y)
    assert mid.max() < 0.69 and len(mid) > 50


def _evans_hochmuth_history(stretch=1.2, t_release=0.2, t_end=1.2, rows=121, rest_um=7.108):
    """A strip held at ``stretch`` until ``t_release``, then released: λ(t) from the ODE
    λ̇ = −μλ(λ² − λ⁻²)/(4η_m)."""
    t = np.linspace(0.0, t_end, rows)
    after = t >= t_release
    sol = solve_ivp(lambda _, lam: -MU_UN_PER_M * lam * (lam ** 2 - lam ** -2) / (4 * ETA_PN_S_PER_UM),
                    (t_release, t_end), [stretch], t_eval=t[after], rtol=1e-11, atol=1e-13)
    lam = np.ones_like(t)
    lam[(t > 0) & ~after] = stretch
    lam[after] = sol.y[0]
    major = rest_um * lam
    return {"time_s": t, "major_axis_um": major, "minor_axis_um": rest_um / np.sqrt(lam),
            "mode_amplitude": np.where(t >= t_release, (lam - 1) / (stretch - 1), np.nan)}


def test_the_shape_parameter_of_the_evans_hochmuth_strip_recovers_with_t_c(tmp_path):
    h = _evans_hochmuth_history()
    out = recovery_analysis(h, 0.2, figure_path=tmp_path / "relaxation.png", title="strip")
    sp = out["shape_parameter"]
    assert sp["tau_s"][0] == pytest.approx(T_C, rel=1e-4)
    assert sp["exponential_departure"] < 1e-4
    assert sp["window_s"] == [pytest.approx(0.2), pytest.approx(1.2)]
    # the stretch itself (here as the mode_amplitude column, λ − 1) is not one exponential at
    # 20 %: its local decay time runs from ≈ t_c/(1 + (λ₀−1)) upward, and the report shows it
    assert out["column"] == "mode_amplitude" and out["exponential_departure"] > 0.05
    ld = out["local_decay"]["tau_s"]
    assert ld[0] < ld[-1]
    assert (tmp_path / "relaxation.png").stat().st_size > 10000


def test_the_shape_parameter_is_hochmuths():
    lam = np.array([1.0, 1.1, 1.5])
    assert np.allclose(shape_parameter(7.0 * lam, 7.0), (lam ** 2 - 1) / (lam ** 2 + 1), rtol=1e-15)


def test_an_exponential_mode_amplitude_is_fitted_from_the_release():
    t = np.linspace(0.0, 1.0, 101)
    amp = np.where(t >= 0.3, np.exp(-(t - 0.3) / 0.05), np.nan)
    h = {"time_s": t, "major_axis_um": 7.0 + 0.1 * np.nan_to_num(amp), "minor_axis_um": np.full_like(t, 7.0),
         "mode_amplitude": amp}
    out = recovery_analysis(h, 0.3)
    assert out["column"] == "mode_amplitude" and out["t0_s"] == pytest.approx(0.3)
    assert out["tau_s"][0] == pytest.approx(0.05, rel=1e-6)
    assert out["exponential_departure"] < 1e-9


def test_without_mode_amplitude_the_major_axis_is_fitted():
    t = np.linspace(0.0, 1.0, 101)
    major = 7.0 + 0.1 * np.exp(-np.clip(t - 0.3, 0.0, None) / 0.05)
    out = recovery_analysis({"time_s": t, "major_axis_um": major, "minor_axis_um": major}, 0.3)
    assert out["column"] == "major_axis_um" and out["tau_s"][0] == pytest.approx(0.05, rel=1e-6)


def test_kelvin_voigt_creep_and_recovery_solve_the_ode():
    tau, t_on, t_off = 0.117, 0.1, 0.6
    t = np.linspace(0.0, 1.5, 301)
    sol = solve_ivp(lambda s, y: [((1.0 if t_on <= s < t_off else 0.0) - y[0]) / tau], (0.0, 1.5), [0.0],
                    t_eval=t, rtol=1e-10, atol=1e-12, max_step=1e-3)
    assert np.allclose(kelvin_voigt_creep(t, t_on, t_off, tau), sol.y[0], atol=2e-6)
