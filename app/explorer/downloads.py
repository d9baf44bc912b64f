"""The downloads of a tab's run: its rerun recording and its report page (each with the kept
runs), its time series as CSV and its figures as a zip of PNGs, each named by the run's label;
and the link to the rerun viewer."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from functools import partial
from html import escape
from typing import Any

import viser

import flexarm_core as fc

from ..files import csv_bytes, figures_zip, recording_file
from ..labels import download_name
from ..lessons import Lesson
from ..report import report_file
from ..runs import KeptRun
from ..units import SI, Units
from .compare import PRESET_LABEL
from .outbound import MAX_UNREAD_BYTES, SENT_BYTES, Connection
from .run_queue import Batch, RunQueue, describe_failure


class Downloads:
    """The download buttons of one tab. A file is made as a job of the tab's `runs` (so it
    takes turns with the tab's own runs), by `make(function, *args)` (the server's: in a worker
    process, sparing its other tabs a second of rerun's or matplotlib's time and memory), then
    sent; one at a time, the next only once the last has left for the tab (`connection`'s
    unread bytes: outbound.py). It reaches the tab through `current()` (the run on screen, its
    label and the kept runs), `lesson_step()` (the lesson and step on screen, for the report),
    `units()` (the units the files are in) and `tell(kind, text)`."""

    def __init__(self, gui: viser.GuiApi, client: viser.ClientHandle | viser.ViserServer,
                 runs: RunQueue, make: Callable[..., bytes],
                 current: Callable[[], tuple[fc.SimResult | None, str, Sequence[KeptRun]]],
                 tell: Callable[[str | None, str], None],
                 connection: Connection | None = None,
                 lesson_step: Callable[[], tuple[Lesson, int] | None] = lambda: None,
                 units: Callable[[], Units] = lambda: SI) -> None:
        self.client, self.runs, self.make = client, runs, make
        self.current, self.tell, self.connection = current, tell, connection
        self.lesson_step, self.units = lesson_step, units
        self.busy = False  # a file is being made or sent for the tab
        self.sent = 0  # the size of the last file sent [bytes]
        self.lock = threading.Lock()
        self.recording = gui.add_button(
            "Download recording (.rrd)", icon=viser.Icon.DOWNLOAD,
            hint="The current run and the kept runs, in one file: each its own recording, to "
                 "switch between in rerun.")
        self.report = gui.add_button(
            "Download report (.html)", icon=viser.Icon.FILE_TEXT,
            hint="The current run and the kept runs as one web page to open in any browser, "
                 "offline: the arm in 3D, the charts, the tables and every parameter.")
        self.data = gui.add_button(
            "Download data (.csv)", icon=viser.Icon.TABLE_EXPORT,
            hint="The current run's time series, with the columns of `flexarm simulate "
                 "--csv` and a row of their units (the Results panel's Units: SI, in radians, "
                 "or the paper's).")
        self.figures = gui.add_button(
            "Download figures (.zip)", icon=viser.Icon.PHOTO,
            hint="The paper's Figs. 4-9 and U(t) of the current run, as `flexarm figures` "
                 "draws them (PNG, in the Results panel's Units).")
        self.rerun_link = gui.add_html("", visible=False)
        self.recording.on_click(lambda event: event.client is not None and self.download(
            ".rrd", "The recording was not made", recording_file, with_kept=True))
        self.report.on_click(lambda _: self.download(
            ".html", "The report was not made", report_file, self.lesson_step(),
            self.units().name, with_kept=True))
        self.data.on_click(lambda _: self.download(".csv", "The data were not written",
                                                   csv_bytes, self.units().name))
        self.figures.on_click(lambda _: self.download(".zip", "The figures were not drawn",
                                                      figures_zip, self.units().name))

    def unread(self) -> int:
        """What the tab has yet to read of what it was sent [bytes]."""
        return 0 if self.connection is None else self.connection.unread()

    def download(self, suffix: str, failed: str, content: Callable[..., bytes], *more: object,
                 with_kept: bool = False) -> None:
        """Make a file of the run on screen, `content(result, *more)` (or with its label and
        the kept runs, `content(result, label, kept, *more)`), and send it to the tab, named by
        the run's name and label (none when the label is only the name); not while the last is
        being made or sent (each costs the server the file). A failure is said in the status
        line."""
        result, label, kept = self.current()
        if result is None:
            return
        if label in (PRESET_LABEL.format(result.config.name), result.config.name):
            label = None  # the run's name says it all ("paper preset", "lab week 3")
        with self.lock:
            left = 0 if self.busy else self.unread()
            refused = self.busy or left > SENT_BYTES
            self.busy = self.busy or not refused
        if refused:
            on_its_way = f" ({left / 1e6:.1f} MB of it still to reach this tab)" if left else ""
            self.tell("error", f"Not downloaded: the last download is still on its way"
                               f"{on_its_way}; try again once it has arrived.")
            return
        name = download_name(result.config.name, label, suffix)
        args = (result, label, tuple(kept), *more) if with_kept else (result, *more)
        self.runs.add("download", Batch([args], lambda args: self.make(content, *args),
                                        partial(self._made, name, failed)))

    def _made(self, name: str, failed: str, batch: Batch[Any, bytes], index: int,
              data: bytes | Exception) -> None:
        try:
            if not self.runs.retire("download", batch):
                return  # the tab has gone
            if isinstance(data, Exception):  # a worker lost or stopped: this download only
                self.tell("error", f"{failed}: {describe_failure(data)}")
                return
            self.client.send_file_download(name, data, save_immediately=True)
            self.sent = len(data)
        finally:
            self.busy = False

    def check_connection(self) -> None:
        """Close the tab's connection if it holds more than MAX_UNREAD_BYTES beyond the last
        file sent: the tab is not reading what it is sent (outbound.py)."""
        if self.connection is None:
            return
        left = self.unread()
        if left > MAX_UNREAD_BYTES + self.sent:
            self.connection.close(f"{left / 1e6:.0f} MB sent and not read")
        elif left <= SENT_BYTES:
            self.sent = 0

    def link_viewer(self, address: str) -> None:
        """Show the link to the rerun viewer at this address."""
        self.rerun_link.content = (f'<a href="{escape(address)}" target="_blank" '
                                   'rel="noopener" style="padding: 0 0.75em">Open the Rerun '
                                   "viewer (every run is a recording)</a>")
        self.rerun_link.visible = True
