"""The force-term contract and the finite differences every solver's stability estimate uses.

A term adds its forces (pN) into ``state.f`` in ``apply(state)``; its ``energy(state)`` (pN·µm)
is the energy twin of a conservative term (None otherwise); ``update(control)`` takes the
time-varying inputs it reads (a load amplitude, the beams) when they change. Adding a term to a
run is one file with a Term subclass and one line in :func:`warp_rbc.terms.build_terms`
(docs/architecture.md, "Adding a term").
"""

from __future__ import annotations

import weakref
from typing import Any, Callable

import numpy as np

from .launches import RecordedPasses
from .model import Model, State


class Term:
    """Base force term. Subclasses implement ``_record(state)``: the list of callables (recorded
    Warp launches, scratch resets) that ``apply`` runs; it is built once per state and reused every
    step, and built anew after :meth:`invalidate` (an input baked into it changed)."""

    name = "term"
    #: False for a term whose force does not depend on the positions between updates (the optical
    #: dead load between retraces): it adds nothing to the stiffness the stability limit is taken of
    has_stiffness = True

    def __init__(self, model: Model):
        self.model = model
        self._programs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._passes = RecordedPasses()

    def program(self, state: State) -> list[Callable[[], Any]]:
        """The recorded calls of ``apply`` on ``state`` (recorded on first use)."""
        program = self._programs.get(state)
        if program is None:
            program = self._programs[state] = self._record(state)
        return program

    def apply(self, state: State) -> None:
        for call in self.program(state):
            call()

    def run_pass(self, state: State, what: str, record: Callable[[], list]) -> None:
        """Run the pass ``what`` on ``state`` (an energy, a curvature): recorded by ``record()``
        on first use, replayed after (warp_rbc.launches.RecordedPasses)."""
        self._passes.run(state, what, record)

    def invalidate(self) -> None:
        """Forget the recorded programs: the next ``apply`` records them anew."""
        self._programs = weakref.WeakKeyDictionary()
        self._passes = RecordedPasses()

    def _record(self, state: State) -> list[Callable[[], Any]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def update(self, control) -> None:
        """Take the :class:`warp_rbc.control.Control` values this term reads; none by default."""

    def energy(self, state: State) -> float | None:
        return None

    def describe(self) -> dict:
        return {"name": self.name}


def forces_of(state: State, terms, positions_um: np.ndarray) -> np.ndarray:
    """(V, 3) forces (pN) of ``terms`` at ``positions_um``, evaluated on ``state`` (a scratch state:
    its positions and forces are overwritten)."""
    state.set_positions(positions_um)
    state.f.zero_()
    for t in terms:
        t.apply(state)
    return state.forces_pN()


def stiffness_times(state: State, terms, positions_um: np.ndarray, du: np.ndarray,
                    f0: np.ndarray | None = None) -> np.ndarray:
    """K·du (pN, (V, 3)), K = −∂f/∂x of ``terms`` at ``positions_um``, by central differences
    −(f(x + h du) − f(x − h du))/(2h) with h = 1e-6 of the mean edge (1e-3 in float32); given
    ``f0`` = f(x), by the forward difference −(f(x + h du) − f0)/h (one force evaluation, not two;
    float64 only: its O(h) error is then ~1e-6 relative)."""
    m = state.model
    h = m.mean_edge_um * (1e-6 if m.precision == "float64" else 1e-3)
    plus = forces_of(state, terms, positions_um + h * du)
    if f0 is not None and m.precision == "float64":
        return -(plus - f0) / h
    return -(plus - forces_of(state, terms, positions_um - h * du)) / (2.0 * h)
