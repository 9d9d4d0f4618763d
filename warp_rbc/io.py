"""Output files and folders.

Every file is written to a temporary sibling (``.wrbc-tmp.<pid>.<name>.<random><suffix>``) and
renamed into place, so a reader (or an interrupted run) only ever sees a complete old or a
complete new file. :func:`atomic_write_many` writes several temporaries first and renames them
one after the other (a kill between two renames, milliseconds apart here, can leave a mix);
files that must agree at every instant (a run's history.csv, cell.usdc, summary.json) are
switched together by one rename with :class:`CheckpointFiles`. A temporary left behind by a
killed process is removed by the next writer that takes the folder's lock (:class:`OutputFolder`);
a full disk or a file-size limit removes the temporaries and leaves the previous files in place."""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import io
import json
import math
import os
import re
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable

from .interrupts import deferred_signals

import numpy as np
import tomli_w

from .errors import SceneError

#: every temporary output file carries this mark in its name (USD's own sibling temporaries too)
TEMP_MARK = ".wrbc-tmp."
#: the lock file of an output folder (flock: released by the kernel when its holder dies)
LOCK_NAME = ".warp_rbc.lock"
#: files a run or a forces evaluation writes; a new run into a folder removes the earlier run's
#: ones first (nothing else in the folder is touched), so a folder never mixes two runs
RUN_OUTPUTS = ("summary.json", "history.csv", "cell.usdc", "scene.toml", "history.png", "relaxation.png",
               "cell.png", "cell.gif", "forces.npz", "traction.png")


def _temp_path(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_MARK}{os.getpid()}.{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    return Path(tmp)


def _fill(path: Path, tmp: Path, write: Callable[[Path], None], mode: int) -> None:
    write(tmp)
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.chmod(tmp, mode)  # mkstemp files are private (0600)


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, flush it to disk, give it the
    mode an ordinary new file gets (or the mode ``path`` has), then rename it onto ``path``."""
    return atomic_write_many([(path, write)])[0]


def atomic_write_many(items: Iterable[tuple[str | Path, Callable[[Path], None]]]) -> list[Path]:
    """Write every ``(path, write)`` to its temporary first, then rename them all into place: an
    error (a full disk, a signal) before the renames leaves every old file as it was."""
    items = [(Path(p), w) for p, w in items]
    temps: list[Path] = []
    try:
        for path, write in items:
            path.parent.mkdir(parents=True, exist_ok=True)
            mode = _file_mode(path)
            temps.append(_temp_path(path))
            try:
                _fill(path, temps[-1], write, mode)
            except OSError as exc:
                if exc.filename is None or TEMP_MARK in str(exc.filename):
                    raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
                raise
        with deferred_signals():
            for (path, _), tmp in zip(items, temps):
                os.replace(tmp, path)
    finally:
        for tmp in temps:
            with contextlib.suppress(OSError):
                tmp.unlink()
            _remove_siblings_of(tmp)
    return [p for p, _ in items]


def _remove_siblings_of(tmp: Path) -> None:
    """USD writes through its own temporary sibling of the path it is given; a failed write can
    leave it behind."""
    with contextlib.suppress(OSError):
        for p in tmp.parent.iterdir():
            if p.name != tmp.name and tmp.name in p.name:
                p.unlink()


def is_temporary(name: str) -> bool:
    return TEMP_MARK in name


def remove_temporaries(folder: str | Path, only_dead: bool = True) -> list[str]:
    """Remove the temporaries under ``folder`` (recursively) whose writing process is gone (all
    of them with ``only_dead=False``); a killed run's last checkpoint is first made the regular
    files of its folder (:func:`recover_checkpoint`). Returns the names removed."""
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed

    def owner_gone(name: str) -> bool:
        m = re.search(re.escape(TEMP_MARK) + r"(\d+)\.", name)
        return not (only_dead and m and _alive(int(m.group(1))))

    for link in list(folder.rglob(CHECKPOINT_LINK)):
        if link.is_symlink() and owner_gone(os.readlink(link)):
            recover_checkpoint(link.parent)
    for p in sorted(folder.rglob(f"*{TEMP_MARK}*"), key=lambda q: len(q.parts), reverse=True):
        if not owner_gone(p.name) or not (p.exists() or p.is_symlink()):
            continue
        with contextlib.suppress(OSError):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(p.name)
    return removed


# ----------------------------------------------------------------------------- checkpoints
#: in a run's folder during the run: a symlink to the folder of the current checkpoint; the
#: files of the checkpoint (history.csv, cell.usdc, summary.json) are symlinks through it
CHECKPOINT_LINK = ".wrbc-checkpoint"


class CheckpointFiles:
    """Files that describe one moment, switched together by one rename.

    Each checkpoint is written into a new hidden folder (``.wrbc-tmp.<pid>.checkpoint-<n>``) and
    flushed; one ``rename`` of the symlink :data:`CHECKPOINT_LINK` then makes it current. The
    files in the output folder are symlinks through that link (made, dangling, before the first
    checkpoint), so a reader sees every file of one checkpoint or of the next, never a mix —
    whatever stops the writer, kill -9 included (three renames of separate files take
    milliseconds on a journalling file system: a kill between them would leave files that
    disagree). :meth:`finish` turns the symlinks into regular files (hard links to the last
    checkpoint's, each replacement atomic and showing that same checkpoint) and removes the
    hidden folder; a killed writer's is finished by the next writer of the folder."""

    def __init__(self, folder: str | Path, names: Iterable[str]):
        self.folder = Path(folder)
        self.names = list(names)
        self.seq = 0
        self.current: Path | None = None
        for name in self.names:
            _symlink_over(self.folder / name, f"{CHECKPOINT_LINK}/{name}")

    def write(self, items: Iterable[tuple[str, Callable[[Path], None]]]) -> None:
        """Write ``(name, write)`` for the names given at construction into a new checkpoint and
        make it current; on any error the current one stays (and the new one is removed)."""
        items = list(items)
        assert sorted(n for n, _ in items) == sorted(self.names), (items, self.names)
        self.seq += 1
        d = self.folder / f"{TEMP_MARK}{os.getpid()}.checkpoint-{self.seq}"
        try:
            d.mkdir()
            for name, write in items:
                try:
                    write(d / name)
                    fd = os.open(d / name, os.O_RDONLY)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)
                except OSError as exc:
                    raise OSError(exc.errno, exc.strerror or str(exc), str(self.folder / name)) from exc
            _fsync_dir(d)
        except BaseException:
            shutil.rmtree(d, ignore_errors=True)
            raise
        with deferred_signals():  # the switch and the removal of the old checkpoint, whole
            try:
                _symlink_over(self.folder / CHECKPOINT_LINK, d.name)
            except BaseException:
                shutil.rmtree(d, ignore_errors=True)
                raise
            old, self.current = self.current, d
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)

    def finish(self) -> None:
        """The files as regular files of the last checkpoint; the hidden folder and link removed."""
        if self.current is not None:
            with deferred_signals():
                _materialize(self.folder, self.current, self.names)
            self.current = None


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _symlink_over(path: Path, target: str) -> None:
    """``path`` → ``target``, replacing whatever ``path`` was in one rename."""
    tmp = path.parent / f"{TEMP_MARK}{os.getpid()}.{path.name}.link"
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    os.symlink(target, tmp)
    os.replace(tmp, path)


def _materialize(folder: Path, current: Path, names: Iterable[str]) -> None:
    for name in names:
        top, real = folder / name, current / name
        if not real.exists():
            with contextlib.suppress(FileNotFoundError):
                if top.is_symlink():
                    top.unlink()
            continue
        tmp = folder / f"{TEMP_MARK}{os.getpid()}.{name}.final"
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        try:
            os.link(real, tmp)
        except OSError:  # no hard links here: a copy, written atomically
            import shutil as _sh

            _sh.copy2(real, tmp)
        os.replace(tmp, top)
    with contextlib.suppress(FileNotFoundError):
        (folder / CHECKPOINT_LINK).unlink()
    shutil.rmtree(current, ignore_errors=True)


def recover_checkpoint(folder: str | Path) -> None:
    """A killed writer's checkpoint in ``folder``: its files made regular (every one showing the
    checkpoint the link points at), the link and checkpoint folders removed."""
    folder = Path(folder)
    link = folder / CHECKPOINT_LINK
    if not link.is_symlink():
        return
    current = folder / os.readlink(link)
    prefix = f"{CHECKPOINT_LINK}/"
    names = [p.name for p in folder.iterdir() if p.is_symlink() and os.readlink(p).startswith(prefix)]
    _materialize(folder, current, names)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputFolder:
    """Exclusive use of an output folder while a run writes it (``with OutputFolder(path):``).

    The folder (and its parents) is created; ``.warp_rbc.lock`` inside it is locked with
    ``flock`` (the kernel releases it when the holder exits or is killed, so a stale lock never
    blocks), names the holder (pid, host, start time) and is removed at the end. A second writer
    gets a SceneError on ``--out`` naming the live one. With the lock held, temporaries that
    killed writers left behind are removed and, when ``fresh`` and the folder holds an earlier
    run's summary.json, the outputs of that run (:data:`RUN_OUTPUTS`
    and ``export/``; nothing else) so the folder never mixes two runs."""

    def __init__(self, path: str | Path, what: str = "run", fresh: bool = True):
        self.path = Path(path)
        self.what = what
        self.fresh = fresh
        self._fd: int | None = None
        self._created: Path | None = None

    def __enter__(self) -> "OutputFolder":
        lock = self.path / LOCK_NAME
        top = self.path.absolute()
        while not top.parent.exists() and top.parent != top:
            top = top.parent
        self._created = None if self.path.exists() else top  # the first folder this makes
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            os.close(os.open(lock, os.O_RDWR | os.O_CREAT, 0o644))
        except OSError as exc:  # a read-only or special file system, a name that cannot be a folder
            raise SceneError("--out", str(self.path), f"cannot be made a folder to write in "
                             f"({exc.strerror or exc})", "a writable folder") from None
        earlier_run = _written_by_a_run(self.path)  # only a folder warp_rbc wrote before is cleaned
        while True:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = os.pread(fd, 400, 0).decode("utf-8", "replace").strip() or "another process"
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise SceneError("--out", str(self.path), f"another run is writing this folder ({holder})",
                                     "a different --out, or wait until that run ends") from None
                raise
            try:  # the holder before us may have removed the file between our open and our lock
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        self._fd = fd
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{self.what}, pid {os.getpid()} on {socket.gethostname()}, since "
                      f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode(), 0)
        with deferred_signals():  # a folder cleaned whole or not at all by an interrupt
            remove_temporaries(self.path)  # dead writers' (a live one below, e.g. a sweep's run, keeps its own)
            if self.fresh and earlier_run:
                for name in RUN_OUTPUTS:  # summary.json first: the folder stops claiming a run
                    with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                        (self.path / name).unlink()
                export = self.path / "export"
                if export.is_dir():
                    shutil.rmtree(export, ignore_errors=True)
        return self

    def __exit__(self, kind, value, tb) -> None:
        self.release()
        if kind is not None and issubclass(kind, SceneError) and self._created is not None:
            # bad input found once the folder was held: leave no folder behind if nothing is in it
            d = self.path.absolute()
            while True:
                try:
                    d.rmdir()
                except OSError:
                    break
                if d == self._created:
                    break
                d = d.parent

    def release(self) -> None:
        """Remove the lock file and drop the lock (a run that is killed leaves the file, unlocked)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path / LOCK_NAME)
            os.close(self._fd)  # closing drops the flock
            self._fd = None


def _written_by_a_run(folder: Path) -> bool:
    """True when ``folder`` holds the summary.json of an earlier warp-rbc run or evaluation."""
    try:
        with open(folder / "summary.json", encoding="utf-8", errors="replace") as fh:
            return '"warp_rbc_version"' in fh.read(1 << 20)
    except OSError:
        return False


def _file_mode(path: Path) -> int:
    """The mode of an existing ``path``, else 0666 less the process umask."""
    try:
        return path.stat().st_mode & 0o777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, text_writer(text))


def text_writer(text: str) -> Callable[[Path], None]:
    return lambda p: p.write_text(text, encoding="utf-8")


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


def json_text(data: dict[str, Any]) -> str:
    """Strict JSON: NaN and ±inf are written as null (``allow_nan=False`` refuses any left over)."""
    return json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n"


def atomic_write_json(path: str | Path, data: dict[str, Any]) -> Path:
    return atomic_write_text(path, json_text(data))


def csv_text(header: list[str], rows) -> str:
    """A CSV with ``header`` and one line per row (sequences of numbers or strings; non-finite
    floats as empty cells)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([_cell(x) for x in row])
    return buf.getvalue()


def atomic_write_csv(path: str | Path, header: list[str], rows) -> Path:
    return atomic_write_text(path, csv_text(header, rows))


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
