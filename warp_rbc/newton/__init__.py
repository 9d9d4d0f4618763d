"""warp_rbc for Newton (the ``newton`` physics engine on Warp): the radiation force of focused
beams on any Newton particle mesh or rigid body, and a warp_rbc cell handed both ways.

    pip install "warp-rbc[newton]"

``RadiationForce`` adds the ray-optics force of warp_rbc's tracer into ``state.particle_f`` (a
closed cloth or soft-body surface) or ``state.body_f`` (a rigid body's mesh or sphere shape) before
``solver.step``; ``InteriorPressure`` and ``MediumDrag`` supply the enclosed fluid and the medium
that Newton's cloth lacks; ``convert`` builds a Newton model of a warp_rbc scene's cell and reads a
Newton state back as warp_rbc measures and USD. Units: µm, pN, s (mass in pN·s²/µm = 10⁻⁶ kg);
docs/newton.md gives the mapping of the membrane parameters and its limits.
"""

from __future__ import annotations

INSTALL_HINT = "pip install 'warp-rbc[newton]'"

try:
    import newton as _newton  # noqa: F401
except ImportError as exc:  # the core never needs Newton; this plugin does
    raise ImportError(
        f"warp_rbc.newton needs the Newton physics engine (package 'newton'), which is not installed: "
        f"{INSTALL_HINT}") from exc

from .convert import (  # noqa: E402
    CellMap, CellUsdRecorder, add_cell, add_rigid_cell, cell_measures, cell_vertices, membrane_stiffnesses,
)
from .medium import InteriorPressure, MediumDrag  # noqa: E402
from .radiation import RadiationForce  # noqa: E402

__all__ = ["RadiationForce", "InteriorPressure", "MediumDrag", "CellMap", "add_cell", "add_rigid_cell", "cell_vertices",
           "cell_measures", "CellUsdRecorder", "membrane_stiffnesses", "INSTALL_HINT"]
