"""Atomic output files: every file is written to a temporary sibling and renamed into place, so a
reader (or an interrupted run) only ever sees a complete old or a complete new file."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np
import tomli_w


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, flush it to disk, give it the
    mode an ordinary new file gets (or the mode ``path`` has), then rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = _file_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        fd = os.open(tmp_path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp_path, mode)  # mkstemp files are private (0600)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
    return path


def _file_mode(path: Path) -> int:
    """The mode of an existing ``path``, else 0666 less the process umask."""
    try:
        return path.stat().st_mode & 0o777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def to_jsonable(value: Any) -> Any:
    """Numpy scalars/arrays to Python; non-finite floats to None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def atomic_write_json(path: str | Path, data: dict[str, Any]) -> Path:
    """Strict JSON: NaN and ±inf are written as null (``allow_nan=False`` refuses any left over)."""
    return atomic_write_text(path, json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")


def atomic_write_csv(path: str | Path, header: list[str], rows) -> Path:
    """A CSV with ``header`` and one line per row (sequences of numbers or strings)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([_cell(x) for x in row])
    return atomic_write_text(path, buf.getvalue())


def _cell(x):
    if isinstance(x, (float, np.floating)):
        return repr(float(x)) if math.isfinite(x) else ""
    if isinstance(x, np.integer):
        return int(x)
    return x


def atomic_write_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    def write(p: Path):
        with open(p, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    return atomic_write(path, write)


def write_resolved_scene(out_dir: str | Path, scene) -> Path:
    """``scene.toml`` beside the outputs: the scene exactly as resolved (re-runnable as it is)."""
    return atomic_write_text(Path(out_dir) / "scene.toml", tomli_w.dumps(scene.to_dict()))
