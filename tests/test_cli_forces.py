"""``warp-rbc forces``: the files and keys of the README ("Command line"), written as the run computed them."""

import json
import tomllib

import numpy as np

from pathlib import Path

from warp_rbc.beams import aperture_grid
from warp_rbc.cli import main
from warp_rbc.scene import load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
SCENE = """
title = "small dual trap"
[cell]
radius_um = 3.0
mesh_level = 3
[trap]
separation_um = 3.8
rays_per_beam = 3000
[output]
plots = true
"""


def test_forces_writes_contract_files(tmp_path, capsys):
    scene_path = tmp_path / "small.toml"
    scene_path.write_text(SCENE)
    out = tmp_path / "out"
    assert main(["forces", str(scene_path), "--out", str(out), "--set", "trap.power_mW=50"]) == 0
    assert "small dual trap" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    for key in ("net_optical_force_pN", "net_optical_torque_pN_um", "untraced_power_fraction", "rays_traced",
                "interface_events", "wall_time_s", "warp_rbc_version", "scene"):
        assert key in summary
    assert summary["scene"]["trap"]["power_mW"] == 50.0
    data = np.load(out / "forces.npz")
    assert data["vertices_um"].shape == (642, 3) and data["faces"].shape == (1280, 3)
    assert data["vertex_force_pN"].shape == (642, 3) and data["face_traction_Pa"].shape == (1280,)
    # the summary's net force is the sum of the vertex forces written beside it
    assert np.allclose(data["vertex_force_pN"].sum(axis=0), summary["net_optical_force_pN"], atol=1e-4)
    assert summary["rays_traced"] == 2 * len(aperture_grid(3000)[0])
    # the resolved scene re-runs as it is and equals what ran
    resolved = load_scene(out / "scene.toml")
    assert resolved.trap == load_scene(scene_path, {"trap.power_mW": 50}).trap
    assert scene_from_dict(tomllib.loads((out / "scene.toml").read_text())).cell.mesh_level == 3
    assert (out / "traction.png").stat().st_size > 10_000
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_forces_refuses_scene_without_beams(tmp_path, capsys):
    p = tmp_path / "nobeam.toml"
    p.write_text("[cell]\nmesh_level = 2\n")
    assert main(["forces", str(p), "--out", str(tmp_path / "o")]) == 2
    assert f"{p}:beams" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_smoothed_traction_is_the_disc_mean_of_a_smooth_field_and_tames_noise():
    from warp_rbc.geometry import icosphere
    from warp_rbc.recorder import smoothed_traction_Pa

    R, r = 3.5, 1.0
    s = icosphere(R, 5)
    x = s.vertices_um
    cos_t = x[:, 2] / np.linalg.norm(x, axis=1)
    # cos²θ averaged over the cap of points within r (chord) of the pole: half-angle α with
    # 2R sin(α/2) = r, mean = (1 − cos³α) / (3 (1 − cos α)) (area element sin θ dθ)
    alpha = 2 * np.arcsin(r / (2 * R))
    ca = np.cos(alpha)
    expected = (1 - ca ** 3) / (3 * (1 - ca))
    smooth = smoothed_traction_Pa(x, s.faces, cos_t ** 2, r)
    pole = int(np.argmax(x[:, 2]))
    assert abs(smooth[pole] - expected) < 2e-3 * expected
    assert abs(smooth.max() - expected) < 2e-3  # the peak of the smoothed field is the pole's cap mean
    # independent per-vertex noise of σ = 1 Pa on a zero field: the disc of ≈ π r² / (4π R² / V)
    # vertices shrinks it by about √N (to within a factor 2; barycentric weights are near equal)
    noise = np.random.default_rng(3).standard_normal(len(x))
    n_disc = np.pi * r ** 2 / (4 * np.pi * R ** 2 / len(x))
    assert 0.5 / np.sqrt(n_disc) < smoothed_traction_Pa(x, s.faces, noise, r).std() < 2.0 / np.sqrt(n_disc)


def test_forces_quotes_the_smoothed_peak_and_names_the_single_vertex_and_face_ones(tmp_path):
    scene_path = tmp_path / "small.toml"
    scene_path.write_text(SCENE)
    out = tmp_path / "out"
    assert main(["forces", str(scene_path), "--out", str(out), "--quiet", "--set", "output.plots=false"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    data = np.load(out / "forces.npz")
    assert summary["traction_smoothing_radius_um"] == 1.0
    assert summary["peak_face_traction_Pa"] == data["face_traction_Pa"].max()
    assert 0 < summary["peak_traction_Pa"] < summary["peak_vertex_traction_Pa"]


def test_smoothed_ray_peak_matches_the_wave_optics_stress_where_single_vertices_do_not(tmp_path):
    # the paper's Fig. 3 scene at level 3: the ray trace's disc-mean peak against the Lorenz–Mie
    # stress of the same sphere (warp_rbc.wave, an independent computation) smoothed alike;
    # measured at level 5, 2 × 100 000 rays: 1.339 / 1.340 Pa (ray / wave) where the single
    # vertex and face maxima of the trace are 2.57 and 4.90 Pa
    peaks = {}
    for model in ("ray", "wave"):
        out = tmp_path / model
        assert main(["forces", str(ROOT / "scenes" / "paper_fig3.toml"), "--out", str(out), "--quiet",
                     "--set", "cell.mesh_level=3", "--set", "trap.rays_per_beam=5000", "--set", f"optics.model={model}",
                     "--set", "solver.mode=static", "--set", "output.plots=false"]) == 0
        peaks[model] = json.loads((out / "summary.json").read_text())
    ray, wave = peaks["ray"], peaks["wave"]
    assert abs(ray["peak_traction_Pa"] / wave["peak_traction_Pa"] - 1) < 0.03, (ray, wave)
    # the noise the smoothing removes: a single face's peak more than 3× the smoothed tolerance off
    # (measured 15 % at level 3, 2 × 5000 rays on the Gauss rings)
    assert ray["peak_face_traction_Pa"] > 1.10 * wave["peak_face_traction_Pa"]
