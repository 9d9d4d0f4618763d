"""Figures for the science (matplotlib, Agg): every PNG is written atomically."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.tri as mtri  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from .io import atomic_write  # noqa: E402


def save(fig, path: str | Path, tight: bool = True) -> Path:
    """Write ``fig`` (PNG, 130 dpi) atomically and close it; ``tight``: cropped to its drawn
    content (a second drawing pass), else the figure's own size and layout."""
    out = atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=130, bbox_inches="tight" if tight else None))
    plt.close(fig)
    return out


def traction_figure(vertices_um, faces, vertex_traction_Pa, path, title: str = "", beams=(),
                    label: str = "traction (Pa)", note: str = "") -> Path:
    """The paper's Fig. 3 style: the cell coloured by the outward normal traction (Pa, per vertex:
    force·normal/area, or the field the caller gives, e.g. smoothed over a disc: ``label`` names
    it), in 3D and unwrapped on a θ–φ map about the centroid (θ from +z, φ from +x); ``note``
    (e.g. the quoted peak) goes under the title."""
    v = np.asarray(vertices_um, dtype=float)
    tri = v[faces]
    vertex_traction = np.asarray(vertex_traction_Pa, dtype=float)
    traction = vertex_traction[faces].mean(axis=1)
    norm = matplotlib.colors.Normalize(vmin=min(0.0, vertex_traction.min()), vmax=max(vertex_traction.max(), 1e-12))
    cmap = plt.get_cmap("jet")
    fig = plt.figure(figsize=(11.5, 4.8))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.add_collection3d(Poly3DCollection(tri, facecolors=cmap(norm(traction)), edgecolor="none"))
    lim = np.abs(v).max() * 1.05
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(-lim, lim), xlabel="x (µm)", ylabel="y (µm)", zlabel="z (µm)")
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=-60)
    for b in beams:
        f = np.asarray(b.focus_um)
        d = np.asarray(b.direction) / np.linalg.norm(b.direction)
        seg = np.stack([f - 1.3 * lim * d, f + 1.3 * lim * d])
        ax.plot(*seg.T, color="red", lw=1.0)
        ax.scatter(*f, color="red", s=12)
    ax.set_title("outward traction on the cell")

    c = v - v.mean(axis=0)
    r = np.linalg.norm(c, axis=1)
    theta = np.degrees(np.arccos(np.clip(c[:, 2] / r, -1, 1)))
    phi = np.degrees(np.arctan2(c[:, 1], c[:, 0]))
    ax2 = fig.add_subplot(1, 2, 2)
    mesh = ax2.tripcolor(mtri.Triangulation(phi, theta), vertex_traction, shading="gouraud", cmap=cmap, norm=norm)
    ax2.set(xlabel="φ (deg, from +x)", ylabel="θ (deg, from +z)", xlim=(-180, 180), ylim=(180, 0))
    ax2.set_title("unwrapped θ–φ map")
    fig.colorbar(mesh, ax=ax2, label=label)
    if title or note:
        fig.suptitle("\n".join(t for t in (title, note) if t), y=1.0 if note else 0.98)
        if note:
            fig.subplots_adjust(top=0.84)
    return save(fig, path)


MAJOR_AXIS_LABEL = "major axis: largest extent in the x–y plane (µm)"


def sweep_figure(curves: dict, param: str, path, title: str = "", ylabel: str = MAJOR_AXIS_LABEL) -> Path:
    """The paper's Fig. 7 style: the measured axis against the swept value, one curve per mode."""
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    markers = {"analytic": "s--", "static": "^--", "iterative": "o-", "dynamic": "d-"}
    for mode, (xs, ys) in curves.items():
        order = np.argsort(xs)
        ax.plot(np.asarray(xs)[order], np.asarray(ys)[order], markers.get(mode, "o-"), label=str(mode), ms=5)
    label = "beam separation D (µm)" if param == "trap.separation_um" else param
    ax.set(xlabel=label, ylabel=ylabel)
    ax.grid(alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    return save(fig, path)


#: the margins of history.png (fractions of its 6 × 5 in): those matplotlib's tight layout gives
#: its two panels with their labels and tick labels up to six characters wide
HISTORY_FIGURE_LAYOUT = dict(left=0.13, right=0.975, bottom=0.116, top=0.97, hspace=0.098)


def history_figure(path, hist: dict) -> Path:
    """history.png: the major axis (µm) and the force residual against the simulated time (s)
    where the run is in physical time (its steps may differ in length: the viscous step's
    recovery stride), else against the step."""
    time_s = np.asarray(hist["time_s"], dtype=float)  # NaN in every row of a run in steps alone
    timed = time_s.size > 0 and bool(np.all(np.isfinite(time_s)))
    x = time_s if timed else hist["step"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    ax1.plot(x, hist["major_axis_um"], "o-", ms=3)
    ax1.set_ylabel("major axis (x–y, µm)")
    ax2.semilogy(x, np.maximum(hist["residual"], 1e-300), "o-", ms=3)
    ax2.set_ylabel("residual")
    ax2.set_xlabel("time (s)" if timed else "step")
    fig.subplots_adjust(**HISTORY_FIGURE_LAYOUT)
    return save(fig, path, tight=False)  # drawn once, at its fixed layout
