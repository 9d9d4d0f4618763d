"""Kernel launches, counted by term: every launch of the package goes through :func:`launch` (direct)
or :func:`launch_cmd` (recorded once, replayed each step), and each is counted in every
:func:`counting_launches` block active when it runs (direct) or when it was recorded (replays).
Nothing of Warp's own is patched: launches outside these two functions are not counted."""

from __future__ import annotations

from collections import Counter
from contextlib import contextmanager
from typing import Any, Callable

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


def launch_cmd(kernel, dim: int, inputs: list, device) -> Callable[[], Any]:
    """A recorded Warp launch (replayed without re-resolving the arguments), as a callable.
    Recorded inside :func:`counting_launches` blocks, each replay is counted in each of them."""
    cmd = wp.launch(kernel, dim=dim, inputs=inputs, device=device, record_cmd=True)
    if not _COUNTERS:
        return cmd.launch
    counters, name, replay = tuple(_COUNTERS), kernel_name(kernel), cmd.launch

    def counted():
        for counts in counters:  # nested blocks all count
            counts[name] += 1
        replay()

    return counted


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
