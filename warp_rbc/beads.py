"""Two beads pulling the cell apart (``[[loads]] kind = "beads"``), the optical-tweezers stretch of
Mills, Qie, Dao, Lim & Suresh, Mech. Chem. Biosyst. 1, 169 (2004): a bead is attached at each
extreme point of the rest shape along ``axis`` (default x) over a contact patch of diameter
``contact_diameter_um`` (default 2 µm, the paper's), and each is pulled outward along the axis with
``force_pN``. The patch is the rest vertices within d_c/2 of the extreme point; the force of a
bead is spread over its patch by the vertices' rest areas, f_i = ±F a A_i / Σ_patch A, so the two
patches carry exactly ±F and the net force vanishes. A dead load (the pull keeps its direction
while the patch moves); energy W = −Σ f_i·x_i, the twin the tests differentiate. Scaled by the
Control's ``load_scale`` like every load (docs/architecture.md, "Adding a term").

:func:`warp_rbc.measures.pull_diameters_um` gives the two measured diameters of the paper: the axial one (the
extent along the pull axis) and the transverse one (the largest extent across it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import SceneError
from .loads import VertexForceLoad


def unit_axis(axis) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    return a / np.linalg.norm(a)


def contact_patches(rest_vertices_um: np.ndarray, axis, contact_diameter_um: float, center_um=None):
    """Indices of the rest vertices of the two contact patches, ``(minus, plus)``: those within
    d_c/2 (µm) of the rest vertex farthest along −axis and of the one farthest along +axis."""
    x = np.asarray(rest_vertices_um, dtype=np.float64)
    c = x.mean(axis=0) if center_um is None else np.asarray(center_um, dtype=np.float64)
    s = (x - c) @ unit_axis(axis)
    return tuple(np.flatnonzero(np.linalg.norm(x - x[j], axis=1) <= 0.5 * contact_diameter_um)
                 for j in (int(np.argmin(s)), int(np.argmax(s))))


class BeadsTerm(VertexForceLoad):
    name = "load-beads"

    @classmethod
    def from_spec(cls, model, spec, index: int = 0, source: str = "<scene>"):
        """The term of a beads entry; None for a zero pull (no term is built)."""
        force = spec.force_pN if isinstance(spec.force_pN, float) else 0.0
        return cls(model, spec, index, source) if force > 0 else None

    def __init__(self, model, spec, index: int = 0, source: str = "<scene>"):
        super().__init__(model, spec, index)
        self.axis = unit_axis(spec.axis)
        self.force_each_pN = float(spec.force_pN)
        minus, plus = contact_patches(model.rest_vertices_um, self.axis, spec.contact_diameter_um, model.center_um)
        if len(np.intersect1d(minus, plus)):
            raise SceneError(source, f"loads[{index}].contact_diameter_um",
                             f"the two contact patches of {spec.contact_diameter_um} µm overlap",
                             "a diameter below the cell's length along the axis")
        self.patches = (minus, plus)
        area = np.asarray(model.vertex_area0_um2, dtype=np.float64)
        unit = np.zeros((model.n_vertices, 3))
        for idx, sign in ((minus, -1.0), (plus, 1.0)):
            unit[idx] = sign * self.axis[None, :] * (area[idx] / area[idx].sum())[:, None]
        #: (V, 3) the forces of a pull of 1 pN on each bead
        self.unit_force = unit

    def vertex_force_pN(self) -> np.ndarray:
        """(V, 3) f_i = ±scale·F a A_i/Σ_patch A (pN)."""
        return self.scale * self.force_each_pN * self.unit_force

    def describe(self):
        return {"name": self.name, "force_pN": self.force_each_pN * self.scale, "axis": self.axis.tolist(),
                "contact_diameter_um": self.spec.contact_diameter_um,
                "patch_vertices": [len(p) for p in self.patches], "distribution": "by rest vertex area"}


#: the published force–diameter table of Mills et al. 2004 (data/mills2004_stretch.csv in the repository)
MILLS2004_CSV = Path(__file__).resolve().parent.parent / "data" / "mills2004_stretch.csv"


def read_stretch_data(path=MILLS2004_CSV) -> dict[str, np.ndarray]:
    """A force–diameter table (CSV, ``#`` comment lines, then a header row) as columns of floats."""
    lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]
    header = lines[0].split(",")
    values = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {name: values[:, i] for i, name in enumerate(header)}
