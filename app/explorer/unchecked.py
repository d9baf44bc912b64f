"""Property updates for the playback's frames and the charts, sent as viser sends them
without its checks.

A property set through a viser handle (`handle.points = ...`, `handle.position = ...`) checks
and casts the value against the property's type hints and compares it with the last one (with
np.allclose for a position): 30-60 µs a property on this 2-core machine, where the message
itself takes 5. A frame of the arm is four of them and the charts' marker seven large ones, for
every tab, 30 times a second; a new run's charts are two dozen (titles, series, scales,
data). `set_unchecked` and `move_unchecked` keep the handle's value and queue the update
message its setter would, for values that are already what the tab is sent (float32 points and
chart data, a position as three floats, a chart's title, series and scales as the dicts viser
sends) and that are never changed afterwards (viser sends the array itself, later, from its
event loop). A node or control that has been removed (its tab has closed) raises
RuntimeError, as its setter does.

Like inbound.py and outbound.py, this uses viser 1.1's private API (a handle's `_impl` and
`_queue_update`, `_messages.SetPositionMessage`); tests/test_app.py fails if an upgrade moves it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser
from viser import _messages


def set_unchecked(handle: viser.SceneNodeHandle | viser.GuiUplotHandle, name: str,
                  value: Any) -> None:
    """`handle.<name> = value`, for a value of the type the property is sent as."""
    if handle._impl.removed:
        raise RuntimeError(f"Cannot assign to {name!r} on a removed {type(handle).__name__}.")
    setattr(handle._impl.props, name, value)
    handle._queue_update(name, value)


def move_unchecked(handle: viser.SceneNodeHandle, position: np.ndarray) -> None:
    """`handle.position = position`, for a position (3,) of float64."""
    if handle._impl.removed:
        raise RuntimeError(f"Cannot move a removed {type(handle).__name__}.")
    handle._impl.position[:] = position
    handle._impl.api._queue_scene_message(
        _messages.SetPositionMessage(handle.name, tuple(position.tolist())))
