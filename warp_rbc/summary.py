"""summary.json of a finished run: the shape, the light, the run's bookkeeping (README, "Command
line"), and the keys the coupling owns."""

from __future__ import annotations

import numpy as np

from . import measures
from .launches import launches_by_term
from .recorder import TRACTION_SMOOTHING_RADIUS_UM, smoothed_traction_Pa


def run_summary(sim, rest: dict, ext: dict, x: np.ndarray, info, wall: float, energy: float, version: str) -> dict:
    """The summary of ``sim`` (a warp_rbc.simulation.Simulation) ended in positions ``x`` (µm):
    ``rest`` and ``ext`` the extents of the rest and final shapes, ``info`` the coupling's RelaxInfo,
    ``wall`` (s), ``energy`` the final elastic energy (pN·µm)."""
    scene, model, solver = sim.scene, sim.model, sim.solver
    vol = measures.volume_um3(x, model.faces)
    area = measures.area_um2(x, model.faces)
    d0 = rest["major_axis_um"]
    optical = sim.optics.last if sim.optics is not None else None
    out = {
        "major_axis_um": ext["major_axis_um"], "minor_axis_um": ext["minor_axis_um"],
        "z_extent_um": ext["z_extent_um"],
        "major_axis_vertices_um": ext["major_axis_vertices_um"],
        "minor_axis_vertices_um": ext["minor_axis_vertices_um"],
        "z_extent_vertices_um": ext["z_extent_vertices_um"],
        "extent_measure": ext["extent_measure"],
        "axial_diameter_um": ext["axial_diameter_um"], "transverse_diameter_um": ext["transverse_diameter_um"],
        "pull_axis": list(sim.pull_axis),
        "initial_diameter_um": d0, "deformation_percent": 100.0 * (ext["major_axis_um"] / d0 - 1.0),
        "volume_um3": vol, "volume_change_rel": vol / model.volume0_um3 - 1.0,
        "area_change_rel": area / model.area0_um2 - 1.0,
        "pressure_Pa": sim.stepper.pressure_Pa(sim.state),
        "net_optical_force_pN": optical.net_force_pN if optical else [0.0, 0.0, 0.0],
        "net_optical_torque_pN_um": optical.net_torque_pN_um if optical else [0.0, 0.0, 0.0],
        "untraced_power_fraction": optical.untraced_power_fraction if optical else 0.0,
        "peak_traction_Pa": float(smoothed_traction_Pa(x, model.faces, optical.vertex_traction_Pa).max())
        if optical else 0.0,
        "traction_smoothing_radius_um": TRACTION_SMOOTHING_RADIUS_UM,
        "peak_vertex_traction_Pa": float(optical.vertex_traction_Pa.max()) if optical else 0.0,
        "mode": sim.mode, "converged": bool(info.converged), "steps": int(sim.state.step),
        "partial": False, "stopped": info.stopped,
        "retraces": sim.retraces, "iterations": None,
        "residual": info.residual, "shape_change": info.shape_change,
        "optics_wall_time_s": sim.optics.trace_time_s if sim.optics else 0.0,
        "analytic_degree": None, "analytic_degree_converged": None,
        "sim_time_s": sim.state.time_s if sim.physical_time else None,
        "wall_time_s": wall, "mesh_vertices": model.n_vertices, "mesh_faces": model.n_faces,
        "rays_per_beam": max((b.rays for b in scene.beams), default=0),
        "integrator": solver.name if solver else None,
        "dt_s": solver.dt0_s if solver else None, "dt_limit_s": solver.limit_s if solver else None,
        "elastic_energy_pN_um": energy, "fit_rms_um": ext["fit_rms_um"],
        "precision": model.precision, "terms": [t.name for t in sim.all_terms] + [c.name for c in sim.constraints],
        "launches": launches_by_term(sim.launches), "kernel_launches": dict(sim.launches),
        "retardation_time_s": getattr(solver, "tau_s", None),
        "trap": None,
        "term_details": [t.describe() for t in sim.all_terms] + [c.describe() for c in sim.constraints],
        "warp_rbc_version": version, "scene": scene.to_dict(),
    }
    out.update(sim.coupling.summary())
    return out
