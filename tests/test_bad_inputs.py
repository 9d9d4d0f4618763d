"""Bad input of every kind through the command line: each is refused with exit status 2, one line
on stderr naming the key (no traceback), nothing written anywhere — no partial --out folder, no
file next to it — before any work starts."""

import os
from pathlib import Path

import pytest

from warp_rbc.cli import main

GOOD = "[cell]\nmesh_level = 1\n[trap]\nrays_per_beam = 10\n[output]\nplots = false\nusd = false\n"
DATA = "separation_um,major_axis_um\n2.54,7.2\n5.07,7.4\n"


def sets(*items):
    return [a for item in items for a in ("--set", item)]


# (id, command, scene text (None: GOOD), extra arguments, text the message must contain)
CASES = [
    # values out of range or of the wrong type, via --set
    ("radius-huge", "run", None, sets("cell.radius_um=1e300"), "(--set cell.radius_um):cell.radius_um: 1e+300"),
    ("radius-tiny", "run", None, sets("cell.radius_um=1e-300"), "cell.radius_um: 1e-300 is out of range"),
    ("radius-negative", "run", None, sets("cell.radius_um=-1"), "cell.radius_um"),
    ("radius-nan", "run", None, sets("cell.radius_um=nan"), "cell.radius_um: nan is not finite"),
    ("radius-inf", "run", None, sets("cell.radius_um=inf"), "cell.radius_um: inf is not finite"),
    ("level-0", "run", None, sets("cell.mesh_level=0"), "cell.mesh_level: 0 is out of range; allowed: an integer 1..6"),
    ("level-7", "run", None, sets("cell.mesh_level=7"), "cell.mesh_level"),
    ("level-float", "run", None, sets("cell.mesh_level=2.5"), "cell.mesh_level: expected an integer"),
    ("level-bool", "run", None, sets("cell.mesh_level=true"), "cell.mesh_level: expected an integer"),
    ("shape", "run", None, sets("cell.shape=cube"), "cell.shape: unknown value 'cube'"),
    ("cell-index", "run", None, sets("cell.refractive_index=0.5"), "cell.refractive_index"),
    ("cytosol-viscosity", "run", None, sets("cell.viscosity_mPa_s=-1"), "cell.viscosity_mPa_s"),
    ("medium-index", "run", None, sets("medium.refractive_index=4"), "medium.refractive_index"),
    ("medium-viscosity", "run", None, sets("medium.viscosity_mPa_s=-0.1"), "medium.viscosity_mPa_s"),
    ("Eh-huge", "run", None, sets("membrane.Eh_uN_per_m=1e300"), "membrane.Eh_uN_per_m: 1e+300 is out of range"),
    ("Eh-zero", "run", None, sets("membrane.Eh_uN_per_m=0"), "membrane.Eh_uN_per_m"),
    ("nu-1", "run", None, sets("membrane.poisson_ratio=1.0"), "membrane.poisson_ratio"),
    ("nu-minus-1", "run", None, sets("membrane.poisson_ratio=-1"), "membrane.poisson_ratio"),
    ("nu-1.5", "run", None, sets("membrane.poisson_ratio=1.5"), "membrane.poisson_ratio"),
    ("membrane-model", "run", None, sets("membrane.model=neo"), "membrane.model: unknown value"),
    ("bending", "run", None, sets("membrane.bending_modulus_pN_um=-0.2"), "membrane.bending_modulus_pN_um"),
    ("spring-law", "run", None, sets("membrane.spring_law=fene"), "membrane.spring_law"),
    ("penalty-no-modulus", "run", None, sets("volume.mode=penalty"), "volume.bulk_modulus_Pa"),
    ("volume-mode", "run", None, sets("volume.mode=rigid"), "volume.mode"),
    ("constraints-mode", "run", None, sets("constraints.mode=pinned"), "constraints.mode"),
    ("seed-negative", "run", None, sets("trap.seed=-1", "trap.jitter=true"), "trap.seed: -1 is out of range"),
    ("seed-huge", "run", None, sets("trap.seed=9999999999"), "trap.seed"),
    ("rays-1e9", "run", None, sets("trap.rays_per_beam=1000000000"), "trap.rays_per_beam: 1000000000 is out of range"),
    ("rays-0", "run", None, sets("trap.rays_per_beam=0"), "trap.rays_per_beam"),
    ("power-negative", "run", None, sets("trap.power_mW=-5"), "trap.power_mW"),
    ("power-huge", "run", None, sets("trap.power_mW=1e9"), "trap.power_mW"),
    ("NA-above-medium", "run", None, sets("trap.NA=1.4"), "trap.NA: NA 1.4 >= medium refractive index 1.335"),
    ("NA-zero", "run", None, sets("trap.NA=0"), "trap.NA"),
    ("fill-word", "run", None, sets("trap.fill_factor=full"), "trap.fill_factor: unknown value"),
    ("fill-zero", "run", None, sets("trap.fill_factor=0"), "trap.fill_factor"),
    ("polarizations-one", "run", None, sets('trap.polarizations=["x"]'), "trap.polarizations"),
    ("polarizations-z", "run", None, sets('trap.polarizations=["x", "z"]'), "trap.polarizations"),
    ("mapping", "run", None, sets("trap.aperture_mapping=cosine"), "trap.aperture_mapping"),
    ("wavelength", "run", None, sets("trap.wavelength_nm=0"), "trap.wavelength_nm"),
    ("center-two", "run", None, sets("trap.center_um=[0, 0]"), "trap.center_um: expected three numbers"),
    ("separation", "run", None, sets("trap.separation_um=-1"), "trap.separation_um"),
    ("trap-unknown-key", "run", None, sets("trap.bogus=1"), "trap.bogus: unknown key"),
    ("beams-none", "run", None, sets("beams.5.power_mW=1"), "beams.5.power_mW: the scene has no [[beams]] entries"),
    ("timeline-none", "run", None, sets("trap.timeline.0.t_s=1"), "trap.timeline.0.t_s: the scene has no"),
    ("loads-none", "run", None, sets("loads.0.kind=point"), "loads.0.kind: the scene has no [[loads]] entries"),
    ("events-0", "run", None, sets("optics.max_events=0"), "optics.max_events"),
    ("events-100", "run", None, sets("optics.max_events=100"), "optics.max_events"),
    ("min-power-1", "run", None, sets("optics.min_power_fraction=1"), "optics.min_power_fraction"),
    ("optics-model", "run", None, sets("optics.model=mie"), "optics.model: unknown value"),
    ("wave-dynamic", "run", None, sets("optics.model=wave"), "optics.model: the wave stress"),
    ("solver-mode", "run", None, sets("solver.mode=magic"), "solver.mode"),
    ("integrator", "run", None, sets("solver.integrator=rk4"), "solver.integrator"),
    ("dt-word", "run", None, sets("solver.dt_s=soon"), "solver.dt_s: unknown value"),
    ("dt-negative", "run", None, sets("solver.dt_s=-1"), "solver.dt_s"),
    ("relaxation", "run", None, sets("solver.relaxation=2"), "solver.relaxation"),
    ("max-steps", "run", None, sets("solver.max_steps=0"), "solver.max_steps"),
    ("preset", "run", None, sets("solver.preset=ultra"), "solver.preset: unknown value"),
    ("preset-list", "run", None, sets("solver.preset=[1]"), "solver.preset: expected a string"),
    ("frame-every", "run", None, sets("output.frame_every=0"), "output.frame_every"),
    ("usd-word", "run", None, sets("output.usd=yes"), "output.usd: expected true or false"),
    ("title-number", "run", None, sets("title=3"), "title: expected a string"),
    ("set-no-equals", "run", None, ["--set", "noequals"], "--set:noequals: expected table.key=value"),
    ("set-malformed", "run", None, sets(".x=1"), ".x: malformed key"),
    ("set-below-value", "run", None, sets("trap.power_mW.x=1"), "(--set trap.power_mW.x):trap.power_mW"),
    # combinations a run cannot do
    ("floating-fire", "run", None, sets("constraints.mode=trap"), "constraints.mode: a floating cell moves"),
    ("no-drag", "run", None, sets("solver.integrator=damped", "medium.viscosity_mPa_s=0", "cell.viscosity_mPa_s=0"),
     "medium.viscosity_mPa_s: the damped integrator needs a viscous drag"),
    ("schedule-iterative", "run", GOOD + "[[trap.timeline]]\nt_s = 1.0\npower_mW = 0.0\n", sets("solver.mode=iterative"),
     "trap.timeline: a beam schedule runs in physical time"),
    ("schedule-order", "run", GOOD + "[[trap.timeline]]\nt_s = 2.0\n[[trap.timeline]]\nt_s = 1.0\n", [],
     "trap.timeline[1].t_s"),
    ("point-load", "run", GOOD + '[[loads]]\nkind = "point"\nposition_um = [0.0, 0.0, 9.0]\n', [],
     "loads[0].radius_um: no vertex within 0.5 µm"),
    ("forces-no-beams", "forces", "[cell]\nmesh_level = 1\n", [], "beams: the scene has no beams"),
    # scene and mesh files
    ("toml", "run", "[trap\n", [], "not valid TOML"),
    ("not-utf8", "run", b"title = \"\xff\xfe\"\n", [], "cannot read the file"),
    ("stl-binary", "run", '[cell]\nshape = "mesh"\nmesh_file = "noise.stl"\n', [], "noise.stl: not an STL file"),
    ("stl-missing", "run", '[cell]\nshape = "mesh"\nmesh_file = "missing.stl"\n', [], "missing.stl: file not found"),
    ("mesh-folder", "run", '[cell]\nshape = "mesh"\nmesh_file = "folder.obj"\n', [], "folder.obj: not a file"),
    ("mesh-format", "run", '[cell]\nshape = "mesh"\nmesh_file = "cell.off"\n', [], "unsupported mesh format '.off'"),
    ("mesh-none", "run", '[cell]\nshape = "mesh"\n', [], 'cell.mesh_file: shape = "mesh" needs a mesh file'),
    # options
    ("device", "run", None, ["--device", "gpu"], "--device:gpu: unknown device name"),
    ("max-nfev-0", "fit", None, ["--data", "{dir}/data.csv", "--max-nfev", "0"], "--max-nfev:0"),
    ("fit-mode-schedule", "fit", GOOD + "[[trap.timeline]]\nt_s = 1.0\n",
     sets("solver.mode=dynamic", "solver.integrator=overdamped") + ["--mode", "iterative"],
     "trap.timeline: a beam schedule runs in physical time (solver mode 'iterative'"),
    ("fit-data-missing", "fit", None, ["--data", "{dir}/nodata.csv"], "nodata.csv"),
    ("fit-param", "fit", None, ["--data", "{dir}/data.csv", "--params", "cell.nokey"], "cell.nokey"),
    ("sweep-path", "sweep", None, ["--param", "title", "--values", "../../../../../x"],
     "--values:../../../../../x: not a number"),
    ("sweep-word", "sweep", None, ["--param", "title", "--values", "../../../x"], "--values:../../../x: not a number"),
    ("sweep-value", "sweep", None, ["--param", "cell.mesh_level", "--values", "1,9"],
     "(--set cell.mesh_level):cell.mesh_level: 9 is out of range"),
    ("sweep-executor", "sweep", None, ["--param", "trap.power_mW", "--values", "1", "--executor", "mpi"],
     "--executor:mpi"),
    ("bench-set", "bench", None, sets("cell.mesh_level=9"), "cell.mesh_level"),
    # keys that had no upper bound (accepted silently before: 1e300 ran to a meaningless end)
    ("separation-1e300", "run", None, sets("trap.separation_um=1e300"), "trap.separation_um: 1e+300 is out of range"),
    ("center-1e300", "run", None, sets("trap.center_um=[1e300, 0, 0]"),
     "trap.center_um: [1e+300, 0, 0] is out of range; allowed: each coordinate within ±1000 µm"),
    ("duration-1e300", "run", None, sets("solver.duration_s=1e300"), "solver.duration_s: 1e+300 is out of range"),
    ("slow-motion-1e300", "run", None, sets("output.slow_motion=1e300"), "output.slow_motion"),
    ("force-tolerance-1e300", "run", None, sets("solver.force_tolerance=1e300"),
     "solver.force_tolerance: 1e+300 is out of range; allowed: 0 < tolerance <= 0.1"),
    ("membrane-viscosity-1e300", "run", None, sets("membrane.viscosity_pN_s_per_um=1e300"),
     "membrane.viscosity_pN_s_per_um"),
    ("medium-viscosity-1e300", "run", None, sets("medium.viscosity_mPa_s=1e300"), "medium.viscosity_mPa_s"),
    # fit data beyond the physical and resource limits (docs/scenes.md, "Limits and why")
    ("fit-data-1e300", "fit", None, ["--data", "{dir}/huge.csv"],
     "huge.csv:row 1 (line 2), column major_axis_um: 1e+300 µm is out of range"),
    ("fit-separation-1e300", "fit", None, ["--data", "{dir}/far.csv"],
     "far.csv:row 2 (line 3), column separation_um: 1e+300 µm is out of range"),
    ("fit-std-huge", "fit", None, ["--data", "{dir}/std.csv"], "std.csv:row 1 (line 2), column std_um: 5000 µm"),
    ("fit-5000-rows", "fit", None, ["--data", "{dir}/rows.csv"],
     "rows.csv:row 1001 (line 1002): 5000 data rows, more than the limit of 1000"),
    ("fit-65-separations", "fit", None, ["--data", "{dir}/seps.csv"],
     "seps.csv:column separation_um: 65 distinct separations, more than the limit of 64"),
    # output folders and runs to export
    ("out-unmakeable", "run", None, ["--out", "/proc/warp_rbc_out"],
     "--out:/proc/warp_rbc_out: cannot be made a folder"),
    ("forces-out-unmakeable", "forces", None, ["--out", "/proc/warp_rbc_out"],
     "--out:/proc/warp_rbc_out: cannot be made"),
    ("export-scene-file", "export", None, ["--format", "vtk"], "good.toml: not a run folder or a USD stage"),
    ("export-no-stage", "export", "{dir}/folder.obj", ["--format", "ply"], "folder.obj:cell.usdc: no USD stage"),
    ("export-bad-stage", "export", "{dir}/junk.usdc", ["--format", "obj"], "junk.usdc: not a readable USD stage"),
]


@pytest.fixture
def workdir(tmp_path):
    (tmp_path / "good.toml").write_text(GOOD)
    (tmp_path / "data.csv").write_text(DATA)
    (tmp_path / "noise.stl").write_bytes(bytes(range(256)) * 12)
    (tmp_path / "folder.obj").mkdir()
    (tmp_path / "cell.off").write_text("OFF\n")
    (tmp_path / "huge.csv").write_text("separation_um,major_axis_um\n2.54,1e300\n5.07,7.4\n")
    (tmp_path / "far.csv").write_text("separation_um,major_axis_um\n2.54,7.2\n1e300,7.4\n")
    (tmp_path / "std.csv").write_text("separation_um,major_axis_um,std_um\n2.54,7.2,5000\n5.07,7.4,0.05\n")
    (tmp_path / "rows.csv").write_text("separation_um,major_axis_um\n" + "5.07,7.4\n" * 5000)
    (tmp_path / "seps.csv").write_text("separation_um,major_axis_um\n" +
                                       "".join(f"{0.1 * k:.1f},7.4\n" for k in range(65)))
    (tmp_path / "junk.usdc").write_bytes(bytes(range(256)) * 4)
    return tmp_path


def tree(root: Path):
    return sorted((str(p.relative_to(root)), p.stat().st_size if p.is_file() else -1) for p in root.rglob("*"))


def test_the_table_is_large_and_its_ids_unique():
    assert len(CASES) >= 60 and len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("name, command, text, extra, expected", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_refused_with_its_key_and_nothing_written(workdir, capsys, monkeypatch, name, command, text,
                                                               extra, expected):
    monkeypatch.chdir(workdir)
    scene = workdir / "good.toml"
    if isinstance(text, str) and text.startswith("{dir}"):  # an existing path in the work folder
        scene = Path(text.format(dir=workdir))
    elif text is not None:
        scene = workdir / "scene.toml"
        scene.write_bytes(text if isinstance(text, bytes) else text.encode())
    before = tree(workdir)
    out = workdir / "out"
    args = [command, str(scene), "--out", str(out), *[a.format(dir=workdir) for a in extra]]
    if command == "fit" and "--data" not in extra:
        args += ["--data", str(workdir / "data.csv")]
    try:
        status = main(args)
    except SystemExit as exc:  # argparse's own usage errors
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert expected in err, err
    assert not out.exists() and tree(workdir) == before  # nothing written, here or in --out


@pytest.mark.parametrize("make, problem", [
    (lambda d: (d / "afile").write_text("x") and d / "afile", "is an existing file"),
    (lambda d: (d / "afile").write_text("x") and d / "afile" / "sub", "is below the file"),
])
def test_an_out_path_that_cannot_be_a_folder_is_refused(workdir, capsys, make, problem):
    out = make(workdir)
    before = tree(workdir)
    assert main(["run", str(workdir / "good.toml"), "--out", str(out)]) == 2
    assert f"--out:{out}: {problem}" in capsys.readouterr().err and tree(workdir) == before


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root may write anywhere")
def test_an_unwritable_out_folder_is_refused(workdir, capsys):
    locked = workdir / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(["run", str(workdir / "good.toml"), "--out", str(locked / "run")]) == 2
        assert "is not writable" in capsys.readouterr().err
    finally:
        locked.chmod(0o700)


def test_physical_poisson_ratios_near_one_are_accepted(workdir):
    # the 2D Poisson ratio of a membrane whose area modulus far exceeds its shear modulus tends
    # to 1 (docs/physics.md §5.1: ν = (K − μ)/(K + μ)); 0.7 and 0.99 are physical, not bad input
    from warp_rbc.scene import load_scene

    for nu in (0.7, 0.99, -0.5):
        assert load_scene(workdir / "good.toml", {"membrane.poisson_ratio": nu}, check_run=True).membrane.poisson_ratio == nu
