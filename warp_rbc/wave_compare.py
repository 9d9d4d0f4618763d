"""Ray optics against wave optics (GLMT) for a scene's spherical cell: net force, integrated
normal stress, the traction profile and the analytic deformation each gives (docs/wave_optics.md).

``compare_ray_wave(scene)`` traces the scene's beams on its rest sphere with ``OpticalTracer``
and evaluates the exact stress with ``WaveOptics``, feeds both vertex loads to the analytic
membrane response (``analytic.sphere_response``, the scene's membrane and volume) and returns
the numbers as a dict; ``write_comparison_figure`` draws them (PNG, matplotlib Agg, written
atomically).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .analytic import sphere_response
from .geometry import face_normals_areas, mean_edge_length_um, surface_of_cell
from .io import atomic_write
from .measures import smooth_extents_um
from .optics import OpticalTracer
from .wave import WaveOptics

ANALYTIC_DEGREE = 40
PROFILE_BINS = 72


def _deformation(scene, vertices_um, vertex_force_pN) -> dict:
    mem = scene.membrane
    resp = sphere_response(vertices_um, vertex_force_pN, scene.cell.radius_um, mem.Eh_uN_per_m, mem.poisson_ratio,
                           mem.bending_modulus_pN_um, scene.volume.mode == "conserved", degree=ANALYTIC_DEGREE)
    ext = smooth_extents_um(resp.vertices_um)
    return {"major_axis_um": ext["major_axis_um"], "minor_axis_um": ext["minor_axis_um"],
            "z_extent_um": ext["z_extent_um"], "vertices_um": resp.vertices_um}


def _profile(vertices_um, faces, face_traction_Pa, center_um) -> tuple[np.ndarray, np.ndarray]:
    """Mean face traction (Pa) in bins of the angle ψ = atan2(x, z) (deg) of the faces whose
    centroid lies within half an edge of the x–z plane through the centre."""
    c = vertices_um[faces].mean(axis=1) - center_um
    near = np.abs(c[:, 1]) < 0.5 * mean_edge_length_um(vertices_um, faces)
    psi = np.degrees(np.arctan2(c[near, 0], c[near, 2]))
    edges = np.linspace(-180.0, 180.0, PROFILE_BINS + 1)
    idx = np.clip(np.digitize(psi, edges) - 1, 0, PROFILE_BINS - 1)
    total = np.bincount(idx, weights=face_traction_Pa[near], minlength=PROFILE_BINS)
    count = np.bincount(idx, minlength=PROFILE_BINS)
    return 0.5 * (edges[1:] + edges[:-1]), np.where(count > 0, total / np.maximum(count, 1), np.nan)


def compare_ray_wave(scene, device: str = "cpu", n_max: int | None = None, surface=None) -> dict:
    """Ray and wave stress of ``scene`` on its rest sphere and the analytic deformation of each.
    ``surface``: the rest surface when already built (default: ``surface_of_cell(scene.cell)``).
    Raises ``SceneError`` (key ``optics.model``) when the cell is not a sphere."""
    surf = surface if surface is not None else surface_of_cell(scene.cell)
    v, f = surf.vertices_um, surf.faces
    n1, n2 = scene.medium.refractive_index, scene.cell.refractive_index
    wav = WaveOptics(v, f, scene.beams, n1, n2, scene.optics, center_um=None, n_max=n_max)
    wave_forces = wav.trace()
    ray_forces = OpticalTracer(v, f, scene.beams, n1, n2, scene.optics, device=device).trace()
    _, area = face_normals_areas(v, f)
    center = wav.center_um
    result: dict = {"size_parameters": sorted({round(p.sphere.x, 4) for p in wav.expansions()}),
                    "n_max": sorted({p.sphere.n_max for p in wav.expansions()})}
    psi = np.linspace(-180.0, 180.0, 721)
    circle = center + wav.radius_um * np.stack([np.sin(np.radians(psi)), 0 * psi, np.cos(np.radians(psi))], 1)
    result["profile"] = {"psi_deg": psi, "wave_exact_Pa": wav.traction_at_Pa(circle)}
    for name, forces in (("ray", ray_forces), ("wave", wave_forces)):
        centers, binned = _profile(v, f, forces.face_traction_Pa, center)
        result["profile"][f"{name}_binned_psi_deg"] = centers
        result["profile"][f"{name}_binned_Pa"] = binned
        result[name] = {
            "net_force_pN": forces.net_force_pN,
            "integrated_normal_stress_pN": float(forces.face_traction_Pa @ area),
            "peak_traction_Pa": float(forces.face_traction_Pa.max()),
            "untraced_power_fraction": forces.untraced_power_fraction,
            "wall_time_s": forces.wall_time_s,
            **_deformation(scene, v, forces.vertex_force_pN),
        }
    r, w = result["ray"], result["wave"]
    result["difference"] = {
        "net_force_pN": r["net_force_pN"] - w["net_force_pN"],
        "integrated_normal_stress_relative": r["integrated_normal_stress_pN"] / w["integrated_normal_stress_pN"] - 1,
        "major_axis_um": r["major_axis_um"] - w["major_axis_um"],
        "z_extent_um": r["z_extent_um"] - w["z_extent_um"],
    }
    result["rest_vertices_um"], result["faces"] = v, f
    return result


def comparison_summary(result: dict) -> dict:
    """The comparison without its per-vertex arrays and profile (for summary.json)."""
    keep = ("net_force_pN", "integrated_normal_stress_pN", "peak_traction_Pa", "untraced_power_fraction",
            "wall_time_s", "major_axis_um", "minor_axis_um", "z_extent_um")
    out = {name: {k: result[name][k] for k in keep} for name in ("ray", "wave")}
    out["difference"] = dict(result["difference"])
    out["size_parameters"], out["n_max"] = result["size_parameters"], result["n_max"]
    return out


def comparison_table(result: dict) -> list[str]:
    """Lines of text: the comparison's numbers, ray against wave."""
    r, w, d = result["ray"], result["wave"], result["difference"]
    fmt = lambda x: "(" + ", ".join(f"{c:+.3f}" for c in x) + ")"  # noqa: E731
    return [
        f"size parameter x = k1 a: {', '.join(f'{x:.2f}' for x in result['size_parameters'])}; "
        f"multipole order {', '.join(str(n) for n in result['n_max'])}",
        f"{'':28s}{'ray':>26s}{'wave':>26s}",
        f"{'net force (pN)':28s}{fmt(r['net_force_pN']):>26s}{fmt(w['net_force_pN']):>26s}",
        f"{'integrated normal stress':28s}{r['integrated_normal_stress_pN']:>23.3f} pN"
        f"{w['integrated_normal_stress_pN']:>23.3f} pN"
        f"   ({100 * d['integrated_normal_stress_relative']:+.2f} %)",
        f"{'peak face traction':28s}{r['peak_traction_Pa']:>23.3f} Pa{w['peak_traction_Pa']:>23.3f} Pa",
        f"{'analytic major axis (x)':28s}{r['major_axis_um']:>23.4f} um{w['major_axis_um']:>23.4f} um"
        f"   ({1e3 * d['major_axis_um']:+.1f} nm)",
        f"{'analytic z extent':28s}{r['z_extent_um']:>23.4f} um{w['z_extent_um']:>23.4f} um"
        f"   ({1e3 * d['z_extent_um']:+.1f} nm)",
        f"{'untraced power':28s}{r['untraced_power_fraction']:>26.2e}{0.0:>26.2e}",
    ]


def write_comparison_figure(result: dict, path: str | Path, title: str = "") -> Path:
    """Three panels: traction profile in the x–z plane, net force, analytic x–z outlines."""
    from .figures import plt

    prof = result["profile"]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    ax[0].plot(prof["psi_deg"], prof["wave_exact_Pa"], "-", color="C1", lw=1.2, label="wave (GLMT), exact")
    ax[0].plot(prof["wave_binned_psi_deg"], prof["wave_binned_Pa"], "s", ms=3.5, color="C1", mfc="none",
               label="wave, faces near y = 0")
    ax[0].plot(prof["ray_binned_psi_deg"], prof["ray_binned_Pa"], "o", ms=3.5, color="C0",
               label="ray, faces near y = 0")
    ax[0].set_xlabel("angle in the x–z plane, atan2(x, z) (deg)")
    ax[0].set_ylabel("normal traction (Pa)")
    ax[0].set_xlim(-180, 180)
    ax[0].legend(fontsize=8)
    labels = ["Fx", "Fy", "Fz"]
    pos = np.arange(3)
    ax[1].bar(pos - 0.2, result["ray"]["net_force_pN"], 0.4, label="ray", color="C0")
    ax[1].bar(pos + 0.2, result["wave"]["net_force_pN"], 0.4, label="wave", color="C1")
    ax[1].axhline(0, color="k", lw=0.6)
    ax[1].set_xticks(pos, labels)
    ax[1].set_ylabel("net force (pN)")
    ax[1].legend(fontsize=8)
    v0 = result["rest_vertices_um"]
    center = v0.mean(axis=0)
    near = np.abs(v0[:, 1] - center[1]) < 0.5 * mean_edge_length_um(v0, result["faces"])
    disp = max(np.abs(result[n]["vertices_um"] - v0).max() for n in ("ray", "wave"))
    scale = max(1.0, 0.15 * np.linalg.norm(v0 - center, axis=1).mean() / disp) if disp > 0 else 1.0
    for name, color in (("rest", "0.6"), ("ray", "C0"), ("wave", "C1")):
        vv = v0 if name == "rest" else v0 + scale * (result[name]["vertices_um"] - v0)
        p = vv[near] - center
        order = np.argsort(np.arctan2(p[:, 0], p[:, 2]))
        closed = np.vstack([p[order], p[order][:1]])
        ax[2].plot(closed[:, 0], closed[:, 2], "-", color=color, lw=1.2,
                   label=name if name == "rest" else f"{name}: major axis {result[name]['major_axis_um']:.4f} µm")
    ax[2].set_aspect("equal")
    ax[2].set_xlabel("x (µm)")
    ax[2].set_ylabel("z (µm)")
    ax[2].set_title(f"analytic response, displacement × {scale:.3g}", fontsize=9)
    ax[2].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()

    def write(p: Path):
        fig.savefig(p, dpi=130, format="png")

    try:
        return atomic_write(path, write)
    finally:
        plt.close(fig)
