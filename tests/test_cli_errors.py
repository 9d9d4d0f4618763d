"""The command line refuses a bad scene, override or option before Warp is imported: one line
naming the file and key on stderr, exit status 2, nothing written; ``--help`` and ``--version``
never import Warp; a refusal takes well under 2 s end to end; ``python -m warp_rbc`` is the CLI."""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# each CLI call runs in a fresh interpreter: main([...]) in-process, then what it imported
PROBE = """
import json, sys
from warp_rbc.cli import main
try:
    status = main(sys.argv[1:])
except SystemExit as exc:
    status = exc.code
heavy = sorted(m for m in ("warp", "trimesh", "matplotlib", "pxr", "scipy") if m in sys.modules)
print(json.dumps({"status": status, "heavy": heavy}))
"""


def probe(args, cwd):
    r = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                       timeout=120)
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


@pytest.fixture
def scenes(tmp_path):
    def write(name, text):
        p = tmp_path / name
        p.write_text(text)
        return p

    data = write("data.csv", "separation_um,major_axis_um\n2.54,7.2\n5.07,7.4\n")
    return {"bad_key": write("bad_key.toml", "[cell]\nradius = 3.0\n"),
            "floating_no_beams": write("floating.toml", '[constraints]\nmode = "trap"\n'),
            "good": write("good.toml", "[cell]\nmesh_level = 1\n[trap]\nrays_per_beam = 10\n"),
            "data": data, "dir": tmp_path}


@pytest.mark.parametrize("command", ["run", "forces", "sweep", "fit", "bench"])
def test_a_bad_key_is_refused_before_warp_loads(scenes, command):
    out = scenes["dir"] / "out"
    extra = ["--data", scenes["data"]] if command == "fit" else []
    result, err = probe([command, scenes["bad_key"], "--out", out, *extra], scenes["dir"])
    assert result == {"status": 2, "heavy": []}, err
    from dataclasses import fields

    from warp_rbc.scene import CellSpec

    allowed = ", ".join(sorted(f.name for f in fields(CellSpec)))  # the keys of [cell], from the schema
    assert err.strip() == f"warp-rbc: error: {scenes['bad_key']}:cell.radius: unknown key; allowed: {allowed}"
    assert not out.exists()


@pytest.mark.parametrize("args, key", [
    (["run", "{floating_no_beams}"], "constraints.mode"),                     # a check the simulation used to make
    (["run", "{good}", "--set", "solver.mode=iterative", "--set", "trap.timeline.0.t_s=1"], "trap.timeline"),
    (["forces", "{good}", "--set", "trap.rays_per_beam=0"], "trap.rays_per_beam"),
    (["run", "{good}", "--device", "gpu7"], "--device:gpu7"),
    (["sweep", "{good}", "--param", "cell.mesh_level", "--values", "1,9"], "cell.mesh_level"),
    (["sweep", "{good}", "--param", "solver.integrator", "--values", "fire,damped", "--set",
      "medium.viscosity_mPa_s=0", "--set", "cell.viscosity_mPa_s=0"], "medium.viscosity_mPa_s"),
    (["fit", "{good}", "--data", "{data}", "--max-nfev", "0"], "--max-nfev"),
    (["forces", "{dir}/missing.toml"], "missing.toml: file not found"),
])
def test_scene_and_option_errors_exit_2_without_warp(scenes, args, key):
    out = scenes["dir"] / "out"
    argv = [a.format(**scenes) for a in args] + ["--out", str(out)]
    result, err = probe(argv, scenes["dir"])
    assert result == {"status": 2, "heavy": []}, err
    assert len(err.strip().splitlines()) == 1 and key in err and "Traceback" not in err
    assert not out.exists()


def test_an_unusable_out_folder_is_refused(scenes):
    afile = scenes["dir"] / "afile"
    afile.write_text("x")
    for out, problem in ((afile, "is an existing file"), (afile / "below", "is below the file")):
        result, err = probe(["forces", scenes["good"], "--out", out], scenes["dir"])
        assert result["status"] == 2 and f"--out:{out}: {problem}" in err
    assert afile.read_text() == "x"


def test_help_and_version_do_not_import_warp(scenes):
    for args in (["--help"], ["--version"], ["run", "--help"], []):
        result, err = probe(args, scenes["dir"])
        assert result["heavy"] == [] and result["status"] in (0, 2), (args, err)
    r = subprocess.run([sys.executable, "-m", "warp_rbc", "--help"], capture_output=True, text=True, check=True)
    assert "dual-trap optical tweezers" in r.stdout and "exit status" in r.stdout and "docs/scenes.md" in r.stdout
    r = subprocess.run([sys.executable, "-m", "warp_rbc", "--version"], capture_output=True, text=True, check=True)
    assert r.stdout.startswith("warp-rbc ")


def test_a_bad_key_is_refused_in_under_two_seconds(scenes):
    # end to end, as a user runs it: interpreter start, imports, parse, refusal (best of three)
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "warp_rbc", "run", str(scenes["bad_key"])], capture_output=True,
                           text=True, cwd=scenes["dir"])
        walls.append(time.perf_counter() - t0)
        assert r.returncode == 2 and "cell.radius: unknown key" in r.stderr
    assert min(walls) < 2.0, walls
