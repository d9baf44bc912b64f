"""Two lookups viser makes for every control of every tab, made once for the server.

- An icon's SVG: viser reads it from its zip of the tabler icons (1.9 MB, some 5,000 files),
  opening the zip anew for each icon (54 ms on a 2-core machine: the zip's directory is read
  every time) and keeping the last 32 it read. A tab of the explorer shows 21 icons, so its
  first tab took a second longer to build, and every tab opened before the first had finished
  (a class joining at once) read them all again.
- A control's property types: viser works them out (`typing.get_type_hints` of the control's
  kind of properties) once for each control, the same for every control of a kind: half of the
  time a tab took to build (122-129 ms against 55-71 ms with them worked out once a kind).

`share_viser_lookups` makes viser take both from here.

Like inbound.py, this replaces part of viser 1.1's private API (`viser._icons.svg_from_icon`,
under the names viser's GUI modules import it by, and `AssignablePropsBase._prop_hints`);
tests/test_app.py fails if an upgrade moves it.
"""

from __future__ import annotations

import threading
import typing
import zipfile
from functools import cache, cached_property
from typing import Any

import viser._gui_api
import viser._gui_handles
import viser._icons
from viser._assignable_props_api import AssignablePropsBase

ICONS_ZIP = viser._icons.ICONS_DIR / "tabler-icons.zip"
_reading = threading.Lock()  # one read of the zip at a time (opening it the first)


@cache
def _icons_zip() -> zipfile.ZipFile:
    return zipfile.ZipFile(ICONS_ZIP)


@cache
def svg_from_icon(icon_name: str) -> str:
    """The SVG of an icon, as viser's own function returns it."""
    with _reading, _icons_zip().open(f"{icon_name}.svg") as icon_file:
        return icon_file.read().decode("utf-8")


@cache
def property_types(kind: type) -> dict[str, Any]:
    """The type of each property of a kind of control (viser reads, never changes, it)."""
    return typing.get_type_hints(kind)


def share_viser_lookups() -> None:
    """Make viser take icons from svg_from_icon and property types from property_types (kept
    by each control, as viser keeps its own)."""
    for module in (viser._icons, viser._gui_api, viser._gui_handles):
        module.svg_from_icon = svg_from_icon  # type: ignore[attr-defined]
    hints = cached_property(lambda handle: property_types(type(handle._impl.props)))
    hints.__set_name__(AssignablePropsBase, "_prop_hints")
    AssignablePropsBase._prop_hints = hints  # type: ignore[assignment]
