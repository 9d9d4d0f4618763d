"""Executors: how the independent runs of a sweep or of one forward pass of a fit are mapped.

``make_runner(spec)`` turns ``--executor`` into a callable ``runner(fn, items) -> list`` (results in
the order of ``items``; ``fn`` and the items must be picklable for the process and Dask runners):

- ``local:1`` — in this process, one after another;
- ``local`` / ``local:N`` — a pool of N worker processes (N defaults to ``os.cpu_count()``),
  started with the ``spawn`` context (Warp does not survive ``fork``); the pool lives as long as the
  runner, so each worker loads Warp and its kernels once and keeps its caches between calls;
- ``dask:ADDRESS`` — an existing Dask distributed scheduler (``tcp://host:8786``, or any address a
  ``distributed.Client`` accepts); needs the optional extra ``warp-rbc[cluster]``.

Runners are context managers; ``close()`` ends the pool or the client connection."""

from __future__ import annotations

import os
from typing import Any, Callable, Iterable

from .errors import SceneError

SPEC_FORMS = "local, local:N (N >= 1 worker processes), dask:ADDRESS (e.g. dask:tcp://127.0.0.1:8786)"


class Runner:
    """Base runner: maps ``fn`` over ``items`` in this process."""

    spec = "local:1"
    workers = 1

    def __call__(self, fn: Callable, items: Iterable) -> list:
        return [fn(item) for item in items]

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SequentialRunner(Runner):
    """``local:1``: in-process, sequential (kernels and caches of this process are reused)."""


def _worker_init() -> None:
    """Worker start-up: Warp initialised once, quietly (the BLAS thread cap comes with the import)."""
    import warp_rbc  # noqa: F401

    from .runtime import init_warp

    init_warp("cpu")


class ProcessPoolRunner(Runner):
    """``local:N``: a persistent pool of N spawned worker processes."""

    def __init__(self, workers: int, spec: str):
        self.workers, self.spec = workers, spec
        self._pool = None

    def _get_pool(self):
        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                             initializer=_worker_init)
        return self._pool

    def __call__(self, fn: Callable, items: Iterable) -> list:
        items = list(items)
        if len(items) <= 1:  # nothing to overlap: no need to start the pool
            return [fn(item) for item in items]
        return list(self._get_pool().map(fn, items))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskRunner(Runner):
    """``dask:ADDRESS``: submits each item as one task to an existing Dask distributed cluster."""

    def __init__(self, address: str, spec: str):
        self.address, self.spec = address, spec
        self._client = None

    def _get_client(self):
        if self._client is None:
            try:
                from distributed import Client
            except ImportError:
                raise SceneError("--executor", self.spec, "Dask distributed is not installed",
                                 "pip install 'warp-rbc[cluster]', or --executor local[:N]") from None
            try:
                self._client = Client(self.address, timeout=30, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SceneError("--executor", self.spec, f"cannot reach the Dask scheduler ({exc})",
                                 "the address of a running scheduler, e.g. dask:tcp://127.0.0.1:8786") from None
        return self._client

    @property
    def workers(self) -> int:
        info = self._get_client().scheduler_info()
        return max(sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()), 1)

    def __call__(self, fn: Callable, items: Iterable) -> list:
        items = list(items)
        client = self._get_client()
        futures = client.map(fn, items, pure=False)
        return client.gather(futures)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None


def make_runner(spec: str | None) -> Runner:
    """The runner of an ``--executor`` spec (None or "" → ``local:1``); SceneError for a bad spec."""
    text = (spec or "local:1").strip()
    kind, sep, arg = text.partition(":")
    kind = kind.strip().lower()
    if kind == "local":
        if not sep:
            n = os.cpu_count() or 1
        else:
            try:
                n = int(arg.strip())
            except ValueError:
                n = 0
            if n < 1:
                raise SceneError("--executor", text, f"bad worker count {arg!r}", SPEC_FORMS)
        return SequentialRunner() if n == 1 else ProcessPoolRunner(n, text)
    if kind == "dask":
        address = arg.strip()
        if not address:
            raise SceneError("--executor", text, "missing scheduler address", SPEC_FORMS)
        return DaskRunner(address, text)
    raise SceneError("--executor", text, f"unknown executor {kind!r}", SPEC_FORMS)


def describe(runner: Any) -> str:
    """The spec a runner was made from (for reports)."""
    return getattr(runner, "spec", "custom")
