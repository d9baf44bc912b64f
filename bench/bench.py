# ruff: noqa: E402  (the thread counts must be set before numpy is imported)
"""`make bench`: timing and accuracy of flexarm_core.simulate() against the speed targets in
the README, and the timings the tests leave to it: a recording's write, the playback clock's
frame rate and the run budget's time estimates (bench_budget.py).

Prints one table (each case, its median and min-max spread over repeated runs, the
straightforward baseline measured in the same run, the ratio, the accuracy figures and
PASS/FAIL against each target) and writes the same numbers, with the machine they ran on, to
bench/results.json. Everything runs on one thread (the BLAS/OpenMP thread counts are set to 1
before numpy is imported; OPENBLAS_CORETYPE and friends are left as they are).

    .venv/bin/python bench/bench.py [--quick] [--strict] [--no-explorer] [--sessions N]
                                    [--output PATH]

--quick runs fewer repeats (the baseline once; concurrent sessions for 10 s instead of 60 s,
δ changes beside a sweeping tab for 10 s instead of 30 s);
--strict exits 1 when a target is missed; --no-explorer skips the rows of bench_explorer.py
(they need Debian's chromium and Playwright); --sessions 20 adds its concurrent-sessions row
with 20 headless Chromium tabs (far more than 5 minutes on 2 cores). The concurrent-sessions
rows of bench_sessions.py (websocket clients, no browser) always run.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import contextlib
import dataclasses
import datetime
import itertools
import json
import math
import platform
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import Cython
import numpy as np
import scipy

import flexarm_core as fc
from flexarm_core import controller, simulation
from flexarm_core.model import (
    ArmModel,
    build_model,
    kinetic_energy,
    mass_matrix,
    potential_energy,
    shoulder_momentum,
)
from flexarm_core.reference import integrate_reference, plan_reference

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline import baseline_free_motion, baseline_simulate

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results.json"

# The speed targets in the README (one core, medians).
TARGET_SIM2_S = 0.004
TARGET_RATIO = 3000.0
TARGET_SIM4_S = 0.150
TARGET_REFERENCE_S = 0.001
TARGET_MINIMUM_TIME_S = 0.100  # a run at a new delta or target with the minimum-time reference
TARGET_MINIMUM_TIME_SHARE = 12.0  # ... and <= this x the same change's run with the paper's
TARGET_FIRST_RUN_S = 3.0
TARGET_ANGLE_RAD = 1e-5
TARGET_DRIFT = 1e-7
TARGET_RECORDING_S = 1.0  # the paper run's .rrd, written
TARGET_IDLE_FRAME_S = 0.050  # the playback clock with nothing to draw: 20 frames a second or more
TARGET_BUSY_FRAME_S = 1 / 29  # ... beside a busy thread: 29 frames a second, as a class's tabs
TARGET_LOADED_FRAME_S = 0.125  # ... with 40 ms to draw a frame: still 8 frames a second or more
TARGET_CLI_SHARE = 1.5  # `flexarm simulate --json` takes <= this x the numpy + scipy import

BASELINE_RTOL = 1e-8  # the straightforward simulation (bench/baseline.py)
REFERENCE_RTOL = 1e-11  # the tight-tolerance solution for the accuracy figures
FREE_MOTION_S = 5.0
CLOCK_S = 2.0  # how long the playback clock is watched, idle and loaded [s]
DRAW_S, LOADED_TABS = 0.010, 4  # the loaded clock's tabs and their time to draw a frame [s]
PLAYBACK_RATE = 300.0  # [Hz] what 30 fps playback needs at the slowest speed, 0.1x

FIRST_RUN_CODE = ("import time; t=time.perf_counter(); import flexarm_core as fc; "
                  "fc.simulate(fc.load_preset('paper')); print(time.perf_counter()-t)")
CLI_ARGS = ["simulate", "--preset", "paper", "--json"]
IMPORT_CODE = "import numpy, scipy.linalg"  # the yardstick: a numerical program's usual imports (a
# run of flexarm imports numpy alone)
SIMULATE_CODE = ("import time, flexarm_core as fc; c=fc.load_preset('paper'); "
                 "t=time.perf_counter(); fc.simulate(c); print(time.perf_counter()-t)")


@dataclasses.dataclass
class Row:
    """One line of the table; `samples` are the repeated measurements (seconds, or the figure
    itself for accuracy rows)."""

    case: str
    unit: str  # "s" for timings, else the unit of the figure ("rad", "1/s"; "1": none)
    samples: list[float]
    target: float | None  # upper bound on the median, or None (information only)
    baseline_s: float | None = None  # baseline median measured in this run
    ratio: float | None = None  # baseline / median
    ratio_target: float | None = None  # lower bound on the ratio
    note: str = ""
    error: str | None = None  # the case could not be measured
    veto: str | None = None  # a reason it fails besides its target (errors seen, memory growth)
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def median(self) -> float:
        return float(np.median(self.samples)) if self.samples else math.nan

    @property
    def passed(self) -> bool | None:
        if self.error is not None or self.veto is not None:
            return False
        if self.target is None and self.ratio_target is None:
            return None
        ok = self.target is None or self.median <= self.target
        if self.ratio_target is not None:
            ok = ok and self.ratio is not None and self.ratio >= self.ratio_target
        return bool(ok)

    def to_json(self) -> dict[str, Any]:
        s = np.array(self.samples, dtype=float)
        stats = {} if not len(s) else {
            "median": float(np.median(s)), "min": float(s.min()), "max": float(s.max()),
            "q1": float(np.percentile(s, 25)), "q3": float(np.percentile(s, 75))}
        return {"case": self.case, "unit": self.unit, "runs": len(s), **stats,
                "samples": s.tolist(), "target": self.target, "baseline_s": self.baseline_s,
                "ratio": self.ratio, "ratio_target": self.ratio_target, "pass": self.passed,
                "note": self.note, "error": self.error, "veto": self.veto, **self.extra}


def timed(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> tuple[list[float], Any]:
    """Wall-clock seconds of `repeats` calls of fn after `warmup` untimed ones, and the last
    result."""
    result = None
    for _ in range(warmup):
        result = fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        samples.append(time.perf_counter() - start)
    return samples, result


def paper(n_modes: tuple[int, int] = (2, 2)) -> fc.Config:
    cfg = fc.load_preset("paper")
    return dataclasses.replace(cfg, arm=dataclasses.replace(cfg.arm, n_modes=n_modes))


def encoder_angles(model: ArmModel, q: np.ndarray) -> np.ndarray:
    """[theta1, elbow encoder angle] (T, 2), the angles the accuracy figures compare."""
    return np.stack([q[:, 0], q @ model.encoder_row], axis=1)


# --- cases -------------------------------------------------------------------------------

def case_simulate(cfg: fc.Config, label: str, target: float | None,
                  repeats: int) -> tuple[Row, fc.SimResult]:
    samples, result = timed(lambda: fc.simulate(cfg), repeats)
    row = Row(label, "s", samples, target,
              note=f"{len(result.t)} samples, {result.t[-1]:.3f} s simulated")
    return row, result


def case_baseline(cfg: fc.Config, t_eval: np.ndarray, rtol: float, repeats: int,
                  label: str) -> tuple[Row, Any]:
    samples, result = timed(lambda: baseline_simulate(cfg, rtol=rtol, t_eval=t_eval), repeats,
                            warmup=0)
    return Row(label, "s", samples, None, note=f"DOP853 rtol {rtol:g}, {result.nfev} RHS "
                                               f"evaluations"), result


def case_reference(cfg: fc.Config, repeats: int) -> Row:
    """plan_reference + integrate_reference over the run's duration at simulate()'s step, as
    simulate() asks for it (at every step's Gauss stages, and at the steps of its output
    samples; the model is built outside the timing)."""
    model = build_model(cfg.arm)
    tf = plan_reference(model, cfg.maneuver).tf
    h, n_steps, stride = simulation.time_grid(model, tf + cfg.simulation.settle,
                                            cfg.simulation.sample_rate)

    def run() -> Any:
        return integrate_reference(model, plan_reference(model, cfg.maneuver), h, n_steps,
                                   every=stride)

    samples, _ = timed(run, repeats)
    return Row("rigid reference maneuver alone", "s", samples, TARGET_REFERENCE_S,
               note=f"plan + integrate, {n_steps} steps of {h * 1e3:g} ms (their stages, "
                    f"and one step in {stride}: the output samples')")


# What a student's changes ask: δ dragged along its slider (in its steps of 0.01 s), and the
# target's elbow angle stepped by a degree. Each is a new maneuver, planned for the first time.
DELTA_CHANGES = [round(0.10 + 0.01 * k, 2) for k in range(1, 11)] + [0.09, 0.08, 0.07, 0.06]
ELBOW_CHANGES = [31.0, 32.0, 33.0, 34.0, 35.0, 29.0, 28.0, 27.0]


def case_minimum_time_changes() -> list[Row]:
    """simulate() of the paper preset with the minimum-time reference, each run at a δ (or a
    target) not planned before in this process, against the same changes with the paper
    reference (run alternately, so both see the same machine)."""
    rows = []
    for what, path, values in (("δ", "maneuver.delta", DELTA_CHANGES),
                               ("target", "maneuver.target_deg", [
                                   (45.0, elbow) for elbow in ELBOW_CHANGES])):
        fast, paper_s = [], []
        for value in values:
            changed = fc.replace_path(paper(), path, value)
            for kind, samples in (("minimum-time", fast), ("paper", paper_s)):
                config = fc.replace_path(changed, "maneuver.reference", kind)
                start = time.perf_counter()
                fc.simulate(config)
                samples.append(time.perf_counter() - start)
        row = Row(f"a {what} change with the minimum-time reference: simulate()", "s", fast,
                  TARGET_MINIMUM_TIME_S, ratio_target=1 / TARGET_MINIMUM_TIME_SHARE)
        row.baseline_s = float(np.median(paper_s))
        row.ratio = row.baseline_s / row.median
        row.note = (f"{row.median / row.baseline_s:.1f}× the same {len(values)} changes with "
                    f"the paper reference (target ≤ {TARGET_MINIMUM_TIME_SHARE:g}×); ratio: "
                    "the paper run's time over this one's")
        rows.append(row)
    return rows


def fresh_process(code: str, env_extra: dict[str, str] | None = None) -> tuple[float, float]:
    """(seconds printed last by `code` in a new interpreter, wall seconds of that process)."""
    env = {**os.environ, **(env_extra or {})}
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", code], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    return float(out.stdout.strip().splitlines()[-1]), wall


def case_first_run(repeats: int) -> Row:
    """A fresh interpreter: import flexarm_core and simulate the paper preset. Nothing is
    compiled at run time: pip compiled the integrator when it installed flexarm."""
    runs = [fresh_process(FIRST_RUN_CODE) for _ in range(repeats)]
    return Row("first run in a fresh process", "s", [s for s, _ in runs], TARGET_FIRST_RUN_S,
               note=f"imports + simulate; whole process {np.median([w for _, w in runs]):.2f} s",
               extra={"process_wall_s": [w for _, w in runs]})


def process_seconds(command: list[str], env: dict[str, str]) -> float:
    """Wall seconds of a process from its start to its exit."""
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, check=True)
    return time.perf_counter() - start


def case_cli(repeats: int) -> Row:
    """The installed console script, `flexarm simulate --preset paper --json`, as a whole
    process against `python -c "import numpy, scipy.linalg"` alone, the two run in turn after
    one untimed run of each. Bytecode is written and read as by an installed flexarm
    (PYTHONDONTWRITEBYTECODE is dropped)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    flexarm = [str(Path(sys.executable).with_name("flexarm")), *CLI_ARGS]
    imports = [sys.executable, "-c", IMPORT_CODE]
    process_seconds(flexarm, env)
    process_seconds(imports, env)
    runs = [(process_seconds(flexarm, env), process_seconds(imports, env))
            for _ in range(repeats)]
    command_s, import_s = [c for c, _ in runs], [i for _, i in runs]
    row = Row(f"`flexarm {' '.join(CLI_ARGS)}`, whole process", "s", command_s, None,
              ratio_target=1 / TARGET_CLI_SHARE, extra={"import_samples": import_s})
    row.baseline_s = float(np.median(import_s))
    row.ratio = row.baseline_s / row.median
    row.note = (f"{row.median / row.baseline_s:.2f}× `python -c \"{IMPORT_CODE}\"` run in "
                f"turn with it (target ≤ {TARGET_CLI_SHARE:g}×); ratio: the import's time over "
                "the command's")
    return row


def case_uncompiled(compiled_s: float) -> Row:
    """The same simulate() with the integrator's source run as plain Python
    (FLEXARM_PURE_PYTHON=1): what the compiled extension earns."""
    seconds, _ = fresh_process(SIMULATE_CODE, {"FLEXARM_PURE_PYTHON": "1"})
    return Row("simulate(), 2 modes, integrator uncompiled", "s", [seconds], None,
               note=f"plain Python: {seconds / compiled_s:.0f}x the compiled median")


def case_closed_loop_poles(cfg: fc.Config, label: str) -> Row:
    """The figures integrator.py chooses its method by: the linearised closed loop at rest,
    its fastest real pole (which holds an explicit method to h < 2.8 / |pole|), its fastest
    mode and the smallest damping ratio of its modes."""
    model = build_model(cfg.arm)
    Gq, Gv = controller.feedback_matrices(model, cfg.controller)
    N = model.n_coords
    M_inv = np.linalg.inv(mass_matrix(model, np.zeros(N)))
    B = model.input_matrix
    A = np.block([[np.zeros((N, N)), np.eye(N)],
                  [-M_inv @ (model.K + B @ Gq), -M_inv @ (B @ Gv)]])
    poles = np.linalg.eigvals(A)
    fastest_real = float(poles[np.abs(poles.imag) < 1e-9].real.min())
    modes = poles[poles.imag > 1e-9]
    return Row(f"closed loop at rest, {label}: fastest real pole", "1/s", [fastest_real], None,
               note=f"explicit methods need h < {2.8 / abs(fastest_real) * 1e3:.2f} ms; modes "
                    f"up to {np.abs(modes).max():.0f} rad/s, damping ratios from "
                    f"{np.min(-modes.real / np.abs(modes)):.3f}")


def case_accuracy(label: str, model: ArmModel, q: np.ndarray, q_ref: np.ndarray,
                  note: str) -> Row:
    diff = np.abs(encoder_angles(model, q) - encoder_angles(model, q_ref)).max(axis=0)
    return Row(label, "rad", [float(diff.max())], TARGET_ANGLE_RAD, note=note,
               extra={"max_abs_diff_theta1_rad": float(diff[0]),
                      "max_abs_diff_elbow_rad": float(diff[1])})


def free_motion_state(model: ArmModel) -> tuple[np.ndarray, np.ndarray]:
    """A free-vibration test state of the size the paper maneuver reaches: elbow bent, both
    joints turning, each beam bent as by a static tip force (mass-normalised modes: a_i =
    F phi_i(l) / omega_i^2, F such that the first mode alone deflects the tip by 3 mm) and
    every mode moving (a_i' = 0.3 omega_i a_i). Much larger states leave the first-order
    model's range: its M(q) is not positive definite for every deflection."""
    N = model.n_coords
    q0, v0 = np.zeros(N), np.zeros(N)
    q0[1] = 0.5
    v0[:2] = [0.5, -0.5]
    for modes, sl in ((model.modes1, model.link1_slice), (model.modes2, model.link2_slice)):
        tip = modes.shape(modes.l)[0]
        force = 3e-3 * modes.omega[0] ** 2 / tip[0] ** 2
        q0[sl] = force * tip / modes.omega**2
        v0[sl] = 0.3 * modes.omega * q0[sl]
    return q0, v0


def drift(model: ArmModel, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """max |E(t) - E(0)| / E(0) of T + V, and the same for the shoulder angular momentum
    (relative to its initial magnitude)."""
    E = kinetic_energy(model, q, v) + potential_energy(model, q)
    p = shoulder_momentum(model, q, v)
    return (float(np.max(np.abs(E - E[0])) / E[0]),
            float(np.max(np.abs(p - p[0])) / abs(p[0])))


def case_drift(cfg: fc.Config, label: str, with_baseline: bool) -> list[Row]:
    """T+V drift in free motion with the fast integrator; with_baseline adds the baseline's
    drift at BASELINE_RTOL and the fast path's joint angles against REFERENCE_RTOL."""
    model = build_model(cfg.arm)
    q0, v0 = free_motion_state(model)
    t, q, v = simulation.open_loop_response(model, q0, v0, FREE_MOTION_S,
                                          sample_rate=cfg.simulation.sample_rate)
    e, p = drift(model, q, v)
    h = simulation.time_grid(model, FREE_MOTION_S, cfg.simulation.sample_rate)[0]
    name = f"free motion {FREE_MOTION_S:g} s, {label}"
    rows = [Row(f"T+V drift, {name}, fast", "1", [e], TARGET_DRIFT,
                note=f"Gauss-Legendre h = {h * 1e3:g} ms; shoulder momentum drift {p:.1e}",
                extra={"momentum_drift": p, "step_s": h, "energy_J": float(
                    kinetic_energy(model, q[0], v[0]) + potential_energy(model, q[0]))})]
    if not with_baseline:
        return rows
    start = time.perf_counter()
    b = baseline_free_motion(model, q0, v0, t, rtol=BASELINE_RTOL)
    seconds = time.perf_counter() - start
    eb, pb = drift(model, b.q, b.q_dot)
    rows.append(Row(f"T+V drift, {name}, baseline", "1", [eb], None,
                    note=f"DOP853 rtol {BASELINE_RTOL:g}, {seconds:.1f} s; shoulder momentum "
                         f"drift {pb:.1e}", extra={"momentum_drift": pb, "seconds": seconds}))
    tight = baseline_free_motion(model, q0, v0, t, rtol=REFERENCE_RTOL)
    diff = np.abs(encoder_angles(model, q) - encoder_angles(model, tight.q)).max(axis=0)
    rows.append(Row(f"accuracy: {name}, fast joint angles vs rtol 1e-11", "rad",
                    [float(diff.max())], None,
                    note="undamped modes: phase error accumulates (the target is for the "
                         "closed loop)",
                    extra={"max_abs_diff_theta1_rad": float(diff[0]),
                           "max_abs_diff_elbow_rad": float(diff[1])}))
    return rows


def case_recording(result: fc.SimResult, simulate_s: float, repeats: int) -> Row:
    """The run's rerun recording written to a file (app.recording.write_recording), against
    the simulate() that made the run, timed in this same benchmark."""
    from app.recording import write_recording

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper.rrd"
        samples, _ = timed(lambda: write_recording(result, path), repeats)
        size = path.stat().st_size
    median = float(np.median(samples))
    return Row("rerun recording of the paper run, written", "s", samples, TARGET_RECORDING_S,
               baseline_s=simulate_s, ratio=simulate_s / median,
               note=f"{size / 1e6:.1f} MB; baseline: the run's simulate()")


def case_report(result: fc.SimResult, simulate_s: float, repeats: int) -> list[Row]:
    """The run's report page made (app.report.report_html: its 3D scene recorded on a viser
    server of its own, its charts and tables), alone and with as many kept runs as a tab keeps
    (δ = 0 to 0.4 s), against the simulate() that made the run, timed in this same
    benchmark."""
    from app.report import report_html
    from app.runs import MAX_KEPT, KeptRun
    from app.style import KEPT

    deltas = (0.0, 0.05, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)[:MAX_KEPT]
    kept = [KeptRun(f"δ = {delta:g}", fc.simulate(fc.replace_path(result.config,
                                                                   "maneuver.delta", delta)),
                    color) for delta, color in zip(deltas, KEPT, strict=True)]
    rows = []
    for runs, label in (((), "alone"), (kept, f"with {len(kept)} kept runs")):
        samples, page = timed(lambda runs=runs: report_html(result, None, runs), repeats)
        rows.append(Row(f"report page of the paper run, {label}, made", "s", samples, None,
                        baseline_s=simulate_s, ratio=simulate_s / float(np.median(samples)),
                        note=f"{len(page.encode()) / 1e6:.1f} MB; baseline: the run's "
                             "simulate()"))
    return rows


class DrawingTab:
    """A tab on the playback clock whose frames take `draw_s` to draw; it notes when each tick
    came and adds the time it drew to `drawn` under the tick's time (one entry a round)."""

    def __init__(self, draw_s: float, drawn: dict[float, float]) -> None:
        self.draw_s = draw_s
        self.drawn = drawn
        self.ticked: list[float] = []  # when each tick came (perf_counter)

    @property
    def periods(self) -> list[float]:
        """The times between its ticks [s], the first tick's left out (it may have come in the
        middle of a round)."""
        return np.diff(self.ticked[1:]).tolist()

    def tick(self, now: float, dt: float) -> None:
        start = time.perf_counter()
        self.ticked.append(start)
        time.sleep(self.draw_s)
        self.drawn[now] = self.drawn.get(now, 0.0) + time.perf_counter() - start

    def close(self) -> None:
        pass


@contextlib.contextmanager
def python_running() -> Iterator[None]:
    """A thread running Python (holding the interpreter's lock but when made to give it up)
    while inside."""
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            sum(range(1000))

    thread = threading.Thread(target=run, name="running Python", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def case_playback_clock() -> list[Row]:
    """The explorer's playback clock (app/explorer/playback.py) for CLOCK_S with one tab that
    draws nothing, against a bare loop of FRAME_S sleeps timed just before; then for CLOCK_S
    with LOADED_TABS tabs of DRAW_S a frame: their frame period against the idle one, and the
    share of each frame's time spent drawing (at most PLAYBACK_SHARE, by design)."""
    from app.explorer.playback import FRAME_S, PLAYBACK_SHARE, PlaybackClock

    sleeps = []
    for _ in range(round(CLOCK_S / FRAME_S)):
        start = time.perf_counter()
        time.sleep(FRAME_S)
        sleeps.append(time.perf_counter() - start)
    bare = float(np.median(sleeps))
    clock = PlaybackClock()
    idle = DrawingTab(0.0, {})
    clock.add(idle)
    time.sleep(CLOCK_S)
    clock.remove(idle)
    drawn: dict[float, float] = {}
    loaded = [DrawingTab(DRAW_S, drawn) for _ in range(LOADED_TABS)]
    for tab in loaded:
        clock.add(tab)
    time.sleep(CLOCK_S)
    for tab in loaded:
        clock.remove(tab)
    busy = DrawingTab(0.0, {})
    with python_running():
        clock.add(busy)
        time.sleep(CLOCK_S)
        clock.remove(busy)
    idle_row = Row("playback clock, 1 tab drawing nothing: frame period", "s",
                   idle.periods, TARGET_IDLE_FRAME_S, baseline_s=bare,
                   note=f"{FRAME_S * 1e3:.1f} ms by design (30 frames a second); baseline: a "
                        "bare time.sleep of that")
    idle_row.ratio = bare / idle_row.median
    busy_row = Row("playback clock, 1 tab beside a thread running Python: frame period", "s",
                   busy.periods, TARGET_BUSY_FRAME_S, baseline_s=idle_row.median,
                   note="the thread holds the interpreter's lock as viser's busy event loop "
                        "does: each wake-up waits for it; baseline: the idle clock's period")
    busy_row.ratio = idle_row.median / busy_row.median
    periods = loaded[-1].periods  # each after a round that drew all four
    loaded_row = Row(f"playback clock, {len(loaded)} tabs drawing {DRAW_S * 1e3:g} ms a frame: "
                     "frame period", "s", periods, TARGET_LOADED_FRAME_S,
                     baseline_s=idle_row.median,
                     note="fewer frames, in real time; baseline: the idle clock's period")
    loaded_row.ratio = idle_row.median / loaded_row.median
    rounds = sorted(drawn)[1:]  # (the first may have drawn only some of the tabs)
    shares = [drawn[a] / (b - a) for a, b in itertools.pairwise(rounds)]
    share_row = Row(f"playback clock, {len(loaded)} tabs drawing {DRAW_S * 1e3:g} ms a frame: "
                    "share of the time drawing", "1", shares, PLAYBACK_SHARE,
                    note="the rest is left to the runs and GUI updates")
    return [idle_row, busy_row, loaded_row, share_row]


# --- output ------------------------------------------------------------------------------

def fmt(value: float | None, unit: str) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    if unit == "s":
        return f"{value * 1e3:.1f} ms" if value < 1.0 else f"{value:.2f} s"
    return f"{value:.1e}" + ("" if unit == "1" else f" {unit}")


def fmt_ratio(ratio: float | None) -> str:
    """"1154×", "1.76×": whole numbers from 100 on, three significant digits below."""
    if ratio is None:
        return "—"
    return f"{ratio:.0f}×" if ratio >= 100 else f"{ratio:.3g}×"


def fmt_target(row: Row) -> str:
    parts = []
    if row.target is not None:
        parts.append("≤ " + fmt(row.target, row.unit))
    if row.ratio_target is not None:
        parts.append(f"≥ {row.ratio_target:.3g}×")
    return ", ".join(parts) or "—"


def table(rows: list[Row]) -> str:
    head = ["case", "median", "spread (min–max)", "runs", "target", "baseline", "ratio",
            "result"]
    lines = []
    for r in rows:
        if r.error is not None:
            lines.append([r.case, "—", "—", "0", fmt_target(r), "—", "—",
                          f"FAIL (error: {r.error})"])
            continue
        spread = (f"{fmt(min(r.samples), r.unit)} – {fmt(max(r.samples), r.unit)}"
                  if len(r.samples) > 1 else "—")
        status = {True: "PASS", False: "FAIL", None: "info"}[r.passed]
        if r.veto is not None:
            status += f" ({r.veto})"
        lines.append([r.case, fmt(r.median, r.unit), spread, str(len(r.samples)),
                      fmt_target(r), fmt(r.baseline_s, "s"),
                      fmt_ratio(r.ratio),
                      status + (f"  ({r.note})" if r.note else "")])
    widths = [max(len(x[i]) for x in [head, *lines]) for i in range(len(head) - 1)]

    def join(cells: list[str]) -> str:
        return " | ".join([c.ljust(w) for c, w in zip(cells[:-1], widths, strict=True)]
                          + [cells[-1]])

    rule = "-+-".join("-" * w for w in widths) + "-+-------"
    return "\n".join([join(head), rule, *map(join, lines)])


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def git_commit() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine_info() -> dict[str, Any]:
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu": cpu_model(), "cores": os.cpu_count(), "cores_available": affinity,
        "threads": 1, "load_average": list(os.getloadavg()),
        "python": platform.python_version(), "numpy": np.__version__,
        "scipy": scipy.__version__, "cython": Cython.__version__,
        "platform": platform.platform(),
        "openblas_env": {k: v for k, v in os.environ.items() if k.startswith("OPENBLAS_")
                         and k != "OPENBLAS_NUM_THREADS"},
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "git_commit": git_commit(),
    }


def machine_line(info: dict[str, Any]) -> str:
    load = ", ".join(f"{x:.2f}" for x in info["load_average"])
    blas = "".join(f", {k}={v}" for k, v in info["openblas_env"].items())
    return (f"machine: {info['cpu']}, {info['cores']} cores, 1 thread{blas}; "
            f"python {info['python']}, numpy {info['numpy']}, scipy {info['scipy']}, "
            f"Cython {info['cython']}; load average {load} at start; {info['date']}; "
            f"commit {info['git_commit'][:12]}")


# --- main --------------------------------------------------------------------------------

def run_case(rows: list[Row], label: str, fn: Callable[[], list[Row]]) -> list[Row]:
    """Run one case and add its rows; an exception becomes a FAIL row instead of ending the
    benchmark."""
    print(f"  {label} ...", file=sys.stderr, flush=True)
    try:
        new = fn()
    except Exception as exc:  # report it and carry on with the other cases
        traceback.print_exc(file=sys.stderr)
        message = (str(exc).splitlines() or [""])[0]
        new = [Row(label, "s", [], None, error=f"{type(exc).__name__}: {message}")]
    rows.extend(new)
    return new


def explorer_rows(rows: list[Row], sessions: int, seconds: float,
                  sweep_seconds: float) -> None:
    """The explorer's latency rows from bench_explorer.py, where Chromium and Playwright are
    installed (`sweep_seconds`: how long a tab changes δ while another tab sweeps)."""
    try:
        import bench_explorer
    except ImportError as exc:
        print(f"  explorer rows skipped: {exc}", file=sys.stderr)
        return
    reason = bench_explorer.available()
    if reason is not None:
        print(f"  explorer rows skipped: {reason}", file=sys.stderr)
        return
    run_case(rows, "explorer (headless Chromium)", lambda: [
        Row(**d) for d in bench_explorer.run(sessions=sessions, seconds=seconds,
                                             sweep_seconds=sweep_seconds)])


def session_rows(rows: list[Row], seconds: float) -> None:
    """A class of websocket clients on a real `flexarm serve` (bench_sessions.py, 30 of them),
    their playback on (as a new tab starts) and then paused: the animation of 30 tabs is itself
    a load on the server."""
    import bench_sessions

    sessions = bench_sessions.SESSIONS
    for paused in (False, True):
        label = "paused" if paused else "playing"
        run_case(rows, f"explorer server, {sessions} sessions, {label}", lambda paused=paused: [
            Row(**bench_sessions.run(sessions, seconds, paused=paused))])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, baseline once")
    parser.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    parser.add_argument("--output", type=Path, default=RESULTS, help="JSON results file")
    parser.add_argument("--no-explorer", action="store_true",
                        help="skip the explorer rows (headless Chromium)")
    parser.add_argument("--sessions", type=int, default=0,
                        help="also run N concurrent explorer sessions for 60 s (the README's "
                             "case is 20; slow with software WebGL)")
    args = parser.parse_args(argv)
    reps = ({"sim2": 5, "sim4": 3, "ref": 11, "base": 1, "first": 1, "record": 3, "cli": 3}
            if args.quick else
            {"sim2": 21, "sim4": 11, "ref": 51, "base": 3, "first": 5, "record": 7, "cli": 11})

    info = machine_info()
    started = time.perf_counter()
    rows: list[Row] = []
    cfg2, cfg4 = paper((2, 2)), paper((4, 4))
    runs: dict[str, Any] = {}  # results later cases compare against
    print("flexarm benchmark; progress on stderr", file=sys.stderr)

    def sim2_case() -> list[Row]:
        row, runs["sim2"] = case_simulate(cfg2, "simulate(), paper preset, 2 modes",
                                          TARGET_SIM2_S, reps["sim2"])
        return [row]

    def baseline_case() -> list[Row]:
        row, runs["base8"] = case_baseline(cfg2, runs["sim2"].t, BASELINE_RTOL, reps["base"],
                                           f"baseline (DOP853 rtol {BASELINE_RTOL:g}), 2 modes")
        sim2_row.baseline_s = row.median
        sim2_row.ratio = row.median / sim2_row.median
        sim2_row.ratio_target = TARGET_RATIO
        return [row]

    def accuracy_case() -> list[Row]:
        sim2 = runs["sim2"]
        tight = baseline_simulate(cfg2, rtol=REFERENCE_RTOL, t_eval=sim2.t)
        out = [case_accuracy("accuracy: simulate() joint angles vs rtol 1e-11, 2 modes",
                             sim2.model, sim2.q, tight.q,
                             f"theta1 and elbow encoder on {len(sim2.t)} samples; baseline "
                             f"{tight.nfev} RHS evaluations"),
               Row("accuracy: reference arm theta_ref vs rtol 1e-11", "rad",
                   [float(np.abs(sim2.theta_ref - tight.theta_ref).max())], TARGET_ANGLE_RAD,
                   note="flexarm_core.reference vs the baseline's own Eq. 6 states")]
        if "base8" in runs:
            out.append(case_accuracy(f"accuracy: baseline rtol {BASELINE_RTOL:g} vs rtol 1e-11",
                                     sim2.model, runs["base8"].q, tight.q,
                                     "the baseline is as accurate as the fast path"))
        return out

    (sim2_row,) = run_case(rows, "simulate(), 2 modes", sim2_case)
    if "sim2" in runs:
        run_case(rows, f"baseline rtol {BASELINE_RTOL:g}", baseline_case)
    run_case(rows, "simulate(), 4 modes", lambda: [case_simulate(
        cfg4, "simulate(), paper preset, 4 modes", TARGET_SIM4_S, reps["sim4"])[0]])
    cfg300 = dataclasses.replace(
        cfg2, simulation=dataclasses.replace(cfg2.simulation, sample_rate=PLAYBACK_RATE))
    run_case(rows, "simulate(), sampled for playback only", lambda: [case_simulate(
        cfg300, f"simulate(), 2 modes, output at {PLAYBACK_RATE:g} Hz, not 1 kHz", None,
        reps["sim2"])[0]])
    run_case(rows, "rigid reference", lambda: [case_reference(cfg2, reps["ref"])])
    run_case(rows, "minimum-time changes", case_minimum_time_changes)
    if "sim2" in runs:
        run_case(rows, "simulate(), uncompiled", lambda: [case_uncompiled(sim2_row.median)])
    run_case(rows, "first run", lambda: [case_first_run(reps["first"])])
    run_case(rows, "flexarm simulate, whole process", lambda: [case_cli(reps["cli"])])
    if "sim2" in runs:
        run_case(rows, f"accuracy, baseline rtol {REFERENCE_RTOL:g}", accuracy_case)
    run_case(rows, "free motion, 2 modes", lambda: case_drift(cfg2, "2 modes", True))
    run_case(rows, "free motion, 4 modes", lambda: case_drift(cfg4, "4 modes", False))
    for cfg, label in ((cfg2, "2 modes"), (cfg4, "4 modes")):
        run_case(rows, f"closed-loop poles, {label}",
                 lambda cfg=cfg, label=label: [case_closed_loop_poles(cfg, label)])
    if "sim2" in runs:
        run_case(rows, "recording", lambda: [case_recording(runs["sim2"], sim2_row.median,
                                                            reps["record"])])
        run_case(rows, "report", lambda: case_report(runs["sim2"], sim2_row.median,
                                                     reps["record"]))
    run_case(rows, "playback clock", case_playback_clock)
    import bench_sweeps

    run_case(rows, "sweeps", lambda: [Row(**d) for d in bench_sweeps.run(args.quick)])
    import bench_budget

    run_case(rows, "run budget", lambda: [Row(**d) for d in bench_budget.run(args.quick)])
    import bench_tune

    run_case(rows, "tune", lambda: [Row(**d) for d in bench_tune.run(args.quick)])
    seconds = 60.0 if not args.quick else 10.0
    if not args.no_explorer:
        explorer_rows(rows, args.sessions, seconds, 30.0 if not args.quick else 10.0)
    else:
        print("  Chromium rows skipped (--no-explorer)", file=sys.stderr)
    session_rows(rows, seconds)
    run_case(rows, "class", lambda: [Row(**__import__("bench_class").run(30, 5))])

    print()
    print(machine_line(info))
    print(table(rows))
    judged = [r for r in rows if r.passed is not None]
    met = sum(bool(r.passed) for r in judged)
    total = time.perf_counter() - started
    print(f"{met} of {len(judged)} targets met; benchmark took {total:.0f} s")

    document = {"benchmark": "speed targets in the README", "machine": info,
                "benchmark_seconds": total,
                "settings": {"repeats": reps, "baseline_rtol": BASELINE_RTOL,
                             "reference_rtol": REFERENCE_RTOL, "free_motion_s": FREE_MOTION_S},
                "cases": [r.to_json() for r in rows]}
    tmp = args.output.with_name(args.output.name + ".tmp")
    tmp.write_text(json.dumps(document, indent=2) + "\n")
    tmp.replace(args.output)
    print(f"wrote {args.output}")
    return 1 if args.strict and met < len(judged) else 0


if __name__ == "__main__":
    raise SystemExit(main())
