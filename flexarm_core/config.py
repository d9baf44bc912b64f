"""Parameters of an arm, a maneuver, a controller and a simulation, and their TOML presets.

Every parameter is a field of a frozen dataclass in SI units. Its allowed range lives in the
field's metadata, so one function (`validate`) checks a whole configuration and names the
offending field, its unit and the allowed range. A configuration is checked when it is built
(`Config.__post_init__`), so `dataclasses.replace` on a `Config` is checked too.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PRESET_DIR = Path(__file__).resolve().parent.parent / "assets" / "presets"

REFERENCE_KINDS = ("paper", "joint")
CONTROLLER_KINDS = ("tracking", "nontracking", "open-loop")

_INF = math.inf


class ConfigError(ValueError):
    """A configuration value outside its allowed range; `field` is its dotted path."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # picklable across processes
        return ConfigError, (self.field, self.message)


def _f(default: Any, lo: float, hi: float, unit: str, doc: str, *, lo_open: bool = False,
       hi_open: bool = False) -> Any:
    """A float field with an allowed interval; `lo_open`/`hi_open` exclude the end."""
    meta = {"range": (lo, hi, lo_open, hi_open), "unit": unit, "doc": doc}
    return field(default=default, metadata=meta)


def _pair(default: tuple[float, float], lo: float, hi: float, unit: str, doc: str, *,
          lo_open: bool = False) -> Any:
    meta = {"range": (lo, hi, lo_open, False), "unit": unit, "doc": doc, "pair": True}
    return field(default=default, metadata=meta)


def _choice(default: str, choices: tuple[str, ...], doc: str) -> Any:
    return field(default=default, metadata={"choices": choices, "doc": doc})


@dataclass(frozen=True)
class LinkParams:
    """One flexible link: a uniform clamped-free beam on [hub_radius, length] from its joint."""

    hub_radius: float = _f(0.05, 0.0, 10.0, "m", "r: beam root distance from the joint axis")
    length: float = _f(0.5, 0.0, 10.0, "m", "l: joint axis to the next axis (or the tip)",
                       lo_open=True)
    EI: float = _f(9.35, 0.0, 1e9, "N m^2", "bending stiffness", lo_open=True)
    rho: float = _f(0.4355, 0.0, 1e3, "kg/m", "mass per unit length", lo_open=True)
    hub_mass: float = _f(0.0, 0.0, 100.0, "kg", "hub mass on the joint axis (link 2's elbow hub)")
    hub_inertia: float = _f(5e-3, 0.0, 100.0, "kg m^2", "hub inertia about the joint axis",
                            lo_open=True)
    tip_mass: float = _f(0.0, 0.0, 100.0, "kg", "mass at the beam tip (elbow stator or payload)")
    tip_inertia: float = _f(0.0, 0.0, 100.0, "kg m^2", "rotary inertia at the beam tip")

    @property
    def beam_length(self) -> float:
        """L = l - r [m], the flexible span."""
        return self.length - self.hub_radius


@dataclass(frozen=True)
class ArmParams:
    """The planar two-link arm (horizontal plane, no gravity)."""

    link1: LinkParams = field(default_factory=LinkParams)
    link2: LinkParams = field(default_factory=lambda: LinkParams(
        hub_radius=0.03, length=0.4, EI=1.17, rho=0.2177, hub_mass=0.05, hub_inertia=1e-4,
        tip_mass=0.1, tip_inertia=1e-5))
    n_modes: tuple[int, int] = field(default=(2, 2), metadata={
        "int_range": (1, 6), "doc": "assumed modes per link"})


@dataclass(frozen=True)
class Maneuver:
    """The rigid-link near-minimum-time reference maneuver (paper Sec. II)."""

    initial_deg: tuple[float, float] = _pair(
        (0.0, 0.0), -360.0, 360.0, "deg", "[theta1, elbow encoder angle] at the start")
    target_deg: tuple[float, float] = _pair(
        (45.0, 30.0), -360.0, 360.0, "deg", "[theta1, elbow encoder angle] at the end")
    eta_ddot_max: tuple[float, float] = _pair(
        (1.27108, 0.148293), 0.0, 1e3, "N m", "peak reference torques (Eq. 4 u_max)",
        lo_open=True)
    delta: float = _f(0.1, 0.0, 10.0, "s", "smoothing time of the Eq. 4 profile")
    kp: float = _f(400.0, 0.0, 1e6, "1/s^2", "Eq. 6 position gain Kp", lo_open=True)
    kv: float = _f(40.0, 0.0, 1e4, "1/s", "Eq. 6 rate gain Kv", lo_open=True)
    reference: str = _choice("paper", REFERENCE_KINDS,
                             "'paper': eta = M(theta) theta (Eqs. 2-6); "
                             "'joint': the Eq. 4 profile in joint space, torque-limited")


@dataclass(frozen=True)
class ControllerGains:
    """The Liapunov controller (Eqs. 9, 13, 21); g13 is dimensionless."""

    kind: str = _choice("tracking", CONTROLLER_KINDS,
                        "'tracking' (Eq. 21), 'nontracking' (Eq. 9), 'open-loop' (u = u_ref)")
    g11: float = _f(5.64924, 0.0, 1e4, "N m/rad", "shoulder angle gain", lo_open=True)
    g12: float = _f(10.59233, 0.0, 1e4, "N m s/rad", "shoulder rate gain", lo_open=True)
    g13: float = _f(-0.25, -1.0, 1.0, "1", "root-moment gain (a2 = 1 - g13 > 0)", hi_open=True)
    g21: float = _f(5.64924, 0.0, 1e4, "N m/rad", "elbow angle gain", lo_open=True)
    g22: float = _f(1.41231, 0.0, 1e4, "N m s/rad", "elbow rate gain", lo_open=True)


@dataclass(frozen=True)
class SimulationSettings:
    """How long to simulate and how densely to sample the result."""

    settle: float = _f(2.0, 0.0, 60.0, "s", "simulated time after the maneuver ends")
    sample_rate: float = _f(1000.0, 30.0, 10000.0, "Hz", "output samples per second")


@dataclass(frozen=True)
class Config:
    """A complete, validated configuration: what a preset file holds."""

    name: str = "custom"
    description: str = ""
    arm: ArmParams = field(default_factory=ArmParams)
    maneuver: Maneuver = field(default_factory=Maneuver)
    controller: ControllerGains = field(default_factory=ControllerGains)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)

    def __post_init__(self) -> None:
        validate(self)


def _check_number(path: str, value: Any, meta: dict[str, Any]) -> None:
    lo, hi, lo_open, hi_open = meta["range"]
    allowed = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'} {meta['unit']}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(path, f"must be a number in {allowed}, got {value!r}")
    ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and (
        value < hi if hi_open else value <= hi)
    if not ok:
        raise ConfigError(path, f"must be in {allowed}, got {value!r}")


def validate(obj: Any, prefix: str = "") -> None:
    """Check every field of a (nested) config dataclass; raise ConfigError naming the field."""
    for f in dataclasses.fields(obj):
        path = f"{prefix}{f.name}"
        value = getattr(obj, f.name)
        meta = f.metadata
        if dataclasses.is_dataclass(value):
            validate(value, path + ".")
        elif "choices" in meta:
            if value not in meta["choices"]:
                raise ConfigError(path, f"must be one of {', '.join(meta['choices'])}; "
                                        f"got {value!r}")
        elif "int_range" in meta:
            lo, hi = meta["int_range"]
            if (not isinstance(value, tuple | list) or len(value) != 2 or not all(
                    isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi
                    for v in value)):
                raise ConfigError(path, f"must be two integers in [{lo}, {hi}], got {value!r}")
        elif meta.get("pair"):
            if not isinstance(value, tuple | list) or len(value) != 2:
                raise ConfigError(path, f"must be a pair of numbers, got {value!r}")
            for i, v in enumerate(value):
                _check_number(f"{path}[{i}]", v, meta)
        elif "range" in meta:
            _check_number(path, value, meta)
    if isinstance(obj, LinkParams) and obj.hub_radius >= obj.length:
        raise ConfigError(f"{prefix}hub_radius", f"must be less than {prefix}length "
                                                 f"({obj.length:g} m), got {obj.hub_radius!r}")


def _build(default: Any, data: dict[str, Any], prefix: str) -> Any:
    """`default` with the values of a TOML table; unknown keys are rejected by name."""
    names = {f.name for f in dataclasses.fields(default)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{prefix}{key}", f"unknown key; allowed: {', '.join(names)}")
        current = getattr(default, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{prefix}{key}", "must be a table")
            changes[key] = _build(current, value, f"{prefix}{key}.")
        else:
            changes[key] = tuple(value) if isinstance(value, list) else value
    return dataclasses.replace(default, **changes)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Build and validate a Config from a nested dict (a parsed TOML document)."""
    return _build(Config(), data, "")


def config_to_dict(config: Config) -> dict[str, Any]:
    """The nested dict (TOML shape) of a config; tuples become lists."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        return list(v) if isinstance(v, tuple) else v

    return plain(config)


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def dict_to_toml(data: dict[str, Any], table: str = "") -> str:
    """A nested dict of scalars, lists and tables as TOML text (the preset file format)."""
    lines = [f"{key} = {_toml_value(v)}" for key, v in data.items() if not isinstance(v, dict)]
    for key, v in data.items():
        if isinstance(v, dict):
            name = f"{table}.{key}" if table else key
            lines += ["", f"[{name}]", dict_to_toml(v, name)]
    return "\n".join(lines).replace("\n\n\n", "\n\n")


def config_to_toml(config: Config) -> str:
    """The config as a preset file that load_config reads back unchanged."""
    return dict_to_toml(config_to_dict(config)) + "\n"


def load_config(path: str | Path) -> Config:
    """Read a TOML preset file; raises ConfigError (field named) or OSError."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), f"not valid TOML: {exc}") from exc
    return config_from_dict(data)


def preset_names() -> list[str]:
    """Names of the presets shipped in assets/presets/."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_preset(name: str) -> Config:
    """Load a shipped preset by name (see `preset_names()`)."""
    path = PRESET_DIR / f"{name}.toml"
    if not path.is_file():
        raise ConfigError("preset", f"unknown preset {name!r}; available: "
                                    f"{', '.join(preset_names())}")
    return load_config(path)
