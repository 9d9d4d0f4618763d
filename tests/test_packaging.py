"""A non-editable install (`pip install .`, the README's run command) ships every subpackage:
pyproject's explicit package list must name each folder of warp_rbc/ that holds an __init__.py."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_for_installation():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "warp_rbc").rglob("__init__.py")}
    on_disk |= {"warp_rbc.kernels"} if (ROOT / "kernels" / "__init__.py").exists() else set()
    assert on_disk <= listed, sorted(on_disk - listed)
    assert config["package-dir"]["warp_rbc.kernels"] == "kernels"
