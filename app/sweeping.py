"""`flexarm sweep`: the values to vary as the command line gives them, the executor the runs
go to (local processes or a Dask cluster), and what a sweep writes (CSV, JSON and its trade-off
figure, app/sweep_figure.py).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Executor, Future
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

import numpy as np

import flexarm_core as fc
from flexarm_core.config import allowed_text, check_value, element_metadata, field_metadata, shown
from flexarm_core.sweeps import local_executor

from .sweep_figure import tradeoff_svg

MAX_COUNT = 10_000  # values in one START:STOP:COUNT range
MAX_RUNS = 100_000  # runs in one sweep
MAX_WORKERS = 1024  # local worker processes
CONNECT_TIMEOUT_S = 10.0  # to reach a Dask scheduler and have its answer


class SweepArgumentError(ValueError):
    """A --vary, --workers or --scheduler argument that cannot be used (exit 2)."""


def parse_count(text: str, what: str, lo: int, hi: int) -> int:
    """The whole number `text` writes, in [lo, hi]; SweepArgumentError "{what} must be in [lo,
    hi], ..." otherwise (text of over 4300 digits too, which int() refuses to read)."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not lo <= value <= hi:
        raise SweepArgumentError(f"{what} must be in [{lo}, {hi}] (a whole number), got "
                                 f"{shown(text)}")
    return value


def parse_number(text: str, path: str, meta: Mapping[str, Any]) -> float | int:
    """A value of --vary PATH as written: an integer for an integer field, a number for any
    other, within the field's range (so a range between two of them cannot overflow)."""
    integer = "int" in meta
    try:
        value = int(text) if integer else float(text)  # int() refuses over 4300 digits
    except ValueError:
        raise SweepArgumentError(f"--vary {path}: {shown(text)} is not "
                                 f"{'' if integer else 'a number in '}{allowed_text(meta)}"
                                 ) from None
    if not integer and not math.isfinite(value):  # "inf", or beyond a double: as written
        raise SweepArgumentError(f"--vary {path}: must be in {allowed_text(meta)}, got "
                                 f"{shown(text)}")
    try:
        check_value(path, value)
    except fc.ConfigError as exc:
        raise SweepArgumentError(f"--vary {exc}") from None
    return value


def parse_vary(argument: str) -> tuple[str, list[Any]]:
    """"maneuver.delta=0:0.3:7" (COUNT values from START to STOP) or "controller.kind=
    tracking,open-loop" (a list) -> (path, values). Values are parsed, never evaluated; a
    number (START and STOP of a range) is checked against its field's range here, a choice and
    the rules between fields when the sweep is made."""
    path, equals, spec = argument.partition("=")
    path, spec = path.strip(), spec.strip()
    if not equals or not path or not spec:
        raise SweepArgumentError(f"--vary {argument!r}: write PATH=START:STOP:COUNT or "
                                 "PATH=V1,V2,...")
    try:
        meta = field_metadata(path)
    except fc.ConfigError as exc:
        raise SweepArgumentError(f"--vary {path}: not a configuration field") from exc
    if not meta:
        raise SweepArgumentError(f"--vary {path}: not a value that can be varied")
    if (meta.get("pair") or "int_range" in meta) and not path.endswith("]"):
        raise SweepArgumentError(f"--vary {path}: a pair; vary one element of it, e.g. "
                                 f"{path}[0]")
    if "choices" in meta:
        values: list[Any] = [v.strip() for v in spec.split(",")]
        return path, values
    meta = element_metadata(meta)  # of the value varied: n_modes[i] is an integer ("int")
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise SweepArgumentError(f"--vary {path}: a range is START:STOP:COUNT, got "
                                     f"{shown(spec)}")
        start, stop = (parse_number(p, path, meta) for p in parts[:2])
        count = parse_count(parts[2], f"--vary {path}: COUNT", 1, MAX_COUNT)
        grid = np.linspace(start, stop, count)
        values = (sorted({int(v) for v in np.rint(grid)}) if "int" in meta
                  else [float(f"{v:.12g}") for v in grid])  # 0.025, not 0.024999999999999998
        return path, values
    values = [parse_number(v.strip(), path, meta) for v in spec.split(",")]
    if len(values) > MAX_COUNT:
        raise SweepArgumentError(f"--vary {path}: at most {MAX_COUNT} values")
    return path, values


def parse_all(arguments: list[str]) -> dict[str, list[Any]]:
    vary: dict[str, list[Any]] = {}
    for argument in arguments:
        path, values = parse_vary(argument)
        if path in vary:
            raise SweepArgumentError(f"--vary {path}: given twice")
        vary[path] = values
    runs = math.prod(len(v) for v in vary.values())
    if runs > MAX_RUNS:
        raise SweepArgumentError(f"--vary: {runs:,} runs; a sweep has at most {MAX_RUNS:,}")
    return vary


@contextmanager
def sweep_executor(workers: str | None, scheduler: str | None) -> Iterator[Executor]:
    """A local process pool of `workers` (as the command line writes it; default one per core),
    or the executor of the Dask cluster whose scheduler is at `scheduler` (needs `pip install
    flexarm[cluster]`)."""
    if scheduler is None:
        count = None if workers is None else parse_count(workers, "--workers", 1, MAX_WORKERS)
        executor = local_executor(count)
        try:
            yield executor
        finally:
            executor.shutdown(wait=True, cancel_futures=True)
        return
    client = connected_client(scheduler)
    try:
        yield client.get_executor()
    finally:
        client.close()


def connected_client(scheduler: str) -> Any:
    """A Dask client of the scheduler at `scheduler`, connected and answered within
    CONNECT_TIMEOUT_S, else SweepArgumentError. distributed bounds the TCP connect by its
    timeout but waits for the scheduler's first reply without one (a port that accepts and
    never answers would hang the command), so the client is made in a thread waited for here;
    one that connects too late is left to the process's exit."""
    try:
        from distributed import Client
    except ImportError:
        raise SweepArgumentError("--scheduler needs Dask: pip install 'flexarm[cluster]'") from None
    made: Future[Any] = Future()

    def connect() -> None:
        try:
            made.set_result(Client(scheduler, timeout=CONNECT_TIMEOUT_S))
        except Exception as exc:
            made.set_exception(exc)

    threading.Thread(target=connect, name="connect to the Dask scheduler", daemon=True).start()
    try:
        return made.result(timeout=CONNECT_TIMEOUT_S)
    except TimeoutError:  # the wait above or distributed's own
        raise SweepArgumentError(f"--scheduler {scheduler}: no Dask scheduler answered there "
                                 f"within {CONNECT_TIMEOUT_S:g} s") from None
    except (OSError, ValueError, ImportError) as exc:  # ImportError: the scheduler refused us
        raise SweepArgumentError(f"--scheduler {scheduler}: cannot connect ({exc})") from None


STOPPING = ("flexarm: stopping: the runs under way finish, then what finished is written "
            "(Ctrl-C again is ignored)")


@contextmanager
def later_interrupts_ignored() -> Iterator[None]:
    """Inside, the first Ctrl-C raises KeyboardInterrupt as Python's own handler does, and
    every later one is ignored until the process exits, so that what the first one starts
    (stop the sweep, write what finished, print the summary) is not cut short. Without a
    Ctrl-C the handler is put back on leaving; where Python's is not the handler (Ctrl-C
    ignored, or not the main thread) nothing changes."""
    if (signal.getsignal(signal.SIGINT) is not signal.default_int_handler
            or threading.current_thread() is not threading.main_thread()):
        yield
        return

    def first_interrupt(signum: int, frame: object) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, first_interrupt)
    try:
        yield
    finally:
        if signal.getsignal(signal.SIGINT) is first_interrupt:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def run_on_workers(runs: Callable[[Executor], Iterator[Any]], total: int, workers: str | None,
                   scheduler: str | None, quiet: bool) -> bool:
    """Iterate `runs(executor)` (a sweep's or a tune's runs, one item per finished run) on the
    executor of sweep_executor, with a progress bar of `total` runs; whether Ctrl-C stopped
    it. The first Ctrl-C (inside later_interrupts_ignored, which ignores the later ones) stops
    the runs: those under way finish, the rest are cancelled, and the caller writes what
    finished. SweepArgumentError for --workers or --scheduler."""
    interrupted = False
    try:
        with sweep_executor(workers, scheduler) as executor, progress_bar(total, quiet) as bar:
            finished = runs(executor)
            try:
                for _ in finished:
                    bar.update()
            except KeyboardInterrupt:
                interrupted = True
                bar.write(STOPPING, file=sys.stderr)  # above the bar, if there is one
            finally:
                finished.close()  # cancels the runs not started; the pool waits for the rest
    except KeyboardInterrupt:  # before the runs start or while the pool shuts down
        interrupted = True
    return interrupted


def write_json(result: fc.SweepResult, path: Path) -> None:
    """The configuration swept, the grid and every column."""
    table = {name: [v.item() if isinstance(v, np.generic) else v for v in column]
             for name, column in result.columns().items()}
    for column in table.values():  # NaN is not JSON
        column[:] = [None if isinstance(v, float) and math.isnan(v) else v for v in column]
    data = {"config": fc.config_to_dict(result.config),
            "vary": {p: list(axis) for p, axis in zip(result.paths, result.axes, strict=True)},
            "shape": list(result.shape), "columns": table}
    path.write_text(json.dumps(data, indent=1) + "\n")


def write_sweep(result: fc.SweepResult, out_dir: Path) -> list[Path]:
    """sweep.csv, sweep.json and tradeoffs.svg (for one or two varied values) in out_dir."""
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out_dir / "sweep.csv", out_dir / "sweep.json"
    result.to_csv(csv_path)
    write_json(result, json_path)
    figure = tradeoff_svg(result)
    if figure is None:
        return [csv_path, json_path]
    figure_path = out_dir / "tradeoffs.svg"
    figure_path.write_text(figure, encoding="utf-8")
    return [csv_path, json_path, figure_path]


class NoProgressBar:
    """What progress_bar gives when no bar is shown: the part of tqdm's bar used here, without
    importing tqdm (a tenth of a second)."""

    def __enter__(self) -> NoProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def update(self) -> None:
        pass

    @staticmethod
    def write(text: str, file: TextIO) -> None:
        print(text, file=file)


def progress_bar(total: int, quiet: bool) -> Any:
    """A tqdm bar on stderr; none (NoProgressBar) when stderr is not a terminal or when
    quiet."""
    if quiet or not sys.stderr.isatty():
        return NoProgressBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="run", file=sys.stderr, dynamic_ncols=True)

