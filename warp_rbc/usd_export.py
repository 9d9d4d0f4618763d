"""USD animation of a run: one stage, ``cell.usdc``, written atomically at every checkpoint.

Layout (README, "Command line"; docs/architecture.md)::

    /World                      Xform, the default prim
    /World/Cell                 Mesh: topology once; points, normals, extent,
                                primvars:traction_Pa and primvars:displayColor per frame
    /World/Beams                Xform
    /World/Beams/Beam_<i>       Xform, one per beam; ``warp_rbc:power_mW``,
                                ``warp_rbc:direction``
        Focus                   Sphere of FOCUS_RADIUS_UM at the focus
        Axis                    linear BasisCurves through the focus along the beam direction,
                                AXIS_HALF_LENGTH_UM either side

Units and metadata: lengths in µm (``metersPerUnit = 1e-6``), ``upAxis = "Z"``,
``timeCodesPerSecond`` and ``framesPerSecond`` as given, ``startTimeCode``/``endTimeCode`` =
the first/last recorded time code. ``customLayerData`` holds ``generator``, ``version``, the
resolved scene twice (``scene``: a nested dictionary; ``scene_toml``: the same scene as a TOML
string, which keeps every detail) and the colour mapping (``traction_colormap``,
``traction_normalization`` and, when fixed, ``traction_range_Pa``).

Time mapping: a time code is whatever the caller passes to :meth:`UsdRecorder.add_frame` — a
frame index, or physical time × ``time_codes_per_second`` so that playback at
``timeCodesPerSecond`` runs in real time. The recorder stores what it gets; time codes must
increase from frame to frame.

Traction colours: ``primvars:displayColor`` (vertex interpolation) is matplotlib's
:data:`COLORMAP` of the traction, normalised over ``traction_range_Pa`` = (lo, hi) when the
recorder is given one; with ``traction_range_Pa="run"`` over the range of the whole run so far,
(min(0, lowest), highest) over every frame, every frame recoloured when it grows (the default of
a run: one colour is one traction in every frame); ``None`` normalises each frame over its own
(min, max). The range used at each frame is time-sampled in the Cell's
``warp_rbc:displayColorRange_Pa`` attribute. Colours are stored linear (the colormap's sRGB
values decoded), USD's default colour space being linear Rec.709. A frame without traction records zero traction.

Beams: the set given to the constructor is written once (static). Passing ``beams`` to
:meth:`UsdRecorder.add_frame` (the same number of beams) animates their focus, axis and power from
that frame on; the earlier frames keep the initial set. :meth:`UsdRecorder.set_beam_schedule`
instead time-samples every beam from a ``[[trap.timeline]]`` schedule
(:class:`warp_rbc.timeline.BeamTimeline`): a sample at each knot (a step change as two samples
:data:`STEP_EPSILON_CODES` apart, so that a viewer's linear interpolation keeps it a step), one at
every frame, and ``visibility`` = invisible wherever the power is 0.
"""

from __future__ import annotations

import math
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .geometry import vertex_normals_areas
from .io import atomic_write
from .scene import plain_data

COLORMAP = "viridis"
#: entries of the colour table, linearly interpolated between matplotlib's 256 viridis colours
#: (up to 0.021 apart: tractions a hair apart on either side of one would jump by a step)
COLORMAP_ENTRIES = 4096
FOCUS_RADIUS_UM = 0.25
AXIS_HALF_LENGTH_UM = 10.0
AXIS_WIDTH_UM = 0.05
BEAM_COLOR = (1.0, 0.05, 0.02)
CELL_PATH = "/World/Cell"
BEAMS_PATH = "/World/Beams"
_SUFFIXES = (".usdc", ".usd", ".usda")
#: time codes between the two samples of a step change of the beams
STEP_EPSILON_CODES = 1e-3


def _pxr():
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    return Gf, Sdf, Usd, UsdGeom, Vt


# ----------------------------------------------------------------------------- customLayerData


def to_vt_dictionary(value: dict) -> dict:
    """A dictionary USD's ``customLayerData`` stores faithfully: str/bool/int/float leaves; lists of
    bools, ints, numbers or strings as typed arrays; any other list (of dictionaries, lists or
    mixed items; also an empty list) as a sub-dictionary keyed "0", "1", ...; Nones dropped."""
    _, _, _, _, Vt = _pxr()

    def conv(v):
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, list):
            if v and all(isinstance(x, bool) for x in v):
                return Vt.BoolArray(v)
            if v and all(isinstance(x, int) and not isinstance(x, bool) for x in v):
                small = all(-(2**31) <= x < 2**31 for x in v)
                return Vt.IntArray(v) if small else Vt.Int64Array(v)
            if v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                return Vt.DoubleArray([float(x) for x in v])
            if v and all(isinstance(x, str) for x in v):
                return Vt.StringArray(v)
            return {str(i): conv(x) for i, x in enumerate(v)}
        if isinstance(v, float):
            return float(v)
        if isinstance(v, (bool, int, str)):
            return v
        return str(v)

    return conv(plain_data(value))


# ----------------------------------------------------------------------------- colours


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def traction_colors(traction_Pa: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(V, 3) float32 linear RGB of :data:`COLORMAP` over [lo, hi] (a flat range maps to its middle)."""
    t = np.asarray(traction_Pa, dtype=np.float64)
    if hi > lo:
        u = np.clip((t - lo) / (hi - lo), 0.0, 1.0)
    else:
        u = np.full_like(t, 0.5)
    u = np.nan_to_num(u, nan=0.5)
    # the entry matplotlib's colormap call takes for u in [0, 1]: ⌊u N⌋, N − 1 at u = 1
    return _linear_table()[np.minimum((u * COLORMAP_ENTRIES).astype(np.int64), COLORMAP_ENTRIES - 1)]


@lru_cache(maxsize=1)
def _linear_table() -> np.ndarray:
    """(COLORMAP_ENTRIES, 3) float32 linear RGB of :data:`COLORMAP` resampled to COLORMAP_ENTRIES
    colours, built once per process (the colormap and the sRGB decoding cost every frame a few ms)."""
    from matplotlib import colormaps
    from matplotlib.colors import LinearSegmentedColormap

    cmap = LinearSegmentedColormap.from_list(COLORMAP, colormaps[COLORMAP].colors, N=COLORMAP_ENTRIES)
    return _srgb_to_linear(cmap(np.arange(COLORMAP_ENTRIES))[:, :3]).astype(np.float32)  # integers: the entries


# ----------------------------------------------------------------------------- recorder


def _beam_state(beam) -> tuple[np.ndarray, np.ndarray, float]:
    focus = np.asarray(beam.focus_um, dtype=np.float64).reshape(3)
    d = np.asarray(beam.direction, dtype=np.float64).reshape(3)
    n = np.linalg.norm(d)
    if not n > 0 or not np.all(np.isfinite(focus)):
        raise ValueError(f"beam needs a finite focus and a non-zero direction, got {beam.focus_um}, {beam.direction}")
    return focus, d / n, float(beam.power_mW)


class UsdRecorder:
    """Writes one stage; frames are added in order; save() writes atomically.

    ``path``: the stage file (``.usdc``; its folder is created when missing). ``faces``: (F, 3)
    vertex indices, outward winding. ``beams``: items with ``focus_um``, ``direction`` and
    ``power_mW`` (e.g. :class:`warp_rbc.scene.BeamSpec`). ``scene_dict``: the resolved scene
    (``Scene.to_dict()``). ``traction_range_Pa``: fixed (lo, hi) colour normalisation, or None for
    each frame's own range. See the module docstring for the layout and the time mapping.
    """

    def __init__(self, path, faces, beams=(), scene_dict=None, version="", time_codes_per_second=24.0,
                 frames_per_second=24.0, traction_range_Pa=None):
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        self.path = Path(path)
        if self.path.is_dir():
            raise IsADirectoryError(f"USD output {self.path} is a folder")
        if self.path.suffix.lower() not in _SUFFIXES:
            raise ValueError(f"USD output {self.path} must end in one of {', '.join(_SUFFIXES)}")
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"faces must be a non-empty (F, 3) array, got shape {faces.shape}")
        self.faces = faces.astype(np.int32)
        self.n_vertices = int(self.faces.max()) + 1
        for name, v in (("time_codes_per_second", time_codes_per_second), ("frames_per_second", frames_per_second)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        self._run_range = isinstance(traction_range_Pa, str)
        if self._run_range:
            if traction_range_Pa != "run":
                raise ValueError(f"traction_range_Pa must be (lo, hi), 'run' or None, got {traction_range_Pa!r}")
            self.traction_range_Pa: tuple[float, float] | None = None
            self._colored_range: tuple[float, float] | None = None
        elif traction_range_Pa is not None:
            lo, hi = (float(x) for x in traction_range_Pa)
            if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise ValueError(f"traction_range_Pa must be finite (lo, hi) with hi > lo, got {traction_range_Pa}")
            self.traction_range_Pa: tuple[float, float] | None = (lo, hi)
        else:
            self.traction_range_Pa = None
        self.time_codes: list[float] = []

        self.stage = stage = Usd.Stage.CreateInMemory()
        layer = stage.GetRootLayer()
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1e-6)
        stage.SetTimeCodesPerSecond(float(time_codes_per_second))
        stage.SetFramesPerSecond(float(frames_per_second))
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())

        scene = scene_dict.to_dict() if hasattr(scene_dict, "to_dict") else (scene_dict or {})
        scene = plain_data(scene)
        data: dict[str, Any] = {
            "generator": "warp_rbc",
            "version": str(version),
            "scene": to_vt_dictionary(scene),
            "scene_toml": self._toml(scene),
            "traction_colormap": COLORMAP,
            "traction_normalization": "fixed" if (self.traction_range_Pa or self._run_range) else "per_frame",
        }
        if self.traction_range_Pa:
            data["traction_range_Pa"] = Vt.DoubleArray(list(self.traction_range_Pa))
        self._layer_data = data
        layer.customLayerData = data
        layer.documentation = "warp_rbc: red blood cell deformed by laser beams (lengths in um)"

        self.mesh = mesh = UsdGeom.Mesh.Define(stage, CELL_PATH)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(self.faces), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(self.faces.reshape(-1).copy()))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        self._points = mesh.CreatePointsAttr()
        self._normals = mesh.CreateNormalsAttr()
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        self._extent = mesh.CreateExtentAttr()
        pv = UsdGeom.PrimvarsAPI(mesh)
        self._traction = pv.CreatePrimvar("traction_Pa", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        self._color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
        self._range = mesh.GetPrim().CreateAttribute("warp_rbc:displayColorRange_Pa", Sdf.ValueTypeNames.Float2,
                                                     custom=True)
        self._range.SetDocumentation("traction (Pa) mapped to the ends of the displayColor colormap")

        UsdGeom.Xform.Define(stage, BEAMS_PATH)
        self._beams = [_beam_state(b) for b in beams]
        self._beams_animated = False
        self._beam_prims = [self._define_beam(i, *state) for i, state in enumerate(self._beams)]
        self._beam_timeline = None
        self._codes_per_second = None

    @staticmethod
    def _toml(scene: dict) -> str:
        import tomli_w

        try:
            return tomli_w.dumps(scene)
        except (TypeError, ValueError) as exc:  # not TOML-representable (e.g. mixed-type arrays)
            return f"# scene not representable as TOML: {exc}\n"

    # -- beams

    def _define_beam(self, i: int, focus, direction, power):
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        root = UsdGeom.Xform.Define(self.stage, f"{BEAMS_PATH}/Beam_{i}")
        translate = root.AddTranslateOp()
        sphere = UsdGeom.Sphere.Define(self.stage, f"{BEAMS_PATH}/Beam_{i}/Focus")
        sphere.CreateRadiusAttr(FOCUS_RADIUS_UM)
        r = FOCUS_RADIUS_UM
        sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-r, -r, -r), Gf.Vec3f(r, r, r)]))
        sphere.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*BEAM_COLOR)]))
        axis = UsdGeom.BasisCurves.Define(self.stage, f"{BEAMS_PATH}/Beam_{i}/Axis")
        axis.CreateTypeAttr(UsdGeom.Tokens.linear)
        axis.CreateCurveVertexCountsAttr(Vt.IntArray([2]))
        axis.CreateWidthsAttr(Vt.FloatArray([AXIS_WIDTH_UM]))
        axis.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        axis.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*BEAM_COLOR)]))
        prim = root.GetPrim()
        attrs = {
            "translate": translate.GetAttr(),
            "points": axis.CreatePointsAttr(),
            "extent": axis.CreateExtentAttr(),
            "power": prim.CreateAttribute("warp_rbc:power_mW", Sdf.ValueTypeNames.Float, custom=True),
            "direction": prim.CreateAttribute("warp_rbc:direction", Sdf.ValueTypeNames.Float3, custom=True),
            "visibility": root.CreateVisibilityAttr(),
        }
        self._write_beam(attrs, focus, direction, power, Usd.TimeCode.Default())
        return attrs

    @staticmethod
    def _write_beam(attrs, focus, direction, power, time) -> None:
        Gf, _, _, _, Vt = _pxr()
        h = AXIS_HALF_LENGTH_UM * direction  # the axis in the beam's local frame (origin = focus)
        pts = np.array([0.0 - h, h], dtype=np.float32)
        w = 0.5 * AXIS_WIDTH_UM
        attrs["translate"].Set(Gf.Vec3d(*map(float, focus)), time)
        attrs["points"].Set(Vt.Vec3fArray.FromNumpy(pts), time)
        attrs["extent"].Set(Vt.Vec3fArray.FromNumpy(np.stack([pts.min(0) - w, pts.max(0) + w]).astype(np.float32)), time)
        attrs["power"].Set(float(power), time)
        attrs["direction"].Set(Gf.Vec3f(*map(float, direction)), time)
        attrs["visibility"].Set(_pxr()[3].Tokens.inherited if power > 0 else _pxr()[3].Tokens.invisible, time)

    def set_beam_schedule(self, timeline, codes_per_second: float) -> None:
        """Time-sample every beam from ``timeline`` (``beams_at(t_s)``, ``times_s``, ``linear``; a
        :class:`warp_rbc.timeline.BeamTimeline`) at time code = t × ``codes_per_second``: a sample
        at each knot (a step as two samples), and one at every frame added later."""
        _, _, Usd, _, _ = _pxr()
        if timeline is None:
            return
        self._beam_timeline, self._codes_per_second = timeline, float(codes_per_second)
        self._beams_animated = True
        times = [float(t) for t in timeline.times_s]
        for k, t in enumerate(times):
            code = t * self._codes_per_second
            if k > 0 and not timeline.linear[k] and code - STEP_EPSILON_CODES > times[k - 1] * self._codes_per_second:
                self._sample_beams(timeline.beams_at(times[k - 1]), code - STEP_EPSILON_CODES)
            self._sample_beams(timeline.beams_at(t), code)

    def _sample_beams(self, beams, code: float) -> None:
        _, _, Usd, _, _ = _pxr()
        states = [_beam_state(b) for b in beams]
        if len(states) != len(self._beam_prims):
            raise ValueError(f"{len(states)} beams given, the recorder has {len(self._beam_prims)}")
        for attrs, state in zip(self._beam_prims, states):
            self._write_beam(attrs, *state, Usd.TimeCode(code))

    # -- frames

    def add_frame(self, time_code: float, points_um, traction_Pa=None, beams=None) -> None:
        """Record the cell at ``time_code`` (later than the previous one): ``points_um`` (V, 3);
        ``traction_Pa`` (V,) or None (zero); ``beams`` (optional, same count as the initial set)
        moves the beams from this frame on. Normals are the area-weighted vertex normals."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        t = float(time_code)
        if not math.isfinite(t):
            raise ValueError(f"time code must be finite, got {time_code}")
        if self.time_codes and t <= self.time_codes[-1]:
            raise ValueError(f"time codes must increase: {t} after {self.time_codes[-1]}")
        p = np.asarray(points_um, dtype=np.float64)
        if p.shape != (self.n_vertices, 3):
            raise ValueError(f"points must have shape ({self.n_vertices}, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"points at time code {t} are not all finite")
        if traction_Pa is None:
            tr = np.zeros(self.n_vertices, dtype=np.float32)
        else:
            tr = np.asarray(traction_Pa, dtype=np.float32).reshape(-1)
            if tr.shape != (self.n_vertices,):
                raise ValueError(f"traction must have {self.n_vertices} values, got {tr.shape}")
        if beams is not None:
            states = [_beam_state(b) for b in beams]
            if len(states) != len(self._beam_prims):
                raise ValueError(f"{len(states)} beams given, the recorder has {len(self._beam_prims)}")
        else:
            states = None

        tc = Usd.TimeCode(t)
        p32 = np.ascontiguousarray(p, dtype=np.float32)
        normals, _ = vertex_normals_areas(p, self.faces)
        self._points.Set(Vt.Vec3fArray.FromNumpy(p32), tc)
        self._normals.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(normals, dtype=np.float32)), tc)
        self._extent.Set(Vt.Vec3fArray.FromNumpy(np.stack([p32.min(0), p32.max(0)])), tc)
        if self._run_range:
            finite = tr[np.isfinite(tr)]
            if finite.size:
                lo0, hi0 = min(0.0, float(finite.min())), float(finite.max())
                old = self.traction_range_Pa
                self.traction_range_Pa = (lo0, hi0) if old is None else (min(old[0], lo0), max(old[1], hi0))
            lo, hi = self.traction_range_Pa or (0.0, 0.0)
        elif self.traction_range_Pa is not None:
            lo, hi = self.traction_range_Pa
        else:
            finite = tr[np.isfinite(tr)]
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
        self._traction.Set(Vt.FloatArray.FromNumpy(tr), tc)
        self._color.Set(Vt.Vec3fArray.FromNumpy(traction_colors(tr, lo, hi)), tc)
        self._range.Set(Gf.Vec2f(lo, hi), tc)

        if self._beam_timeline is not None:
            self._sample_beams(self._beam_timeline.beams_at(t / self._codes_per_second), t)
            states = None
        elif states is not None and not self._beams_animated:
            self._beams_animated = True  # from now on every frame carries a beam sample
            for earlier in self.time_codes:
                for attrs, state in zip(self._beam_prims, self._beams):
                    self._write_beam(attrs, *state, Usd.TimeCode(earlier))
        if states is not None:
            self._beams = states
        if self._beams_animated and self._beam_timeline is None:
            for attrs, state in zip(self._beam_prims, self._beams):
                self._write_beam(attrs, *state, tc)

        self.time_codes.append(t)
        self.stage.SetStartTimeCode(self.time_codes[0])
        self.stage.SetEndTimeCode(t)

    def _recolor(self) -> None:
        """With the run's range: every frame's colours over the range of the whole run so far."""
        Gf, _, _, _, Vt = _pxr()
        if not self._run_range or self.traction_range_Pa is None or self._colored_range == self.traction_range_Pa:
            return
        lo, hi = self.traction_range_Pa
        for t in self.time_codes:
            tr = np.array(self._traction.Get(t), dtype=np.float32)
            self._color.Set(Vt.Vec3fArray.FromNumpy(traction_colors(tr, lo, hi)), t)
            self._range.Set(Gf.Vec2f(lo, hi), t)
        self._colored_range = self.traction_range_Pa
        data = dict(self._layer_data)
        data["traction_range_Pa"] = Vt.DoubleArray([lo, hi])
        self.stage.GetRootLayer().customLayerData = data

    def writer(self):
        """``write(tmp_path)``: the stage with every frame so far, for :func:`warp_rbc.io.atomic_write_many`
        (USD's own errors become one OSError naming the stage)."""
        self._recolor()
        layer = self.stage.GetRootLayer()
        target = self.path

        def write(tmp: Path) -> None:
            try:
                ok = layer.Export(str(tmp))
            except Exception as exc:  # pxr raises Tf.ErrorException for I/O failures
                raise OSError(_errno_of(exc), f"USD could not write the stage ({_first_line(exc)})",
                              str(target)) from None
            if not ok:
                raise OSError(0, "USD could not write the stage", str(target))

        return write

    def save(self) -> Path:
        """Write the stage with every frame so far onto ``path`` atomically (temporary sibling,
        then rename); call it at every checkpoint. Returns the path."""
        return atomic_write(self.path, self.writer())


def _first_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    for ln in lines:  # Tf's messages: "Error in '...' at line N in file F : 'what'"
        if " : " in ln:
            return ln.rsplit(" : ", 1)[-1].strip("'")
    return lines[0] if lines else type(exc).__name__


def _errno_of(exc: Exception) -> int:
    import errno as _errno

    text = str(exc)
    for code in (_errno.ENOSPC, _errno.EFBIG, _errno.EDQUOT, _errno.EACCES, _errno.EROFS):
        if os.strerror(code) in text:
            return code
    return _errno.EIO


def read_points(path) -> dict[float, np.ndarray]:
    """Time code → (V, 3) float32 points of ``/World/Cell`` in a stage file (read fresh from disk)."""
    from pxr import Sdf, Usd, UsdGeom

    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    if layer is None:
        raise OSError(f"cannot open USD stage {path}")
    stage = Usd.Stage.Open(layer)
    attr = UsdGeom.Mesh(stage.GetPrimAtPath(CELL_PATH)).GetPointsAttr()
    return {float(t): np.array(attr.Get(t), dtype=np.float32) for t in attr.GetTimeSamples()}


def validate_stage(stage_or_path) -> list:
    """Run every validator in ``UsdValidation.ValidationRegistry`` on a stage (or a stage file);
    returns the ValidationErrors (errors, warnings and infos)."""
    from pxr import Sdf, Usd, UsdValidation

    stage = stage_or_path
    if not isinstance(stage, Usd.Stage):
        stage = Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(stage_or_path)))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    return list(UsdValidation.ValidationContext(validators).Validate(stage))


__all__ = ["UsdRecorder", "read_points", "validate_stage", "to_vt_dictionary", "traction_colors"]
