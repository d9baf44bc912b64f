"""The `flexarm` command: one subcommand per job.

Exit status (app/exits.py): 0 success, 2 invalid input (the message names the field and its
allowed range), 3 the reference maneuver cannot reach the target, 4 the simulation failed,
130 interrupted (Ctrl-C). An error is one line on stderr, never a traceback.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal, Optional, TypeVar

from .exits import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_INVALID, EXIT_UNREACHABLE, fail

try:  # Ctrl-C while these load (most of a short command's time) ends quietly, as in main()
    import tyro

    import flexarm_core as fc
    from flexarm_core.config import shown
    from flexarm_core.result import metric_rows

    from .files import reason, resolve_config, write_csv
except KeyboardInterrupt:
    raise SystemExit(EXIT_INTERRUPTED) from None

if TYPE_CHECKING:
    from .lessons import Lesson

T = TypeVar("T")
Output = Annotated[Path, tyro.conf.arg(aliases=("-o",))]
# typing.Optional rather than `X | None` for the options: tyro checks an option's default
# against a typing.Union itself, but imports typeguard for a types.UnionType (about 0.1 s of
# every command's start).
OptionalText = Optional[str]  # noqa: UP045
OptionalPath = Optional[Path]  # noqa: UP045
OptionalWhole = Optional[int]  # noqa: UP045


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


def format_metrics(m: fc.Metrics) -> str:
    """The metrics as aligned lines of text, then the warnings."""
    lines = [f"{label:<37} {value}" for label, value in metric_rows(m)]
    return "\n".join(lines + [f"warning: {w}" for w in m.warnings])


def simulate(
    preset: OptionalText = None,
    config: OptionalPath = None,
    json_: Annotated[bool, tyro.conf.arg(name="json")] = False,
    csv: OptionalPath = None,
    units: Literal["si", "paper"] = "si",
) -> None:
    """Simulate a maneuver and print its metrics.

    Args:
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration (copy a preset and edit it).
        json_: print the metrics as one JSON object; its "reference_tf_s" gives tf of
            every reference kind for this arm and maneuver (null: none reaches the target).
        csv: write the time series at 1 kHz to this file: a row of column names, a row of
            their units, then a row per sample.
        units: of the CSV: si (rad, rad/s, N m) or paper (deg, deg/s, oz-in).
    """
    cfg = resolve_config(preset, config)
    if csv is not None:
        cfg = fc.replace_path(cfg, "simulation.sample_rate", 1000.0)
    result = run_simulation(cfg)
    if csv is not None:
        try:
            write_csv(result, csv, units)
        except OSError as exc:
            fail(EXIT_INVALID, f"--csv: cannot write {csv}: {reason(exc)}")
    times = fc.reference_times(cfg)
    if json_:
        print(json.dumps({**result.metrics.to_dict(), "reference_tf_s": times}))
    else:
        print(f"{cfg.name}: {cfg.description}")
        print(format_metrics(result.metrics))
        print(f"{'tf of each reference [s]':<37} " + ", ".join(
            f"{kind} {'none to this target' if tf is None else f'{tf:.4f}'}"
            for kind, tf in times.items()))


def simulate_and_write(preset: str | None, config: Path | None,
                       write: Callable[[fc.SimResult], T], cannot: str) -> T:
    """Simulate the configured maneuver and write it with `write`; exits 2, saying `cannot`,
    if the output cannot be written."""
    result = run_simulation(resolve_config(preset, config))
    try:
        return write(result)
    except OSError as exc:
        fail(EXIT_INVALID, f"--output: {cannot}: {reason(exc)}")


def record(output: Output, preset: OptionalText = None, config: OptionalPath = None,
           vary: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()) -> None:
    """Simulate a maneuver and write its rerun recording (.rrd) to share or open in rerun.

    Args:
        output: the .rrd file to write.
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration.
        vary: PATH=V1,V2,... (or START:STOP:COUNT), repeatable: one run per combination
            (at most 5), each its own recording in the file, named by its values, as a
            download of the explorer's kept runs is.
    """
    from .recording import comparison_bytes, write_recording  # rerun: only where it is used

    if not vary:
        simulate_and_write(preset, config, lambda result: write_recording(result, output),
                           f"cannot write {output}")
    else:
        results, labels = compared_runs(resolve_config(preset, config), list(vary))
        try:
            output.write_bytes(comparison_bytes(list(zip(results, labels, strict=True))))
        except OSError as exc:
            fail(EXIT_INVALID, f"--output: cannot write {output}: {reason(exc)}")
    print(f"{output} ({output.stat().st_size / 1e6:.1f} MB): open it with `rerun {output}`")


def report(output: Output, preset: OptionalText = None, config: OptionalPath = None,
           lesson: OptionalWhole = None, step: OptionalWhole = None,
           vary: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()) -> None:
    """Simulate a maneuver and write its report: one HTML page that opens in any browser,
    offline, with the arm in 3D, the charts and tables of the explorer's results and every
    parameter.

    Args:
        output: the .html file to write.
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration.
        lesson: a lesson's number (flexarm lesson list): the report of one of its steps, with
            the lesson's text and its questions, each with an answer box (instead of --preset
            or --config).
        step: the lesson's step, from 1 (default 1).
        vary: PATH=V1,V2,... (or START:STOP:COUNT), repeatable: one run per combination
            (at most 5), the first the report's run and the others compared with it, each
            named by its values.
    """
    from .report import report_html  # viser (its 3D player): only where a report is made
    from .runs import KeptRun
    from .style import KEPT

    if lesson is None:
        if step is not None:
            fail(EXIT_INVALID, "--step: a lesson's step, given with --lesson N")
        base, step_of = resolve_config(preset, config), None
    else:
        if preset is not None or config is not None:
            fail(EXIT_INVALID, "--lesson: give no --preset or --config with it (the lesson "
                               "names its preset)")
        base, step_of = lesson_step(lesson, 1 if step is None else step)
    results, labels = compared_runs(base, list(vary)) if vary else ([run_simulation(base)],
                                                                   [None])
    kept = [KeptRun(label, result, color)
            for label, result, color in zip(labels[1:], results[1:], KEPT, strict=False)]
    page = report_html(results[0], labels[0], kept, step_of)
    try:
        output.write_text(page, encoding="utf-8")
    except OSError as exc:
        fail(EXIT_INVALID, f"--output: cannot write {output}: {reason(exc)}")
    print(f"{output} ({output.stat().st_size / 1e6:.1f} MB): open it in a web browser")


def lesson_step(number: int, step: int) -> tuple[fc.Config, tuple[Lesson, int]]:
    """The configuration of a lesson's step, and the step; exits 2 naming a lesson or a step
    that is not there."""
    from .lessons import LessonError, find_lesson, lessons

    try:
        found = find_lesson(number)
        numbers = ", ".join(str(item.number) for item in lessons())
    except LessonError as exc:
        fail(EXIT_INVALID, str(exc))
    if found is None:
        fail(EXIT_INVALID, f"--lesson: must be one of {numbers}, got {number}")
    if not 1 <= step <= len(found.steps):
        fail(EXIT_INVALID, f"--step: lesson {number} has steps 1-{len(found.steps)}, "
                           f"got {step}")
    return found.config(step), (found, step)


def check_output_dir(output: Path) -> None:
    """Exits 2 if --output names something that is not a directory (a missing one is made)."""
    if output.exists() and not output.is_dir():
        fail(EXIT_INVALID, f"--output: {output} is not a directory")


def parsed_sweep(base: fc.Config, vary: list[str]) -> fc.Sweep:
    """The study of the --vary values on `base`; exits 2 naming a bad path, range or value."""
    from .sweeping import SweepArgumentError, parse_all

    try:
        return fc.Sweep(base, parse_all(vary))
    except (SweepArgumentError, fc.ConfigError) as exc:
        fail(EXIT_INVALID, str(exc))


def compared_runs(base: fc.Config, vary: list[str]) -> tuple[list[fc.SimResult], list[str]]:
    """The runs of every combination of the --vary values (at most 1 + MAX_KEPT), and their
    labels ("shaper = zv, delta = 0.2"); exits as simulate does if one fails."""
    from .runs import MAX_KEPT  # the explorer's kept runs, which a recording or report compares

    study = parsed_sweep(base, vary)
    if len(study) > 1 + MAX_KEPT:
        fail(EXIT_INVALID, f"--vary: {len(study)} runs; a recording or a report compares at most "
                           f"{1 + MAX_KEPT}")
    labels = [", ".join(f"{path.rsplit('.', 1)[-1]} = {fc.get_path(c, path)}"
                        for path in study.paths) for c in study.configs]
    return [run_simulation(c) for c in study.configs], labels


def figures(output: Output, preset: OptionalText = None, config: OptionalPath = None,
            units: Literal["si", "paper"] = "si") -> None:
    """Write the paper's Figs. 4-9 of a maneuver (joint angles, phase portraits, torques;
    solid the flexible arm, dashed the reference) and U(t), one PNG each.

    Args:
        output: directory for the PNG files (created if missing).
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration.
        units: si (rad, rad/s, N m) or paper (deg, deg/s, oz-in, gains in oz-in/rad).
    """
    from .figures import write_figures  # matplotlib is imported by the command that uses it

    check_output_dir(output)
    paths = simulate_and_write(preset, config,
                               lambda result: write_figures(result, output, units),
                               f"cannot write figures to {output}")
    for path in paths:
        print(path)


def sweep(
    output: Output,
    vary: Annotated[list[str], tyro.conf.UseAppendAction],
    preset: OptionalText = None,
    config: OptionalPath = None,
    workers: Annotated[OptionalText, tyro.conf.arg(metavar="N")] = None,
    scheduler: OptionalText = None,
    quiet: bool = False,
) -> None:
    """Simulate every combination of some values (a grid) and write sweep.csv, sweep.json and
    a trade-off figure (tradeoffs.svg, for one or two varied values).

    Args:
        output: directory for the files (created if missing).
        vary: PATH=START:STOP:COUNT (COUNT values from START to STOP) or PATH=V1,V2,...;
            repeat --vary for a grid, e.g. --vary maneuver.delta=0:0.3:7
            --vary controller.g13=-0.5,-0.25,0.
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration.
        workers: local worker processes, 1 to 1024 (default: one per core).
        scheduler: run on this Dask distributed cluster instead, e.g. tcp://HOST:8786
            (needs pip install 'flexarm[cluster]').
        quiet: no progress bar (there is none either when stderr is not a terminal).
    """
    from .sweeping import (  # tqdm is imported by the command that uses it
        SweepArgumentError,
        later_interrupts_ignored,
        run_on_workers,
        write_sweep,
    )

    base = resolve_config(preset, config)
    check_output_dir(output)
    study = parsed_sweep(base, vary)
    with later_interrupts_ignored():  # the first Ctrl-C stops the sweep; what it keeps is written
        try:
            interrupted = run_on_workers(study.run, len(study), workers, scheduler, quiet)
        except SweepArgumentError as exc:
            fail(EXIT_INVALID, str(exc))
        result = study.result()
        try:
            paths = write_sweep(result, output)
        except OSError as exc:
            fail(EXIT_INVALID, f"--output: cannot write {output}: {reason(exc)}")
        status = list(result.status)
        failed = len(status) - status.count("ok") - status.count("not run")
        print(f"{base.name}: {status.count('ok')} of {len(status)} runs done, {failed} failed"
              + (f", {status.count('not run')} not run (stopped)" if interrupted else ""))
        for path in paths:
            print(path)
    if interrupted:
        raise SystemExit(EXIT_INTERRUPTED)


def tune(
    output: Output,
    preset: OptionalText = None,
    config: OptionalPath = None,
    vary: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = (),
    objective: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = (),
    constraint: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = (),
    budget: Annotated[str, tyro.conf.arg(metavar="N")] = "500",
    seed: Annotated[str, tyro.conf.arg(metavar="S")] = "0",
    workers: Annotated[OptionalText, tyro.conf.arg(metavar="N")] = None,
    scheduler: OptionalText = None,
    quiet: bool = False,
) -> None:
    """Search the controller's gains (or other values) for the trade-off between objectives
    (NSGA-II, needs pip install 'flexarm[tune]'), and write front.csv (the Pareto-optimal runs:
    the varied values and every metric), history.csv (every run), front.png (the front, with
    the configuration's own gains and the LQR design marked) and best-<objective>.toml (the
    front's best run in each objective, for --config).

    Args:
        output: directory for the files (created if missing).
        preset: name of a preset in assets/presets/.
        config: path of a TOML configuration.
        vary: PATH (the five gains g11, g12, g21, g22 a decade either side of their value,
            g13 over [-1, 1), any other value over its allowed range) or PATH=LO:HI;
            repeatable (default: the five gains).
        objective: a metric to minimise, as simulate --json names it with pairs split into
            _1/_2, e.g. settling_time_s, peak_torque_nm_2; repeatable (default:
            settling_time_s, residual_vibration_energy_j and peak_torque_ratio).
        constraint: METRIC<=VALUE or METRIC>=VALUE; repeatable (default:
            peak_torque_ratio<=1, both joints' peak torques within their bounds; none: no
            constraint).
        budget: runs in all, 1 to 20000.
        seed: seed of the search, 0 to 4294967295: the same seed, the same runs.
        workers: local worker processes, 1 to 1024 (default: one per core).
        scheduler: run on this Dask distributed cluster instead, e.g. tcp://HOST:8786
            (needs pip install 'flexarm[cluster]').
        quiet: no progress bar (there is none either when stderr is not a terminal).
    """
    from flexarm_core.tune import MAX_BUDGET, SEED_RANGE

    from .sweeping import SweepArgumentError, later_interrupts_ignored, parse_count, run_on_workers
    from .tuning import (
        baselines,
        objectives_given,
        parse_constraints,
        parse_variable,
        summary,
        write_tune,
    )

    base = resolve_config(preset, config)
    check_output_dir(output)
    try:
        variables = [parse_variable(base, v) for v in vary] or None
        search = fc.Tune(base, variables, objectives_given(objective),
                         parse_constraints(constraint),
                         parse_count(budget, "--budget", 1, MAX_BUDGET),
                         parse_count(seed, "--seed", *SEED_RANGE))
    except SweepArgumentError as exc:
        fail(EXIT_INVALID, str(exc))
    except fc.ConfigError as exc:  # its field: vary, objective, constraint or budget
        fail(EXIT_INVALID, f"--{exc}")
    with later_interrupts_ignored():  # the first Ctrl-C stops the tune; what it has is written
        try:
            compared = baselines(base)
            interrupted = run_on_workers(search.run, search.budget, workers, scheduler, quiet)
        except KeyboardInterrupt:  # while the baselines run
            compared, interrupted = [], True
        except SweepArgumentError as exc:
            fail(EXIT_INVALID, str(exc))
        result = search.result()
        try:
            paths = write_tune(result, compared, output)
        except OSError as exc:
            fail(EXIT_INVALID, f"--output: cannot write {output}: {reason(exc)}")
        for line in summary(result, compared):
            print(line)
        for path in paths:
            print(path)
    if interrupted:
        raise SystemExit(EXIT_INTERRUPTED)


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    preset: OptionalText = None,
    config: OptionalPath = None,
    rerun: Literal["web", "spawn", "connect", "off"] = "web",
    rerun_url: OptionalText = None,
    rerun_port: OptionalWhole = None,
    tabs_per_address: int = 8,
    allow_origin: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = (),
    hide_answers: bool = False,
    instructor_token: OptionalText = None,
) -> None:
    """Start the explorer and serve it until Ctrl-C.

    Args:
        host: address to bind; 0.0.0.0 shares the explorer with the local network (it has no
            authentication: see SECURITY.md).
        port: port to listen on.
        preset: preset every new tab starts from (a name in assets/presets/; default paper).
        config: a TOML configuration every new tab starts from instead (listed in the preset
            dropdown by its name; "Reset to preset" returns to it).
        rerun: also stream each run that stays on screen to Rerun: web (link in the GUI),
            spawn, connect, or off.
        rerun_url: Rerun gRPC address for --rerun connect.
        rerun_port: the web viewer's port for --rerun web (its data take the port after it),
            for a classroom firewall to let through; free ones by default.
        tabs_per_address: tabs served to one address at once (a student's browser; raise it
            behind a reverse proxy, where every tab comes from the proxy's address).
        allow_origin: also accept tabs of pages at this origin (repeatable), e.g. the
            https://class.example.org of a proxy in front of the explorer; by default only
            pages of the explorer's own address may open a tab.
        hide_answers: the lessons' "What you should see" stays hidden in every tab (by default
            a student may show it, once the questions are tried).
        instructor_token: the instructor secret (12-40 letters, digits, -_.~), for a lab
            computer to keep one; or set FLEXARM_INSTRUCTOR_TOKEN, which `ps` does not show.
            By default a random one, printed at the start.
    """
    from .explorer import server  # viser: imported by the one command that uses it

    server.serve(host=host, port=port, preset=preset, config=config, rerun=rerun,
                 rerun_url=rerun_url, rerun_port=rerun_port, tabs_per_address=tabs_per_address,
                 allow_origin=allow_origin, hide_answers=hide_answers,
                 instructor_token=instructor_token)


def lesson(
    action: Annotated[Literal["list", "show"], tyro.conf.Positional],
    number: Annotated[OptionalText, tyro.conf.Positional, tyro.conf.arg(metavar="[N]")] = None,
) -> None:
    """List the lessons, or print one (Markdown) to hand out or project.

    Args:
        action: list (each lesson's number and title) or show (lesson N's text).
        number: the lesson to show, e.g. 1.
    """
    from .lessons import LessonError, lessons

    try:
        shipped = lessons()
    except LessonError as exc:
        fail(EXIT_INVALID, str(exc))
    numbers = ", ".join(str(item.number) for item in shipped)
    if action == "list":
        if number is not None:
            fail(EXIT_INVALID, f"lesson list takes no lesson number, got {shown(number)}")
        for item in shipped:
            print(f"{item.number}. {item.title}")
        return
    # N as written, never read as an int (int() refuses a text of over 4300 digits): "01" is 1
    found = next((item for item in shipped
                  if number is not None and number.lstrip("0") == str(item.number)), None)
    if found is None:
        fail(EXIT_INVALID, f"lesson show N: N must be one of {numbers}"
                           + ("" if number is None else f", got {shown(number)}"))
    print(found.markdown, end="" if found.markdown.endswith("\n") else "\n")


COMMANDS = {"simulate": simulate, "sweep": sweep, "tune": tune, "serve": serve,
            "record": record, "report": report, "figures": figures, "lesson": lesson}


def main(argv: list[str] | None = None) -> None:
    """Run one command; Ctrl-C ends it quietly with status 130 (`serve` stops by itself)."""
    args = sys.argv[1:] if argv is None else argv
    try:
        if args[:1] and args[0] in COMMANDS:  # that command's parser alone: a faster start
            tyro.cli(COMMANDS[args[0]], args=args[1:], prog=f"flexarm {args[0]}")
        else:
            tyro.extras.subcommand_cli_from_dict(COMMANDS, args=args, prog="flexarm")
    except KeyboardInterrupt:
        raise SystemExit(EXIT_INTERRUPTED) from None


if __name__ == "__main__":
    main()
