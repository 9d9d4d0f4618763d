"""Relaxation analysis: exponential fits to a history column (creep and recovery, PHYSICS.md §6).

single:  y(t) = y∞ + a·exp(−(t − t0)/τ)
double:  y(t) = y∞ + a1·exp(−(t − t0)/τ1) + a2·exp(−(t − t0)/τ2),  τ1 < τ2
Weighted least squares (``scipy.optimize.curve_fit``); standard errors from the covariance
scaled by the residual variance.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

from .io import atomic_write


@dataclass(frozen=True)
class RelaxationFit:
    model: str                   # "single" | "double"
    column: str
    t0_s: float                  # start of the fitted window
    tau_s: list[float]           # time constants, ascending
    tau_err_s: list[float]       # standard errors
    amplitude: list[float]       # a (column units)
    final_value: float           # y∞
    final_value_err: float
    rms_residual: float
    points: int

    def to_dict(self) -> dict:
        return asdict(self)


def _single(t, y_inf, a, tau):
    return y_inf + a * np.exp(-t / tau)


def _double(t, y_inf, a1, tau1, a2, tau2):
    return y_inf + a1 * np.exp(-t / tau1) + a2 * np.exp(-t / tau2)


def fit_relaxation(t_s, y, t0_s: float | None = None, model: str = "single", column: str = "y",
                   t_end_s: float | None = None, below_fraction: float = 1.0) -> RelaxationFit:
    """Fit ``model`` to (t, y) for t0 ≤ t ≤ t_end (t0 default: the first sample). With
    ``below_fraction`` < 1 the window starts where the excursion from the last value has fallen
    to that fraction of its value at t0 (the small-amplitude regime of linear theory, where each
    mode's decay is exponential). Raises ValueError when there are too few points or the fit
    does not converge."""
    t = np.asarray(t_s, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    t0 = float(t[0]) if t0_s is None else float(t0_s)
    keep = np.isfinite(t) & np.isfinite(y) & (t >= t0 - 1e-12)
    if t_end_s is not None:
        keep &= t <= t_end_s
    t, y = t[keep], y[keep]
    if below_fraction < 1.0 and len(y):
        excursion = np.abs(y - y[-1])
        start = int(np.argmax(excursion <= below_fraction * excursion[0]))
        t0, t, y = float(t[start]), t[start:], y[start:]
    t = t - t0
    n_par = 3 if model == "single" else 5
    if len(t) < n_par + 2:
        raise ValueError(f"{len(t)} points after t0 = {t0:g} s: too few for a {model}-exponential fit")
    span = float(t.max()) if t.max() > 0 else 1.0
    y_inf, a = float(y[-1]), float(y[0] - y[-1])
    # initial τ: time to fall to 1/e of the initial excursion
    frac = np.abs(y - y_inf) / max(abs(a), 1e-300)
    below = np.flatnonzero(frac < np.exp(-1.0))
    tau0 = float(t[below[0]]) if len(below) and t[below[0]] > 0 else span / 3.0
    if model == "single":
        f, p0 = _single, [y_inf, a, tau0]
        bounds = ([-np.inf, -np.inf, 1e-12 * span], [np.inf, np.inf, 1e3 * span])
    elif model == "double":
        f, p0 = _double, [y_inf, 0.5 * a, 0.3 * tau0, 0.5 * a, 3.0 * tau0]
        bounds = ([-np.inf, -np.inf, 1e-12 * span, -np.inf, 1e-12 * span], [np.inf, np.inf, 1e3 * span, np.inf, 1e3 * span])
    else:
        raise ValueError(f"model must be 'single' or 'double', not {model!r}")
    try:
        p, cov = curve_fit(f, t, y, p0=p0, bounds=bounds, maxfev=20000)
    except RuntimeError as exc:
        raise ValueError(f"the {model}-exponential fit did not converge: {exc}") from exc
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    resid = y - f(t, *p)
    if model == "single":
        taus, terrs, amps = [p[2]], [err[2]], [p[1]]
    else:
        order = np.argsort([p[2], p[4]])
        taus = [float([p[2], p[4]][i]) for i in order]
        terrs = [float([err[2], err[4]][i]) for i in order]
        amps = [float([p[1], p[3]][i]) for i in order]
    return RelaxationFit(model, column, t0, [float(v) for v in taus], [float(v) for v in terrs],
                         [float(v) for v in amps], float(p[0]), float(err[0]),
                         float(np.sqrt(np.mean(resid ** 2))), len(t))


def relaxation_figure(t_s, y, fit: RelaxationFit, path: str | Path, ylabel: str = "major axis (µm)",
                      title: str = "", events_s=()) -> Path:
    """The curve (points), the fitted exponential over its window, and vertical lines at the
    schedule's events (PNG, written atomically)."""
    from .figures import plt

    t, y = np.asarray(t_s, dtype=float), np.asarray(y, dtype=float)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(t, y, "o", ms=3, color="0.3", label="simulation")
    tt = np.linspace(fit.t0_s, float(np.nanmax(t)), 300) - fit.t0_s
    yy = np.full_like(tt, fit.final_value)
    for a, tau in zip(fit.amplitude, fit.tau_s):
        yy = yy + a * np.exp(-tt / tau)
    taus = ", ".join(f"{v * 1e3:.4g} ± {e * 1e3:.2g} ms" for v, e in zip(fit.tau_s, fit.tau_err_s))
    ax.plot(tt + fit.t0_s, yy, "-", color="C3", label=f"{fit.model}-exponential fit: τ = {taus}")
    for ev in events_s:
        ax.axvline(ev, color="0.7", lw=0.8, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = atomic_write(Path(path), lambda p: fig.savefig(p, format="png", dpi=110))
    plt.close(fig)
    return out


#: a recovery is fitted once its excursion is below this fraction of the initial one: large
#: excursions recover faster or slower than τ where the membrane and bending are nonlinear
RECOVERY_FIT_FRACTION = float(np.exp(-2.0))


def recovery_analysis(history: dict, t0_s: float, figure_path=None, title: str = "", events_s=()) -> dict:
    """The recovery after the last load went at ``t0_s``: the single-exponential fit of the major
    axis where its excursion has fallen below RECOVERY_FIT_FRACTION of the initial one (the linear
    regime), as a dict for summary.json (``{"error", "t0_s"}`` when it cannot be fitted); the
    figure when ``figure_path`` is given."""
    try:
        fit = fit_relaxation(history["time_s"], history["major_axis_um"], t0_s=t0_s, column="major_axis_um",
                             below_fraction=RECOVERY_FIT_FRACTION)
    except ValueError as exc:
        return {"error": str(exc), "t0_s": t0_s}
    if figure_path is not None:
        relaxation_figure(history["time_s"], history["major_axis_um"], fit, figure_path, title=title,
                          events_s=np.asarray(events_s))
    return fit.to_dict()
