"""Where students join a shared explorer: its address as a QR code (segno), printed in the
terminal by `flexarm serve` and shown large in any tab ("Class address (QR)"), for the
instructor to project."""

from __future__ import annotations

import io
from html import escape

import segno
import viser


def qr_text(address: str) -> str:
    """The address as a QR code of text blocks, for a terminal."""
    out = io.StringIO()
    segno.make(address, error="m").terminal(out=out, compact=True)
    return out.getvalue().rstrip("\n")


def class_address_message(address: str) -> str:
    """What `serve` prints for the students: the address, and as a QR code to scan."""
    return (f"Students open {address} (scan it below; \"Class address (QR)\" in any tab "
            f"shows it large, to project):\n{qr_text(address)}")


def qr_html(address: str) -> str:
    """The address as a QR code (inline SVG, dark on white, with its quiet zone) above the
    address itself in large type: what a projector shows across a lecture hall."""
    svg = segno.make(address, error="m").svg_inline(scale=10, dark="#000", light="#fff")
    return (f'<div style="text-align: center">{svg}<p style="font-size: 2em; '
            f'overflow-wrap: anywhere"><b>{escape(address)}</b></p></div>')


def add_class_address(gui: viser.GuiApi, address: str) -> viser.GuiButtonHandle:
    """A button that shows the address students open, as a QR code, in a window of its own."""
    button = gui.add_button("Class address (QR)", icon=viser.Icon.QRCODE,
                            hint="The address students open, as a QR code to project.")

    def show(event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        with event.client.gui.add_modal("Open the explorer at") as modal:
            event.client.gui.add_html(qr_html(address))
            event.client.gui.add_button("Close").on_click(lambda _: modal.close())

    button.on_click(show)
    return button
