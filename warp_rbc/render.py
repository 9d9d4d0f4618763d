"""``cell.png``: the final shape of a run, rendered without any USD viewer (matplotlib, Agg,
``mplot3d``): the cell's faces shaded by a fixed light and coloured by the outward normal
traction over the run's colour range (the range ``cell.usdc`` stores), the beams' axes in red,
three views (oblique, along −y, along −z) and the extents in the title. Cheap: one
Poly3DCollection per view, of the faces turned towards its eye (a closed surface hides the others;
about a third of a second at mesh level 4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from .figures import matplotlib, plt  # the package's one backend choice (Agg)
from .geometry import face_normals_areas
from .io import atomic_write
from .usd_export import COLORMAP

#: direction the light comes from (unit vector after normalisation) and the ambient share
LIGHT_DIRECTION = (0.4, -0.6, 0.7)
AMBIENT = 0.35
DPI = 100
VIEWS = (("oblique", 20, -60), ("side (x–z)", 0, -90), ("top (x–y)", 90, -90))
#: where the three views lie in cell.png (figure fractions: matplotlib's subplots_adjust)
VIEW_BOX = {"left": 0.0, "right": 0.86, "bottom": 0.1, "top": 0.8}


def _shade(normals: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """``rgb`` (F, 3) lit by the fixed light on faces of unit outward ``normals`` (F, 3)."""
    light = np.asarray(LIGHT_DIRECTION, dtype=float)
    light /= np.linalg.norm(light)
    lam = AMBIENT + (1.0 - AMBIENT) * np.clip(normals @ light, 0.0, 1.0)
    return np.clip(rgb * lam[:, None], 0.0, 1.0)


def _eye(elev: float, azim: float) -> np.ndarray:
    """The unit vector towards the eye of the view (``elev``, ``azim``, degrees: matplotlib's)."""
    e, a = np.radians(elev), np.radians(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _facing(normals: np.ndarray, elev: float, azim: float) -> np.ndarray:
    """The faces whose outward ``normals`` (F, 3) have a component towards the eye of the view."""
    return normals @ _eye(elev, azim) > 0


def render_cell(path, vertices_um, faces, vertex_traction_Pa=None, traction_range_Pa=None, title: str = "",
                beams=()) -> Path:
    """Write ``path`` (PNG): the mesh in three views, faces coloured by the mean traction of their
    vertices (Pa) over ``traction_range_Pa`` (lo, hi; None: this shape's own range), or plain grey
    without traction."""
    v = np.asarray(vertices_um, dtype=float)
    f = np.asarray(faces)
    tri = v[f]
    cmap = plt.get_cmap(COLORMAP)
    norm = None
    if vertex_traction_Pa is not None:
        t_face = np.asarray(vertex_traction_Pa, dtype=float)[f].mean(axis=1)
        lo, hi = traction_range_Pa if traction_range_Pa is not None else (min(0.0, t_face.min()), t_face.max())
        norm = matplotlib.colors.Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1e-12)
        rgb = cmap(norm(t_face))[:, :3]
    else:
        rgb = np.tile([0.78, 0.25, 0.25], (len(f), 1))
    normals, _ = face_normals_areas(v, f)
    colors = _shade(normals, rgb)
    center = v.mean(axis=0)
    half = 0.55 * float(np.ptp(v, axis=0).max())
    fig = plt.figure(figsize=(10.0, 3.6))
    fig.subplots_adjust(**VIEW_BOX, wspace=0.05)
    for k, (name, elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        front = _facing(normals, elev, azim)  # a closed surface hides the faces turned away from the eye
        ax.add_collection3d(Poly3DCollection(tri[front], facecolors=colors[front], edgecolor="none"))
        for b in beams:
            if getattr(b, "power_mW", 1.0) <= 0:
                continue
            d = np.asarray(b.direction, dtype=float)
            d /= np.linalg.norm(d)
            seg = np.stack([np.asarray(b.focus_um) - 1.6 * half * d, np.asarray(b.focus_um) + 1.6 * half * d])
            ax.plot(*seg.T, color="red", lw=0.8)
        ax.set(xlim=(center[0] - half, center[0] + half), ylim=(center[1] - half, center[1] + half),
               zlim=(center[2] - half, center[2] + half), xlabel="x (µm)", ylabel="y (µm)", zlabel="z (µm)")
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
        for axis, towards_eye in zip((ax.xaxis, ax.yaxis, ax.zaxis), np.abs(_eye(elev, azim)) > 0.99):
            if towards_eye:  # an axis along the line of sight: its ticks and label would pile up
                axis.set_ticks([])
                axis.set_label_text("")
            else:
                axis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
    if norm is not None:
        sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
        fig.colorbar(sm, cax=fig.add_axes((0.89, 0.15, 0.015, 0.6)), label="outward traction (Pa)")
    ext = np.ptp(v, axis=0)
    fig.suptitle(f"{title}\nvertex extents x {ext[0]:.3f}, y {ext[1]:.3f}, z {ext[2]:.3f} µm", fontsize=10)
    try:  # a fixed layout: a tight bounding box would draw the three views twice
        return atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=DPI))
    finally:
        plt.close(fig)


#: frames of an animation at most (evenly picked from the run's frames, the last one always)
MAX_ANIMATION_FRAMES = 48
ANIMATION_FPS = 8


def render_animation(path, frames, faces, traction_range_Pa=None, time_codes_per_second: float = 24.0) -> Path:
    """Write ``path`` (GIF, Pillow via matplotlib): the oblique view of ``frames`` [(time code,
    points (V, 3), traction (V,) or None)], at most :data:`MAX_ANIMATION_FRAMES` of them, coloured
    over one traction range (``traction_range_Pa``, else the range over the frames shown), with
    each frame's playback time (time code / ``time_codes_per_second``) in its title."""
    from matplotlib.animation import PillowWriter

    f = np.asarray(faces)
    picks = np.unique(np.linspace(0, len(frames) - 1, min(len(frames), MAX_ANIMATION_FRAMES)).round().astype(int))
    shown = [frames[k] for k in picks]
    if traction_range_Pa is None:
        values = [t for _, _, t in shown if t is not None]
        lo = min([0.0] + [float(np.min(t)) for t in values])
        hi = max([lo + 1e-12] + [float(np.max(t)) for t in values])
    else:
        lo, hi = traction_range_Pa
    norm = matplotlib.colors.Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1e-12)
    cmap = plt.get_cmap(COLORMAP)
    allp = np.concatenate([p for _, p, _ in shown])
    center = allp.mean(axis=0)
    half = 0.55 * float(np.ptp(allp, axis=0).max())
    fig = plt.figure(figsize=(4.2, 4.2))
    ax = fig.add_subplot(projection="3d")
    writer = PillowWriter(fps=ANIMATION_FPS)
    _, elev, azim = VIEWS[0]  # the oblique view

    def write(tmp: Path) -> None:
        with writer.saving(fig, str(tmp), dpi=80):
            for code, p, t in shown:
                ax.cla()
                tri = np.asarray(p, dtype=float)[f]
                rgb = (cmap(norm(np.asarray(t, dtype=float)[f].mean(axis=1)))[:, :3] if t is not None
                       else np.tile([0.78, 0.25, 0.25], (len(f), 1)))
                normals, _ = face_normals_areas(p, f)
                front = _facing(normals, elev, azim)
                ax.add_collection3d(Poly3DCollection(tri[front], facecolors=_shade(normals, rgb)[front],
                                                     edgecolor="none"))
                ax.set(xlim=(center[0] - half, center[0] + half), ylim=(center[1] - half, center[1] + half),
                       zlim=(center[2] - half, center[2] + half))
                ax.set_box_aspect((1, 1, 1))
                ax.view_init(elev=elev, azim=azim)
                ax.set_axis_off()
                ax.set_title(f"t = {code / time_codes_per_second:.3g} s (playback)", fontsize=9)
                writer.grab_frame()

    try:
        return atomic_write(path, write)
    finally:
        plt.close(fig)


def run_figures(out, sim, hist: dict, x: np.ndarray, traction_range_Pa=None) -> None:
    """A finished run's history.png and cell.png (its final shape ``x``, µm, coloured by the last
    trace's traction over the run's range ``traction_range_Pa``)."""
    from .figures import history_figure

    history_figure(Path(out) / "history.png", hist)
    last = sim.optics.last if sim.optics is not None else None
    render_cell(Path(out) / "cell.png", x, sim.model.faces, last.vertex_traction_Pa if last else None,
                traction_range_Pa=traction_range_Pa,
                title=f"{sim.scene.title}: step {sim.state.step}"
                      + (f", t = {sim.state.time_s:.4g} s" if sim.physical_time else ""),
                beams=sim.control.beams)
