"""``warp-rbc``: the command line. The only place where errors become messages and exit codes:
status 2 for a bad scene, override, option or input file (one line on stderr, nothing written;
also an output folder another live run is writing), 3 for a numerical instability, 4 when an
output cannot be written (a full disk, a file-size limit: one line; the files already there still
agree with each other), 130 when interrupted (SIGINT), 143 when terminated (SIGTERM). Every scene, ``--set`` and option is
checked before Warp (or anything else heavy) is imported: the command functions import their
engines only after validation."""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from . import __version__
from .errors import InstabilityError, SceneError
from .interrupts import Terminated, handling_interrupts
from .scene import Scene, load_scene

DESCRIPTION = """\
Simulate a red blood cell (swollen to a sphere, or any closed mesh) held and stretched by two
focused laser beams (dual-trap optical tweezers): the beams' rays are traced through the cell's
surface, every refraction and reflection pushes on the membrane, and the membrane deforms until
equilibrium or through physical time.

A scene is a TOML file (every key, unit, default and allowed range: docs/scenes.md); --set
TABLE.KEY=VALUE changes one key without editing the file. Outputs go to runs/<scene>/ unless
--out says otherwise."""

EPILOG = """\
examples:
  warp-rbc run scenes/dual_trap_dynamic.toml
  warp-rbc forces scenes/paper_fig3.toml --set trap.rays_per_beam=20000
  warp-rbc sweep scenes/paper_dual_trap_normal.toml --param trap.separation_um --values 2.54,5.07
  warp-rbc fit scenes/fit_example.toml --data scenes/fit_example_data.csv
  warp-rbc bench scenes/dual_trap_dynamic.toml --quick
  warp-rbc export runs/dual_trap_dynamic --format vtk     (then open export/cell.pvd in ParaView)

outputs of run (runs/<scene>/): summary.json, history.csv, cell.usdc (USD animation), cell.png
(the final shape, no viewer needed), history.png, scene.toml. summary.json is "partial": true
until the run ends and says why a run stopped. "major axis" is the largest extent of the shape
in the x-y plane (the beams' plane); z_extent_um is along the beams. peak_traction_Pa is the
traction averaged over a 1 um radius disc (per-vertex maximum: peak_vertex_traction_Pa).

exit status: 0 done; 2 bad scene, option or input file (one line naming file and key, nothing
written), or an output folder another live run is writing; 3 numerical instability (names the
step and cause), or a continuation sweep that had to stop (names the point and why); 4 an output could not be written (disk full); 130 interrupted; 143 terminated.
Run 'warp-rbc COMMAND --help' for the options of a command."""

DEVICE_FORMS = "cpu, cuda, cuda:N"


def _parse_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SceneError("--set", item, "expected table.key=value")
        out[key.strip()] = value.strip()
    return out


def _out_dir(args, scene_path: Path) -> Path:
    return Path(args.out) if args.out else Path("runs") / scene_path.stem


def check_device(device: str) -> str:
    """A Warp device name, checked by its form before Warp loads (whether it exists is Warp's to say)."""
    if not re.fullmatch(r"cpu|cuda(:\d+)?", device or ""):
        raise SceneError("--device", str(device), "unknown device name", DEVICE_FORMS)
    return device


def check_out_dir(out: Path) -> Path:
    """An output folder that can be made: not an existing file, not below a file, its nearest
    existing parent writable. Nothing is created here."""
    if out.exists() and not out.is_dir():
        raise SceneError("--out", str(out), "is an existing file", "a folder (new or existing)")
    parent = out
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise SceneError("--out", str(out), f"is below the file {parent}", "a folder (new or existing)")
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise SceneError("--out", str(out), f"{parent} is not writable", "a writable folder")
    return out


def _scene_of(args) -> tuple[Path, dict[str, str], Scene]:
    """The scene file with its --set overrides, validated, and the command's options that every
    command shares (device, output folder)."""
    path = Path(args.scene)
    overrides = _parse_sets(args.set)
    scene = load_scene(path, overrides, check_run=True)
    check_device(args.device)
    return path, overrides, scene


def cmd_forces(args) -> int:
    """Optics only, on the shape as given: forces.npz, summary.json, scene.toml, traction.png."""
    path, _, scene = _scene_of(args)
    if not scene.beams:
        raise SceneError(str(path), "beams", "the scene has no beams", "a [trap] table or [[beams]] tables")
    if args.compare_wave and scene.cell.shape != "sphere":
        raise SceneError(str(path), "--compare-wave", f"the Lorenz–Mie stress is that of a sphere (cell.shape = "
                         f"{scene.cell.shape!r})", 'cell.shape = "sphere"')
    out = check_out_dir(_out_dir(args, path))
    import time

    from .geometry import surface_of_cell
    from .io import OutputFolder, atomic_write_json, atomic_write_npz, write_resolved_scene
    from .optics import OpticalTracer
    from .recorder import TRACTION_SMOOTHING_RADIUS_UM, smoothed_traction_Pa

    surface = surface_of_cell(scene.cell, path.parent, str(path))
    with OutputFolder(out, "forces"):
        start = time.perf_counter()
        optics_args = (surface.vertices_um, surface.faces, scene.beams, scene.medium.refractive_index,
                       scene.cell.refractive_index, scene.optics)
        if scene.optics.model == "wave":  # the Lorenz–Mie stress of the sphere, lumped onto the mesh like a trace
            from .wave import WaveOptics

            tracer = WaveOptics(*optics_args, source=str(path))
        else:
            tracer = OpticalTracer(*optics_args, device=args.device)
        result = tracer.trace()
        wall = time.perf_counter() - start
        smoothed = smoothed_traction_Pa(surface.vertices_um, surface.faces, result.vertex_traction_Pa)
        atomic_write_npz(out / "forces.npz", vertices_um=surface.vertices_um, faces=surface.faces,
                         vertex_force_pN=result.vertex_force_pN, face_traction_Pa=result.face_traction_Pa)
        summary = {
            "net_optical_force_pN": result.net_force_pN,
            "net_optical_torque_pN_um": result.net_torque_pN_um,
            "untraced_power_fraction": result.untraced_power_fraction,
            "rays_traced": result.rays_traced,
            "interface_events": result.interface_events,
            "peak_traction_Pa": float(smoothed.max()),
            "traction_smoothing_radius_um": TRACTION_SMOOTHING_RADIUS_UM,
            "peak_face_traction_Pa": float(result.face_traction_Pa.max()) if len(result.face_traction_Pa) else 0.0,
            "peak_vertex_traction_Pa": float(result.vertex_traction_Pa.max()),
            "mesh_vertices": surface.n_vertices,
            "mesh_faces": surface.n_faces,
            "wall_time_s": wall,
            "trace_time_s": result.wall_time_s,
            "warp_rbc_version": __version__,
            "scene": scene.to_dict(),
        }
        comparison = None
        if args.compare_wave:  # ray against the Lorenz–Mie stress of the same beams on the rest sphere
            from .wave_compare import compare_ray_wave, comparison_summary, write_comparison_figure

            comparison = compare_ray_wave(scene, device=args.device, surface=surface)
            summary["wave_comparison"] = comparison_summary(comparison)
            if scene.output.plots:
                write_comparison_figure(comparison, out / "compare_wave.png", title=scene.title)
        write_resolved_scene(out, scene)
        atomic_write_json(out / "summary.json", summary)
        if scene.output.plots:
            from .figures import traction_figure

            r = TRACTION_SMOOTHING_RADIUS_UM
            traction_figure(surface.vertices_um, surface.faces, smoothed, out / "traction.png", title=scene.title,
                            beams=scene.beams, label=f"traction over a {r:g} µm radius (Pa)",
                            note=f"peak traction {summary['peak_traction_Pa']:.3g} Pa (mean over a {r:g} µm radius "
                                 f"disc; one vertex: {summary['peak_vertex_traction_Pa']:.3g} Pa)")
    if not args.quiet:
        f = result.net_force_pN
        how = ("Lorenz–Mie stress" if scene.optics.model == "wave" else
               f"{result.rays_traced} rays, {result.interface_events} events")
        print(f"{scene.title}: {how}, "
              f"net force ({f[0]:.4g}, {f[1]:.4g}, {f[2]:.4g}) pN, peak traction {summary['peak_traction_Pa']:.4g} Pa "
              f"(over a {TRACTION_SMOOTHING_RADIUS_UM:g} µm radius; one vertex: "
              f"{summary['peak_vertex_traction_Pa']:.4g} Pa), "
              f"untraced {result.untraced_power_fraction:.2e}; wrote {out}/")
        if comparison is not None:
            from .wave_compare import comparison_table

            print("\n".join(comparison_table(comparison)))
    return 0


def cmd_run(args) -> int:
    """The membrane (and, where the scene has beams, the light) to equilibrium or through time."""
    path, _, scene = _scene_of(args)
    out = check_out_dir(_out_dir(args, path))
    from .simulation import Simulation

    sim = Simulation(scene, device=args.device, base_dir=path.parent)
    result = sim.run(out_dir=out, quiet=args.quiet)
    if not args.quiet:
        s = result.summary
        longer = " (longer than the major axis)" if s["z_extent_um"] > s["major_axis_um"] * (1 + 1e-4) else ""
        print(f"{scene.title}: major axis {s['major_axis_um']:.4f} µm (largest extent in the x–y plane; "
              f"{s['deformation_percent']:+.2f} %), z extent {s['z_extent_um']:.4f} µm{longer}, "
              f"converged={s['converged']} after {s['steps']} steps"
              + ("" if s["converged"] else f" ({s['stopped']})") + f"; wrote {out}/")
        fit = s.get("relaxation")
        if fit and "tau_s" in fit:
            taus = ", ".join(f"{t * 1e3:.4g} ± {e * 1e3:.2g} ms" for t, e in zip(fit["tau_s"], fit["tau_err_s"]))
            window = fit.get("window_s")
            span = f" over {window[0]:.4g}–{window[1]:.4g} s" if window else f" from t = {fit['t0_s']:.4g} s"
            local = fit.get("local_decay_range_s")
            decay = f"; local decay time {local[0] * 1e3:.4g}–{local[1] * 1e3:.4g} ms" if local else ""
            went = "the light went off" if scene.beams else "the load was released"
            print(f"recovery after {went}: τ = {taus} ({fit['model']}-exponential fit of "
                  f"{fit.get('column', 'the major axis')}{span}{decay}; η_m/μ = {s['retardation_time_s'] * 1e3:.4g} ms)")
        elif fit:
            print(f"recovery fit: {fit['error']}")
        if s.get("trap"):
            o = s["trap"]["offset_from_focus_um"]
            print(f"floating cell: centre offset from the foci ({o[0]:.4f}, {o[1]:.4f}, {o[2]:.4f}) µm, residual "
                  f"net force {s['trap']['net_force_rel']:.2e} of n·P/c")
    return 0


def cmd_sweep(args) -> int:
    """One run per value (and per mode): sweep.csv and a Fig. 7-style plot, each run in its folder."""
    from .scene import parse_value
    from .sweep import PAPER_SEPARATIONS_UM, plan, run_sweep

    path, overrides, scene = _scene_of(args)
    values = [parse_value(v) for v in args.values.split(",")] if args.values else list(PAPER_SEPARATIONS_UM)
    modes = [m.strip() for m in args.modes.split(",")] if args.modes else [scene.solver.mode]
    out = check_out_dir(_out_dir(args, path))
    tasks = plan(path, args.param, values, modes, out, overrides, device=args.device)
    root = out.resolve()
    for task in tasks:  # every run's scene as a run needs it, and its folder inside --out, before any run
        load_scene(path, task.overrides, check_run=True)
        if not Path(task.out_dir).resolve().is_relative_to(root):
            raise SceneError("--values", str(task.overrides[args.param]), f"the run's folder {task.out_dir} "
                             f"would lie outside --out {out}", "values that name no folder outside it")
    for v in values:  # sweep.csv and the plot take the values as numbers
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SceneError("--values", str(v), f"not a number ({args.param} is plotted against the result)",
                             "comma-separated numbers")
    from .io import OutputFolder

    from .executors import make_runner

    if args.param.split(".", 1)[0] in CONTINUED_TABLES and len(modes) == 1:
        with make_runner(args.executor):  # the option is checked like any other, though a ramp runs in order
            pass
        return _sweep_by_continuation(args, path, overrides, values, modes[0], out)

    with make_runner(args.executor) as runner, OutputFolder(out, "sweep", fresh=False):
        summaries = run_sweep(tasks, args.param, out, runner=runner, title=scene.title)
    if not args.quiet:
        for task, s in zip(tasks, summaries):
            print(f"{s['mode']:>9} {args.param} = {task.overrides[args.param]!s:>6}: major axis (x–y plane) "
                  f"{s['major_axis_um']:.4f} µm ({s['deformation_percent']:+.2f} %), "
                  f"z extent {s['z_extent_um']:.4f} µm"
                  + ("" if s["converged"] else f", not converged ({s.get('stopped')})") + f", {s['wall_time_s']:.2f} s")
        print(f"wrote {out}/sweep.csv and sweep.png")
    return 0


#: a sweep over a load's key in one mode is a continuation: each point starts from the previous
#: equilibrium, a jump too large is sub-stepped (a sweep over the trap stays the paper's Fig. 7
#: study: independent runs, in parallel with --executor, and its plot)
CONTINUED_TABLES = ("loads",)


def _sweep_by_continuation(args, path: Path, overrides: dict, values: list, mode: str, out: Path) -> int:
    """``sweep`` over a load or the trap: warp_rbc.continuation into ``out/sweep.csv`` (and the
    shapes of every point); exit 3 when the ramp had to stop, with the reason."""
    from .continuation import run_continuation
    from .io import OutputFolder

    def progress(row):
        if not args.quiet:
            d = row.get("axial_diameter_um")
            print(f"{args.param} = {row['value']!s:>8}: axial {d if d is None else f'{d:.4f}'} µm, transverse "
                  f"{row.get('transverse_diameter_um')} µm, {row.get('substeps', 0)} sub-steps"
                  + (f", stopped: {row['stopped']}" if row.get("stopped") else ""), flush=True)

    with OutputFolder(out, "sweep", fresh=False):
        rows = run_continuation(path, args.param, values, out, overrides={**overrides, "solver.mode": mode},
                                device=args.device, on_point=progress)
    if not args.quiet:
        print(f"wrote {out}/sweep.csv (continuation: each point from the previous equilibrium)")
    if rows and rows[-1].get("stopped"):
        print(f"warp-rbc: sweep stopped: {rows[-1]['stopped']}", file=sys.stderr)
        return 3
    return 0


def _parse_bounds(items: list[str]) -> dict[str, tuple[float, float]]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        lo, sep2, hi = value.partition(":")
        try:
            if not sep or not sep2 or not key.strip():
                raise ValueError
            out[key.strip()] = (float(lo), float(hi))
        except ValueError:
            raise SceneError("--bounds", item, "expected table.key=LOW:HIGH", "e.g. cell.radius_um=2.5:5") from None
    return out


def cmd_fit(args) -> int:
    """Weighted least squares of scene parameters to a measured major-axis curve: fit.json, fit.png;
    several data files (cells) one after another, each into its own folder, and fits.csv."""
    path, overrides, _ = _scene_of(args)
    if args.mode:  # the forward runs' mode, as a run needs it
        load_scene(path, {**overrides, "solver.mode": args.mode}, check_run=True)
    if args.max_nfev is not None and args.max_nfev < 1:
        raise SceneError("--max-nfev", str(args.max_nfev), "no evaluations allowed", "an integer >= 1")
    from .executors import make_runner
    from .fit import fit, fit_cells, load_data

    datas = [load_data(d) for d in args.data]  # every file checked before anything runs
    params = [p.strip() for p in args.params.split(",") if p.strip()]
    out = check_out_dir(_out_dir(args, path))
    options = {"overrides": overrides, "mode": args.mode, "device": args.device, "bounds": _parse_bounds(args.bounds),
               "diff_step": args.diff_step, "step_tolerance": args.step_tolerance, "max_nfev": args.max_nfev}
    from .io import OutputFolder

    with make_runner(args.executor) as runner, OutputFolder(out, "fit", fresh=False):
        if len(datas) == 1:
            reports = [fit(path, datas[0], params, runner=runner, out_dir=out, quiet=args.quiet, **options)]
        else:
            reports = fit_cells(path, datas, params, out_dir=out, quiet=args.quiet, runner=runner, **options)
    if args.quiet:
        return 0
    for report in reports:
        if len(reports) > 1:
            print(f"{report['data']}:")
        for key in params:
            print(f"{key} = {report['best'][key]:.6g} ± {report['standard_error'][key]:.3g} "
                  f"(start {report['start'][key]:.6g})")
        red = report["reduced_chi2"]
        print(f"reduced chi2 = {red:.4g}" if red is not None else "reduced chi2 undefined (no degrees of freedom)")
        if len(params) > 1:
            print("correlation:", "; ".join(f"{params[i]}~{params[j]} {report['correlation'][i][j]:+.3f}"
                                            for i in range(len(params)) for j in range(i + 1, len(params))))
        print(f"{report['forward_runs']} forward runs ({report['mode']}), {report['wall_time_s']:.1f} s; "
              f"{report['message']}")
    print(f"wrote {out}/fit.json and fit.png" if len(reports) == 1 else
          f"wrote {out}/fits.csv and a folder per cell (fit.json, fit.png)")
    return 0


def cmd_bench(args) -> int:
    """Speed against accuracy for one scene: bench.csv, bench.json, bench.png."""
    path, overrides, _ = _scene_of(args)
    size = "quick" if args.quick else args.size
    out = check_out_dir(Path(args.out) if args.out else Path("runs") / path.stem / "bench")
    from .bench import run_bench
    from .io import OutputFolder

    with OutputFolder(out, "bench", fresh=False):
        run_bench(path, out, size=size, overrides=overrides, device=args.device, quiet=args.quiet)
    return 0


def cmd_export(args) -> int:
    """A run's frames as per-frame meshes (PLY, OBJ, or VTK XML with a ParaView .pvd), or a GIF."""
    run = Path(args.run)
    if not run.exists():
        raise SceneError(str(run), "", "no such run folder", "a folder written by warp-rbc run")
    stage = run / "cell.usdc" if run.is_dir() else run
    if run.is_file() and run.suffix.lower() not in (".usdc", ".usd", ".usda"):
        raise SceneError(str(run), "", "not a run folder or a USD stage", "a folder written by warp-rbc run")
    if not stage.is_file():
        raise SceneError(str(run), "cell.usdc", "no USD stage in the folder", "a run written with output.usd = true")
    out = check_out_dir(Path(args.out) if args.out else stage.parent / "export")
    from .export import export_run

    folder = export_run(run, args.format, out)
    if not args.quiet:
        print(f"wrote {folder}/" + (" (open cell.pvd in ParaView)" if args.format == "vtk" else ""))
    return 0


EXECUTOR_HELP = "where the independent runs go: local[:N] (N processes; local:1 in-process) or dask:ADDRESS"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="warp-rbc", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"warp-rbc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("scene", help="scene file (TOML)")
        p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                       help="override a scene key (validated like the file); repeatable")
        p.add_argument("--out", help="output folder (default runs/<scene-stem>/)")
        p.add_argument("--device", default="cpu", help="where the kernels run: cpu (default), cuda or cuda:N")
        p.add_argument("--quiet", action="store_true", help="no progress output")

    common(sub.add_parser("run", help="simulate the cell to equilibrium or through time"))
    forces = sub.add_parser("forces", help="optical forces only, on the shape as given")
    common(forces)
    forces.add_argument("--compare-wave", action="store_true",
                        help="also the Lorenz-Mie stress of the rest sphere, ray against wave (compare_wave.png)")
    sweep = sub.add_parser("sweep", help="one run per value of a scene key; sweep.csv and a Fig. 7-style plot")
    common(sweep)
    sweep.add_argument("--param", default="trap.separation_um", help="the scene key to sweep (dotted)")
    sweep.add_argument("--values", help="comma-separated values (default: the paper's separations)")
    sweep.add_argument("--modes", help="comma-separated solver modes to run at each value (default: the scene's)")
    sweep.add_argument("--executor", default="local:1", help=EXECUTOR_HELP + " (default local:1)")
    fitp = sub.add_parser("fit", help="fit scene parameters to a measured major-axis curve; fit.json and a plot")
    common(fitp)
    fitp.add_argument("--data", required=True, nargs="+", metavar="FILE",
                      help="CSV: separation_um, major_axis_um[, std_um]; # comments. Several files: one fit per "
                           "cell, each into OUT/<file stem>/, and OUT/fits.csv")
    fitp.add_argument("--params", default="membrane.Eh_uN_per_m,cell.radius_um",
                      help="comma-separated scene keys to fit (start: the scene's values after --set)")
    fitp.add_argument("--mode", choices=["iterative", "dynamic", "static", "analytic"],
                      help="solver mode of the forward runs (default: the scene's)")
    fitp.add_argument("--bounds", action="append", default=[], metavar="TABLE.KEY=LOW:HIGH",
                      help="bounds of a parameter (default: a decade either side of the start); repeatable")
    fitp.add_argument("--diff-step", type=float, default=1e-2,
                      help="finite-difference step relative to the start values (default 1e-2)")
    fitp.add_argument("--step-tolerance", type=float, default=0.05,
                      help="stop when the next Gauss-Newton step is below this many standard errors (default 0.05; "
                           "0: only the least-squares tolerances)")
    fitp.add_argument("--max-nfev", type=int, default=None, help="limit on least-squares evaluations")
    fitp.add_argument("--executor", default="local", help=EXECUTOR_HELP + " (default local: all cores)")
    bench = sub.add_parser("bench", help="speed against accuracy: error vs wall time of each knob; bench.csv/json/png")
    common(bench)
    bench.add_argument("--quick", action="store_true", help="the small study (a few minutes); same as --size quick")
    bench.add_argument("--size", choices=["full", "quick", "tiny"], default="full",
                       help="how many and how fine the runs are (default full; tiny: a smoke test in seconds)")
    export = sub.add_parser("export", help="a run's frames as meshes: PLY, OBJ or VTK (+ a ParaView .pvd), or a GIF")
    export.add_argument("run", help="a run folder (or its cell.usdc)")
    export.add_argument("--format", required=True, choices=["ply", "obj", "vtk", "gif"],
                        help="ply (traction per vertex), obj (geometry only), vtk (.vtu frames and cell.pvd) or gif "
                             "(cell.gif, a short animation)")
    export.add_argument("--out", help="output folder (default RUN/export/)")
    export.add_argument("--quiet", action="store_true", help="no message")
    return parser


COMMANDS = {"run": cmd_run, "forces": cmd_forces, "sweep": cmd_sweep, "fit": cmd_fit, "bench": cmd_bench,
            "export": cmd_export}


def _output_error(exc: OSError) -> str:
    where = exc.filename if exc.filename else "an output file"
    what = exc.strerror or str(exc)
    return f"warp-rbc: error: cannot write {where}: {what}"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with handling_interrupts():
            return COMMANDS[args.command](args)
    except SceneError as exc:
        print(f"warp-rbc: error: {exc}", file=sys.stderr)
        return 2
    except InstabilityError as exc:
        print(f"warp-rbc: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as exc:
        how = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"warp-rbc: {how}; the files written so far are complete and agree (summary.json: \"partial\": true)",
              file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except OSError as exc:
        print(_output_error(exc), file=sys.stderr)
        return 4


if __name__ == "__main__":
    sys.exit(main())
