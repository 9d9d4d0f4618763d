"""warp_rbc: a soft cell in dual-trap optical tweezers — ray-optics radiation stress on a triangle
mesh and the membrane mechanics it drives, on NVIDIA Warp."""

from importlib.metadata import PackageNotFoundError, version

from .errors import InstabilityError, MeshError, SceneError, WarpRbcError
from .scene import Scene, load_scene

try:
    __version__ = version("warp-rbc")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["Scene", "load_scene", "SceneError", "MeshError", "InstabilityError", "WarpRbcError", "__version__"]
