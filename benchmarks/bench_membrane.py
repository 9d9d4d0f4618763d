"""Membrane step speed: Warp kernels vs a vectorized NumPy implementation of the same step.

One step = hookean (St Venant–Kirchhoff CST) forces + conserved-volume force projection + FIRE
update + volume correction, on icosphere levels 3–6, in vertex-steps per second; then the step
inside a real run (scenes/dual_trap_dynamic.toml: hookean + bending + conserved volume + poles +
the optical load + FIRE, launches and host work included): steps × vertices / the time spent in
``Stepper.step``, wall and CPU (this process's thread), with the step replayed as one graph and
call by call; then steps and wall time to equilibrium of the fire / damped / overdamped
integrators on scenes/validate_cos2.toml.
Run: ``.venv/bin/python benchmarks/bench_membrane.py`` (writes benchmarks/results_membrane.txt);
``--in-run`` runs the in-run figure alone; ``--calls`` times each call of the run's step graph
replayed alone (µs), on the run's last state: where the step's time goes.
"""

from __future__ import annotations

import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import warp_rbc as wr
from warp_rbc.elastic import MembraneTerm
from warp_rbc.geometry import icosphere
from warp_rbc.integrate import estimate_stiffness, make_solver
from warp_rbc.model import Model, State
from warp_rbc.scene import ConstraintsSpec, MembraneSpec, VolumeSpec
from warp_rbc.coupling import Stepper
from warp_rbc.simulation import Simulation
from warp_rbc.volume import VolumeConstraint

HERE = Path(__file__).resolve().parent


class NumpyStep:
    """The same step in vectorized NumPy (float64): hookean forces, volume projection, FIRE."""

    def __init__(self, model: Model, dt: float, dt_max: float):
        self.f0, self.f1, self.f2 = (model.faces[:, k] for k in range(3))
        dm = model.arrays.face_dm_inv.numpy()
        self.d00, self.d01, self.d10, self.d11 = dm[:, 0, 0], dm[:, 0, 1], dm[:, 1, 0], dm[:, 1, 1]
        self.a0 = model.face_area0_um2
        self.mu, self.lam = model.lame_uN_per_m
        self.inv_m = 1.0 / model.mass
        self.v0 = model.volume0_um3
        self.n = model.n_vertices
        self.dt, self.dt_max, self.alpha, self.npos, self.nstep = dt, dt_max, 0.25, 0, 0

    def _scatter(self, vals0, vals1, vals2):
        out = np.empty((self.n, 3))
        for c in range(3):
            out[:, c] = (np.bincount(self.f0, vals0[:, c], self.n) + np.bincount(self.f1, vals1[:, c], self.n)
                         + np.bincount(self.f2, vals2[:, c], self.n))
        return out

    def forces(self, x):
        p0, p1, p2 = x[self.f0], x[self.f1], x[self.f2]
        d1, d2 = p1 - p0, p2 - p0
        c0 = d1 * self.d00[:, None] + d2 * self.d10[:, None]
        c1 = d1 * self.d01[:, None] + d2 * self.d11[:, None]
        e00 = 0.5 * (np.einsum("ij,ij->i", c0, c0) - 1)
        e11 = 0.5 * (np.einsum("ij,ij->i", c1, c1) - 1)
        e01 = 0.5 * np.einsum("ij,ij->i", c0, c1)
        tr = e00 + e11
        s00 = self.a0 * (2 * self.mu * e00 + self.lam * tr)
        s11 = self.a0 * (2 * self.mu * e11 + self.lam * tr)
        s01 = self.a0 * (2 * self.mu * e01)
        q0 = c0 * s00[:, None] + c1 * s01[:, None]
        q1 = c0 * s01[:, None] + c1 * s11[:, None]
        gj = q0 * self.d00[:, None] + q1 * self.d01[:, None]
        gk = q0 * self.d10[:, None] + q1 * self.d11[:, None]
        return self._scatter(gj + gk, -gj, -gk)

    def volume_gradient(self, x):
        p0, p1, p2 = x[self.f0], x[self.f1], x[self.f2]
        vol = np.einsum("ij,ij->", p0, np.cross(p1, p2)) / 6.0
        return vol, self._scatter(np.cross(p1, p2) / 6, np.cross(p2, p0) / 6, np.cross(p0, p1) / 6)

    def step(self, x, v, g):
        f = self.forces(x)
        w = self.inv_m[:, None]
        f = f - (np.sum(w * g * f) / np.sum(w * g * g)) * g
        power = np.sum(f * v)
        if power > 0:
            self.npos += 1
            if self.npos > 20:
                self.dt, self.alpha = min(self.dt * 1.1, self.dt_max), self.alpha * 0.99
            v = (1 - self.alpha) * v + self.alpha * np.sqrt(np.sum(v * v) / np.sum(f * f)) * f
        else:
            self.npos = 0
            if self.nstep >= 20:
                self.dt, self.alpha = max(self.dt * 0.5, 0.02 * self.dt), 0.25
            x = x - 0.5 * self.dt * v
            v = np.zeros_like(v)
        self.nstep += 1
        v = v + self.dt * f * w
        x = x + self.dt * v
        vol, g = self.volume_gradient(x)
        gmg = np.sum(w * g * g)
        x = x - ((vol - self.v0) / gmg) * w * g
        v = v - (np.sum(g * v) / gmg) * w * g
        return x, v, g


def _time(fn, min_time=1.0, min_reps=5):
    fn()
    reps, t0 = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - t0 < min_time:
        fn()
        reps += 1
    return (time.perf_counter() - t0) / reps


def bench_step(levels=(3, 4, 5, 6)):
    rows = []
    for level in levels:
        m = Model.build(icosphere(3.554, level), MembraneSpec(model="hookean", bending_modulus_pN_um=0.0),
                        VolumeSpec(mode="conserved"), ConstraintsSpec(mode="free"))
        terms = [MembraneTerm(m, "hookean")]
        solver = make_solver(m, "fire", "auto", estimate_stiffness(m, terms, iterations=30))
        sp = Stepper(m, terms, [VolumeConstraint(m)], solver)
        rng = np.random.default_rng(0)
        x0 = m.rest_vertices_um * np.array([1.02, 1.0, 0.99]) + 1e-3 * rng.standard_normal((m.n_vertices, 3))
        st = State(m, x0)
        sp.constraints[0].refresh(st)
        n_inner = max(10, 200000 // m.n_vertices)

        def warp_steps():
            for _ in range(n_inner):
                sp.step(st)

        t_warp = _time(warp_steps) / n_inner
        ns = NumpyStep(m, solver.dt0_s, solver.dt0_s)
        state = [x0.copy(), np.zeros_like(x0), ns.volume_gradient(x0)[1]]

        def numpy_steps():
            for _ in range(max(3, n_inner // 10)):
                state[:] = ns.step(*state)

        t_np = _time(numpy_steps) / max(3, n_inner // 10)
        rows.append((level, m.n_vertices, t_warp, t_np))
    return rows


def bench_in_run(use_graphs: bool, scene: str = "dual_trap_dynamic.toml") -> dict:
    """One run of ``scene`` (no USD, no plots) with a timer around ``Stepper.step`` and
    ``Stepper._maybe_reestimate`` (the stability-limit re-estimate): wall and thread-CPU seconds."""
    sc = wr.load_scene(HERE.parent / "scenes" / scene, overrides={"output.usd": False, "output.plots": False})
    sim = Simulation(sc)
    stepper = sim.stepper
    stepper.use_graphs = use_graphs
    spent = {"step": [0.0, 0.0], "reestimate": [0.0, 0.0]}

    def timed(fn, key):
        def call(*args):
            w0, c0 = time.perf_counter(), time.thread_time()
            try:
                return fn(*args)
            finally:
                spent[key][0] += time.perf_counter() - w0
                spent[key][1] += time.thread_time() - c0
        return call

    stepper.step = timed(stepper.step, "step")
    stepper._maybe_reestimate = timed(stepper._maybe_reestimate, "reestimate")
    w0 = time.perf_counter()
    s = sim.run(quiet=True).summary
    wall = time.perf_counter() - w0
    nv = sim.model.n_vertices
    return {"graphs": use_graphs, "steps": s["steps"], "vertices": nv, "run_wall_s": wall,
            "step_wall_s": spent["step"][0], "step_cpu_s": spent["step"][1],
            "reestimate_wall_s": spent["reestimate"][0], "reestimate_cpu_s": spent["reestimate"][1],
            "major_axis_um": s["major_axis_um"], "z_extent_um": s["z_extent_um"]}


def in_run_lines(repeats: int = 2) -> list[str]:
    """The in-run figure, graphs off and on alternately (``repeats`` runs each, best kept)."""
    rows = {False: [], True: []}
    for _ in range(repeats):
        for g in (False, True):
            rows[g].append(bench_in_run(g))
    lines = ["", "The step inside a real run (scenes/dual_trap_dynamic.toml, level 4, hookean + bending + conserved",
             "volume + poles + optical load + FIRE; time inside Stepper.step, best of "
             f"{repeats}; the optics and the checks excluded):",
             f"{'step as':>14} {'steps':>6} {'wall ms/step':>13} {'cpu ms/step':>12} {'v-steps/s (wall)':>17} "
             f"{'v-steps/s (cpu)':>16} {'re-estimates s (cpu)':>21} {'major axis um':>16}"]
    for g in (False, True):
        best = min(rows[g], key=lambda r: r["step_cpu_s"])
        n, nv = best["steps"], best["vertices"]
        lines.append(f"{'one graph' if g else 'call by call':>14} {n:>6} {best['step_wall_s'] / n * 1e3:>13.3f} "
                     f"{best['step_cpu_s'] / n * 1e3:>12.3f} {n * nv / best['step_wall_s']:>17.3e} "
                     f"{n * nv / best['step_cpu_s']:>16.3e} {best['reestimate_cpu_s']:>21.3f} "
                     f"{best['major_axis_um']:>16.12f}")
    lines.append("Target: >= 1e7 vertex-steps/s in the run.")
    return lines


def call_lines(replays: int = 1000) -> list[str]:
    """Each call of the step graph of scenes/dual_trap_dynamic.toml (kernel launches and array
    clears, in order), replayed ``replays`` times alone on the run's last state (µs a call), beside
    the whole graph's replay."""
    sc = wr.load_scene(HERE.parent / "scenes" / "dual_trap_dynamic.toml",
                       overrides={"output.usd": False, "output.plots": False})
    sim = Simulation(sc)
    sim.run(quiet=True)
    (graph,) = [g for _, g in sim.stepper._graphs.values()]

    def us(call) -> float:
        call()
        t0 = time.perf_counter()
        for _ in range(replays):
            call()
        return (time.perf_counter() - t0) / replays * 1e6

    lines = ["", f"Where the step's time goes (scenes/dual_trap_dynamic.toml, level 4, {sim.model.n_edges} edges, "
             f"{sim.model.n_faces} faces; each call replayed alone, µs):"]
    total = 0.0
    for call in graph.calls:
        t = us(call)
        total += t
        name = getattr(call, "name", None) or f"clear ({len(call.__self__)})"
        lines.append(f"{name:>40} {t:>8.1f}")
    lines += [f"{'sum of the calls':>40} {total:>8.1f}", f"{'the graph replayed':>40} {us(graph):>8.1f}"]
    return lines


def bench_equilibrium():
    scene = wr.load_scene(HERE.parent / "scenes" / "validate_cos2.toml")
    rows = []
    for integrator in ("fire", "damped", "overdamped"):
        sc = wr.load_scene(HERE.parent / "scenes" / "validate_cos2.toml",
                           overrides={"solver.integrator": integrator, "solver.max_steps": 200000,
                                      "output.frame_every": 10 ** 6})
        sim = Simulation(sc)
        t0 = time.perf_counter()
        s = sim.run(quiet=True).summary
        rows.append((integrator, s["steps"], time.perf_counter() - t0, s["converged"], s["z_extent_um"],
                     s["sim_time_s"]))
    return scene, rows


def main():
    warnings.simplefilter("ignore")
    if "--in-run" in sys.argv[1:]:
        print("\n".join(in_run_lines()))
        return 0
    if "--calls" in sys.argv[1:]:
        print("\n".join(call_lines()))
        return 0
    lines = [f"warp_rbc {wr.__version__}, Python {platform.python_version()}, {platform.machine()}, CPU device "
             "(Warp kernels on one thread), float64",
             "", "One step (hookean + conserved volume + FIRE), vertex-steps per second:",
             f"{'level':>5} {'vertices':>9} {'warp ms':>9} {'numpy ms':>9} {'warp v-steps/s':>15} "
             f"{'numpy v-steps/s':>16} {'ratio':>6}"]
    for level, nv, tw, tn in bench_step():
        lines.append(f"{level:>5} {nv:>9} {tw * 1e3:>9.3f} {tn * 1e3:>9.3f} {nv / tw:>15.3e} {nv / tn:>16.3e} "
                     f"{tn / tw:>6.1f}")
    lines += ["", "Targets: >= 5e6 vertex-steps/s at level >= 4 and >= 5x NumPy."]
    lines += in_run_lines()
    lines += ["",
              "Equilibrium of scenes/validate_cos2.toml (level 4, hookean + bending, cos² load):",
              f"{'integrator':>11} {'steps':>7} {'wall s':>8} {'converged':>10} {'z extent um':>12} {'sim time s':>11}"]
    _, eq = bench_equilibrium()
    for integ, steps, wall, conv, z, simt in eq:
        lines.append(f"{integ:>11} {steps:>7} {wall:>8.2f} {str(conv):>10} {z:>12.6f} "
                     f"{'-' if simt is None else f'{simt:.4g}':>11}")
    text = "\n".join(lines) + "\n"
    print(text)
    (HERE / "results_membrane.txt").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    sys.exit(main())
