"""Warp start-up: one quiet initialisation, the device a run asked for.

On a machine without the NVIDIA driver Warp's native library prints "Could not find or load the
NVIDIA CUDA driver" to the process's stderr while it initialises; a CPU run needs no driver, so
that one notice is dropped (every other line Warp writes there is passed on). A run that asked
for a CUDA device keeps it, next to the SceneError naming the devices there are."""

from __future__ import annotations

import os
import sys
import tempfile

import warp as wp

from .errors import SceneError

#: the notice of Warp's native library on a machine without the CUDA driver
NO_DRIVER_NOTICE = "Could not find or load the NVIDIA CUDA driver"

_initialised = False


def _init_dropping_no_driver_notice() -> None:
    """``wp.init()`` with the process's stderr (file descriptor 2, where the native library
    writes) captured, then written on without the no-driver notice."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no usable stderr: nothing to filter
        wp.init()
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            wp.init()
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode("utf-8", errors="replace")
    kept = [line for line in text.splitlines(keepends=True) if NO_DRIVER_NOTICE not in line]
    if kept:
        sys.stderr.write("".join(kept))
        sys.stderr.flush()


def init_warp(device: str = "cpu"):
    """Initialise Warp once (banner and module-load messages off) and return the device."""
    global _initialised
    if not _initialised:
        wp.config.log_level = wp.LOG_WARNING
        wp.config.quiet = True
        if str(device).startswith("cuda"):
            wp.init()
        else:
            _init_dropping_no_driver_notice()
        _initialised = True
    try:
        return wp.get_device(device)
    except Exception as exc:
        names = ", ".join(d.alias for d in wp.get_devices())
        raise SceneError("--device", device, f"no such Warp device ({exc})", names) from None
