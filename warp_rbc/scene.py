"""Scene files: TOML → frozen dataclasses, layered defaults → preset → file → ``--set`` overrides.

Every table is a frozen dataclass whose fields carry their units, defaults and checks; the loader
is driven by those fields alone, so a key exists exactly where a field does (DESIGN.md, "Scene
files"). Every problem is a :class:`SceneError` ``file:table.key: problem; allowed: ...``, raised
before any work starts.
"""

from __future__ import annotations

import math
import tomllib
import typing
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from .errors import SceneError

Vec3 = tuple[float, float, float]


def _spec(default, *, choices=None, check=None, allowed=None, tokens=()):
    """A scene key: default, allowed enum ``choices``, predicate ``check`` (with ``allowed`` text),
    and string ``tokens`` accepted in place of a number (``"auto"``, ``"uniform"``)."""
    meta = {"choices": choices, "check": check, "allowed": allowed, "tokens": tokens}
    return field(default=default, metadata=meta)


def _positive(v):
    return v > 0


def _non_negative(v):
    return v >= 0


POS = dict(check=_positive, allowed="a number > 0")
NONNEG = dict(check=_non_negative, allowed="a number >= 0")


@dataclass(frozen=True)
class CellSpec:
    shape: str = _spec("sphere", choices=("sphere", "mesh"))
    radius_um: float = _spec(3.554, **POS)
    mesh_level: int = _spec(4, check=lambda v: 0 <= v <= 7, allowed="an integer 0..7")
    mesh_file: str | None = _spec(None)
    refractive_index: float = _spec(1.378, check=lambda v: 1.0 <= v <= 3.0, allowed="1.0..3.0")
    viscosity_mPa_s: float = _spec(6.0, **NONNEG)


@dataclass(frozen=True)
class MediumSpec:
    refractive_index: float = _spec(1.335, check=lambda v: 1.0 <= v <= 3.0, allowed="1.0..3.0")
    viscosity_mPa_s: float = _spec(1.0, **NONNEG)


@dataclass(frozen=True)
class MembraneSpec:
    model: str = _spec("hookean", choices=("linear", "hookean", "springs"))
    Eh_uN_per_m: float = _spec(15.99, **POS)
    poisson_ratio: float = _spec(0.5, check=lambda v: -1.0 < v < 1.0, allowed="-1 < ν < 1")
    bending_modulus_pN_um: float = _spec(0.2, **NONNEG)
    viscosity_pN_s_per_um: float = _spec(0.0, **NONNEG)
    spring_law: str = _spec("linear", choices=("linear", "wlc"))
    area_modulus_uN_per_m: float = _spec(0.0, **NONNEG)
    global_area_modulus_uN_per_m: float = _spec(0.0, **NONNEG)


@dataclass(frozen=True)
class VolumeSpec:
    mode: str = _spec("conserved", choices=("conserved", "penalty", "free"))
    bulk_modulus_Pa: float = _spec(0.0, **NONNEG)


@dataclass(frozen=True)
class ConstraintsSpec:
    mode: str = _spec("poles", choices=("poles", "free", "trap"))


FILL = dict(check=_positive, allowed='a number > 0 or "uniform"', tokens=("uniform",))
POLARIZATIONS = ("x", "y", "circular", "unpolarized")
MAPPINGS = ("sine", "tangent")


@dataclass(frozen=True)
class TimelinePoint:
    """One point of a beam schedule; unset quantities hold their previous value."""

    t_s: float = _spec(0.0, **NONNEG)
    separation_um: float | None = _spec(None, **NONNEG)
    power_mW: float | None = _spec(None, **NONNEG)
    center_um: Vec3 | None = _spec(None)  # midpoint of the foci: moves the trap
    interpolation: str = _spec("step", choices=("step", "linear"))


@dataclass(frozen=True)
class TrapSpec:
    """The paper's dual trap: two beams along +z with foci at center ± (separation/2, 0, 0)."""

    separation_um: float = _spec(5.07, **NONNEG)
    center_um: Vec3 = _spec((0.0, 0.0, 0.0))
    power_mW: float = _spec(89.0, **NONNEG)
    NA: float = _spec(1.25, **POS)
    wavelength_nm: float = _spec(1064.0, **POS)
    fill_factor: float | str = _spec(1.0, **FILL)
    aperture_mapping: str = _spec("sine", choices=MAPPINGS)
    polarizations: tuple[str, ...] = _spec(
        ("x", "y"),
        check=lambda v: len(v) == 2 and all(p in POLARIZATIONS for p in v),
        allowed=f"two of {', '.join(POLARIZATIONS)}",
    )
    rays_per_beam: int = _spec(20000, check=lambda v: v >= 1, allowed="an integer >= 1")
    seed: int = _spec(0)
    jitter: bool = _spec(False)
    timeline: tuple[TimelinePoint, ...] = _spec(())


@dataclass(frozen=True)
class BeamSpec:
    """One focused Gaussian beam (PHYSICS.md §3)."""

    focus_um: Vec3 = _spec((0.0, 0.0, 0.0))
    direction: Vec3 = _spec((0.0, 0.0, 1.0), check=lambda v: math.hypot(*v) > 0, allowed="a non-zero vector")
    power_mW: float = _spec(89.0, **NONNEG)
    NA: float = _spec(1.25, **POS)
    wavelength_nm: float = _spec(1064.0, **POS)
    fill_factor: float | str = _spec(1.0, **FILL)
    aperture_mapping: str = _spec("sine", choices=MAPPINGS)
    polarization: str = _spec("x", choices=POLARIZATIONS)
    rays: int = _spec(20000, check=lambda v: v >= 1, allowed="an integer >= 1")
    seed: int = _spec(0)
    jitter: bool = _spec(False)


@dataclass(frozen=True)
class OpticsSpec:
    max_events: int = _spec(6, check=lambda v: 1 <= v <= 32, allowed="an integer 1..32")
    min_power_fraction: float = _spec(1e-4, check=lambda v: 0 <= v < 1, allowed="0 <= f < 1")


@dataclass(frozen=True)
class SolverSpec:
    preset: str = _spec("balanced", choices=("fast", "balanced", "accurate"))
    mode: str = _spec("dynamic", choices=("analytic", "static", "iterative", "dynamic"))
    integrator: str = _spec("fire", choices=("fire", "damped", "overdamped"))
    retrace_every: int = _spec(20, check=lambda v: v >= 1, allowed="an integer >= 1")
    retrace_displacement_fraction: float = _spec(0.0, **NONNEG)
    force_tolerance: float = _spec(1e-5, **POS)
    shape_tolerance: float = _spec(1e-5, **POS)
    relaxation: float | str = _spec(1.0, check=lambda v: 0 < v <= 1, allowed='0 < r <= 1 or "aitken"', tokens=("aitken",))
    max_steps: int = _spec(200000, check=lambda v: v >= 1, allowed="an integer >= 1")
    dt_s: float | str = _spec("auto", check=_positive, allowed='a number > 0 or "auto"', tokens=("auto",))
    mass_scale: float = _spec(1.0, **POS)  # numerical mass / enclosed fluid's, with membrane viscosity
    net_force_tolerance: float = _spec(1e-5, **POS)  # floating cell: |net optical force| / (n_medium ΣP/c)
    duration_s: float = _spec(0.0, **NONNEG)  # physical time: stop at this time (0: when settled)


@dataclass(frozen=True)
class LoadSpec:
    """A prescribed outward traction (Pa) or a point force (pN) spread over nearby vertices."""

    kind: str = _spec("uniform", choices=("uniform", "cos2", "legendre", "point"))
    amplitude_Pa: float = _spec(0.0)
    axis: Vec3 = _spec((0.0, 0.0, 1.0), check=lambda v: math.hypot(*v) > 0, allowed="a non-zero vector")
    degree: int = _spec(2, check=lambda v: 0 <= v <= 64, allowed="an integer 0..64")
    position_um: Vec3 = _spec((0.0, 0.0, 0.0))
    force_pN: Vec3 = _spec((0.0, 0.0, 0.0))
    radius_um: float = _spec(0.5, **POS)


@dataclass(frozen=True)
class OutputSpec:
    usd: bool = _spec(True)
    frame_every: int = _spec(50, check=lambda v: v >= 1, allowed="an integer >= 1")
    checkpoint_every: int = _spec(20, check=lambda v: v >= 1, allowed="an integer >= 1")
    plots: bool = _spec(True)
    slow_motion: float = _spec(1.0, **POS)  # USD playback: viewer seconds per simulated second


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
NESTED_ARRAYS: dict[type, dict[str, type]] = {TrapSpec: {"timeline": TimelinePoint}}

#: overrides for the runs of a fit or a study, whose per-run USD and figures nobody reads
QUIET_OUTPUT = {"output.usd": False, "output.plots": False}

# Presets fill the keys a scene does not set itself (explicit keys and --set override a preset):
# resolution (cell.mesh_level, rays per beam: trap.rays_per_beam, or each [[beams]] entry's rays),
# optics.max_events and the solver's tolerances. Chosen from `warp-rbc bench` on the normal cell
# (README, "Choosing accuracy", with the error each gives); "balanced" is the defaults.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "fast": {"cell": {"mesh_level": 3}, "trap": {"rays_per_beam": 5000}, "optics": {"max_events": 4},
             "solver": {"retrace_every": 40, "force_tolerance": 1e-4, "shape_tolerance": 1e-4}},
    "balanced": {"cell": {"mesh_level": 4}, "trap": {"rays_per_beam": 20000}, "optics": {"max_events": 6},
                 "solver": {"retrace_every": 20, "force_tolerance": 1e-5, "shape_tolerance": 1e-5}},
    "accurate": {"cell": {"mesh_level": 5}, "trap": {"rays_per_beam": 80000}, "optics": {"max_events": 8},
                 "solver": {"retrace_every": 10, "force_tolerance": 1e-5, "shape_tolerance": 1e-6}},
}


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

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene as TOML-ready data (the input form: [trap] or [[beams]], no Nones)."""
        out: dict[str, Any] = {"title": self.title}
        for name in TABLES:
            spec = getattr(self, name)
            if spec is not None:
                out[name] = _plain(asdict(spec))
        if self.trap is None and self.beams:
            out["beams"] = [_plain(asdict(b)) for b in self.beams]
        if self.loads:
            out["loads"] = [_plain(asdict(x)) for x in self.loads]
        return out


def _plain(value):
    """Drop Nones and turn tuples into lists (TOML has no null)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if v is not None and v != ()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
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
        jitter=trap.jitter,
    )
    return (
        BeamSpec(focus_um=(cx - d / 2, cy, cz), polarization=trap.polarizations[0], seed=trap.seed, **common),
        BeamSpec(focus_um=(cx + d / 2, cy, cz), polarization=trap.polarizations[1], seed=trap.seed + 1, **common),
    )


# ----------------------------------------------------------------------------------- loading


def load_scene(path: str | Path, overrides: dict[str, Any] | None = None) -> Scene:
    """Read, layer and validate a scene file. ``overrides`` maps dotted keys to values (a string
    value is parsed as a TOML value, falling back to a bare string, as ``--set`` gives it)."""
    path = Path(path)
    source = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SceneError(source, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(source, "", f"cannot read the file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(source, "", f"not valid TOML ({exc})") from None
    return scene_from_dict(raw, source=source, overrides=overrides, base_dir=path.parent)


def scene_from_dict(raw: dict[str, Any], source: str = "<scene>", overrides: dict[str, Any] | None = None,
                    base_dir: Path | None = None) -> Scene:
    """Validate a scene given as nested data (the parsed TOML); see :func:`load_scene`."""
    raw = _deepcopy(raw)
    for dotted, value in (overrides or {}).items():
        _apply_override(raw, dotted, value, f"{source} (--set {dotted})")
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

    trap, medium, cell = specs["trap"], specs["medium"], specs["cell"]
    if trap is not None and arrays["beams"]:
        raise SceneError(source, "beams", "both [trap] and [[beams]] given", "one of them")
    if "beams" in raw and not arrays["beams"]:
        raise SceneError(source, "beams", "empty beam list", "at least one [[beams]] table")
    beams = beams_of_trap(trap) if trap is not None else arrays["beams"]
    _check_physics(source, specs, beams, medium, cell, base_dir)
    return Scene(title=title, beams=beams, loads=arrays["loads"], source=source, **specs)


def _apply_preset(raw: dict) -> None:
    """Fill the keys the scene leaves unset from its ``solver.preset`` (default "balanced"). A
    preset never creates a [trap]: its ``trap.rays_per_beam`` goes to the trap the scene has, or
    as ``rays`` to each [[beams]] entry."""
    solver = raw.get("solver")
    preset = solver.get("preset", "balanced") if isinstance(solver, dict) else "balanced"
    for table, values in PRESETS.get(preset, {}).items():
        if table == "trap":
            if isinstance(raw.get("trap"), dict):
                dests = [(raw["trap"], values)]
            else:
                beams = raw.get("beams") if isinstance(raw.get("beams"), list) else []
                dests = [(b, {"rays": values["rays_per_beam"]}) for b in beams
                         if isinstance(b, dict) and "rays_per_beam" in values]
        else:
            dests = [(raw.setdefault(table, {}), values)]
        for dest, vals in dests:
            if isinstance(dest, dict):
                for k, v in vals.items():
                    dest.setdefault(k, v)


def _check_physics(source, specs, beams, medium, cell, base_dir):
    """Cross-key checks: impossible physics is refused before anything runs."""
    trap = specs["trap"]
    for i, b in enumerate(beams):
        key = "trap.NA" if trap is not None else f"beams[{i}].NA"
        if b.NA >= medium.refractive_index:
            raise SceneError(source, key, f"NA {b.NA} >= medium refractive index {medium.refractive_index}",
                             f"NA < {medium.refractive_index}")
    if trap is not None:
        times = [p.t_s for p in trap.timeline]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise SceneError(source, "trap.timeline", "t_s values not strictly increasing", "increasing times")
    if specs["volume"].mode == "penalty" and specs["volume"].bulk_modulus_Pa <= 0:
        raise SceneError(source, "volume.bulk_modulus_Pa", "penalty mode needs a bulk modulus", "a number > 0")
    if cell.shape == "mesh":
        if not cell.mesh_file:
            raise SceneError(source, "cell.mesh_file", 'shape = "mesh" needs a mesh file', "a path to .obj, .stl or .ply")
        from .geometry import load_mesh_file  # geometry imports no scene code: no cycle

        load_mesh_file(resolve_mesh_path(cell, base_dir), source=source, key="cell.mesh_file")


def resolve_mesh_path(cell: CellSpec, base_dir: Path | None) -> Path:
    """A mesh file path relative to the scene file's folder."""
    p = Path(cell.mesh_file)
    return p if p.is_absolute() or base_dir is None else base_dir / p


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
    if hint == Vec3 or Vec3 in args:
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
            if not part.isdigit() or int(part) >= len(node):
                raise SceneError(source, dotted, f"no entry {part!r}", f"0..{len(node) - 1}")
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


def _typename(v) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "a table"}.get(type(v), type(v).__name__)


def _deepcopy(x):
    if isinstance(x, dict):
        return {k: _deepcopy(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_deepcopy(v) for v in x]
    return x
