"""benchmarks/gpu_check.py stays runnable where no GPU is: its cases run on ``--device cpu``, and
the JSON it writes names the device and holds every case."""

import json
import runpy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_gpu_check_runs_on_the_cpu(tmp_path, monkeypatch):
    out = tmp_path / "gpu_check.json"
    monkeypatch.setattr(sys, "argv", ["gpu_check.py", "--device", "cpu", "--quick", "--out", str(out)])
    module = runpy.run_path(str(ROOT / "benchmarks" / "gpu_check.py"), run_name="gpu_check")
    assert module["main"]() == 0
    report = json.loads(out.read_text())
    assert report["device"] == "cpu" and report["device_name"]
    assert set(report["cases"]) == set(module["CASES"])
    for case in report["cases"].values():
        assert case["device"]["steps"] > 0 and case["max_rel_diff"] == 0.0
    assert report["pocket_trace"]["device"]["walk"] == "pockets" and report["pocket_trace"]["max_rel_diff"] == 0.0
