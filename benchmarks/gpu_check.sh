#!/usr/bin/env bash
# The GPU check (benchmarks/gpu_check.py): every kernel module on the device beside the CPU, the
# optics and main-job figures, a JSON with the card's name. Installs nothing: run it from the
# repository root in an environment where warp_rbc is installed.
#   benchmarks/gpu_check.sh [device] [out.json]      (device: cuda:0 by default; cpu to try it here)
set -euo pipefail
cd "$(dirname "$0")/.."
exec python benchmarks/gpu_check.py --device "${1:-cuda:0}" --out "${2:-gpu_check.json}" "${@:3}"
