"""The fit's figure, in the style of the paper's Fig. 7: measured major axis against beam
separation with error bars, the fitted model curve, and the static theory (analytic mode) at the
same parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import plt, save

SHORT = {"membrane.Eh_uN_per_m": ("Eh", "µN/m"), "cell.radius_um": ("ρ", "µm")}


def _label(key: str, value: float, se: float) -> str:
    name, unit = SHORT.get(key, (key, ""))
    return f"{name} = {value:.4g} ± {se:.2g}" + (f" {unit}" if unit else "")


def fit_figure(report: dict, path: str | Path, title: str = "") -> Path:
    """Plot a ``fit.json`` report (µm on both axes) into ``path`` (PNG, atomically)."""
    pts, curve = report["points"], report["curve"]
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    d = np.asarray(pts["separation_um"], dtype=float)
    y = np.asarray(pts["major_axis_um"], dtype=float)
    yerr = None if pts.get("std_um") is None else np.asarray(pts["std_um"], dtype=float)
    ax.errorbar(d, y, yerr=yerr, fmt="ko", ms=5, capsize=3, label="data")
    dc = np.asarray(curve["separation_um"], dtype=float)
    params = report["params"]
    mode = report["mode"] + (" = static theory" if report["mode"] == "analytic" else "")
    fit_label = f"fit ({mode}): " + ", ".join(
        _label(k, report["best"][k], report["standard_error"][k]) for k in params)
    ax.plot(dc, curve["model_um"], "o-", ms=3, color="C0", label=fit_label)
    if curve.get("analytic_um") is not None and report["mode"] != "analytic":
        ax.plot(dc, curve["analytic_um"], "s--", ms=3, color="C1", label="static theory (analytic), same parameters")
    red = report.get("reduced_chi2")
    note = f"χ²/dof = {red:.3g}" if red is not None else "χ²/dof undefined (no free degrees)"
    ax.text(0.98, 0.03, f"{note}; {report['forward_runs']} forward runs", transform=ax.transAxes, ha="right",
            va="bottom", fontsize=8)
    ax.set(xlabel="beam separation D (µm)", ylabel="major axis (µm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    if title:
        ax.set_title(title, fontsize=10)
    return save(fig, path)
