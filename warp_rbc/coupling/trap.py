"""A cell floating in the trap (``constraints.mode = "trap"``): no pole holds it, the net optical
force moves it against the Stokes drag. Between retraces that force follows a trap spring,
f = F(x_trace) − K_trap (x̄ − x̄_trace), which the viscous solver takes implicitly from the
Control; K_trap = −∂F/∂c is measured by central differences of the net force under rigid
shifts c of the shape (docs/physics.md §9)."""

from __future__ import annotations

import numpy as np

from ..geometry import volume_centroid_um

#: rigid shift (µm) of the finite differences that measure the trap stiffness
TRAP_PROBE_UM = 0.05


class FloatingTrap:
    def __init__(self, model, optics, control):
        self.model = model
        self.optics = optics
        self.control = control
        area = model.vertex_area0_um2
        self._w = area / area.sum()
        self.stiffness_pN_per_um = np.zeros((3, 3))

    def centroid_um(self, x: np.ndarray) -> np.ndarray:
        """Area-weighted vertex centroid x̄ (µm): the translation the trap spring acts on."""
        return self._w @ x

    def measure(self, x: np.ndarray) -> None:
        """K_trap (pN/µm, 3×3) on the shape ``x`` from ±TRAP_PROBE_UM shifts (6 traces; none in the dark)."""
        k = np.zeros((3, 3))
        if not self.optics.dark:
            for j in range(3):
                d = np.zeros(3)
                d[j] = TRAP_PROBE_UM
                fp = self.optics.tracer.trace(x + d).net_force_pN
                fm = self.optics.tracer.trace(x - d).net_force_pN
                k[:, j] = -(fp - fm) / (2.0 * TRAP_PROBE_UM)
        self.stiffness_pN_per_um = k
        self.control.set_trap(stiffness_pN_per_um=k)

    def recenter(self, x: np.ndarray) -> None:
        """The spring restarts from ``x`` (after a retrace there)."""
        self.control.set_trap(center_um=self.centroid_um(x))

    def summary(self, x: np.ndarray, n_medium: float) -> dict:
        """Where the cell settled: volume centroid, its offset from the mean focus, the residual net
        optical force (pN and relative to n_medium ΣP/c) and the trap stiffness."""
        center = volume_centroid_um(x, self.model.faces)
        focus = np.mean([b.focus_um for b in self.optics.tracer.beams], axis=0)
        last = self.optics.last
        net = last.net_force_pN if last is not None else np.zeros(3)
        return {"center_um": center.tolist(), "offset_from_focus_um": (center - focus).tolist(),
                "net_force_pN": np.asarray(net).tolist(), "net_force_rel": self.optics.net_force_rel(n_medium),
                "stiffness_pN_per_um": self.stiffness_pN_per_um.tolist()}
