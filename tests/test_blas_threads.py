"""The engine's host linear algebra runs on one BLAS thread unless the user chose a count, also
where NumPy was imported before warp_rbc (warp_rbc/__init__.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = ("import numpy, warp_rbc, json; from threadpoolctl import threadpool_info; "
         "print(json.dumps([i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas']))")
VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _blas_threads(**env_set):
    env = {k: v for k, v in os.environ.items() if k not in VARS}
    env.update(env_set)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def test_numpy_imported_first_still_gets_one_blas_thread():
    threads = _blas_threads()
    assert threads and all(n == 1 for n in threads)


def _cores() -> int:
    """Cores this process may run on (a BLAS caps its threads there: ``taskset`` included)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@pytest.mark.skipif(_cores() < 2, reason="one core: no thread count to choose")
def test_a_count_the_user_chose_is_kept():
    assert all(n == 2 for n in _blas_threads(OPENBLAS_NUM_THREADS="2"))
