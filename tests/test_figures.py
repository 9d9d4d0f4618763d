"""history.png (warp_rbc.figures.history_figure): a run in physical time is drawn against the
simulated time, whose steps may differ in length (the viscous step's recovery stride), so that
the curve keeps its shape; a run in steps alone is drawn against the step."""

from __future__ import annotations

import numpy as np
import pytest

from warp_rbc import figures


@pytest.mark.parametrize("timed", [True, False])
def test_history_is_drawn_against_time_where_the_run_has_it(tmp_path, monkeypatch, timed):
    kept = []
    monkeypatch.setattr(figures.plt, "close", kept.append)
    step = np.array([0, 5, 10, 11, 12])
    time_s = np.array([0.0, 0.05, 0.10, 0.15, 0.20]) if timed else np.full(5, np.nan)  # steps of 10 ms, then 50
    hist = {"step": step, "time_s": time_s, "major_axis_um": np.linspace(7.1, 7.4, 5),
            "residual": np.logspace(-2, -6, 5)}
    figures.history_figure(tmp_path / "history.png", hist)
    (fig,) = kept
    for ax in fig.axes:
        (line,) = ax.get_lines()
        assert np.array_equal(line.get_xdata(), time_s if timed else step)
    assert fig.axes[-1].get_xlabel() == ("time (s)" if timed else "step")
    assert (tmp_path / "history.png").stat().st_size > 1000
