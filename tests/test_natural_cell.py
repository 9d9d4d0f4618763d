"""scenes/natural_dual_trap.toml: the biconcave cell edge-on in the paper's dual trap. Quick: the
scene's geometry (the disc's normal along y, the foci inside the thick rim, where the beams can
pull on it). Slow: the dynamic run at level 3 — settled, the volume conserved, the cell
stretched along the line of the foci and narrowed along the beams, by the amounts stated in
docs/natural_cell.md."""

from pathlib import Path

import numpy as np
import pytest

from warp_rbc.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "natural_dual_trap.toml"


def test_the_disc_stands_edge_on_with_the_foci_in_its_rim():
    import trimesh

    from warp_rbc.geometry import surface_of_cell

    scene = load_scene(SCENE, {"cell.mesh_level": 3}, check_run=True)
    s = surface_of_cell(scene.cell)
    ext = np.ptp(s.vertices_um, axis=0)
    assert ext[0] == pytest.approx(7.82, abs=1e-6) and ext[2] == pytest.approx(7.82, abs=1e-6)
    assert ext[1] < 2.7  # the disc's thickness along y
    mesh = trimesh.Trimesh(s.vertices_um, s.faces, process=False)
    foci = np.array([b.focus_um for b in scene.beams])
    assert np.allclose(foci[:, 0], [-3.17, 3.17]) and mesh.contains(foci).all()
    # the centre of the disc (the dimple, 0.8 µm thick) is inside too, but the foci are in the rim:
    # the membrane is at least 0.8 µm away from them on either side along y
    thickness = np.array([np.ptp(s.vertices_um[np.abs(s.vertices_um[:, 0] - fx) < 0.3][:, 1]) for fx in foci[:, 0]])
    assert (thickness > 1.6).all()


@pytest.mark.slow
def test_the_natural_cell_stretches_along_the_foci():
    from warp_rbc import Simulation

    # the measured values are the flat faces' on the midpoint aperture rings (on the smooth surface
    # and the Gauss rings, the defaults, it settles in 1 080 steps at 8.151 / 2.651 / 7.523 µm at this
    # level and ray count; flat faces on Gauss rings hover without settling, the faceting's noise)
    scene = load_scene(SCENE, {"cell.mesh_level": 3, "trap.rays_per_beam": 5000, "output.usd": False,
                               "output.plots": False, "optics.normals": "flat", "trap.aperture_rule": "midpoint"},
                       check_run=True)
    sim = Simulation(scene)
    x0 = sim.vertices.copy()
    s = sim.run(quiet=True).summary
    x = sim.vertices
    assert s["converged"]
    assert abs(s["volume_change_rel"]) < 1e-6
    before, after = np.ptp(x0, axis=0), np.ptp(x, axis=0)
    # measured (docs/natural_cell.md): 7.820 -> 8.159 µm along x, 7.820 -> 7.507 µm along z,
    # the thickness 2.566 -> 2.662 µm
    assert after[0] == pytest.approx(8.159, abs=0.01)
    assert after[2] == pytest.approx(7.507, abs=0.01)
    assert after[1] == pytest.approx(2.662, abs=0.01)
    assert after[1] > before[1]  # the rim thickens as the disc is pulled out along x
    assert np.isfinite(x).all()
