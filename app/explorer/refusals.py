"""Values a tab sent that its controls could not take, or that set a field the instructor has
locked: screened on viser's event loop before viser takes them (inbound.screen_values asks),
the last one said in the status line."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

import flexarm_core as fc

from .controls import accepts, refusal


class RefusedValues:
    """The screen of one tab's controls and the last value it refused. The tab fills in, once
    its controls exist, `param_paths` (a parameter control's id -> its configuration path) and
    `texts` (the ids of the text boxes the configuration checks) and `labels` (the label of
    a slider shown below the box that names it, by its id); `config()` gives the
    configuration in effect, and `changed()` is called when the status line has more to say.
    The class (class_tab.py) fills in `typed_paths` (a number's text box's id -> its path) and
    `locked(path)`: whether the instructor has locked that field for this tab."""

    def __init__(self, config: Callable[[], fc.Config], changed: Callable[[], None]) -> None:
        self.config, self.changed = config, changed
        self.param_paths: dict[int, str] = {}
        self.texts: set[int] = set()
        self.labels: dict[int, str] = {}
        self.typed_paths: dict[int, str] = {}
        self.locked: Callable[[str], bool] = lambda path: False
        self.refused: tuple[viser.GuiInputHandle, Any] | None = None  # (control, value)

    def screen(self, handle: viser.GuiInputHandle, value: Any) -> bool:
        """Whether a control may take a value the tab sent: a value of the control's kind
        (`controls.accepts`: a finite number, one of its options, ...), for a parameter's
        control also beyond a slider's span (the range is the configuration's to check), and
        nothing for a field locked by the instructor. A value taken clears the notice of an
        earlier refused one."""
        taken = (accepts(handle, value, within_span=not self._checked_by_config(handle))
                 and not self._locked(handle))
        if taken and self.refused is not None:
            self.refused = None
            self.changed()
        return taken

    def refuse(self, handle: viser.GuiInputHandle, value: Any) -> None:
        """A value the control could not take (it keeps its own): the status line says so
        at the next tick of the playback clock, however many come."""
        self.refused = (handle, value)
        self.changed()

    def text(self, handle: viser.GuiInputHandle, value: Any) -> str:
        """What was wrong with a refused value: for a parameter the configuration's own message
        (naming the field and its allowed range), otherwise the control's label and range."""
        if self._locked(handle):
            path = self.param_paths.get(id(handle)) or self.typed_paths[id(handle)]
            return f"{path}: locked by the instructor (this tab keeps the class's value)"
        path = self.param_paths.get(id(handle))
        if path is not None:
            try:
                fc.replace_path(self.config(), path, value)
            except fc.ConfigError as exc:
                return str(exc)
        return refusal(handle, value, within_span=not self._checked_by_config(handle),
                       label=self.labels.get(id(handle)))

    def _locked(self, handle: viser.GuiInputHandle) -> bool:
        path = self.param_paths.get(id(handle)) or self.typed_paths.get(id(handle))
        return path is not None and self.locked(path)

    def _checked_by_config(self, handle: viser.GuiInputHandle) -> bool:
        """A parameter's control or a settings text box: the configuration checks its value."""
        return id(handle) in self.param_paths or id(handle) in self.texts
