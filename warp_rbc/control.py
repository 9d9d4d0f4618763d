"""What changes in time during a run, apart from the State: the beams (separation, power and
centre of the trap, as a schedule sets them), the trap spring of a floating cell, and the
amplitude scale of each prescribed load. A schedule writes these values; terms (``update``)
and solvers (``step``) read them. Each group carries a revision number that grows whenever the
group is written with new values, so a reader acts only on a change."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Control:
    beams: tuple = ()
    """The beams the light is traced with (``warp_rbc.scene.BeamSpec``), empty without light."""
    trap_stiffness_pN_per_um: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    """K_trap = −∂F/∂c (pN/µm) of a floating cell: the net optical force's response to a rigid shift c."""
    trap_center_um: np.ndarray | None = None
    """Centroid (µm) at the last trace, about which the trap spring acts; None: no trap spring."""
    load_scale: tuple[float, ...] = ()
    """Multiplier of each ``[[loads]]`` entry's amplitude or force (1 = as in the scene)."""
    beams_revision: int = 0
    trap_revision: int = 0
    loads_revision: int = 0

    @classmethod
    def of_scene(cls, scene) -> "Control":
        """The values at t = 0: the scene's beams and loads as given, no trap spring."""
        return cls(beams=tuple(scene.beams), load_scale=tuple(1.0 for _ in scene.loads))

    def set_beams(self, beams) -> None:
        self.beams = tuple(beams)
        self.beams_revision += 1

    def set_trap(self, stiffness_pN_per_um=None, center_um=None) -> None:
        """A new trap spring (stiffness and/or centre; an argument left None is kept)."""
        if stiffness_pN_per_um is not None:
            self.trap_stiffness_pN_per_um = np.asarray(stiffness_pN_per_um, dtype=np.float64)
        if center_um is not None:
            self.trap_center_um = np.asarray(center_um, dtype=np.float64)
        self.trap_revision += 1

    def set_load_scale(self, index: int, scale: float) -> None:
        values = list(self.load_scale)
        if values[index] != float(scale):
            values[index] = float(scale)
            self.load_scale = tuple(values)
            self.loads_revision += 1
