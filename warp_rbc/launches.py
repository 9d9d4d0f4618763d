"""Kernel launches, counted by term: every launch of the package goes through :func:`launch` (direct)
or :func:`launch_cmd` (recorded once, replayed each step), and each is counted in every
:func:`counting_launches` block active when it runs (direct) or when it was recorded (replays).
Nothing of Warp's own is patched: launches outside these two functions are not counted.

:func:`capture` turns a list of recorded launches and array clears into one Warp graph (a CUDA
graph on a GPU, Warp's C++ replay of recorded operations on the CPU): one call from Python runs
them all, in order, with the launch counts of the launches it holds."""

from __future__ import annotations

import weakref
from collections import Counter
from contextlib import contextmanager
from typing import Callable

import warp as wp

#: the active launch counters of :func:`counting_launches` (innermost last)
_COUNTERS: list[Counter] = []


def kernel_name(kernel) -> str:
    """``<kernel file>.<kernel>``, e.g. ``bending.bending_edge_force``: the file names the term."""
    return f"{kernel.module.name.rsplit('.', 1)[-1]}.{kernel.key}"


def launch(kernel, dim: int, inputs: list, device, outputs: list | None = None) -> None:
    """``wp.launch`` of ``kernel`` over ``dim`` threads, counted under :func:`kernel_name`."""
    for counts in _COUNTERS:
        counts[kernel_name(kernel)] += 1
    wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs or [], device=device)


class RecordedLaunch:
    """A recorded Warp launch (``wp.Launch``), called to replay it; counted in the
    :func:`counting_launches` blocks active when it was recorded (``counters``)."""

    __slots__ = ("cmd", "name", "counters")

    def __init__(self, cmd, name: str, counters: tuple):
        self.cmd, self.name, self.counters = cmd, name, counters

    def __call__(self) -> None:
        for counts in self.counters:  # nested blocks all count
            counts[self.name] += 1
        self.cmd.launch()


def launch_cmd(kernel, dim: int, inputs: list, device) -> RecordedLaunch:
    """A recorded Warp launch (replayed without re-resolving the arguments), as a callable.
    Recorded inside :func:`counting_launches` blocks, each replay is counted in each of them."""
    cmd = wp.launch(kernel, dim=dim, inputs=inputs, device=device, record_cmd=True)
    return RecordedLaunch(cmd, kernel_name(kernel), tuple(_COUNTERS))


class RecordedPasses:
    """Passes (lists of recorded launches and array clears) kept per state and name, recorded by
    :meth:`run` on first use and replayed after: a replay skips the argument packing of a direct
    launch (about 140 µs for a generic kernel on the CPU). Forgotten with the state."""

    def __init__(self):
        self._by_state: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def run(self, state, name: str, record: Callable[[], list]) -> None:
        """Run the pass ``name`` on ``state``; ``record()`` gives its calls the first time."""
        passes = self._by_state.setdefault(state, {})
        calls = passes.get(name)
        if calls is None:
            calls = passes[name] = record()
        for call in calls:
            call()


#: CPU graphs (Warp's C++ replay of recorded operations) came with Warp 1.20
CPU_GRAPHS = tuple(int(p) for p in wp.__version__.split(".")[:2]) >= (1, 20)


def _is_clear(call) -> bool:
    """True for the bound ``zero_`` of a Warp array (a memset, capturable)."""
    return getattr(call, "__func__", None) is wp.array.zero_ and isinstance(getattr(call, "__self__", None), wp.array)


def capturable(calls) -> bool:
    """True when every call is a recorded launch or an array's ``zero_``: device work only,
    which a graph replays exactly (a host callable would run once, at capture)."""
    return all(isinstance(c, RecordedLaunch) or _is_clear(c) for c in calls)


def capture(calls: list, device) -> Callable[[], None] | None:
    """One Warp graph of ``calls`` (recorded launches and array clears, in order), as a callable
    that replays it and counts its launches as the calls themselves would; None when a call is
    not device work (:func:`capturable`) or the device cannot capture (CPU graphs need Warp ≥ 1.20).
    The arrays the calls hold must stay allocated: the graph keeps their addresses."""
    dev = wp.get_device(device)
    if not capturable(calls) or (dev.is_cpu and not CPU_GRAPHS):
        return None
    with wp.ScopedCapture(device=dev, force_module_load=False) as cap:
        for c in calls:
            (c.cmd.launch if isinstance(c, RecordedLaunch) else c)()
    graph = cap.graph
    tally: dict[int, tuple[Counter, Counter]] = {}
    for c in calls:
        if isinstance(c, RecordedLaunch):
            for counts in c.counters:
                tally.setdefault(id(counts), (counts, Counter()))[1][c.name] += 1
    deltas = tuple(tally.values())

    def replay() -> None:
        for counts, delta in deltas:
            counts.update(delta)
        wp.capture_launch(graph)

    replay.graph = graph  # the graph and the calls whose arrays it uses stay alive with the callable
    replay.calls = list(calls)
    return replay


@contextmanager
def counting_launches():
    """Count the package's kernel launches in the block (direct :func:`launch` calls and replays of
    the commands :func:`launch_cmd` recorded there) by :func:`kernel_name`; yields the Counter. A
    program recorded inside the block keeps counting into it when replayed later."""
    counts: Counter = Counter()
    _COUNTERS.append(counts)
    try:
        yield counts
    finally:
        _COUNTERS.remove(counts)


def launches_by_term(counts: Counter) -> dict[str, int]:
    """Launches summed by kernel file (one file per term: ``bending``, ``elastic``, ``optics``…)."""
    out: Counter = Counter()
    for name, n in counts.items():
        out[name.split(".", 1)[0]] += n
    return dict(sorted(out.items()))
