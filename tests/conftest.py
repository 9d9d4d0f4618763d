"""Shared test set-up: Warp initialised once, quietly, on the CPU."""

import warp_rbc  # noqa: F401  (first: it sets the BLAS thread count before NumPy loads)
import matplotlib  # noqa: E402

matplotlib.use("Agg")

from warp_rbc.runtime import init_warp  # noqa: E402

init_warp("cpu")
