"""A uniform body force (``[[loads]] kind = "body"``): a total force F (pN, ``force_pN``) acting on
the cell's content and spread over the vertices in proportion to their lumped mass, f_i = F m_i/M
— the net weight less buoyancy of a cell denser than its medium, say (an RBC of 94 µm³ at
Δρ = 0.1 g/cm³ weighs about 0.09 pN). Its energy is that of a constant field, W = −Σ f_i·x_i,
the twin its force is checked against (tests/test_extension.py). Scaled by the Control's
``load_scale`` like every load. This file and one line of warp_rbc.registry.LOAD_KINDS are all
it takes (docs/architecture.md, "Adding a term")."""

from __future__ import annotations

import numpy as np

from .loads import VertexForceLoad


class BodyForceTerm(VertexForceLoad):
    name = "load-body"

    @classmethod
    def from_spec(cls, model, spec, index: int = 0, source: str = "<scene>"):
        """The term of a body-force entry; None for a zero force (no term is built)."""
        return cls(model, spec, index) if any(spec.force_pN) else None

    def vertex_force_pN(self) -> np.ndarray:
        """(V, 3) f_i = scale · F m_i/M (pN)."""
        share = self.model.mass / self.model.mass.sum()
        return self.scale * share[:, None] * np.asarray(self.spec.force_pN, dtype=np.float64)[None, :]

    def describe(self):
        return {"name": self.name, "force_pN": list(self.spec.force_pN), "distribution": "by lumped mass"}
