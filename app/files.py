"""What flexarm reads and writes as files, for the command line and the explorer alike: a
configuration named by --preset or --config, a settings file a tab sends (read as --config
reads one), a run's time series as CSV (`flexarm simulate --csv`, "Download data (.csv)"), its
recording ("Download recording (.rrd)") and its figures as a zip ("Download figures (.zip)").
"""

from __future__ import annotations

import io
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

import flexarm_core as fc
from flexarm_core.config import config_text, one_line
from flexarm_core.result import SERIES_INFO

from .exits import EXIT_INVALID, fail
from .runs import KeptRun
from .units import UNITS

# The series of a result (SimResult.series) that the CSV holds, after the time t.
CSV_SERIES = ("theta1", "theta2", "theta1_ref", "theta2_ref", "theta1_dot", "theta2_dot", "u1",
              "u2", "u1_ref", "u2_ref", "root_moment", "root_moment_ref", "liapunov",
              "tip_deflection1", "tip_deflection2")
CSV_COLUMNS = ",".join(("t", *CSV_SERIES))
MAX_SOURCE_CHARS = 100  # a file name as a message quotes it


def resolve_config(preset: str | None, config: Path | None,
                   default: str | None = None) -> fc.Config:
    """The configuration named by exactly one of --preset and --config (or by neither, if
    there is a `default` preset); exits 2 otherwise, or with the loader's message."""
    if preset is None and config is None and default is not None:
        preset = default
    if (preset is None) == (config is None):
        fail(EXIT_INVALID, f"give {'at most' if default else 'exactly'} one of --preset NAME "
                           f"or --config FILE (presets: {', '.join(fc.preset_names())})")
    try:
        return fc.load_preset(preset) if preset is not None else fc.load_config(config)
    except fc.ConfigError as exc:
        fail(EXIT_INVALID, str(exc))
    except OSError as exc:
        fail(EXIT_INVALID, f"--config: cannot read {config}: {reason(exc)}")


def reason(exc: OSError) -> str:
    """Why a file could not be read or written, e.g. "No space left on device"."""
    return exc.strerror or str(exc)


def shown_source(name: str) -> str:
    """A file name sent by a tab as messages quote it (`one_line`, at most MAX_SOURCE_CHARS),
    or "the file" for none."""
    return one_line(name, MAX_SOURCE_CHARS) or "the file"


def config_from_bytes(content: bytes, source: str) -> fc.Config:
    """A configuration file's content (a settings file a tab sent), checked as
    `flexarm simulate --config` checks a file: at most MAX_CONFIG_BYTES of UTF-8 TOML, every
    value in its range. Raises ConfigError naming the field, or the file as `source`."""
    return fc.config_from_toml(config_text(content, source), source)


def csv_units(units: str = "si") -> str:
    """The CSV's second row: each column's unit, in "si" or "paper" units (app/units.py)."""
    shown = UNITS[units]
    return ",".join(("s", *(shown.of(SERIES_INFO[name].unit)[0] for name in CSV_SERIES)))


def result_table(result: fc.SimResult, units: str = "si") -> np.ndarray:
    """The CSV columns of a result (CSV_COLUMNS), shape (T, 16), in "si" (radians) or "paper"
    units."""
    series, shown = result.series(), UNITS[units]
    return np.column_stack([result.t, *(shown.of(SERIES_INFO[name].unit)[1] * series[name].values
                                        for name in CSV_SERIES)])


def write_csv(result: fc.SimResult, file: str | Path | TextIO, units: str = "si") -> None:
    """The time series of a result as CSV: a header of CSV_COLUMNS, a row of their units
    (csv_units), then a row per sample."""
    np.savetxt(file, result_table(result, units), delimiter=",", comments="",
               header=f"{CSV_COLUMNS}\n{csv_units(units)}", fmt="%.10g")


def csv_bytes(result: fc.SimResult, units: str = "si") -> bytes:
    """`write_csv` as the bytes of a file (UTF-8)."""
    text = io.StringIO()
    write_csv(result, text, units)
    return text.getvalue().encode()


def recording_file(result: fc.SimResult, label: str | None = None,
                   kept: Sequence[KeptRun] = ()) -> bytes:
    """The .rrd of a run and the runs kept beside it (recording.recording_bytes)."""
    from .recording import recording_bytes  # lazily: rerun, only where recordings are made

    return recording_bytes(result, label, kept)


def figures_zip(result: fc.SimResult, units: str = "si") -> bytes:
    """The PNGs of `flexarm figures` (figures.write_figures) in one zip file, in memory."""
    from .figures import write_figures  # lazily: matplotlib, only where figures are drawn

    with tempfile.TemporaryDirectory(prefix="flexarm-figures-") as folder:
        paths = write_figures(result, Path(folder), units)
        data = io.BytesIO()
        with zipfile.ZipFile(data, "w", zipfile.ZIP_STORED) as archive:  # PNGs are compressed
            for path in paths:
                archive.write(path, path.name)
    return data.getvalue()
