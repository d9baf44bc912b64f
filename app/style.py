"""The colours every view of a run shares (3D scene, explorer charts, rerun, figures): each
quantity is drawn in one colour everywhere, and its reference in a paler shade of it."""

from __future__ import annotations

Color = tuple[int, int, int]

SHOULDER: Color = (28, 126, 214)  # joint 1 and link 1
ELBOW: Color = (232, 89, 12)  # joint 2 and link 2
JOINTS: tuple[Color, Color] = (SHOULDER, ELBOW)
LIAPUNOV: Color = (112, 72, 232)
DISSIPATION: Color = (174, 62, 201)
ROOT_MOMENT: Color = (140, 86, 75)
TRUE_MOMENT: Color = (127, 127, 127)
PEAK: Color = (214, 39, 40)  # actuator limits
GHOST: Color = (134, 142, 150)  # the rigid reference arm
HUB: Color = (73, 80, 87)
PAYLOAD: Color = (47, 158, 68)
MARKER: Color = (73, 80, 87)  # the playback time in the charts
TF: Color = (95, 61, 196)  # the maneuver time tf, in the explorer's sweep charts
# Runs kept for comparison, one colour each (none of them a joint's or a quantity's above).
KEPT: tuple[Color, ...] = ((12, 166, 120), (214, 51, 108), (245, 159, 0), (130, 201, 30),
                           (0, 190, 230), (120, 0, 60), (128, 128, 0), (240, 0, 200))

WHOLE_ARM = {"liapunov": LIAPUNOV, "dissipation": DISSIPATION, "root_moment": ROOT_MOMENT,
             "root_moment_true": TRUE_MOMENT, "root_moment_ref": ROOT_MOMENT,
             "root_moment_sensor": ROOT_MOMENT}


def paler(color: Color, amount: float = 0.55) -> Color:
    """`color` blended towards white, for reference series."""
    r, g, b = (round(c + (255 - c) * amount) for c in color)
    return r, g, b


def hex_color(color: Color) -> str:
    """"#rrggbb" for the browser and matplotlib."""
    return "#{:02x}{:02x}{:02x}".format(*color)


def series_color(name: str, joint: int | None) -> Color:
    """The colour of a result series (flexarm_core.Series): its joint's, or its quantity's."""
    return JOINTS[joint] if joint is not None else WHOLE_ARM[name]
