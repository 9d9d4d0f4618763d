"""Scene files: TOML → frozen dataclasses, layered defaults → preset → file → ``--set`` overrides.

Every table is a frozen dataclass whose fields carry their units, defaults, meanings and checks;
the loader is driven by those fields alone, so a key exists exactly where a field does, and
``docs/scenes.md`` is rendered from them (``python -m warp_rbc.scenedoc``). Every problem is a
:class:`SceneError` ``file:table.key: problem; allowed: ...``, raised by the loader before Warp is
imported or any work starts: each value on its own, keys that contradict each other
(:func:`check_consistent`) and, with ``check_run`` (the command line always asks for it), every
combination a simulation cannot run (:func:`check_scene`). This module imports only the
standard library (the rest surface of a scene with a mesh file or point loads is built with
NumPy and trimesh by ``warp_rbc.geometry``).
"""

from __future__ import annotations

import math
import tomllib
import typing
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from .errors import SceneError
from .registry import CONSTRAINTS, LOAD_KINDS, SCENE_MODES

Vec3 = tuple[float, float, float]

#: integrators that step in physical time (they need a viscous drag)
PHYSICAL_INTEGRATORS = ("damped", "overdamped")

# resource and physics limits of the scene keys (docs/scenes.md lists them with each key)
MAX_RAYS_PER_BEAM = 10_000_000    # ≈ 300 B of host and device arrays per ray: 3 GB per beam at the limit
MAX_POWER_MW = 10_000.0           # 10 W at the focus: far above any optical tweezers
MAX_SEED = 2**31 - 2              # the second beam of a [trap] takes seed + 1


def _spec(default, doc: str, *, unit: str | None = None, choices=None, check=None, allowed=None, tokens=()):
    """A scene key: default, one-line meaning ``doc``, ``unit`` (derived from the key's name when
    None), allowed enum ``choices``, predicate ``check`` (with ``allowed`` text), and string
    ``tokens`` accepted in place of a number (``"auto"``, ``"uniform"``)."""
    meta = {"doc": doc, "unit": unit, "choices": choices, "check": check, "allowed": allowed, "tokens": tokens}
    return field(default=default, metadata=meta)


def _positive(v):
    return v > 0


def _non_negative(v):
    return v >= 0


def _between(lo, hi, *, integer=False):
    """A check lo <= v <= hi and its allowed text."""
    text = f"an integer {lo}..{hi}" if integer else f"{lo:g}..{hi:g}"
    return dict(check=lambda v: lo <= v <= hi, allowed=text)


POS = dict(check=_positive, allowed="a number > 0")
NONNEG = dict(check=_non_negative, allowed="a number >= 0")
AT_LEAST_1 = dict(check=lambda v: v >= 1, allowed="an integer >= 1")
RAYS = dict(check=lambda v: 1 <= v <= MAX_RAYS_PER_BEAM, allowed=f"an integer 1..{MAX_RAYS_PER_BEAM}")
POWER = dict(check=lambda v: 0 <= v <= MAX_POWER_MW, allowed=f"0..{MAX_POWER_MW:g}")
SEED = _between(0, MAX_SEED, integer=True)
INDEX = _between(1.0, 3.0)
NA_RANGE = dict(check=lambda v: 0 < v < 3.0, allowed="0 < NA < 3 (and below the medium's index)")
WAVELENGTH = _between(100.0, 20000.0)
# Physical ranges of keys that had none (docs/scenes.md, "Limits and why"): a sample chamber is
# about 2 mm across (foci, centres, point loads within ±1 mm; two fibres of a stretcher ≈ 0.2 mm
# apart); an hour of physical time is 10⁴ retardation times of a red cell (η_m/μ ≈ 0.1 s);
# glycerol is 1.4 × 10³ mPa·s; a membrane viscosity of 10³ pN·s/µm is 10³ times a red cell's
MAX_POSITION_UM = 1000.0
POSITION = dict(check=lambda v: max(abs(c) for c in v) <= MAX_POSITION_UM,
                allowed=f"each coordinate within ±{MAX_POSITION_UM:g} µm")
SEPARATION = _between(0.0, MAX_POSITION_UM)
FLUID_VISCOSITY = _between(0.0, 1e5)
TOLERANCE = dict(check=lambda v: 0 < v <= 0.1, allowed="0 < tolerance <= 0.1")

# Unit of a key from the end of its name (house style: units in every physical name).
UNIT_SUFFIXES = (
    ("_pN_s_per_um", "pN·s/µm"), ("_uN_per_m", "µN/m"), ("_pN_um", "pN·µm"), ("_mPa_s", "mPa·s"),
    ("_um", "µm"), ("_nm", "nm"), ("_mW", "mW"), ("_Pa", "Pa"), ("_pN", "pN"), ("_s", "s"),
)


def unit_of(name: str, meta: dict | None = None) -> str:
    """The unit of a scene key: its ``unit=`` if given, else from its name's suffix, else "—"."""
    if meta and meta.get("unit"):
        return meta["unit"]
    for suffix, unit in UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "—"


@dataclass(frozen=True)
class CellSpec:
    shape: str = _spec("sphere", "rest shape: an icosphere of radius_um, the natural biconcave cell "
                       "(Evans–Fung), or the closed surface in mesh_file", choices=("sphere", "biconcave", "mesh"))
    radius_um: float = _spec(3.554, "radius of the sphere (the swollen cell; the paper's normal cell 3.554 µm)",
                             **_between(0.1, 100.0))
    diameter_um: float = _spec(7.82, "biconcave: diameter D0 of the Evans–Fung surface (normal human cell 7.82 µm)",
                               **_between(0.2, 200.0))
    shape_coefficients: Vec3 = _spec((0.2072, 2.0026, -1.1228), "biconcave: Evans–Fung c0, c1, c2 of the "
                                     "half-thickness (D0/4)√(1−ρ²)(c0 + c1ρ² + c2ρ⁴) (normal human cell)", unit="1")
    axis: Vec3 = _spec((0.0, 0.0, 1.0), "biconcave: the symmetry axis (the disc's normal)",
                       check=lambda v: math.hypot(*v) > 0, allowed="a non-zero vector")
    mesh_level: int = _spec(4, "icosphere subdivisions: 10·4^level + 2 vertices (level 6: 40 962)",
                            **_between(1, 6, integer=True))
    mesh_file: str | None = _spec(None, "closed, outward-wound .obj/.stl/.ply surface in µm, relative to the "
                                  'scene file (shape = "mesh")', unit="—", allowed="a path to .obj, .stl or .ply")
    refractive_index: float = _spec(1.378, "refractive index of the cell's interior", **INDEX)
    viscosity_mPa_s: float = _spec(6.0, "cytosol viscosity (local drag; time-resolved runs)", **FLUID_VISCOSITY)


@dataclass(frozen=True)
class MediumSpec:
    refractive_index: float = _spec(1.335, "refractive index of the surrounding medium", **INDEX)
    viscosity_mPa_s: float = _spec(1.0, "medium viscosity: local drag, Stokes drag of a floating cell",
                                   **FLUID_VISCOSITY)


@dataclass(frozen=True)
class MembraneSpec:
    model: str = _spec("hookean", "in-plane law: small-strain triangles, St Venant–Kirchhoff, Skalak, or edge "
                       "springs", choices=("linear", "hookean", "skalak", "springs"))
    Eh_uN_per_m: float = _spec(15.99, "2D Young's modulus Eh (µN/m = pN/µm; the paper's normal cell 15.99)",
                               check=lambda v: 0 < v <= 1e6, allowed="0 < Eh <= 1e6")
    poisson_ratio: float = _spec(0.5, "2D Poisson ratio ν (linear, hookean, skalak; springs have ν = 1/3)",
                                 check=lambda v: -1.0 < v < 1.0, allowed="-1 < ν < 1")
    bending_modulus_pN_um: float = _spec(0.2, "bending modulus κ (0: no bending; the result then depends on "
                                         "the mesh)", **NONNEG)
    viscosity_pN_s_per_um: float = _spec(0.0, "surface viscosity η_m (Kelvin–Voigt; > 0: physical time, "
                                         "retardation time η_m/μ)", **_between(0.0, 1e3))
    spring_law: str = _spec("linear", 'force law of the edge springs (model = "springs")', choices=("linear", "wlc"))
    area_modulus_uN_per_m: float = _spec(0.0, 'extra local area stiffness of each triangle (model = "springs")',
                                         **NONNEG)
    global_area_modulus_uN_per_m: float = _spec(0.0, "stiffness of the total area (0: off), any model", **NONNEG)


@dataclass(frozen=True)
class VolumeSpec:
    mode: str = _spec("conserved", "enclosed volume: projected each step, a penalty, or free",
                      choices=("conserved", "penalty", "free"))
    bulk_modulus_Pa: float = _spec(0.0, 'bulk modulus of the penalty (mode = "penalty" needs > 0)', **NONNEG)


@dataclass(frozen=True)
class ConstraintsSpec:
    mode: str = _spec("poles", "rigid motion: six axis points slide on their axes, removed, or a cell floating "
                      "in the trap", choices=tuple(CONSTRAINTS))


FILL = dict(check=_positive, allowed='a number > 0 or "uniform"', tokens=("uniform",))
POLARIZATIONS = ("x", "y", "circular", "unpolarized")
MAPPINGS = ("sine", "tangent")
#: the aperture quadratures (warp_rbc.beams.aperture_grid)
APERTURE_RULES = ("gauss", "midpoint")
_RULE_DOC = ("the aperture quadrature: rings at the Gauss–Legendre nodes of (r/R)² with their weights, or at "
            "the centres of equal-area cells (docs/physics.md §3)")
NONZERO = dict(check=lambda v: math.hypot(*v) > 0, allowed="a non-zero vector")



@dataclass(frozen=True)
class TimelinePoint:
    """One point of a beam schedule; unset quantities hold their previous value."""

    t_s: float = _spec(0.0, "time of the point (strictly after the previous point)", **NONNEG)
    separation_um: float | None = _spec(None, "separation of the foci reached at t_s (unset: held)", **SEPARATION)
    power_mW: float | None = _spec(None, "power of each beam reached at t_s (0: light off; unset: held)", **POWER)
    center_um: Vec3 | None = _spec(None, "midpoint of the foci reached at t_s (moves the trap; unset: held)",
                                   **POSITION)
    interpolation: str = _spec("step", "how the values are reached from the previous point: at t_s, or a "
                               "linear ramp", choices=("step", "linear"))


@dataclass(frozen=True)
class LoadTimelinePoint:
    """One point of a load schedule; an unset scale holds its previous value."""

    t_s: float = _spec(0.0, "time of the point (strictly after the previous point)", **NONNEG)
    scale: float | None = _spec(None, "multiplier of the load's amplitude or force reached at t_s (0: released; "
                                "unset: held)", unit="1")
    interpolation: str = _spec("step", "how the scale is reached from the previous point: at t_s, or a "
                               "linear ramp", choices=("step", "linear"))


@dataclass(frozen=True)
class TrapSpec:
    """The paper's dual trap: two beams along +z with foci at center ± (separation/2, 0, 0)."""

    separation_um: float = _spec(5.07, "distance D between the two foci, along x", **SEPARATION)
    center_um: Vec3 = _spec((0.0, 0.0, 0.0), "midpoint of the foci at t = 0", **POSITION)
    power_mW: float = _spec(89.0, "power of each beam at its focus", **POWER)
    NA: float = _spec(1.25, "numerical aperture of each beam's objective (below the medium's index)",
                      unit="—", **NA_RANGE)
    wavelength_nm: float = _spec(1064.0, "vacuum wavelength (recorded; ray optics is scale-free)", **WAVELENGTH)
    fill_factor: float | str = _spec(1.0, "aperture radius / Gaussian waist of the incident beam, or a uniformly "
                                     "filled aperture", **FILL)
    aperture_mapping: str = _spec("sine", "aperture radius ↔ ray angle: r ∝ sin θ (aplanatic) or tan θ",
                                  choices=MAPPINGS)
    polarizations: tuple[str, ...] = _spec(
        ("x", "y"), "polarization of the beam at −D/2 and of the beam at +D/2",
        check=lambda v: len(v) == 2 and all(p in POLARIZATIONS for p in v),
        allowed=f"two of {', '.join(POLARIZATIONS)}",
    )
    rays_per_beam: int = _spec(5000, "rays sampled on each beam's aperture grid", **RAYS)
    aperture_rule: str = _spec("gauss", _RULE_DOC, choices=APERTURE_RULES)
    seed: int = _spec(0, "seed of the jitter (the beam at +D/2 takes seed + 1)", **SEED)
    jitter: bool = _spec(False, "seeded random offsets of the rays inside their grid cells")
    timeline: tuple[TimelinePoint, ...] = _spec((), "beam schedule: [[trap.timeline]] points (physical time)")


@dataclass(frozen=True)
class BeamSpec:
    """One focused Gaussian beam (docs/physics.md §3)."""

    focus_um: Vec3 = _spec((0.0, 0.0, 0.0), "position of the focus", **POSITION)
    direction: Vec3 = _spec((0.0, 0.0, 1.0), "propagation direction (normalized)", **NONZERO)
    power_mW: float = _spec(89.0, "power at the focus", **POWER)
    NA: float = _spec(1.25, "numerical aperture of the objective (below the medium's index)", unit="—", **NA_RANGE)
    wavelength_nm: float = _spec(1064.0, "vacuum wavelength (recorded; ray optics is scale-free)", **WAVELENGTH)
    fill_factor: float | str = _spec(1.0, "aperture radius / Gaussian waist, or a uniformly filled aperture", **FILL)
    aperture_mapping: str = _spec("sine", "aperture radius ↔ ray angle: r ∝ sin θ (aplanatic) or tan θ",
                                  choices=MAPPINGS)
    polarization: str = _spec("x", "polarization of the beam", choices=POLARIZATIONS)
    rays: int = _spec(5000, "rays sampled on the aperture grid", **RAYS)
    aperture_rule: str = _spec("gauss", _RULE_DOC, choices=APERTURE_RULES)
    seed: int = _spec(0, "seed of the jitter", **SEED)
    jitter: bool = _spec(False, "seeded random offsets of the rays inside their grid cells")


@dataclass(frozen=True)
class OpticsSpec:
    model: str = _spec("ray", 'radiation stress: the ray tracer, or "wave" (Lorenz–Mie stress of a sphere; '
                       'analytic or static mode only)', choices=("ray", "wave"))
    max_events: int = _spec(6, "interface events followed per ray path (refractions and reflections)",
                            **_between(1, 32, integer=True))
    min_power_fraction: float = _spec(1e-4, "a branch below this fraction of its ray's power is dropped",
                                      check=lambda v: 0 <= v < 1, allowed="0 <= f < 1")
    normals: str = _spec("smooth", "the surface the rays refract and reflect on: smooth through the vertices "
                         "(normals from the vertex normals) or the flat faces", choices=("smooth", "flat"))


@dataclass(frozen=True)
class SolverSpec:
    preset: str = _spec("balanced", "resolution and tolerances for the keys the scene leaves unset (table below)",
                        choices=("fast", "balanced", "accurate"))
    mode: str = _spec("dynamic", "coupling of light and membrane: membrane theory of the sphere, dead load, "
                      "retrace loop, or retraced while moving", choices=SCENE_MODES)
    integrator: str = _spec("fire", "FIRE to equilibrium, or physical time: damped (with mass) or overdamped",
                            choices=("fire", *PHYSICAL_INTEGRATORS))
    retrace_every: int = _spec(20, "dynamic mode: steps between retraces (until the retrace tolerance's "
                               "sensitivity is measured, or always with tolerance 0; nominal steps: a "
                               "viscous step of several counts as that many)", **AT_LEAST_1)
    retrace_tolerance: float = _spec(0.0, "dynamic mode: retrace when the held traction's estimated relative "
                                     "error would pass this (0: every retrace_every steps)", **NONNEG)
    retrace_displacement_fraction: float = _spec(0.0, "dynamic mode: also retrace when a vertex moved this "
                                                 "fraction of a mean edge (0: off)", **NONNEG)
    force_tolerance: float = _spec(1e-5, "settled when the residual force is below this fraction of the load",
                                   **TOLERANCE)
    shape_tolerance: float = _spec(1e-5, "settled when the extents change by less than this fraction", **TOLERANCE)
    relaxation: float | str = _spec(1.0, "iterative mode: under-relaxation of the retrace loop, or Aitken's",
                                    check=lambda v: 0 < v <= 1, allowed='0 < r <= 1 or "aitken"', tokens=("aitken",))
    max_steps: int = _spec(200000, "most time steps of a run", **AT_LEAST_1)
    dt_s: float | str = _spec("auto", "time step (auto: from the measured stability limit; an explicit value "
                              "above it is refused)", check=_positive, allowed='a number > 0 or "auto"',
                              tokens=("auto",))
    mass_scale: float = _spec(1.0, "damped integrator with membrane viscosity: numerical mass / enclosed fluid's",
                              **POS)
    net_force_tolerance: float = _spec(1e-5, "floating cell: settled when |net optical force| < this × n·ΣP/c",
                                       **POS)
    duration_s: float = _spec(0.0, "physical time: stop at this time (0: when settled)", **_between(0.0, 3600.0))


@dataclass(frozen=True)
class LoadSpec:
    """A prescribed outward traction (Pa), a point force (pN) spread over nearby vertices, a body
    force (pN) spread over all vertices by their lumped mass, or two beads pulling the cell apart."""

    kind: str = _spec("uniform", "traction a, a·cos²θ, a·P_n(cos θ) about axis, a point force, a body force, "
                      "or two beads pulled apart along axis", choices=tuple(LOAD_KINDS))
    amplitude_Pa: float = _spec(0.0, "amplitude a of the outward normal traction")
    axis: Vec3 | None = _spec(None, "axis of θ (cos2, legendre; unset: z) or of the pull (beads; unset: x)",
                              unit="—", **NONZERO)
    degree: int = _spec(2, "degree n of the Legendre load", **_between(0, 64, integer=True))
    position_um: Vec3 = _spec((0.0, 0.0, 0.0), "point load: centre of the vertices that share the force",
                              **POSITION)
    force_pN: Vec3 | float = _spec((0.0, 0.0, 0.0), "point load: total force, shared equally; body: total force, "
                                   "spread by the vertices' lumped mass; beads: one number, the pull on each bead")
    contact_diameter_um: float = _spec(2.0, "beads: diameter of each bead's contact patch on the rest shape "
                                       "(Mills et al. 2004: 2 µm)", **POS)
    radius_um: float = _spec(0.5, "point load: the vertices within this distance of position_um share it "
                             "(at least one must be)", **POS)
    timeline: tuple[LoadTimelinePoint, ...] = _spec((), "load schedule: [[loads.timeline]] points scaling this "
                                                     "load in time (physical time)")

    def __post_init__(self):
        if self.axis is None:  # the kind's own default axis
            object.__setattr__(self, "axis", (1.0, 0.0, 0.0) if self.kind == "beads" else (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class OutputSpec:
    usd: bool = _spec(True, "write the USD animation cell.usdc")
    frame_every: int = _spec(50, "steps between history rows and USD frames", **AT_LEAST_1)
    checkpoint_every: int = _spec(20, "history rows between checkpoints written to disk", **AT_LEAST_1)
    plots: bool = _spec(True, "write the figures")
    slow_motion: float = _spec(1.0, "USD playback: viewer seconds per simulated second", **_between(1e-3, 1e4))


TABLES: dict[str, type] = {
    "cell": CellSpec,
    "medium": MediumSpec,
    "membrane": MembraneSpec,
    "volume": VolumeSpec,
    "constraints": ConstraintsSpec,
    "trap": TrapSpec,
    "optics": OpticsSpec,
    "solver": SolverSpec,
    "output": OutputSpec,
}
ARRAYS: dict[str, type] = {"beams": BeamSpec, "loads": LoadSpec}
NESTED_ARRAYS: dict[type, dict[str, type]] = {TrapSpec: {"timeline": TimelinePoint},
                                              LoadSpec: {"timeline": LoadTimelinePoint}}

#: overrides for the runs of a fit or a study, whose per-run USD and figures nobody reads
QUIET_OUTPUT = {"output.usd": False, "output.plots": False}

# Presets fill the keys a scene does not set itself (explicit keys and --set override a preset):
# resolution (cell.mesh_level, rays per beam: trap.rays_per_beam, or each [[beams]] entry's rays),
# optics.max_events and the solver's tolerances. Chosen from `warp-rbc bench` on the normal cell
# (README, "Choosing accuracy", with the error each gives); "balanced" is the defaults.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "fast": {"cell": {"mesh_level": 3}, "trap": {"rays_per_beam": 1250}, "optics": {"max_events": 4},
             "solver": {"retrace_every": 40, "force_tolerance": 1e-4, "shape_tolerance": 1e-4}},
    "balanced": {"cell": {"mesh_level": 4}, "trap": {"rays_per_beam": 5000}, "optics": {"max_events": 6},
                 "solver": {"retrace_every": 20, "force_tolerance": 1e-5, "shape_tolerance": 1e-5}},
    "accurate": {"cell": {"mesh_level": 5}, "trap": {"rays_per_beam": 80000}, "optics": {"max_events": 8},
                 "solver": {"retrace_every": 10, "force_tolerance": 1e-5, "shape_tolerance": 1e-6}},
}


def preset_values(name: str, has_trap: bool, n_beams: int, mesh_level: bool = True) -> dict[str, Any]:
    """A preset as dotted scene keys for a scene of that layout: ``trap.rays_per_beam`` stays on a
    [trap], becomes ``beams.<i>.rays`` for each of ``n_beams`` [[beams]] entries, and is dropped
    without beams (a preset never creates a [trap]); ``mesh_level=False`` leaves out
    ``cell.mesh_level`` (a mesh-file cell has no level to set)."""
    out: dict[str, Any] = {}
    for table, values in PRESETS[name].items():
        for key, value in values.items():
            if table == "trap" and key == "rays_per_beam":
                if has_trap:
                    out["trap.rays_per_beam"] = value
                else:
                    out.update({f"beams.{i}.rays": value for i in range(n_beams)})
            elif table == "trap" and not has_trap:
                continue
            elif table == "cell" and key == "mesh_level" and not mesh_level:
                continue
            else:
                out[f"{table}.{key}"] = value
    return out


@dataclass(frozen=True)
class Scene:
    """A validated scene. ``beams`` is always the resolved beam list ([trap] expanded at t = 0)."""

    title: str
    cell: CellSpec
    medium: MediumSpec
    membrane: MembraneSpec
    volume: VolumeSpec
    constraints: ConstraintsSpec
    trap: TrapSpec | None
    beams: tuple[BeamSpec, ...]
    optics: OpticsSpec
    solver: SolverSpec
    loads: tuple[LoadSpec, ...]
    output: OutputSpec
    source: str = "<scene>"

    @property
    def pull_axis(self) -> tuple[float, float, float]:
        """The axis the axial and transverse diameters are measured along: the first beads load's, else x."""
        return next((tuple(load.axis) for load in self.loads if load.kind == "beads"), (1.0, 0.0, 0.0))

    @property
    def coupling_mode(self) -> str:
        """How the run couples light and membrane: ``solver.mode`` when the scene has beams, else
        ``"equilibrium"`` (the membrane under its prescribed loads alone)."""
        return self.solver.mode if self.beams else "equilibrium"

    @property
    def floating(self) -> bool:
        """True for a cell floating in the trap (``constraints.mode = "trap"``)."""
        return self.constraints.mode == "trap"

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene as TOML-ready data (the input form: [trap] or [[beams]], no Nones)."""
        out: dict[str, Any] = {"title": self.title}
        for name in TABLES:
            spec = getattr(self, name)
            if spec is not None:
                out[name] = plain_data(asdict(spec), drop_empty=True)
        if self.trap is None and self.beams:
            out["beams"] = [plain_data(asdict(b), drop_empty=True) for b in self.beams]
        if self.loads:
            out["loads"] = [plain_data(asdict(x), drop_empty=True) for x in self.loads]
        return out


def plain_data(value, *, drop_empty: bool = False):
    """Data for TOML, JSON or USD metadata: Nones dropped (TOML has no null), tuples and NumPy
    arrays as lists, NumPy scalars as Python numbers, keys as strings; ``drop_empty`` also drops
    empty tuples and lists from tables."""
    if isinstance(value, dict):
        return {str(k): plain_data(v, drop_empty=drop_empty) for k, v in value.items()
                if v is not None and not (drop_empty and isinstance(v, (tuple, list)) and len(v) == 0)}
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):  # ndarray or NumPy scalar
        return plain_data(value.tolist(), drop_empty=drop_empty)
    if isinstance(value, (list, tuple)):
        return [plain_data(v, drop_empty=drop_empty) for v in value if v is not None]
    return value


def beams_of_trap(trap: TrapSpec, separation_um: float | None = None, power_mW: float | None = None,
                  center_um=None) -> tuple[BeamSpec, ...]:
    """The paper's two beams: foci at c ∓ (D/2, 0, 0) (c = ``trap.center_um``), along +z,
    polarizations [beam at −D/2, beam at +D/2]."""
    d = trap.separation_um if separation_um is None else separation_um
    p = trap.power_mW if power_mW is None else power_mW
    cx, cy, cz = trap.center_um if center_um is None else (float(v) for v in center_um)
    common = dict(
        direction=(0.0, 0.0, 1.0), power_mW=p, NA=trap.NA, wavelength_nm=trap.wavelength_nm,
        fill_factor=trap.fill_factor, aperture_mapping=trap.aperture_mapping, rays=trap.rays_per_beam,
        aperture_rule=trap.aperture_rule, jitter=trap.jitter,
    )
    return (
        BeamSpec(focus_um=(cx - d / 2, cy, cz), polarization=trap.polarizations[0], seed=trap.seed, **common),
        BeamSpec(focus_um=(cx + d / 2, cy, cz), polarization=trap.polarizations[1], seed=trap.seed + 1, **common),
    )


# ----------------------------------------------------------------------------------- loading


def load_scene(path: str | Path, overrides: dict[str, Any] | None = None, *, check_run: bool = False) -> Scene:
    """Read, layer and validate a scene file. ``overrides`` maps dotted keys to values (a string
    value is parsed as a TOML value, falling back to a bare string, as ``--set`` gives it).
    ``check_run``: also refuse the combinations of keys a simulation cannot run
    (:func:`check_scene`; the command line always asks for it, ``Simulation`` checks them too)."""
    path = Path(path)
    source = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SceneError(source, "", "file not found") from None
    except IsADirectoryError:
        raise SceneError(source, "", "is a folder, not a scene file", "a TOML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(source, "", f"cannot read the file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(source, "", f"not valid TOML ({exc})") from None
    return scene_from_dict(raw, source=source, overrides=overrides, base_dir=path.parent, check_run=check_run)


def scene_from_dict(raw: dict[str, Any], source: str = "<scene>", overrides: dict[str, Any] | None = None,
                    base_dir: Path | None = None, *, check_run: bool = False) -> Scene:
    """Validate a scene given as nested data (the parsed TOML); see :func:`load_scene`. Every value
    on its own and the scene's consistency (:func:`check_consistent`); with ``check_run`` also
    what a run needs (:func:`check_scene`). A value given by an override is reported as coming
    from ``--set``."""
    raw = _deepcopy(raw)
    overridden: dict[str, str] = {}
    for dotted, value in (overrides or {}).items():
        _apply_override(raw, dotted, value, f"{source} (--set {dotted})")
        overridden[_bracketed(dotted)] = dotted
    try:
        scene = _build_scene(raw, source)
        surface = check_consistent(scene, base_dir)
        if check_run:
            check_scene(scene, base_dir, surface=surface)
    except SceneError as exc:
        dotted = next((d for k, d in overridden.items()
                       if exc.key == k or exc.key.startswith(k + ".") or k.startswith(exc.key + ".")), None)
        if dotted is None or exc.source != source:
            raise
        raise type(exc)(f"{source} (--set {dotted})", exc.key, exc.problem, exc.allowed) from None
    return scene


def _build_scene(raw: dict[str, Any], source: str) -> Scene:
    """Every table and array from the raw data, each value checked on its own."""
    for key in raw:
        if key not in TABLES and key not in ARRAYS and key != "title":
            raise SceneError(source, key, "unknown table or key", ", ".join(["title", *TABLES, *ARRAYS]))
    _apply_preset(raw)

    title = raw.get("title", Path(source).stem)
    if not isinstance(title, str):
        raise SceneError(source, "title", f"expected a string, got {_typename(title)}")
    specs: dict[str, Any] = {}
    for name, cls in TABLES.items():
        if name == "trap" and "trap" not in raw:
            specs[name] = None
            continue
        specs[name] = _build(cls, raw.get(name, {}), source, name)
    arrays: dict[str, tuple] = {}
    for name, cls in ARRAYS.items():
        items = raw.get(name, [])
        if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
            raise SceneError(source, name, "expected an array of tables", f"[[{name}]] entries")
        arrays[name] = tuple(_build(cls, x, source, f"{name}[{i}]") for i, x in enumerate(items))

    trap = specs["trap"]
    if trap is not None and arrays["beams"]:
        raise SceneError(source, "beams", "both [trap] and [[beams]] given", "one of them")
    if "beams" in raw and not arrays["beams"]:
        raise SceneError(source, "beams", "empty beam list", "at least one [[beams]] table")
    beams = beams_of_trap(trap) if trap is not None else arrays["beams"]
    return Scene(title=title, beams=beams, loads=arrays["loads"], source=source, **specs)


def _apply_preset(raw: dict) -> None:
    """Fill the keys the scene leaves unset from its ``solver.preset`` (default "balanced"),
    laid out for the scene's [trap] or [[beams]] by :func:`preset_values`."""
    solver = raw.get("solver")
    preset = solver.get("preset", "balanced") if isinstance(solver, dict) else "balanced"
    if not isinstance(preset, str) or preset not in PRESETS:
        return  # the loader refuses the value itself
    beams = raw.get("beams") if isinstance(raw.get("beams"), list) else []
    for dotted, value in preset_values(preset, isinstance(raw.get("trap"), dict), len(beams)).items():
        *path, key = dotted.split(".")
        node: Any = raw
        for part in path:
            node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
            if not isinstance(node, (dict, list)):
                break
        if isinstance(node, dict):
            node.setdefault(key, value)


# ------------------------------------------------------------------------------ cross-key checks


def check_consistent(scene: Scene, base_dir: Path | str | None = None):
    """Keys that contradict each other, refused by every load: a beam's NA at or above the
    medium's index, a schedule out of time order, a penalty without a modulus, a mesh cell
    without a readable closed mesh. Returns the rest surface when it had to read one."""
    source, cell, trap = scene.source, scene.cell, scene.trap
    for i, b in enumerate(scene.beams):
        key = "trap.NA" if trap is not None else f"beams[{i}].NA"
        n = scene.medium.refractive_index
        if b.NA >= n:
            raise SceneError(source, key, f"NA {b.NA} >= medium refractive index {n}", f"NA < {n}")
    if trap is not None:
        check_timeline_order(trap, source)
    for i, load in enumerate(scene.loads):
        check_timeline_order(load, source, f"loads[{i}].timeline")
        check_load_force(load, source, i)
    if scene.volume.mode == "penalty" and scene.volume.bulk_modulus_Pa <= 0:
        raise SceneError(source, "volume.bulk_modulus_Pa", "penalty mode needs a bulk modulus", "a number > 0")
    if cell.shape == "mesh":
        if not cell.mesh_file:
            raise SceneError(source, "cell.mesh_file", 'shape = "mesh" needs a mesh file', "a path to .obj, .stl or .ply")
        from .geometry import surface_of_cell

        return surface_of_cell(cell, base_dir, source)
    return None


def check_scene(scene: Scene, base_dir: Path | str | None = None, surface=None) -> None:
    """What a run of the scene needs, refused before anything is built (Warp is not imported):
    the wave stress on a sphere in the analytic or static coupling; a floating cell or a beam
    schedule in physical time (beams, dynamic mode, damped/overdamped integrator, a medium
    viscosity); the analytic mode on a sphere; every point load reaching a vertex of the rest
    shape; a drag for the explicit damped/overdamped integrators. Builds the rest surface
    (NumPy, trimesh) only for point loads, unless ``surface`` (a ``geometry.Surface``) is given."""
    source, cell = scene.source, scene.cell
    _check_optics_model(scene)
    _check_time_resolved(scene)
    if scene.coupling_mode == "analytic" and cell.shape != "sphere":
        raise SceneError(source, "solver.mode", "analytic mode is the membrane theory of a sphere",
                         'cell.shape = "sphere", or another mode')
    points = [(i, spec) for i, spec in enumerate(scene.loads) if spec.kind == "point"]
    if points:
        if surface is None:
            from .geometry import surface_of_cell

            surface = surface_of_cell(cell, Path(base_dir) if base_dir is not None else None, source)
        for i, spec in points:
            check_point_load(spec, surface.vertices_um, source, i)
    _check_drag(scene)


def check_timeline_order(owner, source: str = "<scene>", key: str = "trap.timeline") -> None:
    """The points of a schedule (``owner.timeline``: a trap's or a load's) in strictly increasing
    time (the first may be at 0)."""
    for i in range(1, len(owner.timeline)):
        before, t = owner.timeline[i - 1].t_s, owner.timeline[i].t_s
        if t <= before:
            raise SceneError(source, f"{key}[{i}].t_s", f"{t} s is not after the previous point "
                             f"({before} s)", "times in increasing order")


def check_load_force(spec: LoadSpec, source: str = "<scene>", index: int = 0) -> None:
    """force_pN is a vector for point and body loads, one number (each bead's pull, >= 0) for beads."""
    scalar = isinstance(spec.force_pN, float)
    if spec.kind == "beads":
        if not scalar and any(spec.force_pN):
            raise SceneError(source, f"loads[{index}].force_pN", "beads are pulled along axis by one force each",
                             "one number >= 0 (pN)")
        if scalar and spec.force_pN < 0:
            raise SceneError(source, f"loads[{index}].force_pN", f"{spec.force_pN} pN pushes the beads together",
                             "one number >= 0 (pN)")
    elif scalar:
        raise SceneError(source, f"loads[{index}].force_pN", f"a {spec.kind} load's force is a vector", "[x, y, z]")


def point_load_vertices(spec: LoadSpec, vertices_um) -> tuple[list[int], float]:
    """Indices of the rest vertices within ``spec.radius_um`` of ``spec.position_um`` (µm) and the
    distance to the nearest vertex."""
    import numpy as np

    d = np.linalg.norm(np.asarray(vertices_um, dtype=np.float64) - np.asarray(spec.position_um), axis=1)
    return np.flatnonzero(d <= spec.radius_um).tolist(), float(d.min())


def check_point_load(spec: LoadSpec, vertices_um, source: str = "<scene>", index: int = 0) -> None:
    """A point load must reach at least one vertex of the rest shape."""
    idx, nearest = point_load_vertices(spec, vertices_um)
    if not idx:
        raise SceneError(source, f"loads[{index}].radius_um",
                         f"no vertex within {spec.radius_um} µm of {list(spec.position_um)} "
                         f"(nearest at {nearest:.4g} µm)", f"a radius >= {nearest:.4g}")


def _check_optics_model(scene: Scene) -> None:
    """The wave (Lorenz–Mie) stress is of the undeformed sphere: the couplings that retrace the
    deforming mesh stay ray-traced."""
    if scene.optics.model != "wave":
        return
    if scene.cell.shape != "sphere":
        raise SceneError(scene.source, "optics.model", "the wave (Lorenz–Mie) stress is of a sphere",
                         'cell.shape = "sphere", or model = "ray"')
    if scene.solver.mode not in ("analytic", "static"):
        raise SceneError(scene.source, "optics.model", f"the wave stress is of the undeformed sphere (solver mode "
                         f"{scene.solver.mode!r} retraces the deforming mesh)",
                         'solver.mode = "analytic" | "static", or model = "ray"')


def _physical(scene: Scene) -> bool:
    sv = scene.solver
    return sv.mode == "dynamic" and sv.integrator in PHYSICAL_INTEGRATORS


def _check_time_resolved(scene: Scene) -> None:
    """A floating cell and a beam schedule need physical time with the light retraced."""
    sv, src = scene.solver, scene.source
    if scene.floating:
        if not scene.beams:
            raise SceneError(src, "constraints.mode", "a cell floating in the trap needs beams",
                             'a [trap] or [[beams]], or mode = "poles" | "free"')
        if not _physical(scene):
            raise SceneError(src, "constraints.mode", "a floating cell moves in physical time under the light "
                             f"retraced on its moving surface (solver mode {sv.mode!r}, integrator {sv.integrator!r})",
                             'solver.mode = "dynamic" with integrator = "damped" | "overdamped"')
        if scene.medium.viscosity_mPa_s <= 0:
            raise SceneError(src, "medium.viscosity_mPa_s", "a floating cell needs the medium's Stokes drag",
                             "a viscosity > 0")
    for i, load in enumerate(scene.loads):
        if load.timeline and (sv.integrator not in PHYSICAL_INTEGRATORS
                              or scene.coupling_mode not in ("dynamic", "equilibrium")):
            raise SceneError(src, f"loads[{i}].timeline", f"a load schedule runs in physical time (solver mode "
                             f"{scene.coupling_mode!r}, integrator {sv.integrator!r})",
                             'integrator = "damped" | "overdamped", with solver.mode = "dynamic" or no beams')
    if scene.trap is not None and scene.trap.timeline and not _physical(scene):
        raise SceneError(src, "trap.timeline", f"a beam schedule runs in physical time (solver mode {sv.mode!r}, "
                         f"integrator {sv.integrator!r})",
                         'solver.mode = "dynamic" with integrator = "damped" | "overdamped"')


def _check_drag(scene: Scene) -> None:
    """The explicit damped/overdamped integrators (no membrane viscosity, not floating) step the
    local drag of the fluids, γ ∝ η_medium + η_cytosol: it must not vanish."""
    integrator = scene.solver.integrator
    if scene.coupling_mode == "analytic" or integrator not in PHYSICAL_INTEGRATORS:
        return
    if scene.membrane.viscosity_pN_s_per_um > 0 or scene.floating:
        return
    if scene.medium.viscosity_mPa_s + scene.cell.viscosity_mPa_s <= 0:
        raise SceneError(scene.source, "medium.viscosity_mPa_s", f"the {integrator} integrator needs a viscous drag "
                         "(medium + cytosol viscosity is 0)", "a viscosity > 0")


# ------------------------------------------------------------------------------ values one by one


def _build(cls, values, source: str, where: str):
    """One dataclass from a table, rejecting unknown keys, wrong types and out-of-range values."""
    if not isinstance(values, dict):
        raise SceneError(source, where, f"expected a table, got {_typename(values)}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    for key in values:
        if key not in names:
            raise SceneError(source, f"{where}.{key}", "unknown key", ", ".join(sorted(names)))
    kwargs = {}
    nested = NESTED_ARRAYS.get(cls, {})
    for f in fields(cls):
        if f.name not in values:
            continue
        key = f"{where}.{f.name}"
        if f.name in nested:
            items = values[f.name]
            if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
                raise SceneError(source, key, "expected an array of tables", f"[[{key}]] entries")
            kwargs[f.name] = tuple(_build(nested[f.name], x, source, f"{key}[{i}]") for i, x in enumerate(items))
            continue
        kwargs[f.name] = _coerce(values[f.name], hints[f.name], f.metadata, source, key)
    return cls(**kwargs)


def _coerce(value, hint, meta, source, key):
    tokens = meta.get("tokens", ())
    if isinstance(value, str) and value in tokens:
        return value
    args = typing.get_args(hint)
    if Vec3 in args and float in args and isinstance(value, (int, float)) and not isinstance(value, bool):
        out = float(value)  # a key that takes a vector or one number (beads: force_pN)
        if not math.isfinite(out):
            raise SceneError(source, key, f"{value} is not finite", meta.get("allowed") or "a finite number")
    elif hint == Vec3 or Vec3 in args:
        ok = isinstance(value, list) and len(value) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)
        if not ok:
            raise SceneError(source, key, f"expected three numbers, got {value!r}", "[x, y, z]")
        out = tuple(float(x) for x in value)
    elif hint is bool:
        if not isinstance(value, bool):
            raise SceneError(source, key, f"expected true or false, got {_typename(value)}", "true, false")
        return value
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(source, key, f"expected an integer, got {_typename(value)}", meta.get("allowed"))
        out = value
    elif hint is float or (float in args and not isinstance(value, str)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            allowed = meta.get("allowed") or "a number"
            raise SceneError(source, key, f"expected a number, got {_typename(value)}", allowed)
        out = float(value)
        if not math.isfinite(out):
            raise SceneError(source, key, f"{value} is not finite", meta.get("allowed") or "a finite number")
    elif hint == tuple[str, ...]:
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise SceneError(source, key, f"expected a list of strings, got {value!r}", meta.get("allowed"))
        out = tuple(value)
    elif str in (hint, *args):
        if not isinstance(value, str):
            allowed = meta.get("allowed") or (", ".join(meta["choices"]) if meta.get("choices") else "a string")
            raise SceneError(source, key, f"expected a string, got {_typename(value)}", allowed)
        if tokens:
            raise SceneError(source, key, f"unknown value {value!r}", meta.get("allowed"))
        out = value
    else:  # pragma: no cover - a field type the loader does not know is a programming error
        raise TypeError(f"unsupported scene field type {hint} for {key}")
    choices = meta.get("choices")
    if choices and out not in choices:
        raise SceneError(source, key, f"unknown value {out!r}", ", ".join(choices))
    check = meta.get("check")
    if check is not None and not check(out):
        raise SceneError(source, key, f"{value!r} is out of range", meta.get("allowed"))
    return out


def _apply_override(raw: dict, dotted: str, value, source: str):
    """Set ``table.key`` (or ``beams.0.key``, ``title``) in the raw scene data."""
    if isinstance(value, str):
        value = parse_value(value)
    parts = dotted.split(".")
    if not all(parts):
        raise SceneError(source, dotted, "malformed key", "table.key")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            name = ".".join(parts[:i])
            if not node:
                raise SceneError(source, dotted, f"the scene has no [[{name}]] entries",
                                 f"an index into the [[{name}]] tables of the file")
            if not part.isdigit() or int(part) >= len(node):
                raise SceneError(source, dotted, f"no entry {part!r} (the scene has {len(node)})", f"0..{len(node) - 1}")
            node = node[int(part)]
        else:
            nxt = parts[i + 1]
            default = [] if (part in ARRAYS or part == "timeline") and nxt.isdigit() else {}
            node = node.setdefault(part, default)
        if not isinstance(node, (dict, list)):
            raise SceneError(source, dotted, f"{part!r} is not a table")
    if isinstance(node, list):
        raise SceneError(source, dotted, "cannot set a whole array entry", "a key inside it")
    node[parts[-1]] = value


def parse_value(text: str):
    """A ``--set`` value: a TOML value if it parses as one (``5.07``, ``true``, ``[0, 0, 1]``), else the string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _bracketed(dotted: str) -> str:
    """``beams.0.rays`` → ``beams[0].rays``: an override's key as the loader's messages name it."""
    out = ""
    for part in dotted.split("."):
        out += f"[{part}]" if part.isdigit() and out else (f".{part}" if out else part)
    return out


def _typename(v) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "a table"}.get(type(v), type(v).__name__)


def _deepcopy(x):
    if isinstance(x, dict):
        return {k: _deepcopy(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_deepcopy(v) for v in x]
    return x
