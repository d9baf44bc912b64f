"""PNG figures of a run laid out as the paper's Figs. 4-9, one per file, plus U(t).

Figs. 4-5 are the joint angles against time, 6-7 the joint phase portraits, 8-9 the joint
torques; in each the solid line is the flexible arm and the dashed line the rigid reference.
Units are SI (rad, rad/s, N·m) or, with `units="paper"`, those the paper quotes its numbers in
(deg, deg/s, oz-in, gains in oz-in/rad): app/units.py. Drawn with matplotlib's Agg canvas (no
display, no pyplot state).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import flexarm_core as fc

from . import style
from .units import UNITS, Units

FIGSIZE_IN = (6.4, 4.0)
DPI = 110
JOINTS = (("θ1", "u1", style.hex_color(style.SHOULDER)),
          ("θ2", "u2", style.hex_color(style.ELBOW)))
REFERENCE = {"color": "0.25", "linestyle": "--", "linewidth": 1.3}


def gains_text(config: fc.Config, units: Units) -> str:
    """The controller and reference peaks in these units, for a figure's subtitle."""
    g = config.controller
    (angle_gain, ka), (rate_gain, kr), (torque, kt) = (units.of("N m/rad"),
                                                       units.of("N m/(rad/s)"), units.of("N m"))
    peaks = ", ".join(f"{p * kt:.4g}" for p in config.maneuver.eta_ddot_max)
    return (f"{config.name}, {g.kind}: g11 = {g.g11 * ka:.4g}, g21 = {g.g21 * ka:.4g} "
            f"{angle_gain}; g12 = {g.g12 * kr:.4g}, g22 = {g.g22 * kr:.4g} {rate_gain}; "
            f"g13 = {g.g13:g}\nη̈max = ({peaks}) {torque}")


def mark_maneuver_end(ax: Axes, tf: float) -> None:
    ax.axvline(tf, color="0.6", linestyle=":", linewidth=1.0, label=f"tf = {tf:.3f} s")


def joint_angle(ax: Axes, r: fc.SimResult, joint: int, units: Units) -> None:
    """Figs. 4-5: a joint angle against time."""
    symbol, _, color = JOINTS[joint]
    unit, k = units.of("rad")
    ax.plot(r.t, k * r.theta[:, joint], color=color, label=f"{symbol}, flexible arm")
    ax.plot(r.t, k * r.theta_ref[:, joint], **REFERENCE, label=f"{symbol}, rigid reference")
    mark_maneuver_end(ax, r.tf)
    ax.set(xlabel="time [s]", ylabel=f"{symbol} [{unit}]")
    ax.legend(loc="lower right")


def phase_portrait(ax: Axes, r: fc.SimResult, joint: int, units: Units) -> None:
    """Figs. 6-7: a joint's rate against its angle."""
    symbol, _, color = JOINTS[joint]
    (unit, k), (rate_unit, kr) = units.of("rad"), units.of("rad/s")
    ax.plot(k * r.theta[:, joint], kr * r.theta_dot[:, joint], color=color,
            label="flexible arm")
    ax.plot(k * r.theta_ref[:, joint], kr * r.theta_ref_dot[:, joint], **REFERENCE,
            label="rigid reference")
    ax.set(xlabel=f"{symbol} [{unit}]", ylabel=f"d{symbol}/dt [{rate_unit}]")
    ax.legend(loc="upper right")


def joint_torque(ax: Axes, r: fc.SimResult, joint: int, units: Units) -> None:
    """Figs. 8-9: a joint's torque with the open-loop reference torque and the peak."""
    _, symbol, color = JOINTS[joint]
    unit, k = units.of("N m")
    ax.plot(r.t, k * r.torque[:, joint], color=color, label=f"{symbol}, feedback control")
    ax.plot(r.t, k * r.torque_ref[:, joint], **REFERENCE, label=f"{symbol}, reference")
    peak = k * r.config.maneuver.eta_ddot_max[joint]
    for sign in (1, -1):
        ax.axhline(sign * peak, color=style.hex_color(style.PEAK), linewidth=0.8, alpha=0.5,
                   label="± η̈max" if sign > 0 else None)
    mark_maneuver_end(ax, r.tf)
    ax.set(xlabel="time [s]", ylabel=f"{symbol} [{unit}]")
    ax.legend(loc="upper right", fontsize="small")


def liapunov(ax: Axes, r: fc.SimResult, joint: int, units: Units) -> None:
    """The Liapunov function U(t) (Eqs. 7 and 11; not a figure of the paper)."""
    ax.plot(r.t, r.liapunov, color=style.hex_color(style.LIAPUNOV), label="U")
    mark_maneuver_end(ax, r.tf)
    ax.set(xlabel="time [s]", ylabel="U [J]")
    ax.legend(loc="upper right")


Draw = Callable[[Axes, fc.SimResult, int, Units], None]
# name: (title, draw, joint). The titles are the paper's captions.
FIGURES: dict[str, tuple[str, Draw, int]] = {
    "fig4_shoulder_angle": ("Fig. 4 Shoulder joint angle vs time", joint_angle, 0),
    "fig5_elbow_angle": ("Fig. 5 Elbow joint angle vs time", joint_angle, 1),
    "fig6_shoulder_phase": ("Fig. 6 Shoulder joint phase portrait", phase_portrait, 0),
    "fig7_elbow_phase": ("Fig. 7 Elbow joint phase portrait", phase_portrait, 1),
    "fig8_shoulder_torque": ("Fig. 8 Shoulder joint control torques", joint_torque, 0),
    "fig9_elbow_torque": ("Fig. 9 Elbow joint control torques", joint_torque, 1),
    "liapunov": ("The Liapunov function U", liapunov, 0),
}


def write_figures(result: fc.SimResult, out_dir: Path, units: str = "si") -> list[Path]:
    """Write FIGURES as `<name>.png` into out_dir (created if missing) in "si" or "paper"
    units; returns the paths."""
    shown = UNITS[units]
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (title, draw, joint) in FIGURES.items():
        fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        draw(ax, result, joint, shown)
        ax.grid(alpha=0.3)
        ax.set_title(gains_text(result.config, shown), fontsize="x-small", color="0.35")
        fig.suptitle(title, fontsize="medium")
        path = out_dir / f"{name}.png"
        fig.savefig(path)
        paths.append(path)
    return paths
