"""The text of the results: the status line, the metrics of the run on screen, the comparison
table of the kept runs and the arm's modal frequencies. Every figure comes from the run's
Metrics (flexarm_core), formatted here: a measure that can be small (torques, errors, tip
deflections, energies, U) and the modal frequencies with SIGNIFICANT_DIGITS significant digits
by `significant`, so 0.0049 mm reads 0.00490, never 0.000; times with fixed decimals (tf
1.2245 s, settling 1.629 s) and where the arm ends to a thousandth of a degree. SHOWN_UNITS
are the units shown that are not a metric's own (tip deflections in mm, the peak torque as a
share of its limit in %); the lessons quote every number as shown here (app/lessons.py).

Two metrics mislead across runs, so the comparison table says what they are:

- "max tracking error" is measured against the reference the controller follows; the
  nontracking controller (Eq. 9) follows no maneuver but holds the target from t = 0, so its
  error is measured against that target once the maneuver time tf has passed;
- U weighs the arm's energy by a2 = 1 - g13, so max U compares runs with the same g13 only. The
  vibration energy (the modes' strain and kinetic energy) after tf compares any two.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from functools import lru_cache
from html import escape

import flexarm_core as fc
from flexarm_core.controller import control_law
from flexarm_core.modes import BeamModes
from flexarm_core.result import SETTLE_BAND_DEG, describe_metric, torque_bounds

from ..labels import markdown_text
from ..runs import KeptRun
from ..units import MM_PER_M, SI, Units, on_screen

SIGNIFICANT_DIGITS = 3  # of a measure that can be small
PERCENT = 1e2
# The units the results show a metric in where they are not its own (SI): the Metrics field ->
# (unit, shown value per value of the metric).
SHOWN_UNITS: dict[str, tuple[str, float]] = {
    "max_tip_deflection_m": ("mm", MM_PER_M),
    "residual_tip_deflection_m": ("mm", MM_PER_M),
    "peak_torque_ratio": ("%", PERCENT),
}


def significant(value: float, digits: int = SIGNIFICANT_DIGITS) -> str:
    """A value with `digits` significant digits, trailing zeros kept: 0.00490, 9.02, 24.9,
    170, 1.53e-6 (Python's "g": an exponent below 1e-4 or from 10**digits, written unpadded)."""
    mantissa, exponent, power = format(value, f"#.{digits}g").partition("e")
    mantissa = mantissa.rstrip(".")
    return f"{mantissa}e{int(power)}" if exponent else mantissa


def shown_unit(column: str) -> tuple[str, float] | None:
    """(unit, scale) of SHOWN_UNITS for a metric column ("residual_tip_deflection_m_2"), or
    None if the results show it in its own unit."""
    return SHOWN_UNITS.get(re.sub(r"_\d+$", "", column))


STATUS_COLORS = {"ok": "#2b8a3e", "running": "#1c7ed6", "warning": "#e67700", "error": "#c92a2a"}


def status_html(kind: str, text: str) -> str:
    """The status line: kind is "ok", "running", "warning" (a run, of an arm that is not the
    paper's ideal one) or "error"."""
    return (f'<div class="flexarm-status flexarm-status-{kind}" style="padding: 0 0.75em; '
            f'color: {STATUS_COLORS[kind]}; font-size: 0.85em; overflow-wrap: anywhere">'
            f"{escape(text)}</div>")


def frequencies_markdown(modes1: BeamModes, modes2: BeamModes) -> str:
    """Clamped modal frequencies of both links, from `link_modes(arm)`."""
    def hz(modes: BeamModes) -> str:
        return ", ".join(significant(f) for f in modes.omega / (2 * math.pi))

    return f"Modal frequencies: link 1 **{hz(modes1)} Hz**; link 2 **{hz(modes2)} Hz**"


def real_arm_warning(config: fc.Config) -> str | None:
    """What the status line says when a switch that makes runs incomparable with the ideal
    arm's is on (saturation, noise, sampling, backlash), so nobody compares unaware."""
    c, noise = config.controller, config.controller.sensor_noise
    on = [name for name, active in (
        ("torque limits", any(c.torque_limit)),
        ("sensor noise", any((noise.encoder_deg, noise.rate_deg_s, noise.root_moment_nm))),
        (f"sampling at {c.sample_rate:g} Hz", c.sample_rate > 0),
        ("elbow backlash", config.arm.elbow_backlash_deg > 0),
        ("damping", any(config.arm.damping_ratio))) if active]
    return None if not on else f"Real arm: {', '.join(on)} on (not the paper's ideal arm)."


@lru_cache(maxsize=32)
def other_references(config: fc.Config) -> dict[str, float | None] | None:
    """For a minimum-time run, the tf of the paper and joint references it is measured against
    (milliseconds to plan both), as the metrics show beside its tf; None for the other
    kinds."""
    if config.maneuver.reference != "minimum-time":
        return None
    return fc.reference_times(config, ("paper", "joint"))


def max_error(result: fc.SimResult) -> tuple[list[float], str]:
    """The largest joint-angle errors [deg] the tables show, and what they are measured
    against: the reference followed, or for a controller that holds the target, that target
    once tf has passed."""
    m = result.metrics
    if control_law(result.config.controller).holds_target:
        return m.max_target_error_after_tf_deg, "vs the held target, t ≥ tf"
    return m.max_tracking_error_deg, "vs the reference"


def metrics_markdown(result: fc.SimResult, others: dict[str, float | None] | None = None,
                     units: Units = SI) -> str:
    """The metrics panel: a table of the run's summaries (torques in `units`) and its
    warnings; `others`, the tf of other reference kinds on the same arm and maneuver
    (fc.reference_times), beside tf."""
    m, gains = result.metrics, result.config.controller
    torque, per_nm = on_screen(units, "N m")
    settle = describe_metric("settling_time_s", m.settling_time_s)
    if m.settling_time_s is not None and m.settling_time_s < m.tf_s:
        settle += (f" (before tf: both joints stay within {SETTLE_BAND_DEG:g}° of the target "
                   "from then on, while the reference's last motion is smaller than that)")
    peak = [f"{significant(p * per_nm)} ({significant(p / bound * PERCENT)}% of the "
            f"{bound * per_nm:.3g} limit)"
            for p, bound in zip(m.peak_torque_nm, torque_bounds(result.config), strict=True)]
    (track, against), tip, residual = (max_error(result), m.max_tip_deflection_m,
                                       m.residual_tip_deflection_m)
    rows = [
        "| | shoulder / link 1 | elbow / link 2 |",
        "|---|---|---|",
        f"| arm ends at [deg] | {m.final_deg[0]:.3f} | {m.final_deg[1]:.3f} |",
        f"| peak torque [{torque}] | {peak[0]} | {peak[1]} |",
        f"| max error {against} [deg] | {significant(track[0])} | {significant(track[1])} |",
        f"| max tip deflection [mm] | {_pair(tip, MM_PER_M, ' | ')} |",
        f"| residual tip deflection [mm] | {_pair(residual, MM_PER_M, ' | ')} |",
    ]
    if any(result.config.controller.torque_limit):
        saturated = m.saturation_time_s
        rows.append(f"| time in torque saturation [s] | {saturated[0]:.3f} | "
                    f"{saturated[1]:.3f} |")
    after_tf, last_second = m.vibration_energy_after_tf_j, m.residual_vibration_energy_j
    shaping = ("" if m.shaper_hz is None else
               f" ({result.config.maneuver.shaper.upper()} shaper at {m.shaper_hz:.4g} Hz: "
               f"+{m.shaping_s:.4f} s)")
    if others:
        shaping += " (" + ", ".join(
            f"{kind}: {'cannot reach the target' if tf is None else f'{tf:.4f} s'}"
            for kind, tf in others.items()) + ")"
    header = (f"**tf = {m.tf_s:.4f} s**{shaping} · settling time {settle} · vibration energy "
              f"after tf ≤ {significant(after_tf)} J, in the last 1 s ≤ "
              f"{significant(last_second)} J · max U {significant(m.max_liapunov)} J, final U "
              f"{significant(m.final_liapunov)} J (weighted by a2 = 1 − g13 = "
              f"{1 - gains.g13:g}: compare it only at equal g13)")
    warnings = [f"⚠️ {w}" for w in m.warnings] or ["No warnings."]
    return "\n\n".join([header, "\n".join(rows), *warnings])


def _pair(values: Sequence[float], scale: float = 1.0, between: str = " / ") -> str:
    """Both joints' values, scaled (to a unit shown: MM_PER_M), to significant digits."""
    return between.join(significant(v * scale) for v in values)


def _column(result: fc.SimResult, units: Units) -> list[str]:
    """One run's cells, in the order of ROWS (torques in `units`)."""
    m, cfg = result.metrics, result.config
    error, against = max_error(result)
    return [
        cfg.controller.kind,
        f"{m.tf_s:.4f}",
        describe_metric("settling_time_s", m.settling_time_s).removesuffix(" s"),
        _pair(m.peak_torque_nm, on_screen(units, "N m")[1]),
        _pair(m.max_tip_deflection_m, MM_PER_M),
        _pair(m.residual_tip_deflection_m, MM_PER_M),
        f"{_pair(error)} {against}",
        _pair((m.vibration_energy_after_tf_j, m.residual_vibration_energy_j)),
        f"{significant(m.max_liapunov)} (g13 = {cfg.controller.g13:g})",
    ]


ROWS = ("controller", "tf [s]", "settling time [s]", "peak torque u1 / u2 [{torque}]",
        "max tip deflection 1 / 2 [mm]", "residual tip deflection 1 / 2 [mm] (last 1 s)",
        "max error θ1 / θ2 [deg]", "vibration energy [J]: max after tf / in the last 1 s",
        "max U [J] (weights depend on g13)")
CAPTION = (
    "*Max error* is measured against the reference the controller follows; nontracking "
    "follows none and holds the target from t = 0, so its error is measured against the "
    "target after tf. *Max U* weighs the arm's energy by a2 = 1 − g13 (and means nothing "
    "open-loop): compare it only between runs with the same g13. *Vibration energy* compares "
    "any runs: the strain + kinetic energy of the links' modes, ½ qᵀ K q + ½ q̇ᵀ M q̇ of the "
    "modal coordinates (joint rates held at zero), at its largest after tf (what the maneuver "
    "leaves) and in the last second (what is left of it).")


def comparison_markdown(label: str, result: fc.SimResult, kept: Sequence[KeptRun],
                        units: Units = SI) -> str:
    """The metrics of the current run and the kept runs side by side, one column each
    (torques in `units`); empty with nothing kept."""
    if not kept:
        return ""
    names = [f"current: {markdown_text(label)}", *(markdown_text(k.label) for k in kept)]
    columns = [_column(result, units), *(_column(k.result, units) for k in kept)]
    torque = on_screen(units, "N m")[0]
    lines = ["**Compared runs**", "", "| | " + " | ".join(names) + " |",
             "|---" * (len(names) + 1) + "|"]
    for i, row in enumerate(ROWS):
        lines.append(f"| {row.format(torque=torque)} | "
                     + " | ".join(column[i] for column in columns) + " |")
    return "\n".join([*lines, "", CAPTION])
