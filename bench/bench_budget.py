# ruff: noqa: E402  (the thread counts must be set before numpy is imported)
"""The run budget's rows of the benchmark: for every combination of the real arm's switches
that flexarm_core.simulation's cost constants were calibrated on, the run's estimated time
(fc.run_budget(config).estimated_s) against the time it takes; and the time of run_budget
itself.

Each case is a preset, its modes and a combination of switches (the noise and the backlash at
about the amplitude that costs most, as the estimate assumes). Measured is the fastest of a few
fc.simulate(config), each with nothing kept from a run before (the arm's model, the
reference's plan and samples, a minimum-time maneuver) as a run of a new configuration is, in
CPU seconds of this process on one thread: the machine is shared, and the CPU time is what a
run takes with a core to itself. A case passes if the estimate is within TARGET_FACTOR of the
measured time either way; a case marked "upper bound" has a mild noise, which costs less than
the estimate assumes, and passes if the run takes at most TARGET_FACTOR times the estimate.

bench.py calls `run()`; alone (one JSON object per row):

    .venv/bin/python bench/bench_budget.py [--quick]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import time
from dataclasses import dataclass
from typing import Any

import flexarm_core as fc
from flexarm_core import minimum_time, simulation

TARGET_FACTOR = 3.0  # the estimate within this factor of the measured time
TARGET_BUDGET_S = 0.005  # fc.run_budget itself, as the explorer calls it on every change
REPEATS = 2  # runs of a case, the fastest counted ...
ONCE_S = 2.0  # ... or one, if it took longer than this

LIMITS = {"controller.torque_limit": (1.2, 0.3)}  # [N m] below the paper maneuver's peaks
BACKLASH = {"arm.elbow_backlash_deg": 3.0}
RATE_NOISE = {"controller.sensor_noise.rate_deg_s": 30.0}  # about the costliest amplitudes
ENCODER_NOISE = {"controller.sensor_noise.encoder_deg": 3.0}
ROOT_NOISE = {"controller.sensor_noise.root_moment_nm": 3.0}
DIGITAL = {"controller.sample_rate": 20_000.0, "controller.delay_samples": 0}

# name: the switches set, and whether the estimate is only an upper bound for it
SWITCHES: dict[str, tuple[dict[str, Any], bool]] = {
    "ideal arm": ({}, False),
    "damping": ({"arm.damping_ratio": (0.01, 0.02)}, False),
    "torque limits": (LIMITS, False),
    "backlash": (BACKLASH, False),
    "limits + backlash": ({**LIMITS, **BACKLASH}, False),
    "encoder noise": ({"controller.sensor_noise.encoder_deg": 0.1}, False),
    "rate noise": ({"controller.sensor_noise.rate_deg_s": 10.0}, False),
    "root-moment noise": ({"controller.sensor_noise.root_moment_nm": 0.3}, False),
    "rate noise + limits": ({**RATE_NOISE, **LIMITS}, False),
    "encoder noise + backlash": ({**ENCODER_NOISE, **BACKLASH}, False),
    "root-moment noise + limits": ({**ROOT_NOISE, **LIMITS}, False),
    "root-moment noise + backlash": ({**ROOT_NOISE, **BACKLASH}, False),
    "rate noise + limits + backlash": ({**RATE_NOISE, **LIMITS, **BACKLASH}, False),
    "mild rate noise + limits + backlash": ({"controller.sensor_noise.rate_deg_s": 0.3,
                                             **LIMITS, **BACKLASH}, True),
    "digital 20 kHz": (DIGITAL, False),
    "digital 20 kHz, a sample's delay + noise + limits + backlash": (
        {**DIGITAL, "controller.delay_samples": 1, **RATE_NOISE, **LIMITS, **BACKLASH}, False),
    "joint reference": ({"maneuver.reference": "joint"}, False),
    "minimum-time reference": ({"maneuver.reference": "minimum-time"}, False),
    "minimum-time reference, delta 0.5 s": (
        {"maneuver.reference": "minimum-time", "maneuver.delta": 0.5}, False),
}


@dataclass(frozen=True)
class Size:
    preset: str
    n_modes: tuple[int, int]
    settle: float  # [s]

    def config(self, switches: dict[str, Any]) -> fc.Config:
        return fc.replace_paths(fc.load_preset(self.preset), {
            "arm.n_modes": self.n_modes, "simulation.settle": self.settle, **switches})

    def __str__(self) -> str:
        return f"{self.preset} {self.n_modes[0]}+{self.n_modes[1]} modes, settle {self.settle:g} s"


SIZES = [Size("paper", (2, 2), 2.0), Size("paper", (2, 2), 20.0), Size("paper", (4, 4), 2.0),
         Size("paper", (6, 6), 2.0), Size("paper-lab", (2, 2), 2.0),
         Size("paper-lab", (6, 6), 2.0)]
QUICK_SIZES = [SIZES[0], SIZES[3], SIZES[4]]


def forget_runs() -> None:
    """Drop what flexarm keeps from the runs before: the next run is a new configuration's."""
    for cache in (simulation.arm_model, simulation.reused_plan, simulation.reused_reference,
                  minimum_time._planned, minimum_time._start, minimum_time._candidates_on_grid):
        cache.cache_clear()


def measured(config: fc.Config) -> tuple[list[float], list[float], str]:
    """CPU and wall-clock seconds of fc.simulate(config), each run with nothing kept from
    before, and the error it stopped with ("" if none)."""
    cpu, wall, error = [], [], ""
    for _ in range(REPEATS):
        forget_runs()
        start, start_cpu = time.perf_counter(), time.process_time()
        try:
            fc.simulate(config)
        except (fc.SimulationError, fc.UnreachableTargetError) as exc:
            error = type(exc).__name__
        cpu.append(time.process_time() - start_cpu)
        wall.append(time.perf_counter() - start)
        if cpu[-1] > ONCE_S:
            break
    return cpu, wall, error


def case_row(size: Size, name: str, switches: dict[str, Any], upper_bound: bool
             ) -> dict[str, Any]:
    config = size.config(switches)
    budget = fc.run_budget(config)
    samples, wall, error = measured(config)
    seconds = min(samples)
    ratio = budget.estimated_s / seconds
    veto = None
    if ratio > TARGET_FACTOR and not (upper_bound or error):
        veto = f"the estimate is {ratio:.1f}× the time"
    judged = ("not judged: the run stopped early, " + error if error
              else "an upper bound here" if upper_bound else "")
    return {"case": f"budget: {size}, {name}", "unit": "s", "samples": [seconds],
            "target": None if error else TARGET_FACTOR * budget.estimated_s,
            "baseline_s": budget.estimated_s, "ratio": ratio, "veto": veto,
            "note": (f"CPU time; baseline: the estimate, {budget.step_coordinates:,} "
                     f"step-coordinates at {budget.step_coordinate_s * 1e6:.3g} µs"
                     + (f" + {budget.planning_s:.3f} s planning" if budget.planning_s else "")
                     + f"; measured {seconds / budget.step_coordinates * 1e6:.3g} µs"
                     + (f" ({judged})" if judged else "")),
            "extra": {"estimated_s": budget.estimated_s, "cpu_s": samples, "wall_s": wall,
                      "step_coordinates": budget.step_coordinates,
                      "n_coords": budget.n_coords, "step_s": budget.step}}


def budget_row(repeats: int) -> dict[str, Any]:
    """fc.run_budget of the paper preset with every switch of the continuous loop on, the
    arm's model given, as the explorer asks for it on every value change."""
    name = "rate noise + limits + backlash"
    config = SIZES[0].config(SWITCHES[name][0])
    model = simulation.arm_model(config.arm)
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fc.run_budget(config, model)
        samples.append(time.perf_counter() - start)
    return {"case": f"budget: fc.run_budget() itself, paper preset, {name}", "unit": "s",
            "samples": samples, "target": TARGET_BUDGET_S,
            "note": "wall-clock, the model given (the explorer keeps it)"}


def run(quick: bool = False) -> list[dict[str, Any]]:
    """The budget rows, as dicts of bench.Row fields."""
    return [budget_row(51 if quick else 201)] + [
        case_row(size, name, switches, upper_bound)
        for size in (QUICK_SIZES if quick else SIZES)
        for name, (switches, upper_bound) in SWITCHES.items()]


if __name__ == "__main__":
    from alone import run_alone

    run_alone(__doc__, run)
