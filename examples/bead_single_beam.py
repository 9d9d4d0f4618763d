"""An optically trapped bead: a rigid sphere in one focused beam, stepped by Newton (example a).

A sphere of radius 3.554 µm and index 1.378 in water (1.335) — the stiff sphere of
tests/test_floating.py — is a Newton rigid body (``add_body`` + ``add_shape_sphere``) released
off the focus of a 20 mW, NA 1.25, circularly polarized beam along +z. ``RadiationForce`` traces
the beam on the sphere (an icosphere of the same level as warp_rbc's cell mesh) at every step and
adds the net force and torque into ``state.body_f``; ``MediumDrag`` adds the Stokes drag 6πηR
(η = 1 mPa·s) and the rotational 8πηR³; Newton's ``SolverSemiImplicit`` integrates the body.
The mass is numerical (``mass_scale`` × the bead's, chosen so that the lateral motion is about
critically damped): it sets how the bead gets there, not where it settles.

The bead settles where the net optical force vanishes, downstream of the focus (the scattering
force). Then the trap stiffness is measured twice: from ±0.05 µm displacements of the bead (the
force's central difference, as warp_rbc's floating trap measures it) and from the bead released
0.05 µm either side of its equilibrium along x and z (a fit of the damped motion m x'' + γ x' + k x = 0 with
the known m and γ).

Run (CPU, ≈ 30 s):  python examples/bead_single_beam.py [--out DIR] [--usd] [--compare]
Writes ``bead_single_beam.png`` (the bead's path to the equilibrium and the release fits),
``bead_single_beam.json`` and with --usd ``bead_single_beam.usdc`` (Newton's USD viewer);
--compare also runs warp_rbc's own floating-trap mode on the same sphere and beam and prints both.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RADIUS_UM, N_MEDIUM, N_BEAD, POWER_MW = 3.554, 1.335, 1.378, 20.0
BEAD_DENSITY_PN_S2_PER_UM4 = 1.0e-9  # 1000 kg/m³ (the cell's cytosol; polystyrene is 1050)
PROBE_UM = 0.05  # as warp_rbc's floating trap (coupling.trap.TRAP_PROBE_UM)


def beam(rays: int):
    from warp_rbc.scene import BeamSpec

    return BeamSpec(focus_um=(0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), power_mW=POWER_MW, NA=1.25,
                    polarization="circular", rays=rays)


def warp_rbc_scene(level: int, rays: int):
    """The same sphere and beam as a warp_rbc floating-trap scene (a membrane so stiff that the
    shape stays spherical to ~10⁻⁴ µm), as in tests/test_floating.py."""
    from warp_rbc.scene import scene_from_dict

    eh = 1.0e4
    return scene_from_dict({
        "cell": {"radius_um": RADIUS_UM, "mesh_level": level, "refractive_index": N_BEAD},
        "medium": {"refractive_index": N_MEDIUM, "viscosity_mPa_s": 1.0},
        "membrane": {"model": "hookean", "Eh_uN_per_m": eh, "poisson_ratio": 0.5, "bending_modulus_pN_um": 0.2,
                     "viscosity_pN_s_per_um": 5e-3 * eh / 3.0},
        "constraints": {"mode": "trap"},
        "beams": [{"focus_um": [0.0, 0.0, 0.0], "power_mW": POWER_MW, "NA": 1.25, "rays": rays,
                   "polarization": "circular"}],
        "solver": {"mode": "dynamic", "integrator": "overdamped", "dt_s": 4e-3, "retrace_every": 2,
                   "max_steps": 3000},
        "output": {"frame_every": 10 ** 6, "usd": False, "plots": False},
    })


class Bead:
    """The Newton model of the bead, its light, drag and solver."""

    def __init__(self, level: int = 3, rays: int = 3000, start_um=(0.4, 0.0, -0.6), mass_scale: float = 1.3e4,
                 device: str = "cpu"):
        import newton
        import warp as wp

        from warp_rbc.newton import MediumDrag, RadiationForce

        builder = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))  # neutrally buoyant
        rho = BEAD_DENSITY_PN_S2_PER_UM4 * mass_scale
        self.body = builder.add_body(xform=wp.transform(wp.vec3(*start_um), wp.quat_identity()), label="bead")
        builder.add_shape_sphere(self.body, radius=RADIUS_UM, cfg=newton.ModelBuilder.ShapeConfig(density=rho))
        self.model = builder.finalize(device=device)
        self.mass = float(self.model.body_mass.numpy()[self.body])
        self.light = RadiationForce(self.model, [beam(rays)], body=self.body, n_medium=N_MEDIUM, n_cell=N_BEAD,
                                    sphere_level=level)
        self.drag = MediumDrag(self.model, body=self.body, radius_um=RADIUS_UM, viscosity_mPa_s=1.0)
        self.gamma = self.drag.gamma_pN_s_per_um
        self.solver = newton.solvers.SolverSemiImplicit(self.model, angular_damping=0.0)
        self.state, self._next = self.model.state(), self.model.state()
        self.t_s = 0.0

    @property
    def center_um(self) -> np.ndarray:
        return self.state.body_q.numpy()[self.body][:3].astype(np.float64)

    def set_center(self, c) -> None:
        q = self.state.body_q.numpy()
        q[self.body][:3] = c
        self.state.body_q.assign(q)
        self.state.body_qd.zero_()

    def step(self, dt: float) -> None:
        s = self.state
        s.clear_forces()
        self.light.apply(s)
        self.drag.apply(s)
        self.solver.step(s, self._next, None, None, dt)
        self.state, self._next = self._next, s
        self.t_s += dt

    def force_at(self, c) -> np.ndarray:
        """Net optical force (pN) with the bead held at ``c`` (a fresh trace; the state is kept)."""
        keep_q, keep_qd = self.state.body_q.numpy().copy(), self.state.body_qd.numpy().copy()
        self.set_center(c)
        self.light.trace(self.state)
        f = self.light.wrench[0].copy()
        self.state.body_q.assign(keep_q)
        self.state.body_qd.assign(keep_qd)
        self.light.trace(self.state)
        return f


def settle(bead: Bead, dt: float, max_steps: int, net_force_tolerance: float = 1e-5, usd=None):
    """Step until |F| < tolerance × n P/c and the bead is at rest; returns the path."""
    scale = N_MEDIUM * 3.3356409519815204 * POWER_MW  # n P / c in pN (PN_PER_MW = 1e-3 W / c)
    path = [(0.0, *bead.center_um)]
    for i in range(max_steps):
        bead.step(dt)
        c = bead.center_um
        path.append((bead.t_s, *c))
        if usd is not None:
            usd.begin_frame(bead.t_s)
            usd.log_state(bead.state)
            usd.end_frame()
        f = np.linalg.norm(bead.light.wrench[0])
        v = np.linalg.norm(bead.state.body_qd.numpy()[bead.body][:3])
        if f < net_force_tolerance * scale and v * bead.gamma < net_force_tolerance * scale:
            return np.array(path), True
    return np.array(path), False


def release_stiffness(bead: Bead, eq_um: np.ndarray, axis: int, dt: float, offset_um: float = 0.05,
                      duration_s: float = 0.25):
    """Release the bead at rest ``offset_um`` off ``eq_um`` along ``axis`` and fit x(t) of
    m x'' + γ x' + k (x − x_eq) = 0 (m, γ known; k and the settling point x_eq fitted, scipy
    least squares)."""
    from scipy.optimize import least_squares

    c = eq_um.copy()
    c[axis] += offset_um
    bead.set_center(c)
    t, x = [0.0], [offset_um]
    for _ in range(int(round(duration_s / dt))):
        bead.step(dt)
        t.append(t[-1] + dt)
        x.append(bead.center_um[axis] - eq_um[axis])
    t, x = np.array(t), np.array(x)
    m, g = bead.mass, bead.gamma

    def model(p):
        k, x_eq = p
        # the semi-implicit Euler recurrence itself (v += (−k(x − x_eq) − γv)/m dt; x += v dt), so
        # that the fit measures k, not the integrator's error; released at rest from the offset
        out = np.empty_like(t)
        xx, vv = offset_um, 0.0
        out[0] = xx
        for i in range(1, len(t)):
            vv += (-k * (xx - x_eq) - g * vv) / m * dt
            xx += vv * dt
            out[i] = xx
        return out

    fit = least_squares(lambda p: model(p) - x, x0=[g / 0.05, 0.0])
    return float(fit.x[0]), t, x, model(fit.x)


def run(level: int = 3, rays: int = 3000, dt: float = 5e-3, max_steps: int = 1000, usd_path: Path | None = None,
        release: bool = True) -> dict:
    start = time.perf_counter()
    bead = Bead(level=level, rays=rays)
    usd = None
    if usd_path is not None:
        import newton

        usd = newton.viewer.ViewerUSD(str(usd_path), fps=int(round(1.0 / dt)), up_axis="Z", num_frames=None)
        usd.set_model(bead.model)
    path, settled = settle(bead, dt, max_steps, usd=usd)
    if usd is not None:
        usd.close()
    eq = bead.center_um
    k_probe = np.zeros(3)
    for j in range(3):
        d = np.zeros(3)
        d[j] = PROBE_UM
        k_probe[j] = -(bead.force_at(eq + d)[j] - bead.force_at(eq - d)[j]) / (2 * PROBE_UM)
    out = {"settled": settled, "steps": len(path) - 1, "dt_s": dt, "mass_pN_s2_per_um": bead.mass,
           "gamma_pN_s_per_um": bead.gamma, "equilibrium_um": eq.tolist(),
           "net_force_pN": bead.light.wrench[0].tolist(), "stiffness_probe_pN_per_um": k_probe.tolist(),
           "path": path.tolist(), "rays": len(bead.light.tracer.rays), "vertices": bead.light.n_vertices}
    if release:
        fits = {}
        for axis, name in ((0, "x"), (2, "z")):
            for sign, side in ((1.0, "+"), (-1.0, "-")):
                k, t, x, xf = release_stiffness(bead, eq, axis, dt, offset_um=sign * 0.05)
                fits[name + side] = {"k_pN_per_um": k, "t_s": t.tolist(), "x_um": x.tolist(), "fit_um": xf.tolist()}
            fits[name + "_mean_pN_per_um"] = 0.5 * (fits[name + "+"]["k_pN_per_um"] + fits[name + "-"]["k_pN_per_um"])
        out["release"] = fits
    out["wall_time_s"] = time.perf_counter() - start
    return out


def compare_with_warp_rbc(level: int, rays: int) -> dict:
    """warp_rbc's floating-trap run of the same sphere and beam: summary["trap"] (its stiffness is
    measured where the cell starts), and the stiffness at its equilibrium from ±``PROBE_UM``
    shifts of its final shape, traced by warp_rbc's own tracer."""
    from warp_rbc.optics import OpticalTracer
    from warp_rbc.simulation import Simulation

    scene = warp_rbc_scene(level, rays)
    sim = Simulation(scene)
    s = sim.run(quiet=True).summary
    x = sim.vertices
    tracer = OpticalTracer(x, sim.faces, scene.beams, N_MEDIUM, N_BEAD, scene.optics)
    k = [-(tracer.trace(x + d).net_force_pN[j] - tracer.trace(x - d).net_force_pN[j]) / (2 * PROBE_UM)
         for j, d in enumerate(np.eye(3) * PROBE_UM)]
    return {"converged": s["converged"], **s["trap"], "stiffness_at_equilibrium_pN_per_um": [float(v) for v in k]}


def plot(r: dict, path: Path, reference: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = np.array(r["path"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ax = axes[0]
    ax.plot(p[:, 0] * 1e3, p[:, 1], label="x")
    ax.plot(p[:, 0] * 1e3, p[:, 3], label="z")
    if reference is not None:
        ax.axhline(reference["center_um"][2], color="k", ls="--", lw=0.8, label="warp_rbc floating trap z")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("bead centre (µm)")
    ax.set_title(f"Newton rigid bead in one beam: settles at z = {r['equilibrium_um'][2]:.4f} µm")
    ax.legend()
    ax = axes[1]
    for name, fit in r.get("release", {}).items():
        if not isinstance(fit, dict):
            continue
        t = np.array(fit["t_s"]) * 1e3
        ax.plot(t, fit["x_um"], lw=2, alpha=0.6, label=f"{name}: k = {fit['k_pN_per_um']:.3f} pN/µm")
        ax.plot(t, fit["fit_um"], "k:", lw=1)
    ax.set_xlabel("time after release (ms)")
    ax.set_ylabel("offset from equilibrium (µm)")
    ax.set_title("release from 0.05 µm: fit of m x'' + γ x' + k x = 0")
    ax.legend(fontsize=8, title="released along (fit dotted)", title_fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "examples")
    p.add_argument("--level", type=int, default=3)
    p.add_argument("--rays", type=int, default=3000)
    p.add_argument("--usd", action="store_true", help="also write bead_single_beam.usdc with Newton's ViewerUSD")
    p.add_argument("--compare", action="store_true", help="also run warp_rbc's floating trap on the same bead")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    r = run(level=a.level, rays=a.rays, usd_path=a.out / "bead_single_beam.usdc" if a.usd else None)
    ref = compare_with_warp_rbc(a.level, a.rays) if a.compare else None
    if ref is not None:
        r["warp_rbc_floating_trap"] = ref
    plot(r, a.out / "bead_single_beam.png", ref)
    (a.out / "bead_single_beam.json").write_text(json.dumps(r, indent=1))
    eq, k = r["equilibrium_um"], r["stiffness_probe_pN_per_um"]
    print(f"{'settled' if r['settled'] else 'NOT settled'} in {r['steps']} steps ({r['wall_time_s']:.1f} s): "
          f"centre ({eq[0]:+.5f}, {eq[1]:+.5f}, {eq[2]:+.5f}) µm; stiffness from ±{PROBE_UM} µm "
          f"{k[0]:.4f} / {k[1]:.4f} / {k[2]:.4f} pN/µm; from releases (mean of ±0.05 µm) "
          f"x {r['release']['x_mean_pN_per_um']:.4f}, z {r['release']['z_mean_pN_per_um']:.4f} pN/µm")
    if ref is not None:
        kk = ref["stiffness_at_equilibrium_pN_per_um"]
        print(f"warp_rbc floating trap: centre ({ref['center_um'][0]:+.5f}, {ref['center_um'][1]:+.5f}, "
              f"{ref['center_um'][2]:+.5f}) µm; stiffness at its equilibrium {kk[0]:.4f} / {kk[1]:.4f} / "
              f"{kk[2]:.4f} pN/µm")
    return 0 if r["settled"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
