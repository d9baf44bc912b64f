"""The Preset folder of a tab: the preset to start from, and the tab's configuration as a preset
file to download or upload back (checked as `flexarm simulate --config` checks a file; the
upload is gated by inbound.UploadGate)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass

import viser

import flexarm_core as fc
from flexarm_core.config import MAX_CONFIG_BYTES, TOO_LARGE, one_line

from ..files import config_from_bytes, shown_source
from ..labels import file_safe, unique_label
from .inbound import UploadGate
from .tab_callbacks import assign


def choice_label(config: fc.Config, source: str, taken: Sequence[str]) -> str:
    """How the preset dropdown lists a configuration read from a file: by its name, or if a
    choice has that name already, with the file's name too ("paper (my-arm.toml)")."""
    return (config.name if config.name not in taken
            else unique_label(f"{config.name} ({source})", taken))


def settings_file(config: fc.Config) -> tuple[str, bytes]:
    """A configuration as a preset file: its name ("my-arm.toml", by the configuration's
    name) and content, which reads back as the same configuration (checked)."""
    content = fc.config_to_toml(config).encode()
    name = f"{file_safe(config.name) or 'flexarm-settings'}.toml"
    if config_from_bytes(content, name) != config:
        raise fc.ConfigError(name, "would not read back as the same configuration")
    return name, content


@dataclass
class SettingsControls:
    """The tab's configuration as a file to download or upload."""

    name: viser.GuiTextHandle  # the name and description the downloaded file gives
    description: viser.GuiTextHandle
    download: viser.GuiButtonHandle
    upload: viser.GuiUploadButtonHandle


def add_settings_controls(gui: viser.GuiApi, config: fc.Config) -> SettingsControls:
    name = gui.add_text("Settings name", config.name,
                        hint="The name the downloaded settings file gives; the file is "
                             "named by it.")
    description = gui.add_text("Description", config.description, multiline=True,
                               hint="What the downloaded settings are for (on one line in "
                                    "the file).")
    download = gui.add_button("Download settings (.toml)", icon=viser.Icon.FILE_DOWNLOAD,
                              hint="Every value of the controls as a preset file, for "
                                   "`flexarm simulate --config` or Upload settings.")
    upload = gui.add_upload_button("Upload settings", icon=viser.Icon.FILE_UPLOAD,
                                   mime_type=".toml,application/toml,text/plain",
                                   hint=f"Load a preset file (.toml, at most "
                                        f"{MAX_CONFIG_BYTES / 1e6:g} MB), checked as `flexarm "
                                        "simulate --config` checks one, and run it.")
    return SettingsControls(name, description, download, upload)


class PresetPanel:
    """The Preset folder of one tab. Its preset dropdown offers the shipped presets and, first,
    `choices` (label -> configuration: the configuration `serve --config` starts from, the last
    settings file uploaded). It reaches the tab through `current()` (the configuration in the
    controls, or the error that keeps the controls' values from forming one), `load(choice,
    config)` (Session.show_config), `tell(kind, text)` and `updating()`; `refused(text)` says
    an upload was refused (on viser's event loop: the status line shows it at its next turn).
    Create it before any other control: it gates the tab's uploads."""

    def __init__(self, gui: viser.GuiApi, client: viser.ClientHandle | viser.ViserServer,
                 preset: str, config: fc.Config, choices: dict[str, fc.Config],
                 current: Callable[[], tuple[fc.Config, str | None]],
                 load: Callable[[str | None, fc.Config], None],
                 tell: Callable[[str | None, str], None],
                 refused: Callable[[str], None],
                 updating: Callable[[], AbstractContextManager[None]]) -> None:
        self.client, self.current, self.load, self.tell = client, current, load, tell
        self.refused, self.updating = refused, updating
        self.choices = dict(choices)
        self.uploaded: str | None = None  # the choice of the last settings file uploaded
        self.syncing = False  # the controls are being set from a configuration
        self.lock = threading.Lock()
        gate = UploadGate(gui, MAX_CONFIG_BYTES, self.refuse_upload)
        with gui.add_folder("Preset"):
            self.preset = gui.add_dropdown("Preset", self.options(), initial_value=preset)
            self.reset = gui.add_button("Reset to preset", icon=viser.Icon.REFRESH)
            self.settings = s = add_settings_controls(gui, config)
        gate.button = s.upload
        self.preset.on_update(lambda _: self.syncing or self.load_preset(self.preset.value))
        self.reset.on_click(lambda _: self.load_preset(self.preset.value))
        for handle in (s.name, s.description):
            handle.on_update(lambda _: self.syncing or self.check_text())
        s.download.on_click(lambda _: self.download())
        s.upload.on_upload(lambda _: self.load_upload(s.upload.value))

    def options(self) -> tuple[str, ...]:
        return (*self.choices, *fc.preset_names())

    def texts(self) -> set[int]:
        """The ids of the text boxes whose values the configuration checks."""
        return {id(self.settings.name), id(self.settings.description)}

    def show(self, choice: str | None, config: fc.Config) -> None:
        """The configuration's name and description in the text boxes, and the dropdown at
        `choice` if given (without loading it again); within the tab's update."""
        self.syncing = True
        try:
            if choice is not None:
                assign(self.preset, choice)
            assign(self.settings.name, config.name)
            assign(self.settings.description, config.description)
        finally:
            self.syncing = False

    def load_preset(self, name: str) -> None:
        """Every value from a choice of the dropdown (a name in fc.preset_names(), or one of
        the choices), then one run."""
        config = self.choices.get(name)
        if config is None:
            try:
                config = fc.load_preset(name)
            except fc.ConfigError as exc:  # not the name of a shipped preset
                self.tell("error", str(exc))
                return
        self.load(None, config)

    def settings_config(self) -> fc.Config:
        """The configuration on screen with the name and description typed for its file, each
        on one line (`one_line`); ConfigError if they do not fit it (naming the field)."""
        config, _ = self.current()
        s = self.settings
        return fc.replace_paths(config, {"name": one_line(s.name.value),
                                         "description": one_line(s.description.value)})

    def check_text(self) -> None:
        """A name or description typed: checked as the configuration checks them."""
        try:
            self.settings_config()
        except fc.ConfigError as exc:
            self.tell("error", f"Settings file: {exc}.")
        else:
            self.tell(None, "")

    def download(self) -> None:
        """Send the tab its configuration as a preset file, named by the name typed; not
        while the controls hold a value the configuration refused."""
        _, error = self.current()
        if error is not None:
            self.tell("error", f"Settings not downloaded: {error}.")
            return
        try:
            name, content = settings_file(self.settings_config())
        except fc.ConfigError as exc:
            self.tell("error", f"Settings not downloaded: {exc}.")
            return
        self.client.send_file_download(name, content, save_immediately=True)

    def refuse_upload(self, filename: str, oversized: bool) -> None:
        """An upload inbound.UploadGate refused (on viser's event loop)."""
        why = TOO_LARGE if oversized else "the upload sent other than it declared"
        self.refused(f"Settings not loaded: {shown_source(filename)}: {why}.")

    def load_upload(self, file: viser.UploadedFile) -> None:
        """A settings file uploaded: checked as `flexarm simulate --config` checks a file, then
        listed in the dropdown (in place of the last one uploaded), shown and run."""
        source = shown_source(file.name)
        try:
            config = config_from_bytes(file.content, source)
        except fc.ConfigError as exc:
            self.tell("error", f"Settings not loaded: {exc}.")
            return
        with self.lock:
            choices = {k: v for k, v in self.choices.items() if k != self.uploaded}
            label = choice_label(config, source, [*choices, *fc.preset_names()])
            self.choices, self.uploaded = {**choices, label: config}, label
        self.syncing = True
        try:
            with self.updating():
                self.preset.options = self.options()
        finally:
            self.syncing = False
        self.load(label, config)
