"""optics.model = "wave": the Lorenz–Mie stress of the sphere drives the analytic and static
couplings in place of the ray trace.

References: the analytic membrane response is linear in the load, so its deformation under the
wave stress differs from that under the ray stress as the stresses do — tests/test_wave.py
measures the integrated normal stress of the two within 2 % on this scene (D = 0 and 5.07 µm);
the deformation, an integral of the same stress, agrees to a few per cent (measured 2.7 % and
2.6 % at level 3). The static coupling holds the same dead load: its equilibrium under the wave
stress lies as close to the ray one.
"""

from __future__ import annotations

import warnings

import pytest

import warp_rbc as wr

SCENE = "scenes/paper_dual_trap_normal.toml"


def _summary(mode, model, d_um):
    scene = wr.load_scene(SCENE, overrides={"solver.mode": mode, "optics.model": model, "trap.separation_um": d_um,
                                            "cell.mesh_level": 3, "output.usd": False, "output.plots": False})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = wr.Simulation(scene)
        return sim, sim.run(quiet=True).summary


@pytest.mark.parametrize("mode", ["analytic", "static"])
@pytest.mark.parametrize("d_um", [0.0, 5.07])
def test_wave_stress_drives_the_rest_shape_couplings(mode, d_um):
    sim, wave = _summary(mode, "wave", d_um)
    _, ray = _summary(mode, "ray", d_um)
    assert wave["converged"] and ray["converged"]
    assert any(t.get("model") == "wave" for t in wave["term_details"] if t["name"] == "optical")
    assert wave["untraced_power_fraction"] == 0.0 and wave["retraces"] == 1
    assert wave["deformation_percent"] == pytest.approx(ray["deformation_percent"], rel=0.05)
    assert wave["z_extent_um"] == pytest.approx(ray["z_extent_um"], rel=0.01)


def test_the_retracing_couplings_refuse_the_wave_stress():
    for mode in ("iterative", "dynamic"):
        with pytest.raises(wr.SceneError) as err:
            wr.load_scene(SCENE, overrides={"solver.mode": mode, "optics.model": "wave"}, check_run=True)
        assert err.value.key == "optics.model"
