"""In-plane elastic terms of the membrane (kernels in ``warp_rbc.kernels.elastic``).

- ``linear``: geometrically linear constant-strain triangles about the rest shape (the paper's
  membrane theory; the exact discrete counterpart of docs/physics.md §5 at any load amplitude);
- ``hookean``: the same triangles on the Green strain (St Venant–Kirchhoff): Hooke's law at small
  strain, invariant under rigid rotations of any size; it softens in compression;
- ``skalak``: the Skalak law on the same triangles, W = (G/4)(I1² + 2I1 − 2I2) + (G·c/4)·I2²
  (Skalak et al. 1973), the red-cell standard for large strain: shear modulus G = μ and area
  modulus K = G(1 + 2c) taken from the scene's Eh and ν (μ = Eh/(2(1+ν)), K = λ + μ); the
  same as ``hookean`` at small strain, strain-hardening in area at large strain;
- ``springs``: edge springs (linear, or worm-like chain + power-law repulsion), optionally with
  per-triangle area springs;
- a global area term (``global_area_modulus_uN_per_m`` > 0), with any model.

Spring network moduli (docs/physics.md §5): on a regular triangular lattice, springs of stiffness k
give μ = √3k/4 and K = √3k/2, i.e. Eh = 2√3k/3 and ν = 1/3. Here each edge gets
k_e = Eh·Σ_t A_t/ℓ_e² over its two triangles, which is k = √3Eh/2 on the regular lattice
(so Eh is the scene's value and ν = 1/3) and keeps the dilation stiffness of every triangle exact
on an irregular mesh. Local area springs W = K_a(A−A0)²/(2A0) add K_a to the area modulus:
K = 3Eh/4 + K_a, μ = 3Eh/8, so Eh_eff = 4Kμ/(K+μ) and ν_eff = (K−μ)/(K+μ)
(:func:`spring_network_moduli`). The scene's ``poisson_ratio`` does not enter a spring network.
Measured on the icosphere (tests/test_membrane_theory.py): the uniform-dilation response is
0.9 % (level 3) to 1.4 % (level 5) softer than the regular-lattice value, from non-affine
relaxation of the irregular lattice.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import elastic as K
from .launches import launch, launch_cmd
from .model import Model, State
from .term import Term

#: WLC rest extension x0 = L0/ℓmax (Fedosov, Caswell & Karniadakis 2010)
WLC_REST_EXTENSION = 1.0 / 2.2


def spring_network_moduli(Eh_uN_per_m: float, area_modulus_uN_per_m: float = 0.0) -> tuple[float, float]:
    """Effective (Eh, ν) of the spring network with local area springs of modulus K_a (pN/µm)."""
    mu = 3.0 * Eh_uN_per_m / 8.0
    k_area = 3.0 * Eh_uN_per_m / 4.0 + area_modulus_uN_per_m
    return 4.0 * k_area * mu / (k_area + mu), (k_area - mu) / (k_area + mu)


#: kind → (force kernel, energy kernel) of the constant-strain triangles
CST_KERNELS = {"linear": (K.cst_linear_force, K.cst_linear_energy),
               "hookean": (K.cst_hookean_force, K.cst_hookean_energy),
               "skalak": (K.cst_skalak_force, K.cst_skalak_energy)}


class MembraneTerm(Term):
    """Constant-strain triangles, ``kind`` = "linear" (small strain about the rest shape),
    "hookean" (Green strain, St Venant–Kirchhoff: energy Σ A0 [μ tr(E²) + (λ/2) tr(E)²]) or
    "skalak" (Σ A0 W_Skalak with G = μ, c = λ/(2μ): the same moduli at small strain)."""

    def __init__(self, model: Model, kind: str):
        super().__init__(model)
        if kind not in CST_KERNELS:
            raise ValueError(kind)
        self.name = kind
        mu, lam = model.lame_uN_per_m
        if kind == "skalak":  # the kernel's (G, c)
            mu, lam = mu, lam / (2.0 * mu)
        self.mu, self.lam = model.s(mu), model.s(lam)
        self._energy = wp.zeros(model.n_faces, dtype=model.scalar, device=model.device)

    def _args(self, state: State, out) -> list:
        m = self.model
        if self.name == "linear":
            a = m.arrays
            return [state.x, a.rest_vertices_um, a.faces, a.face_e1, a.face_e2, a.face_dm_inv, a.face_area0_um2,
                    self.mu, self.lam, out]
        return [state.x, m.arrays.faces, m.arrays.face_dm_inv, m.arrays.face_area0_um2, self.mu, self.lam, out]

    def _record(self, state):
        kernel = CST_KERNELS[self.name][0]
        return [launch_cmd(kernel, self.model.n_faces, self._args(state, state.f), self.model.device)]

    def energy(self, state: State) -> float:
        kernel = CST_KERNELS[self.name][1]
        self.run_pass(state, "energy", lambda: [launch_cmd(kernel, self.model.n_faces, self._args(state, self._energy),
                                                           self.model.device)])
        return float(np.sum(self._energy.numpy(), dtype=np.float64))

    def describe(self):
        return {"name": self.name, "Eh_uN_per_m": self.model.membrane.Eh_uN_per_m,
                "poisson_ratio": self.model.membrane.poisson_ratio}


class SpringTerm(Term):
    """Edge springs: ``linear`` W = ½k(ℓ−L0)², or ``wlc`` (worm-like chain + 1/ℓ repulsion,
    stress-free at L0 with the same stiffness k there), k_e = Eh·Σ_t A_t/ℓ_e²."""

    def __init__(self, model: Model):
        super().__init__(model)
        self.law = model.membrane.spring_law
        self.name = f"springs-{self.law}"
        X, e = model.rest_vertices_um, model.edges
        l0 = np.linalg.norm(X[e[:, 1]] - X[e[:, 0]], axis=1)
        # the two faces of each edge: (a, b, c) and (b, a, d)
        o = model.edge_opposite
        a1 = 0.5 * np.linalg.norm(np.cross(X[e[:, 1]] - X[e[:, 0]], X[o[:, 0]] - X[e[:, 0]]), axis=1)
        a2 = 0.5 * np.linalg.norm(np.cross(X[e[:, 0]] - X[e[:, 1]], X[o[:, 1]] - X[e[:, 1]]), axis=1)
        k = model.membrane.Eh_uN_per_m * (a1 + a2) / l0 ** 2
        x0 = WLC_REST_EXTENSION
        lmax = l0 / x0
        fhat = 1.0 / (4.0 * (1.0 - x0) ** 2) - 0.25 + x0
        a_wlc = k / ((1.0 / (2.0 * (1.0 - x0) ** 3) + 1.0) / lmax + 2.0 * fhat / l0)
        kp = a_wlc * fhat * l0 ** 2
        dt, dev = model.np_dtype, model.device
        self.rest_length_um = l0
        self.stiffness_pN_per_um = k
        self._arrays = [wp.array(a.astype(dt), dtype=model.scalar, device=dev) for a in (l0, k, lmax, a_wlc, kp)]
        self._law = 0 if self.law == "linear" else 1
        self.overstretched = wp.zeros(1, dtype=wp.int32, device=dev)
        self._energy = wp.zeros(model.n_edges, dtype=model.scalar, device=dev)

    def _record(self, state):
        m = self.model
        return [launch_cmd(K.spring_force, m.n_edges, [state.x, m.arrays.edges, *self._arrays, self._law, state.f,
                                                        self.overstretched], m.device)]

    def energy(self, state):
        m = self.model
        self.run_pass(state, "energy", lambda: [launch_cmd(K.spring_energy, m.n_edges, [
            state.x, m.arrays.edges, *self._arrays, self._law, self._energy], m.device)])
        return float(np.sum(self._energy.numpy(), dtype=np.float64))

    def describe(self):
        Eh, nu = spring_network_moduli(self.model.membrane.Eh_uN_per_m, self.model.membrane.area_modulus_uN_per_m)
        return {"name": self.name, "effective_Eh_uN_per_m": Eh, "effective_poisson_ratio": nu}


class LocalAreaTerm(Term):
    """Per-triangle area springs W = K_a (A − A0)²/(2 A0)."""

    name = "local-area"

    def __init__(self, model: Model, modulus_uN_per_m: float):
        super().__init__(model)
        self.modulus = model.s(modulus_uN_per_m)
        self._energy = wp.zeros(model.n_faces, dtype=model.scalar, device=model.device)

    def _record(self, state):
        m = self.model
        return [launch_cmd(K.local_area_force, m.n_faces,
                           [state.x, m.arrays.faces, m.arrays.face_area0_um2, self.modulus, state.f],
                           m.device)]

    def energy(self, state):
        m = self.model
        self.run_pass(state, "energy", lambda: [launch_cmd(K.local_area_energy, m.n_faces, [
            state.x, m.arrays.faces, m.arrays.face_area0_um2, self.modulus, self._energy], m.device)])
        return float(np.sum(self._energy.numpy(), dtype=np.float64))

    def describe(self):
        return {"name": self.name, "area_modulus_uN_per_m": float(self.modulus)}


class GlobalAreaTerm(Term):
    """Global area term W = K_g (A − A0)²/(2 A0) on the total area A (float64 sum)."""

    name = "global-area"

    def __init__(self, model: Model, modulus_uN_per_m: float):
        super().__init__(model)
        self.modulus_uN_per_m = float(modulus_uN_per_m)
        self._area = wp.zeros(1, dtype=wp.float64, device=model.device)

    def _record(self, state):
        m = self.model
        return [self._area.zero_,
                launch_cmd(K.total_area, m.n_faces, [state.x, m.arrays.faces, self._area], m.device),
                launch_cmd(K.global_area_force, m.n_faces, [state.x, m.arrays.faces, self._area, wp.float64(m.area0_um2),
                                                            wp.float64(self.modulus_uN_per_m), state.f], m.device)]

    def area_um2(self, state) -> float:
        self._area.zero_()
        launch(K.total_area, self.model.n_faces, [state.x, self.model.arrays.faces, self._area], self.model.device)
        return float(self._area.numpy()[0])

    def energy(self, state):
        a0 = self.model.area0_um2
        return 0.5 * self.modulus_uN_per_m * (self.area_um2(state) - a0) ** 2 / a0

    def describe(self):
        return {"name": self.name, "global_area_modulus_uN_per_m": self.modulus_uN_per_m}


def build_elastic_terms(model: Model) -> list[Term]:
    """The in-plane terms a ``[membrane]`` table asks for."""
    spec = model.membrane
    terms: list[Term] = []
    if spec.model == "springs":
        terms.append(SpringTerm(model))
        if spec.area_modulus_uN_per_m > 0:
            terms.append(LocalAreaTerm(model, spec.area_modulus_uN_per_m))
    else:
        terms.append(MembraneTerm(model, spec.model))
    if spec.global_area_modulus_uN_per_m > 0:
        terms.append(GlobalAreaTerm(model, spec.global_area_modulus_uN_per_m))
    return terms
