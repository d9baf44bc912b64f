"""The downloads of a tab's run: its rerun recording (with the kept runs), its time series as
CSV and its figures as a zip of PNGs, each named by the run's label; and the link to the rerun
viewer."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from html import escape

import viser

import flexarm_core as fc

from ..files import csv_bytes, figures_zip, recording_file
from ..labels import download_name
from ..runs import KeptRun
from .compare import PRESET_LABEL
from .run_queue import describe_failure


class Downloads:
    """The download buttons of one tab. It reaches the tab through `current()` (the run on
    screen, its label and the kept runs) and `tell(kind, text)`. Files are made by
    `make(function, *args)`: in the server, in a worker process (a recording or the figures
    take a second of rerun's or matplotlib's time and memory, which the server's other tabs
    are then spared); by default, here."""

    def __init__(self, gui: viser.GuiApi, client: viser.ClientHandle | viser.ViserServer,
                 current: Callable[[], tuple[fc.SimResult | None, str, Sequence[KeptRun]]],
                 tell: Callable[[str | None, str], None],
                 make: Callable[..., bytes] | None = None) -> None:
        self.client, self.current, self.tell = client, current, tell
        self.make = make or (lambda function, *args: function(*args))
        self.sending = False  # a file is being made for the tab
        self.lock = threading.Lock()
        self.recording = gui.add_button(
            "Download recording (.rrd)", icon=viser.Icon.DOWNLOAD,
            hint="The current run and the kept runs, in one file: each its own recording, to "
                 "switch between in rerun.")
        self.data = gui.add_button(
            "Download data (.csv)", icon=viser.Icon.TABLE_EXPORT,
            hint="The current run's time series, with the columns of `flexarm simulate "
                 "--csv` (SI units, radians).")
        self.figures = gui.add_button(
            "Download figures (.zip)", icon=viser.Icon.PHOTO,
            hint="The paper's Figs. 4-9 and U(t) of the current run, as `flexarm figures` "
                 "draws them (PNG, SI units).")
        self.rerun_link = gui.add_html("", visible=False)
        self.recording.on_click(lambda event: event.client is not None and self.download(
            ".rrd", "The recording was not made", recording_file, with_kept=True))
        self.data.on_click(lambda _: self.download(".csv", "The data were not written",
                                                   csv_bytes))
        self.figures.on_click(lambda _: self.download(".zip", "The figures were not drawn",
                                                      figures_zip))

    def download(self, suffix: str, failed: str, content: Callable[..., bytes],
                 with_kept: bool = False) -> None:
        """Send the tab a file of the run on screen, `content(result)` (or with its label and
        the kept runs, `content(result, label, kept)`), named by the run's preset and label
        (none for the preset itself). Clicks while one is being made are ignored (each costs
        the server the file); a failure is said in the status line."""
        result, label, kept = self.current()
        if result is None:
            return
        if label == PRESET_LABEL.format(result.config.name):
            label = None
        with self.lock:
            if self.sending:
                return
            self.sending = True
        try:
            data = self.make(content, result, label, tuple(kept)) if with_kept else self.make(
                content, result)
            self.client.send_file_download(download_name(result.config.name, label, suffix),
                                           data, save_immediately=True)
        except Exception as exc:  # a worker lost or stopped: this download only
            self.tell("error", f"{failed}: {describe_failure(exc)}")
        finally:
            self.sending = False

    def link_viewer(self, address: str) -> None:
        """Show the link to the rerun viewer at this address."""
        self.rerun_link.content = (f'<a href="{escape(address)}" target="_blank" '
                                   'rel="noopener" style="padding: 0 0.75em">Open the Rerun '
                                   "viewer (every run is a recording)</a>")
        self.rerun_link.visible = True
