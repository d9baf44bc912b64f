"""What a tab is told: the status line under the title; an error also as a notification over
the 3D view, which is in view whatever the control panel is scrolled to; and, while the values
in the controls have not run, a note above the results naming the run they show."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager

import viser

from ..labels import markdown_text
from .results_text import status_html

STALE = ("**Showing the last good run: {label}.** The values in the controls have not run: "
         "see the message above.")


def status_text(refused: str | None, typed: str | None, input_error: str | None,
                notice: tuple[str, str] | None, progress: list[tuple[str, int, int]] | None,
                run_error: str | None, run_seconds: float,
                warning: str | None) -> tuple[str, str]:
    """(kind, text) of the status line, the first that applies: a value a control refused, a
    typed number refused, values that form no configuration, what a button did, the runs in
    progress (`progress`: each group's kind, runs done and runs in all; None if none run), a
    failed run, or how long the last run took (with a real-arm `warning`)."""
    if refused is not None:
        return "error", f"{refused}. The control keeps its last accepted value."
    if typed is not None:
        return "error", f"{typed}. The box shows the value in effect."
    if input_error is not None:
        return "error", (f"{input_error}. Showing the last good result; correct the value to "
                         "re-simulate.")
    if notice is not None:
        return notice
    if progress is not None:
        groups = [f"{kind}: {done} of {total} runs done" for kind, done, total in progress]
        return "running", "Running…" + (f" ({'; '.join(groups)})" if groups else "")
    if run_error is not None:
        return "error", f"{run_error} Showing the last good result."
    text = f"Simulated in {run_seconds * 1e3:.0f} ms."
    return ("ok", text) if warning is None else ("warning", f"{text} {warning}")


class StatusLine:
    """The status line of one tab, its notification and the results' note (`stale`, a
    markdown handle of the results panel, given once that exists)."""

    def __init__(self, gui: viser.GuiApi, client: viser.ClientHandle | viser.ViserServer,
                 updating: Callable[[], AbstractContextManager[None]]) -> None:
        self.client, self.updating = client, updating
        self.html = gui.add_html(status_html("running", "starting…"))
        self.stale: viser.GuiMarkdownHandle | None = None
        self.notification: viser.NotificationHandle | None = None
        self.notified = ""  # the error the notification shows

    def show(self, kind: str, text: str, stale_label: str | None = None) -> None:
        """Say `text` (kind "ok", "running", "warning" or "error"); `stale_label`, the label of
        the run on screen if the values in the controls are not those it ran with."""
        with self.updating():
            self.html.content = status_html(kind, text)
            if self.stale is not None:
                self.stale.content = ("" if stale_label is None else
                                      STALE.format(label=markdown_text(stale_label)))
            self._notify(text if kind == "error" else "")

    def _notify(self, error: str) -> None:
        """The error as the notification (a new one for a new error: the last may have been
        closed), or none."""
        if error == self.notified:
            return
        if self.notification is not None:
            self.notification.remove()
            self.notification = None
        add = getattr(self.client, "add_notification", None)  # (a tab's; not the server's)
        if error and add is not None:
            self.notification = add("Not done", error, color="red", with_close_button=True)
        self.notified = error
