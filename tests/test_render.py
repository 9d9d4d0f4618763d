"""cell.png (warp_rbc.render): each view draws only the faces turned towards its eye — the half
of a closed surface the eye sees — and so shows what the whole mesh, depth-sorted, shows."""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pytest

from warp_rbc import render
from warp_rbc.geometry import face_normals_areas, icosphere


def _centre_colour(path, view):
    """Mean RGB of a 7 × 7 patch at the centre of view ``view`` of cell.png."""
    img = matplotlib.image.imread(path)
    h, w = img.shape[:2]
    left, right, bottom, top = (render.VIEW_BOX[k] for k in ("left", "right", "bottom", "top"))
    x = int(w * (left + (right - left) * (view + 0.5) / 3))
    y = int(h * (1 - (bottom + top) / 2))
    return img[y - 3:y + 4, x - 3:x + 4, :3].reshape(-1, 3).mean(axis=0)


@pytest.mark.parametrize("view", range(len(render.VIEWS)))
def test_each_view_shows_what_the_whole_mesh_shows(tmp_path, view, monkeypatch):
    _, elev, azim = render.VIEWS[view]
    e, a = np.radians(elev), np.radians(azim)
    eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    s = icosphere(3.0, 3)
    kept = render._facing(face_normals_areas(s.vertices_um, s.faces)[0], elev, azim)
    assert 0.45 < kept.mean() < 0.55  # half of a sphere's faces
    # the two hemispheres about the view axis at the two ends of the colour range
    traction = np.where(s.vertices_um @ eye > 0, 1.0, -1.0)
    culled = _centre_colour(render.render_cell(tmp_path / "culled.png", s.vertices_um, s.faces, traction, (-1, 1)), view)
    monkeypatch.setattr(render, "_facing", lambda normals, elev, azim: np.ones(len(normals), dtype=bool))
    whole = _centre_colour(render.render_cell(tmp_path / "whole.png", s.vertices_um, s.faces, traction, (-1, 1)), view)
    # the far hemisphere seen from inside would have the other end's colour (viridis purple
    # against yellow: 0.58–0.78 apart in a channel); the seams between faces differ by up to
    # 0.05 (the background behind them, not the far faces)
    assert np.abs(culled - whole).max() < 0.15, (culled, whole)


def test_an_axis_along_the_line_of_sight_has_no_ticks_or_label(tmp_path, monkeypatch):
    # the side view looks along y and the top view along z: their ticks and labels would pile up
    # on one point of the picture; every other axis keeps ticks and its label
    kept = []
    monkeypatch.setattr(render.plt, "close", kept.append)
    s = icosphere(3.0, 2)
    render.render_cell(tmp_path / "cell.png", s.vertices_um, s.faces)
    (fig,) = kept
    views = [ax for ax in fig.axes if ax.name == "3d"]
    assert [ax.get_title() for ax in views] == [name for name, _, _ in render.VIEWS]
    for ax, (name, _, _) in zip(views, render.VIEWS):
        bare = [len(axis.get_ticklocs()) == 0 and axis.get_label_text() == ""
                for axis in (ax.xaxis, ax.yaxis, ax.zaxis)]
        assert bare == {"oblique": [False] * 3, "side (x–z)": [False, True, False],
                        "top (x–y)": [False, False, True]}[name], name
