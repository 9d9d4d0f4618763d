"""docs/scenes.md is the scene schema rendered (it cannot drift): equal to a fresh rendering,
and every key of the schema is in the table of its scene table with a unit, default, allowed
values and meaning."""

import re
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

from warp_rbc import scene as S
from warp_rbc.scenedoc import nested_tables, render, schema_keys

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenes.md"


def sections(text):
    """{heading: [key, ...]} from the rendered tables."""
    out, current = {}, None
    for line in text.splitlines():
        if line.startswith("## "):
            current = out.setdefault(line[3:].strip(), [])
        elif current is not None and line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            current.append(cells)
    return out


def test_docs_file_is_the_rendered_schema():
    assert DOC.read_text(encoding="utf-8") == render(), "run: python -m warp_rbc.scenedoc"
    r = subprocess.run([sys.executable, "-m", "warp_rbc.scenedoc", "--check", str(DOC)], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stdout


def test_every_schema_key_is_documented_in_its_table():
    secs = sections(DOC.read_text(encoding="utf-8"))
    tables = {**{f"[{n}]": c for n, c in S.TABLES.items()}, **{f"[[{n}]]": c for n, c in S.ARRAYS.items()},
              **dict(nested_tables())}
    assert tables["[[trap.timeline]]"] is S.TimelinePoint
    documented = ["title"] if [r for r in secs["Top level"] if r[0] == "`title`"] else []
    for heading, cls in tables.items():
        rows = {r[0].strip("`"): r for r in secs[heading]}
        assert list(rows) == [f.name for f in fields(cls)], heading
        for f in fields(cls):
            row = rows[f.name]
            assert len(row) == 5 and all(row), (heading, row)  # unit, default, allowed, meaning all given
            assert row[4] == f.metadata["doc"].replace("|", "\\|")
            documented.append(f"{heading.strip('[]')}.{f.name}")
    assert sorted(documented) == sorted(schema_keys())
    # the presets table lists every preset value
    preset_rows = {r[0].strip("`"): r[1:] for r in secs["Presets (`solver.preset`)"]}
    for i, name in enumerate(S.PRESETS):
        for table, values in S.PRESETS[name].items():
            for k, v in values.items():
                assert preset_rows[f"{table}.{k}"][i] == str(v)


def test_units_follow_the_key_names():
    classes = (*S.TABLES.values(), *S.ARRAYS.values(), *(c for _, c in nested_tables()))
    units = {f.name: S.unit_of(f.name, f.metadata) for cls in classes for f in fields(cls)}
    explicit = {f.name for cls in classes for f in fields(cls) if f.metadata.get("unit")}
    assert units["radius_um"] == "µm" and units["power_mW"] == "mW" and units["Eh_uN_per_m"] == "µN/m"
    assert units["viscosity_pN_s_per_um"] == "pN·s/µm" and units["viscosity_mPa_s"] == "mPa·s"
    assert units["bending_modulus_pN_um"] == "pN·µm" and units["t_s"] == "s" and units["amplitude_Pa"] == "Pa"
    # a key without a unit suffix is dimensionless (or a count, a name, a switch)
    for name, unit in units.items():
        if name not in explicit and not re.search(r"_(um|nm|mW|Pa|pN|s|uN_per_m|pN_um|mPa_s|pN_s_per_um)$", name):
            assert unit == "—", name
