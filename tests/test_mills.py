"""The Mills et al. (2004) bead stretch against the published diameters (data/mills2004_stretch.csv):
the RMS difference between the model and the published mean axial and transverse diameters over
the 13 published forces, for each membrane law at its fitted shear modulus, asserted at the values
docs/natural_cell.md reports (a regression either way fails); the 193 pN point converging at
mesh levels 3 and 4 for every law in one continuation over the level, the volume kept.

Quick: the shipped scene's 193 pN point at level 3. Slow: the laws' ramps and the levels."""

import sys
from pathlib import Path

import numpy as np
import pytest

from warp_rbc.beads import read_stretch_data
from warp_rbc.continuation import run_continuation

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "mills_stretch.toml"
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_mills import FITTED_MU, LAWS  # noqa: E402  (the laws and their fitted μ, one place)

#: measured at level 3 (docs/natural_cell.md): RMS (µm) of model − published mean over the 13 forces
STATED_RMS = {
    "skalak": (0.2396, 0.8908),
    "skalak, volume free": (0.2516, 0.6801),
    "hookean (St Venant–Kirchhoff)": (0.4237, 0.8508),
    "springs (WLC + area)": (0.1624, 0.5984),
}
#: the shipped scene (WLC springs + area springs) at 193 pN, level 3: axial, transverse diameter (µm)
STATED_193 = (16.264, 4.678)


def _rms(rows, key, data_key):
    d = read_stretch_data()
    got = np.array([r[key] for r in rows], dtype=float)
    return float(np.sqrt(np.mean((got - d[data_key]) ** 2)))


def test_shipped_scene_at_193_pN():
    rows = run_continuation(SCENE, "loads.0.force_pN", [192.97], None, overrides={"cell.mesh_level": 3})
    r = rows[0]
    assert r["converged"] and abs(r["volume_change_rel"]) < 1e-6
    d = read_stretch_data()
    # within the published error bars at 193 pN, axially; and the stated values
    assert d["axial_low_um"][-1] < r["axial_diameter_um"] < d["axial_high_um"][-1]
    assert r["axial_diameter_um"] == pytest.approx(STATED_193[0], abs=0.01)
    assert r["transverse_diameter_um"] == pytest.approx(STATED_193[1], abs=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("law", list(LAWS))
def test_rms_against_the_published_diameters(law):
    d = read_stretch_data()
    mu = FITTED_MU[law]
    rows = run_continuation(SCENE, "loads.0.force_pN", list(d["force_pN"]), None,
                            overrides={**LAWS[law](mu), "cell.mesh_level": 3})
    assert len(rows) == 13 and all(r["converged"] for r in rows), [r["stopped"] for r in rows]
    rms_axial = _rms(rows, "axial_diameter_um", "axial_mean_um")
    rms_transverse = _rms(rows, "transverse_diameter_um", "transverse_mean_um")
    axial, transverse = STATED_RMS[law]
    assert rms_axial == pytest.approx(axial, abs=0.005)
    assert rms_transverse == pytest.approx(transverse, abs=0.005)


@pytest.mark.slow
@pytest.mark.parametrize("law", list(LAWS))
def test_193_pN_converges_at_levels_3_and_4(law):
    rows = run_continuation(SCENE, "cell.mesh_level", [3, 4], None,
                            overrides={**LAWS[law](FITTED_MU[law]), "loads.0.force_pN": 192.97})
    assert [r["converged"] for r in rows] == [True, True], [r["stopped"] for r in rows]
    for r in rows:
        assert np.isfinite(r["axial_diameter_um"]) and np.isfinite(r["transverse_diameter_um"])
        if "volume.mode" not in LAWS[law](1.0):
            assert abs(r["volume_change_rel"]) < 1e-6
    # the two levels agree to the mesh's resolution (a level-3 edge is 0.5 µm)
    assert abs(rows[0]["axial_diameter_um"] - rows[1]["axial_diameter_um"]) < 0.25
    assert abs(rows[0]["transverse_diameter_um"] - rows[1]["transverse_diameter_um"]) < 0.25
