"""Shared test set-up: Warp initialised once, quietly, on the CPU."""

import matplotlib

matplotlib.use("Agg")

from warp_rbc.runtime import init_warp  # noqa: E402

init_warp("cpu")
