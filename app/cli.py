"""The `flexarm` command: one subcommand per job.

Exit status: 0 success, 2 invalid input (the message names the field and its allowed range),
3 the reference maneuver cannot reach the target, 4 the simulation failed.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, TypeVar

import numpy as np
import tyro

import flexarm_core as fc

from .server import serve

EXIT_INVALID, EXIT_UNREACHABLE, EXIT_FAILED = 2, 3, 4
T = TypeVar("T")
Output = Annotated[Path, tyro.conf.arg(aliases=("-o",))]

CSV_COLUMNS = ("t,theta1,theta2,theta1_ref,theta2_ref,theta1_dot,theta2_dot,u1,u2,u1_ref,u2_ref,"
               "root_moment,root_moment_ref,liapunov,tip_deflection1,tip_deflection2")


def fail(status: int, message: str) -> None:
    print(f"flexarm: error: {message}", file=sys.stderr)
    raise SystemExit(status)


def resolve_config(preset: str | None, config: Path | None) -> fc.Config:
    """The configuration named by exactly one of --preset and --config; exits 2 otherwise."""
    if (preset is None) == (config is None):
        fail(EXIT_INVALID, "give exactly one of --preset NAME or --config FILE "
                           f"(presets: {', '.join(fc.preset_names())})")
    try:
        return fc.load_preset(preset) if preset is not None else fc.load_config(config)
    except fc.ConfigError as exc:
        fail(EXIT_INVALID, str(exc))
    except OSError as exc:
        fail(EXIT_INVALID, f"--config: cannot read {config}: {exc.strerror}")
    raise AssertionError  # unreachable


def run_simulation(config: fc.Config) -> fc.SimResult:
    """simulate(), with the exit statuses of this module for its errors."""
    try:
        return fc.simulate(config)
    except fc.ConfigError as exc:
        fail(EXIT_INVALID, str(exc))
    except fc.UnreachableTargetError as exc:
        fail(EXIT_UNREACHABLE, str(exc))
    except fc.SimulationError as exc:
        fail(EXIT_FAILED, str(exc))
    raise AssertionError  # unreachable


def result_table(result: fc.SimResult) -> np.ndarray:
    """The CSV columns of a result, shape (T, 16), SI units and radians."""
    r = result
    return np.column_stack([
        r.t, r.theta, r.theta_ref, r.theta_dot, r.torque, r.torque_ref, r.root_moment,
        r.root_moment_ref, r.liapunov, r.tip_deflection])


def format_metrics(m: fc.Metrics) -> str:
    def pair(values: list[float], fmt: str) -> str:
        return ", ".join(format(v, fmt) for v in values)

    settle = "not settled" if m.settling_time_s is None else f"{m.settling_time_s:.3f} s"
    lines = [
        f"maneuver time tf          {m.tf_s:.4f} s",
        f"link 1 frequencies        {pair(m.link1_frequencies_hz, '.4g')} Hz",
        f"link 2 frequencies        {pair(m.link2_frequencies_hz, '.4g')} Hz",
        f"reference ends at         {pair(m.reference_final_deg, '.4f')} deg",
        f"arm ends at               {pair(m.final_deg, '.4f')} deg",
        f"settling time (0.1 deg)   {settle}",
        f"peak torques              {pair(m.peak_torque_nm, '.4f')} N m",
        f"max tracking errors       {pair(m.max_tracking_error_deg, '.4f')} deg",
        f"max tip deflections       {pair(m.max_tip_deflection_m, '.3e')} m",
        f"residual tip deflections  {pair(m.residual_tip_deflection_m, '.3e')} m (last 1 s)",
        f"max / final U             {m.max_liapunov:.4e} / {m.final_liapunov:.4e} J",
    ]
    lines += [f"warning: {w}" for w in m.warnings]
    return "\n".join(lines)


def simulate(
    preset: str | None = None,
    config: Path | None = None,
    json_: Annotated[bool, tyro.conf.arg(name="json")] = False,
    csv: Path | None = None,
) -> None:
    """Simulate a maneuver and print its metrics.

    Args:
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration (copy a preset and edit it).
        json_: print the metrics as one JSON object.
        csv: write the time series at 1 kHz to this file.
    """
    cfg = resolve_config(preset, config)
    if csv is not None:
        cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation,
                                                                      sample_rate=1000.0))
    result = run_simulation(cfg)
    if csv is not None:
        np.savetxt(csv, result_table(result), delimiter=",", header=CSV_COLUMNS, comments="",
                   fmt="%.10g")
    if json_:
        print(json.dumps(result.metrics.to_dict()))
    else:
        print(f"{cfg.name}: {cfg.description}")
        print(format_metrics(result.metrics))


def simulate_and_write(preset: str | None, config: Path | None,
                       write: Callable[[fc.SimResult], T], cannot: str) -> T:
    """Simulate the configured maneuver and write it with `write`; exits 2, saying `cannot`,
    if the output cannot be written."""
    result = run_simulation(resolve_config(preset, config))
    try:
        return write(result)
    except OSError as exc:
        fail(EXIT_INVALID, f"--output: {cannot}: {exc.strerror}")
    raise AssertionError  # unreachable


def record(output: Output, preset: str | None = None, config: Path | None = None) -> None:
    """Simulate a maneuver and write its rerun recording (.rrd) to share or open in rerun.

    Args:
        output: the .rrd file to write.
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration.
    """
    from .rerun_log import write_recording  # rerun is imported by the commands that use it

    simulate_and_write(preset, config, lambda result: write_recording(result, output),
                       f"cannot write {output}")
    print(f"{output} ({output.stat().st_size / 1e6:.1f} MB): open it with `rerun {output}`")


def figures(output: Output, preset: str | None = None, config: Path | None = None) -> None:
    """Write PNG figures of a maneuver (joint angles, phase portraits, torques, U).

    Args:
        output: directory for the PNG files (created if missing).
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration.
    """
    from .figures import write_figures  # matplotlib is imported by the command that uses it

    paths = simulate_and_write(preset, config, lambda result: write_figures(result, output),
                               f"cannot write figures to {output}")
    for path in paths:
        print(path)


COMMANDS = {"simulate": simulate, "serve": serve, "record": record, "figures": figures}


def main(argv: list[str] | None = None) -> None:
    tyro.extras.subcommand_cli_from_dict(COMMANDS, args=argv, prog="flexarm")


if __name__ == "__main__":
    main()
