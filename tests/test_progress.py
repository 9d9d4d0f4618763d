"""The progress line follows what ends a run: the residual against its tolerance (a log scale
from the first residual), the simulated time against solver.duration_s, the iteration; plain
lines without carriage returns off a terminal; nothing when quiet."""

import io
import math

from warp_rbc.progress import BAR_WIDTH, Progress, convergence_fraction


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_convergence_fraction_is_the_log_distance_to_the_tolerance():
    # first residual 1e-1, tolerance 1e-5: four decades; 1e-3 is half way, 1e-4 three quarters
    assert convergence_fraction(1e-1, 1e-1, 1e-5) == 0.0
    assert math.isclose(convergence_fraction(1e-3, 1e-1, 1e-5), 0.5, rel_tol=1e-12)
    assert math.isclose(convergence_fraction(1e-4, 1e-1, 1e-5), 0.75, rel_tol=1e-12)
    assert convergence_fraction(1e-6, 1e-1, 1e-5) == 1.0
    assert convergence_fraction(1.0, 1e-1, 1e-5) == 0.0  # a residual above the first: nothing done
    assert convergence_fraction(float("nan"), 1e-1, 1e-5) == 0.0
    assert convergence_fraction(1e-3, None, 1e-5) == 0.0


def test_a_500_step_convergence_fills_the_bar_though_max_steps_is_200000():
    out = Tty()
    p = Progress(200_000, stream=out, interval_s=0.0, tolerance=1e-5)
    for step, res in ((0, 1e-1), (250, 1e-3), (500, 9e-6)):
        p.update(step, res, 7.5)
    frames = out.getvalue().split("\r")[1:]
    bars = [f[f.index("[") + 1:f.index("]")] for f in frames]
    assert [b.count("#") for b in bars] == [0, BAR_WIDTH // 2, BAR_WIDTH]
    assert "residual 9.000e-06 / tolerance 1.0e-05" in frames[-1] and "step 500" in frames[-1]
    assert "/200000" not in out.getvalue()


def test_time_resolved_runs_show_simulated_time_and_fill_by_it():
    out = Tty()
    p = Progress(200_000, stream=out, interval_s=0.0, tolerance=1e-5, duration_s=2.0)
    p.update(100, 1e-2, 7.5, time_s=0.5)
    frame = out.getvalue().split("\r")[-1]
    assert "t = 0.5 s / 2 s" in frame and frame[frame.index("[") + 1:frame.index("]")].count("#") == BAR_WIDTH // 4


def test_iterative_runs_show_the_iteration_and_plain_streams_get_lines():
    out = io.StringIO()
    p = Progress(1000, stream=out, interval_s=0.0, tolerance=1e-5)
    p.update(40, 1e-3, 7.4, iteration=3)
    p.update(80, 1e-4, 7.41, iteration=4)
    p.close("done")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and len(lines) == 3
    assert lines[0].startswith("relax: step 40  iteration 3  residual 1.000e-03") and lines[-1] == "done"


def test_quiet_writes_nothing_and_the_interval_limits_lines():
    out = io.StringIO()
    Progress(10, quiet=True, stream=out, interval_s=0.0).update(1, 1.0)
    assert out.getvalue() == ""
    p = Progress(10, stream=out, interval_s=3600.0)
    for k in range(50):
        p.update(k, 1.0 / (k + 1))
    assert len(out.getvalue().splitlines()) == 1
