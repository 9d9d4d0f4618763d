"""Typed errors raised by the library; only ``cli.py`` turns them into messages and exit codes."""


class WarpRbcError(Exception):
    """Base class of every error the library raises on purpose."""


class SceneError(WarpRbcError):
    """A scene, override or input file is invalid: ``file:table.key: problem; allowed: ...``."""

    def __init__(self, source: str, key: str, problem: str, allowed: str | None = None):
        self.source, self.key, self.problem, self.allowed = source, key, problem, allowed
        where = f"{source}:{key}" if key else source
        text = f"{where}: {problem}"
        if allowed:
            text += f"; allowed: {allowed}"
        super().__init__(text)


class MeshError(SceneError):
    """A mesh is not a closed, manifold, outward-oriented triangle surface."""


class InstabilityError(WarpRbcError):
    """A numerical blow-up (NaN, inverted triangle, runaway energy): names the step, time and cause."""

    def __init__(self, step: int, time_s: float | None, cause: str):
        self.step, self.time_s, self.cause = step, time_s, cause
        when = f"step {step}" + (f", t = {time_s:.6g} s" if time_s is not None else "")
        super().__init__(f"instability at {when}: {cause}")
