"""Relaxation analysis: exponential fits to a history column, the local decay time and
Hochmuth's shape parameter (creep and recovery, docs/physics.md §6, §10.6).

single:  y(t) = y∞ + a·exp(−(t − t0)/τ)
double:  y(t) = y∞ + a1·exp(−(t − t0)/τ1) + a2·exp(−(t − t0)/τ2),  τ1 < τ2
Least squares (``scipy.optimize.curve_fit``); standard errors from the covariance scaled by the
residual variance. The local decay time τ_loc = −dt/d ln(y − y∞) shows whether a recovery is one
exponential (τ_loc constant) or not. Hochmuth's shape parameter (λ² − 1)/(λ² + 1), λ the axial
stretch, recovers as e^(−t/t_c), t_c = η_m/μ, for the Evans–Hochmuth membrane at any stretch
(Hochmuth, Worthy & Evans, Biophys. J. 26, 101 (1979); docs/physics.md §6).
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


#: the major axis is fitted (for comparison) once its excursion is below this fraction of the
#: initial one: a maximum over the surface need not recover exponentially at large excursion
RECOVERY_FIT_FRACTION = float(np.exp(-2.0))
#: the local decay time is read while the excursion is above this fraction of the initial one
#: (below it the differences of ln|y| are round-off)
LOCAL_DECAY_FLOOR = 1e-4
#: a cell counts as stretched along x when its major axis at the release exceeds the rest value
#: by this fraction: then the shape parameter is fitted too
STRETCH_MIN = 1e-3


def local_decay_time(t_s, y, y_inf: float = 0.0, floor: float = LOCAL_DECAY_FLOOR) -> tuple[np.ndarray, np.ndarray]:
    """τ_loc = −Δt/Δ ln|y − y∞| between successive samples (s), at the midpoints of the
    intervals, while |y − y∞| stays above ``floor`` × its first value and keeps its sign; a
    single exponential gives a constant."""
    t = np.asarray(t_s, dtype=np.float64)
    e = np.asarray(y, dtype=np.float64) - y_inf
    if len(e) < 2 or e[0] == 0:
        return np.zeros(0), np.zeros(0)
    ok = (np.abs(e) > floor * abs(e[0])) & (np.sign(e) == np.sign(e[0]))
    stop = int(np.argmin(ok)) if not ok.all() else len(e)
    t, e = t[:stop], np.abs(e[:stop])
    dl = np.diff(np.log(e))
    keep = dl < 0
    mid = 0.5 * (t[1:] + t[:-1])
    return mid[keep], (-np.diff(t) / np.where(dl < 0, dl, -1.0))[keep]


def shape_parameter(major_axis_um, rest_axis_um: float) -> np.ndarray:
    """Hochmuth's (λ² − 1)/(λ² + 1), λ = major axis / its rest value (the axial stretch)."""
    lam2 = (np.asarray(major_axis_um, dtype=np.float64) / rest_axis_um) ** 2
    return (lam2 - 1.0) / (lam2 + 1.0)


def _fit_dict(t, y, t0_s, column, below_fraction=1.0, y_inf=None) -> dict:
    """The single-exponential fit of (t, y) after t0 with its window and the local decay time."""
    fit = fit_relaxation(t, y, t0_s=t0_s, column=column, below_fraction=below_fraction)
    out = fit.to_dict()
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    sel = np.isfinite(y) & (t >= fit.t0_s - 1e-12)
    out["window_s"] = [float(fit.t0_s), float(t[sel].max())]
    tl, taul = local_decay_time(t[sel], y[sel], fit.final_value if y_inf is None else y_inf)
    out["local_decay"] = {"time_s": [float(v) for v in tl], "tau_s": [float(v) for v in taul]}
    if len(taul):
        out["local_decay_range_s"] = [float(taul.min()), float(taul.max())]
        out["exponential_departure"] = float(np.max(np.abs(taul / fit.tau_s[0] - 1.0)))
    return out


def recovery_analysis(history: dict, t0_s: float, figure_path=None, title: str = "", events_s=()) -> dict:
    """The recovery after the last load went at ``t0_s``, as a dict for summary.json: the
    single-exponential fit of ``mode_amplitude`` (the shape's displacement projected on its
    displacement at the release; rest value 0) from the release on, with its window
    (``window_s``) and the local decay time against time (``local_decay``); under
    ``"major_axis"`` the fit of the major axis in its linear regime (RECOVERY_FIT_FRACTION), and
    under ``"shape_parameter"`` the fit of Hochmuth's (λ² − 1)/(λ² + 1) for a cell stretched along
    x. Without a usable mode_amplitude column the major axis fit is the main one. ``{"error",
    "t0_s"}`` when nothing can be fitted; the figure when ``figure_path`` is given."""
    t = np.asarray(history["time_s"], dtype=float)
    major = np.asarray(history["major_axis_um"], dtype=float)
    amp = np.asarray(history.get("mode_amplitude", np.full_like(t, np.nan)), dtype=float)
    out: dict = {}
    extra: dict = {}
    try:
        extra["major_axis"] = _fit_dict(t, major, t0_s, "major_axis_um", below_fraction=RECOVERY_FIT_FRACTION)
    except ValueError as exc:
        extra["major_axis"] = {"error": str(exc), "t0_s": t0_s}
    after = t >= t0_s - 1e-12
    if np.isfinite(amp[after]).sum() >= 5:
        try:
            out = _fit_dict(t, amp, t0_s, "mode_amplitude", y_inf=0.0)
        except ValueError as exc:
            out = {"error": str(exc), "t0_s": t0_s}
    elif "error" not in extra["major_axis"]:
        out = dict(extra.pop("major_axis"))
    else:
        return extra["major_axis"]
    rest = float(major[0]) if len(major) else np.nan
    at_release = major[after][0] if after.any() else np.nan
    if np.isfinite(rest) and rest > 0 and at_release > rest * (1.0 + STRETCH_MIN):
        y = shape_parameter(major, rest)
        try:
            extra["shape_parameter"] = _fit_dict(t, y, t0_s, "shape_parameter", y_inf=0.0)
        except ValueError as exc:
            extra["shape_parameter"] = {"error": str(exc), "t0_s": t0_s}
    out.update(extra)
    if figure_path is not None and "tau_s" in out:
        recovery_figure(history, t0_s, out, figure_path, title=title, events_s=events_s)
    return out


def kelvin_voigt_creep(t_s, t_on_s: float, t_off_s: float, tau_s: float) -> np.ndarray:
    """The Kelvin–Voigt response to a load on from t_on to t_off, relative to its equilibrium
    amplitude: 1 − e^(−(t−t_on)/τ) while on, then (1 − e^(−(t_off−t_on)/τ)) e^(−(t−t_off)/τ)
    (docs/physics.md §6)."""
    t = np.asarray(t_s, dtype=float)
    on = np.clip(t - t_on_s, 0.0, None)
    creep = 1.0 - np.exp(-np.minimum(on, t_off_s - t_on_s) / tau_s)
    return np.where(t <= t_off_s, creep, creep * np.exp(-(t - t_off_s) / tau_s))


#: the margins of relaxation.png (fractions of its 6.4 × 8.4 in): those matplotlib's tight layout
#: gives its three panels with their labels and tick labels up to six characters wide
RECOVERY_FIGURE_LAYOUT = dict(left=0.122, right=0.965, bottom=0.07, top=0.959, hspace=0.28)


def recovery_figure(history: dict, t0_s: float, result: dict, path, title: str = "", events_s=()) -> Path:
    """Three panels (PNG, written atomically): the recovery of mode_amplitude (log scale) and of
    the shape parameter with their exponential fits; the local decay time against time with
    the fitted τ; creep and recovery over the whole run (the major axis's excursion and the mode
    amplitude, 1 at the release) with the Kelvin–Voigt curve of the fitted τ (load on from the
    first row to the release) and the schedule's events."""
    from .figures import matplotlib, plt

    t = np.asarray(history["time_s"], dtype=float)
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 8.4))
    ax = axes[0]
    after = t >= t0_s - 1e-12
    series = [(result, "C3", "mode amplitude")]
    if "tau_s" in result.get("shape_parameter", {}):
        series.append((result["shape_parameter"], "C0", "shape parameter (λ²−1)/(λ²+1)"))
    for fit, color, label in series:
        col = fit["column"]
        y = (shape_parameter(history["major_axis_um"], float(history["major_axis_um"][0])) if col == "shape_parameter"
             else np.asarray(history[col], dtype=float))
        y0 = y[after][0]
        ax.semilogy(t[after] - t0_s, np.abs(y[after] - fit["final_value"]) / abs(y0), "o", ms=3, color=color,
                    label=f"{label}")
        tt = np.linspace(fit["t0_s"], float(t.max()), 200)
        ax.semilogy(tt - t0_s, np.abs(fit["amplitude"][0] * np.exp(-(tt - fit["t0_s"]) / fit["tau_s"][0])) / abs(y0),
                    "-", color=color, lw=1, label=f"fit: τ = {fit['tau_s'][0] * 1e3:.4g} ms")
    ax.set_xlabel("time after the release (s)")
    ax.set_ylabel("excursion / excursion at release")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    ax = axes[1]
    for fit, color, label in series + ([(result["major_axis"], "0.4", "major axis")]
                                      if "local_decay" in result.get("major_axis", {}) else []):
        ld = fit.get("local_decay", {})
        ax.plot(np.asarray(ld.get("time_s", [])) - t0_s, np.asarray(ld.get("tau_s", [])) * 1e3, ".-", ms=3,
                color=color, label=f"{label}")
    ax.axhline(result["tau_s"][0] * 1e3, color="C3", lw=0.8, ls="--")
    ax.set_xlabel("time after the release (s)")
    ax.set_ylabel("local decay time −dt/d ln y (ms)")
    ax.legend(fontsize=7)
    ax = axes[2]
    major = np.asarray(history["major_axis_um"], dtype=float)
    ext = major - major[0]
    at_release = ext[after][0] if after.any() else np.nan
    if np.isfinite(at_release) and at_release != 0:
        tau = result["tau_s"][0]
        t_on = float(t[0])
        ax.plot(t, ext / at_release, "o", ms=2.5, color="0.3", label="major axis − rest, / its value at the release")
        amp = np.asarray(history.get("mode_amplitude", np.full_like(t, np.nan)), dtype=float)
        ax.plot(t[after], amp[after], "o", ms=2.5, color="C3", label="mode amplitude")
        tt = np.linspace(t_on, float(t.max()), 400)
        kv = kelvin_voigt_creep(tt, t_on, t0_s, tau) / kelvin_voigt_creep(np.array([t0_s]), t_on, t0_s, tau)[0]
        ax.plot(tt, kv, "-", color="C0", lw=1, label=f"Kelvin–Voigt, τ = {tau * 1e3:.4g} ms")
        ax.set_ylabel("creep and recovery (1 at the release)")
    else:
        ax.plot(t, major, "-", color="0.3", label="major axis")
        ax.set_ylabel("major axis (µm)")
    for ev in events_s:
        ax.axvline(ev, color="0.7", lw=0.8, ls="--")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    axes[0].yaxis.set_minor_locator(matplotlib.ticker.NullLocator())  # decades only: each tick costs a drawing
    fig.subplots_adjust(**RECOVERY_FIGURE_LAYOUT)  # fixed: a tight layout lays every tick label out once more
    out = atomic_write(Path(path), lambda p: fig.savefig(p, format="png", dpi=100))
    plt.close(fig)
    return out
