"""``docs/scenes.md``, rendered from the scene schema (the fields of ``warp_rbc.scene``): every key
with its unit, default, allowed values and meaning, one table per scene table, then the
presets. ``python -m warp_rbc.scenedoc [PATH]`` writes it (default docs/scenes.md; ``--check``
exits 1 when the file differs from the schema); ``tests/test_scene_docs.py`` keeps them equal."""

from __future__ import annotations

import sys
import typing
from dataclasses import MISSING, fields
from pathlib import Path

from . import scene as S

HEADER = """\
# Scene files

<!-- Generated from the scene schema (warp_rbc/scene.py) by `python -m warp_rbc.scenedoc`; do not edit. -->

A scene is a TOML file of the tables below; every key is optional (its default is used) and
`--set TABLE.KEY=VALUE` (`--set beams.0.rays=5000`, `--set trap.timeline.1.t_s=2.0`) changes one
key after the file is read. Values are layered: defaults → the preset of `solver.preset` (only
the keys the scene leaves unset) → the file → `--set`. A key that does not exist, a value of the
wrong type or outside its allowed range, and a combination of keys a run cannot do (listed at
the end) is refused before anything runs, with one line naming the file and the key
(`warp-rbc`: exit status 2).

A scene has either a `[trap]` (the paper's two beams along +z, foci at the centre ± D/2 along x)
or `[[beams]]` entries, or neither (the membrane under its `[[loads]]` alone).
"""

CROSS_CHECKS = """\
## Combinations refused

- `trap.NA` (`beams[i].NA`) at or above `medium.refractive_index`.
- `[[trap.timeline]]` times not strictly increasing.
- `volume.mode = "penalty"` with `volume.bulk_modulus_Pa = 0`.
- `cell.shape = "mesh"` without a readable, closed, manifold, outward-wound `cell.mesh_file`.
- `optics.model = "wave"` with `cell.shape = "mesh"`, or with `solver.mode` other than `analytic` or
  `static` (the iterative and dynamic couplings retrace the deforming mesh).
- `constraints.mode = "trap"` (a floating cell) without beams, outside physical time
  (`solver.mode = "dynamic"` with `integrator = "damped" | "overdamped"`), or with
  `medium.viscosity_mPa_s = 0`.
- `[[trap.timeline]]` outside physical time (as above).
- `[[loads.timeline]]` outside physical time (`integrator = "damped" | "overdamped"`, with
  `solver.mode = "dynamic"` or no beams).
- `solver.mode = "analytic"` with `cell.shape = "mesh"` (membrane theory of a sphere).
- a `point` load whose `radius_um` reaches no vertex of the rest shape.
- `integrator = "damped" | "overdamped"` without membrane viscosity and with both
  `medium.viscosity_mPa_s` and `cell.viscosity_mPa_s` at 0 (no drag).
- An explicit `solver.dt_s` above the stability limit of the mesh is refused when the run starts
  (the limit is measured on the model).
"""


def limits_text() -> str:
    """The resource limits and the ranges that need a reason, with their reasons."""
    from . import fit as F
    from .coupling.iterative import MAX_ITERATIONS

    return f"""\
## Limits and why

- `trap.rays_per_beam`, `beams[i].rays` ≤ {S.MAX_RAYS_PER_BEAM:,}: each ray holds about 300 bytes
  of host and device arrays, 3 GB per beam at the limit (the sampling noise of the traction
  falls as 1/√rays; `warp-rbc bench` shows what more rays buy).
- `cell.mesh_level` 1–6: level 6 has 40 962 vertices; a membrane step costs ∝ 4^level and the
  explicit step shrinks with the edge, so level 7 (163 842 vertices) would cost at least 8 times
  level 6. Level 0 (12 vertices) cannot carry a shape.
- `trap.power_mW` ≤ {S.MAX_POWER_MW:g}: 10 W at the focus, far above any optical tweezers.
- `membrane.poisson_ratio`: any −1 < ν < 1. A membrane's 2D Poisson ratio
  ν = (K − μ)/(K + μ) tends to 1 as the area modulus K far exceeds the shear modulus μ (a red
  cell's area modulus is about 10⁴ times its shear modulus: ν ≈ 0.9998), so 0.7 and 0.99 are physical, not bad input; such runs
  settle (more steps: the stiff area mode sets the explicit step).
- A run ends within its own budget: `solver.max_steps`, `solver.duration_s` in physical time,
  the iterative loop's {MAX_ITERATIONS} retraces; a relaxation without a schedule whose residual
  stops falling stops as stalled (`warp_rbc.coupling.base.STALL_CHECKS`: an oscillating load,
  too few rays, a narrow cone). `summary.json` says why a run stopped (`stopped`).
- `warp-rbc fit --data`: at most {F.MAX_DATA_ROWS} rows and {F.MAX_SEPARATIONS} distinct separations
  (each separation is a forward run in every pass of the fit), lengths 0–{F.MAX_LENGTH_UM:g} µm (a cell
  is a few µm across: a larger number is a unit mistake); `--max-nfev` ≥ 1.
"""


def _default_text(f) -> str:
    value = f.default if f.default is not MISSING else None
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, tuple):
        if not value:
            return "none"
        return "`[" + ", ".join(f'"{v}"' if isinstance(v, str) else f"{v:g}" for v in value) + "]`"
    if isinstance(value, float):
        return f"`{value:g}`"
    return f"`{value}`"


def allowed_text(cls, f) -> str:
    """The allowed values of a field: its ``allowed`` text, its choices, or what its type takes."""
    meta = f.metadata
    if meta.get("choices"):
        return ", ".join(f'`"{c}"`' for c in meta["choices"])
    if meta.get("allowed"):
        return meta["allowed"]
    hint = typing.get_type_hints(cls)[f.name]
    args = typing.get_args(hint)
    if hint is bool:
        return "true, false"
    if hint == S.Vec3 or S.Vec3 in args:
        return "[x, y, z] (finite numbers)"
    if f.name in S.NESTED_ARRAYS.get(cls, {}):
        return "[[…]] entries"
    if hint is int:
        return "an integer"
    if hint is float or float in args:
        return "a finite number"
    return "a string"


def _table(title: str, cls, intro: str = "") -> list[str]:
    lines = [f"## {title}", ""]
    if intro:
        lines += [intro, ""]
    lines += ["| key | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for f in fields(cls):
        cells = [f"`{f.name}`", S.unit_of(f.name, f.metadata), _default_text(f), allowed_text(cls, f),
                 f.metadata["doc"]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return lines + [""]


def _presets() -> list[str]:
    keys: list[str] = []
    for values in S.PRESETS.values():
        for table, items in values.items():
            keys += [f"{table}.{k}" for k in items if f"{table}.{k}" not in keys]
    lines = ["## Presets (`solver.preset`)", "",
             "A preset fills the keys a scene leaves unset (the file and `--set` win); it never creates a "
             "`[trap]`: with `[[beams]]` its `trap.rays_per_beam` sets each entry's `rays`. `balanced` is "
             "the defaults.", "",
             "| key | " + " | ".join(f"`{n}`" for n in S.PRESETS) + " |",
             "|---|" + "---|" * len(S.PRESETS)]
    for key in keys:
        table, k = key.split(".")
        row = [f"{S.PRESETS[n].get(table, {}).get(k, '')}" for n in S.PRESETS]
        lines.append(f"| `{key}` | " + " | ".join(row) + " |")
    return lines + [""]


def schema_keys() -> list[str]:
    """Every key of the schema as docs/scenes.md names it: ``table.key``, ``beams.key``,
    ``loads.key``, ``trap.timeline.key`` and ``title``."""
    out = ["title"]
    for name, cls in S.TABLES.items():
        out += [f"{name}.{f.name}" for f in fields(cls)]
    for name, cls in S.ARRAYS.items():
        out += [f"{name}.{f.name}" for f in fields(cls)]
    for heading, cls in nested_tables():
        out += [f"{heading.strip('[]')}.{f.name}" for f in fields(cls)]
    return out


def nested_tables() -> list[tuple[str, type]]:
    """The arrays of tables inside a table or array entry: (``[[trap.timeline]]``, its class), …"""
    owners = {cls: name for name, cls in {**S.TABLES, **S.ARRAYS}.items()}
    return [(f"[[{owners[owner]}.{key}]]", cls) for owner, nested in S.NESTED_ARRAYS.items()
            for key, cls in nested.items()]


def render() -> str:
    """The text of docs/scenes.md."""
    lines = [HEADER, "## Top level", "", "| key | unit | default | allowed | meaning |", "|---|---|---|---|---|",
             "| `title` | — | the file's name | a string | title of the run (figures, summary, USD) |", ""]
    intros = {
        "trap": "The paper's dual trap; each beam as in `[[beams]]`, with the rays, seed and jitter shared "
                "(the beam at +D/2 takes `seed + 1`). Not with `[[beams]]`.",
        "optics": "How the rays are followed through the cell.",
        "solver": "How light and membrane are coupled and the membrane is relaxed or stepped in time.",
    }
    intros.update({
        "beams": "Any number of focused Gaussian beams (instead of `[trap]`).",
        "loads": "Prescribed loads on the membrane: outward normal tractions (Pa) on the faces, or a force (pN) "
                 "on its vertices.",
        "trap.timeline": "Beam schedule: each point sets the separation, power and/or centre at its time, as a "
                         "step or a linear ramp from the previous point; unset values are held, and everything "
                         "holds after the last point. Needs physical time.",
    })
    nested = nested_tables()

    def with_nested(name, heading, cls):
        out = _table(heading, cls, intros.get(name, ""))
        for sub_heading, sub_cls in nested:
            if sub_heading.startswith(f"[[{name}."):
                sub = sub_heading.strip("[]")
                out += _table(sub_heading, sub_cls, intros.get(sub, sub_cls.__doc__.split("\n")[0]
                                                                 if sub_cls.__doc__ else ""))
        return out

    for name, cls in S.TABLES.items():
        lines += with_nested(name, f"[{name}]", cls)
    for name, cls in S.ARRAYS.items():
        lines += with_nested(name, f"[[{name}]]", cls)
    lines += _presets()
    lines += [CROSS_CHECKS, limits_text()]
    return "\n".join(lines).rstrip("\n") + "\n"


DEFAULT_PATH = Path(__file__).resolve().parent.parent / "docs" / "scenes.md"


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    check = "--check" in args
    args = [a for a in args if a != "--check"]
    path = Path(args[0]) if args else DEFAULT_PATH
    text = render()
    if check:
        same = path.exists() and path.read_text(encoding="utf-8") == text
        print(f"{path}: {'up to date' if same else 'differs from the schema; run python -m warp_rbc.scenedoc'}")
        return 0 if same else 1
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
