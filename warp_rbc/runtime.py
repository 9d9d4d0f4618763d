"""Warp start-up: one quiet initialisation, the device a run asked for."""

from __future__ import annotations

import warp as wp

from .errors import SceneError

_initialised = False


def init_warp(device: str = "cpu"):
    """Initialise Warp once (banner and module-load messages off) and return the device."""
    global _initialised
    if not _initialised:
        wp.config.log_level = wp.LOG_WARNING
        wp.config.quiet = True
        wp.init()
        _initialised = True
    try:
        return wp.get_device(device)
    except Exception as exc:
        names = ", ".join(d.alias for d in wp.get_devices())
        raise SceneError("--device", device, f"no such Warp device ({exc})", names) from None
