"""Couplings of light and membrane, one class per ``solver.mode`` (docs/physics.md §10), named in
warp_rbc.registry.COUPLINGS: a new coupling is one file with a
:class:`~warp_rbc.coupling.base.Coupling` subclass and one line there; nothing else switches on
the mode."""

from ..registry import COUPLINGS as _NAMES
from ..registry import resolve
from .base import CHECK_EVERY, Coupling, RelaxInfo, Stepper


def coupling_class(mode: str) -> type[Coupling]:
    """The Coupling class of ``Scene.coupling_mode``."""
    return resolve(_NAMES[mode])


__all__ = ["CHECK_EVERY", "Coupling", "RelaxInfo", "Stepper", "coupling_class"]
