"""Beam schedules and the exponential fits of the relaxation analysis.

References: piecewise-linear / step interpolation by hand; exponentials with known time
constants and seeded noise (the fit must return them within its reported standard errors).
"""

import json

import numpy as np
import pytest

from warp_rbc.analysis import fit_relaxation
from warp_rbc.errors import SceneError
from warp_rbc.scene import TimelinePoint, TrapSpec, scene_from_dict
from warp_rbc.timeline import BeamTimeline


def timeline(*points, sep=5.07, power=89.0):
    return BeamTimeline.of_trap(TrapSpec(separation_um=sep, power_mW=power, timeline=tuple(points)))


def test_step_and_linear_schedules():
    tl = timeline(TimelinePoint(t_s=0.5, separation_um=2.54),
                  TimelinePoint(t_s=1.5, separation_um=6.34, interpolation="linear"),
                  TimelinePoint(t_s=2.0, power_mW=0.0))
    at = [tl.values_at(t)[:2] for t in (0.0, 0.4999, 0.5, 1.0, 1.75, 99.0)]
    assert at[0] == (5.07, 89.0) and at[1] == (5.07, 89.0)
    assert at[2] == (2.54, 89.0)                                    # a step at its time
    assert at[3] == pytest.approx((0.5 * (2.54 + 6.34), 89.0))     # half-way up the ramp
    assert at[4] == pytest.approx((6.34, 89.0))                     # unset power held
    assert at[5] == pytest.approx((6.34, 0.0))                      # holds after the last point
    assert tl.values_at(99.0)[2] == (0.0, 0.0, 0.0)
    assert tl.next_knot_s(0.5) == 1.5 and tl.next_knot_s(2.0) is None
    assert tl.light_off_s() == 2.0
    beams = tl.beams_at(1.0)
    assert [b.focus_um[0] for b in beams] == pytest.approx([-2.22, 2.22])
    assert timeline(TimelinePoint(t_s=1.0, power_mW=0.0), TimelinePoint(t_s=2.0, power_mW=10.0)).light_off_s() is None


def test_the_trap_centre_moves_with_the_schedule():
    tl = timeline(TimelinePoint(t_s=1.0, center_um=(2.0, 0.0, 0.0), interpolation="linear"),
                  TimelinePoint(t_s=2.0, center_um=(2.0, 1.0, 0.0)))
    assert tl.values_at(0.25)[2] == pytest.approx((0.5, 0.0, 0.0))
    assert tl.values_at(1.5)[2] == (2.0, 0.0, 0.0) and tl.values_at(2.0)[2] == (2.0, 1.0, 0.0)
    beams = tl.beams_at(0.5)
    assert [b.focus_um for b in beams] == [pytest.approx((1.0 - 2.535, 0.0, 0.0)), pytest.approx((1.0 + 2.535, 0.0, 0.0))]
    scene = scene_from_dict({"trap": {"center_um": [0.0, 0.0, 1.0],
                                      "timeline": [{"t_s": 1.0, "center_um": [1.0, 0.0, 1.0]}]}})
    assert scene.trap.timeline[0].center_um == (1.0, 0.0, 1.0)
    assert [b.focus_um[2] for b in scene.beams] == [1.0, 1.0]
    with pytest.raises(SceneError) as err:
        scene_from_dict({"trap": {"timeline": [{"t_s": 1.0, "center_um": [1.0, 0.0]}]}})
    assert err.value.key == "trap.timeline[0].center_um"


def test_times_out_of_order_are_refused():
    with pytest.raises(SceneError) as err:
        timeline(TimelinePoint(t_s=1.0, power_mW=0.0), TimelinePoint(t_s=0.5, power_mW=10.0))
    assert err.value.key == "trap.timeline[1].t_s"


def test_schedule_needs_physical_time(tmp_path):
    from warp_rbc.simulation import Simulation

    scene = scene_from_dict({"trap": {"timeline": [{"t_s": 0.1, "power_mW": 0.0}], "rays_per_beam": 10},
                             "cell": {"mesh_level": 1}, "solver": {"mode": "iterative"}})
    with pytest.raises(SceneError) as err:
        Simulation(scene)
    assert err.value.key == "trap.timeline"
    scene = scene_from_dict({"trap": {"rays_per_beam": 10}, "cell": {"mesh_level": 1},
                             "constraints": {"mode": "trap"}})
    with pytest.raises(SceneError) as err:
        Simulation(scene)
    assert err.value.key == "constraints.mode"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_single_exponential_fit_returns_tau_within_its_error(seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 80)
    y = 7.1 + 0.4 * np.exp(-t / 0.117) + rng.normal(0.0, 0.002, t.size)
    fit = fit_relaxation(t, y)
    assert abs(fit.tau_s[0] - 0.117) < 3 * fit.tau_err_s[0]
    assert fit.tau_err_s[0] < 0.01 * 0.117
    assert abs(fit.final_value - 7.1) < 3 * fit.final_value_err
    json.dumps(fit.to_dict())


def test_double_exponential_fit_separates_two_times():
    t = np.linspace(0.0, 3.0, 300)
    y = 1.0 + 0.3 * np.exp(-t / 0.05) + 0.2 * np.exp(-t / 0.8)
    fit = fit_relaxation(t, y, model="double")
    assert fit.tau_s == pytest.approx([0.05, 0.8], rel=1e-4)
    assert fit.amplitude == pytest.approx([0.3, 0.2], rel=1e-4)


def test_window_below_a_fraction_skips_the_fast_start():
    # a fast component dominates the start; below 2 % of the initial excursion only the slow one is left
    t = np.linspace(0.0, 5.0, 500)
    y = 2.0 * np.exp(-t / 0.05) + 0.1 * np.exp(-t / 1.0)
    assert fit_relaxation(t, y, below_fraction=0.02).tau_s[0] == pytest.approx(1.0, rel=0.02)
    with pytest.raises(ValueError):
        fit_relaxation(t[:3], y[:3])


# ---- load schedules ([[loads.timeline]]) write the Control like the beams' schedule


def _load_scene(points, integrator="overdamped", **solver):
    return scene_from_dict({
        "cell": {"mesh_level": 2, "viscosity_mPa_s": 0.0},
        "membrane": {"model": "hookean", "Eh_uN_per_m": 18.0, "poisson_ratio": 0.5,
                     "viscosity_pN_s_per_um": 0.6},
        "medium": {"viscosity_mPa_s": 0.0},
        "loads": [{"kind": "cos2", "amplitude_Pa": 0.05, "timeline": points}],
        "solver": {"integrator": integrator, "max_steps": 20000, **solver},
        "output": {"usd": False, "plots": False, "frame_every": 2},
    }, check_run=True)


def test_a_load_schedule_scales_the_control_as_its_points_say():
    from warp_rbc.control import Control
    from warp_rbc.timeline import Schedule

    scene = _load_scene([{"t_s": 1.0, "scale": 0.5, "interpolation": "linear"}, {"t_s": 2.0, "scale": 0.0}])
    schedule = Schedule.of_scene(scene)
    control = Control.of_scene(scene)
    expected = {0.0: 1.0, 0.5: 0.75, 1.0: 0.5, 1.5: 0.5, 2.0: 0.0, 3.0: 0.0}  # ramp, hold, step
    for t, scale in expected.items():
        schedule.apply(control, t)
        assert control.load_scale == (pytest.approx(scale, abs=1e-15),), t
    assert schedule.released_s() == 2.0 and schedule.end_s == 2.0 and schedule.next_knot_s(1.0) == 2.0


def test_a_load_schedule_needs_physical_time():
    with pytest.raises(SceneError) as err:
        _load_scene([{"t_s": 0.1, "scale": 0.0}], integrator="fire")
    assert err.value.key == "loads[0].timeline"


def test_a_released_load_recovers_with_tau_eta_over_mu():
    # Kelvin–Voigt with no fluid drag: after the load is released every mode of the linearized
    # membrane relaxes with τ = η_m/μ = 0.6/6 = 0.1 s (docs/physics.md §9); no beams at all
    from warp_rbc.simulation import Simulation

    tau_s = 0.1
    sim = Simulation(_load_scene([{"t_s": 6 * tau_s, "scale": 0.0}]))
    result = sim.run(quiet=True)
    s, h = result.summary, result.history
    assert s["mode"] == "equilibrium" and s["converged"] and s["retardation_time_s"] == pytest.approx(tau_s)
    on = h["time_s"] < 6 * tau_s
    assert h["major_axis_um"][on].min() < s["initial_diameter_um"] - 1e-3  # cos² along z squeezes x–y
    assert abs(s["major_axis_um"] / s["initial_diameter_um"] - 1) < 1e-3  # and it came back
    assert s["relaxation"]["t0_s"] >= 6 * tau_s  # the fit starts at the release (or later, in its window)
    assert s["relaxation"]["tau_s"][0] == pytest.approx(tau_s, rel=0.05)
