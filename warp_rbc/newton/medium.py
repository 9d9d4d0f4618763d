"""What a Newton cloth lacks to be a cell in water: the enclosed fluid's pressure and the drag of
the medium. Both add into the state's force arrays before ``solver.step``, like ``RadiationForce``.

* :class:`InteriorPressure`: p = p0 + K (V0 − V)/V0 on the closed surface (Pa = pN/µm²), the force
  p ∂V/∂x on each vertex. K → ∞ is warp_rbc's conserved volume (``volume.mode = "conserved"``),
  finite K its ``penalty`` mode; Newton's cloth has no volume constraint of its own.
* :class:`MediumDrag`: the Stokes drag of a sphere of radius R in a medium of viscosity η — on a
  rigid body γ_t = 6πηR and γ_r = 8πηR³ (Lamb), on a particle mesh the local drag
  γ_i = 3ηA_i/(2R) of warp_rbc's viscous model (README "Time"), which sums to 6πηR for the
  surface moving as a whole. Explicit, as Newton's semi-implicit integrator takes every external
  force: stable for dt < 2m/γ (m the particle's or body's mass).

Units: µm, pN, s; viscosity in mPa·s (10⁻³ pN·s/µm²).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import SceneError
from ..geometry import signed_volume_um3, vertex_normals_areas
from ..kernels import newton_coupling as kern

PN_S_PER_UM2_PER_MPA_S = 1e-3


def _triangles(model, triangles) -> np.ndarray:
    if triangles is None:
        return model.tri_indices.numpy().reshape(-1, 3).astype(np.int32)
    return np.asarray(triangles, dtype=np.int32).reshape(-1, 3)


class InteriorPressure:
    """The pressure of the enclosed fluid on a closed particle mesh (outward winding):
    p = ``pressure_Pa`` + ``bulk_modulus_Pa`` × (V0 − V)/V0, V0 = ``rest_volume_um3`` (default:
    the volume of the model's initial positions). ``apply(state)`` adds p ∂V/∂x into
    ``state.particle_f``; ``pressure_Pa_now`` and ``volume_um3`` hold the last values."""

    def __init__(self, model, *, pressure_Pa: float = 0.0, bulk_modulus_Pa: float = 0.0, rest_volume_um3=None,
                 triangles=None):
        tris = _triangles(model, triangles)
        x0 = model.particle_q.numpy().astype(np.float64)
        self.model, self.device = model, model.device
        self.p0_Pa, self.bulk_modulus_Pa = float(pressure_Pa), float(bulk_modulus_Pa)
        if self.bulk_modulus_Pa < 0:
            raise SceneError("warp_rbc.newton.InteriorPressure", "bulk_modulus_Pa", "must be >= 0", "K >= 0")
        self.rest_volume_um3 = float(rest_volume_um3) if rest_volume_um3 is not None else signed_volume_um3(x0, tris)
        if not self.rest_volume_um3 > 0:
            raise SceneError("warp_rbc.newton.InteriorPressure", "triangles",
                             f"the enclosed volume is {self.rest_volume_um3:.6g} µm³", "a closed, outward-wound mesh")
        self._origin = wp.vec3(*x0[np.unique(tris)].mean(axis=0).astype(np.float32))
        self._tris = wp.array(tris, dtype=wp.int32, device=self.device)
        self._volume = wp.zeros(1, dtype=wp.float64, device=self.device)
        self._pressure = wp.zeros(1, dtype=wp.float32, device=self.device)
        self.volume_um3 = self.rest_volume_um3
        self.pressure_Pa_now = self.p0_Pa

    def apply(self, state) -> None:
        n = self._tris.shape[0]
        if self.bulk_modulus_Pa > 0:
            self._volume.zero_()
            wp.launch(kern.enclosed_volume, n, inputs=[state.particle_q, self._tris, self._origin],
                      outputs=[self._volume], device=self.device)
            self.volume_um3 = float(self._volume.numpy()[0])
            v0 = self.rest_volume_um3
            self.pressure_Pa_now = self.p0_Pa + self.bulk_modulus_Pa * (v0 - self.volume_um3) / v0
        self._pressure.fill_(self.pressure_Pa_now)
        wp.launch(kern.pressure_forces, n, inputs=[state.particle_q, self._tris, self._pressure],
                  outputs=[state.particle_f], device=self.device)


class MediumDrag:
    """Stokes drag of the medium (``viscosity_mPa_s``) on a rigid ``body`` (a sphere of
    ``radius_um``) or, with ``body=None``, on the particles of the model's closed triangle mesh
    (γ_i = 3ηA_i/(2R), A_i the vertex's area, R = ``radius_um`` or the equal-volume radius).
    ``gamma_pN_s_per_um`` holds the translational drag of the whole."""

    def __init__(self, model, *, viscosity_mPa_s: float = 1.0, radius_um: float | None = None, body: int | None = None,
                 triangles=None):
        eta = float(viscosity_mPa_s) * PN_S_PER_UM2_PER_MPA_S
        self.model, self.device, self.body = model, model.device, body
        if body is not None:
            if radius_um is None:
                raise SceneError("warp_rbc.newton.MediumDrag", "radius_um", "a rigid body's drag needs its radius",
                                 "radius_um > 0")
            r = float(radius_um)
            self.gamma_pN_s_per_um = 6 * np.pi * eta * r
            self.gamma_rot_pN_s_um = 8 * np.pi * eta * r**3
            return
        tris = _triangles(model, triangles)
        particles, faces = np.unique(tris, return_inverse=True)
        faces = faces.reshape(-1, 3)
        x = model.particle_q.numpy().astype(np.float64)[particles]
        r = float(radius_um) if radius_um is not None else (3 * signed_volume_um3(x, faces) / (4 * np.pi)) ** (1 / 3)
        _, area = vertex_normals_areas(x, faces)
        gamma = 3 * eta * area / (2 * r)
        self.gamma_pN_s_per_um = float(gamma.sum())
        self._index = wp.array(particles.astype(np.int32), dtype=wp.int32, device=self.device)
        self._gamma = wp.array(gamma.astype(np.float32), dtype=wp.float32, device=self.device)

    def apply(self, state) -> None:
        if self.body is not None:
            wp.launch(kern.body_drag, 1, inputs=[state.body_qd, int(self.body), float(self.gamma_pN_s_per_um),
                                                 float(self.gamma_rot_pN_s_um)],
                      outputs=[state.body_f], device=self.device)
        else:
            wp.launch(kern.particle_drag, len(self._gamma),
                      inputs=[state.particle_qd, self._index, self._gamma], outputs=[state.particle_f],
                      device=self.device)
