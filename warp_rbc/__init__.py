"""warp_rbc: a soft cell in dual-trap optical tweezers — ray-optics radiation stress on a triangle
mesh and the membrane mechanics it drives, on NVIDIA Warp."""

import os

# The host-side linear algebra here is small (fits of a few hundred coefficients): BLAS threads
# only contend with each other and with the Warp kernels. One thread unless the user chose.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from importlib.metadata import PackageNotFoundError, version  # noqa: E402

from .errors import InstabilityError, MeshError, SceneError, WarpRbcError  # noqa: E402
from .scene import Scene, load_scene  # noqa: E402

try:
    __version__ = version("warp-rbc")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["Scene", "Simulation", "load_scene", "SceneError", "MeshError", "InstabilityError", "WarpRbcError", "__version__"]


def __getattr__(name):
    """``warp_rbc.Simulation`` without importing Warp until it is asked for."""
    if name == "Simulation":
        from .simulation import Simulation

        return Simulation
    raise AttributeError(f"module 'warp_rbc' has no attribute {name!r}")
