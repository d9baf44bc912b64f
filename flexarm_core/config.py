"""Parameters of an arm, a maneuver, a controller and a simulation, and their TOML presets.

Every parameter is a field of a frozen dataclass in SI units. Its allowed range lives in the
field's metadata, so one function (`validate`) checks a whole configuration and names the
offending field, its unit and the allowed range. A configuration is checked when it is built
(`Config.__post_init__`), so `dataclasses.replace` on a `Config` is checked too.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import stat
import tomllib
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import cache
from importlib.resources import files
from pathlib import Path
from typing import Any

PRESETS = files("flexarm_core.presets")  # package data: assets/presets/ in the source tree

REFERENCE_KINDS = ("paper", "joint", "minimum-time")
SHAPER_KINDS = ("none", "zv", "zvd")
CONTROLLER_KINDS = ("tracking", "nontracking", "open-loop")  # see controller.CONTROL_LAWS
MIN_BEAM_LENGTH = 0.01  # [m] the shortest flexible span l - r of a link

# The budget of one run. Every value inside the ranges below makes a configuration, but not
# every combination makes a run of reasonable cost: a tiny eta_ddot_max makes tf hours long,
# stiff links with six modes need a tiny step, sensor noise through the elbow's torque limit
# or backlash makes each step up to a hundred times dearer. What a run will cost is known before
# it starts (simulation.run_budget: simulated time, integrator steps x coordinates, output
# samples, and the time they take, estimated), and a run over any of these limits is refused
# with a ConfigError naming the fields that drive it. At the limits a run takes a few hundred
# MB, and at most MAX_ESTIMATED_S by the estimate: the costliest runs measured took 1.5x their
# estimate (bench/bench_budget.py), so an allowed run takes at most about 9 s on one core,
# under half the 20 s after which the explorer stops a run: room for a core it shares.
MAX_DURATION_S = 120.0  # [s] simulated time tf + simulation.settle
MAX_STEP_COORDINATES = 3_000_000  # integrator steps x coordinates (2 joints + the modes)
MAX_SAMPLES = 200_000  # output samples, (tf + settle) x simulation.sample_rate
MAX_ESTIMATED_S = 6.0  # [s] the run's time on one core, estimated (RunBudget.estimated_s)
# A digital controller (controller.sample_rate) adds control samples, one per integrator
# step at most: the step divides the sample period, so MAX_STEP_COORDINATES bounds them too.
MAX_CONTROL_RATE = 100_000.0  # [Hz]
MAX_DELAY_SAMPLES = 100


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
          lo_open: bool = False, hi_open: bool = False) -> Any:
    meta = {"range": (lo, hi, lo_open, hi_open), "unit": unit, "doc": doc, "pair": True}
    return field(default=default, metadata=meta)


def _choice(default: str, choices: tuple[str, ...], doc: str) -> Any:
    return field(default=default, metadata={"choices": choices, "doc": doc})


def _int(default: int, lo: int, hi: int, doc: str) -> Any:
    """An integer field in [lo, hi] (a scalar; a pair of integers uses "int_range")."""
    return field(default=default, metadata={"int": (lo, hi), "doc": doc})


@dataclass(frozen=True)
class LinkParams:
    """One flexible link: a uniform clamped-free beam on [hub_radius, length] from its joint."""

    hub_radius: float = _f(0.05, 0.0, 10.0, "m", "r: beam root distance from the joint axis")
    length: float = _f(0.5, 0.0, 10.0, "m", "l: joint axis to the next axis (or the tip)",
                       lo_open=True)
    EI: float = _f(9.35, 0.0, 1e9, "N m^2", "bending stiffness", lo_open=True)
    rho: float = _f(0.4355, 1e-3, 1e3, "kg/m", "mass per unit length (a gram a metre at least)")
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
    # The real arm (docs/model.md, "The real arm"); 0 keeps the paper's ideal model.
    damping_ratio: tuple[float, float] = _pair(
        (0.0, 0.0), 0.0, 1.0, "1", "modal structural damping ratio zeta of every clamped mode "
        "of [link 1, link 2] (0: undamped, as in the paper)", hi_open=True)
    elbow_backlash_deg: float = _f(0.0, 0.0, 10.0, "deg", "total width of the elbow "
                                   "transmission's dead zone, motor-side encoder (0: none)")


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
    # Eq. 6's fastest error pole, about kv, sets the reference's explicit steps (0.12 / kv
    # at most): kv = 2e3 takes 60 us steps.
    kv: float = _f(40.0, 0.0, 2e3, "1/s", "Eq. 6 rate gain Kv", lo_open=True)
    reference: str = _choice("paper", REFERENCE_KINDS,
                             "'paper': eta = M(theta) theta (Eqs. 2-6); "
                             "'joint': the Eq. 4 profile in joint space, torque-limited; "
                             "'minimum-time': the rigid arm's torque-limited minimum-time "
                             "maneuver, Eq. 4-smoothed at every switch")
    shaper: str = _choice("none", SHAPER_KINDS,
                          "input shaper convolved with the reference's acceleration: 'zv' "
                          "(adds half a vibration period to tf), 'zvd' (a whole period)")
    shaper_hz: float = _f(0.0, 0.0, 1e3, "Hz", "vibration frequency the shaper cancels (0: "
                          "the arm's lowest vibration held at the target, closed loop)")


@dataclass(frozen=True)
class SensorNoise:
    """White noise on the sensors the controller reads (not on the arm's true state): one
    normal draw per integrator step under continuous control, per sample when sampling."""

    encoder_deg: float = _f(0.0, 0.0, 10.0, "deg", "std of the noise on both joint angles")
    rate_deg_s: float = _f(0.0, 0.0, 1e3, "deg/s", "std of the noise on both joint rates")
    root_moment_nm: float = _f(0.0, 0.0, 10.0, "N m", "std of the noise on the strain-gauge "
                               "root moment")
    seed: int = _int(0, 0, 2**32 - 1, "seed of the noise: the same seed, the same run")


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
    # The real arm (docs/model.md, "The real arm"); the defaults keep the paper's ideal loop.
    torque_limit: tuple[float, float] = _pair(
        (0.0, 0.0), 0.0, 1e3, "N m", "motor saturation |u| <= limit of [shoulder, elbow] "
        "(0: no limit)")
    sample_rate: float = _f(0.0, 0.0, MAX_CONTROL_RATE, "Hz", "digital controller's sampling "
                            "rate, zero-order hold (0: continuous control)")
    delay_samples: int = _int(1, 0, MAX_DELAY_SAMPLES, "sample periods between sampling the "
                              "sensors and applying the torque (used only when sampling)")
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)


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


def allowed_text(meta: Mapping[str, Any]) -> str:
    """The allowed values of a field from its metadata, e.g. "(0, 1e+09] N m^2"."""
    if "choices" in meta:
        return "one of " + ", ".join(meta["choices"])
    if "int_range" in meta or "int" in meta:
        lo, hi = meta.get("int_range") or meta["int"]
        return f"an integer in [{lo}, {hi}]"
    lo, hi, lo_open, hi_open = meta["range"]
    unit = "" if meta["unit"] == "1" else f" {meta['unit']}"  # "1": dimensionless
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{unit}"


def _check_number(path: str, value: Any, meta: Mapping[str, Any]) -> None:
    lo, hi, lo_open, hi_open = meta["range"]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(path, f"must be a number in {allowed_text(meta)}, got {shown(value)}")
    number = float(value) if abs(value) < 1e300 else math.inf  # an int may have 400 digits
    ok = math.isfinite(number) and (lo < number if lo_open else lo <= number) and (
        number < hi if hi_open else number <= hi)
    if not ok:
        raise ConfigError(path, f"must be in {allowed_text(meta)}, got {shown(value)}")


def one_line(text: str, max_chars: int | None = None) -> str:
    """Text on one line, as flexarm shows what it was given (a label, a file name, a value in a
    message): runs of whitespace, line breaks among them, become one space, other unprintable
    characters are dropped, and beyond `max_chars` it is cut short with "…"."""
    line = "".join(ch for ch in " ".join(text.split()) if ch.isprintable())
    return line if max_chars is None or len(line) <= max_chars else line[:max_chars - 1] + "…"


def shown(value: Any) -> str:
    """A refused value as a message quotes it: a long one cut short, a huge integer by size."""
    if isinstance(value, int) and abs(value) >= 1e300:
        return "an integer beyond 1e300"
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # an integer of over 4300 digits or deep nesting in it
        return f"a {type(value).__name__} too large to show"
    return one_line(text, 41)


def _check_field(path: str, value: Any, meta: Mapping[str, Any]) -> None:
    """One field's value against its metadata; ConfigError naming the field and its range."""
    if "choices" in meta:
        if value not in meta["choices"]:
            raise ConfigError(path, f"must be {allowed_text(meta)}; got {shown(value)}")
    elif "int_range" in meta or meta.get("pair"):
        if not isinstance(value, tuple) or len(value) != 2:
            pair = ("two integers in [{}, {}]".format(*meta["int_range"]) if "int_range" in meta
                    else "a pair of numbers")
            raise ConfigError(path, f"must be {pair}, got {shown(value)}")
        for i, v in enumerate(value):
            _check_field(f"{path}[{i}]", v, element_metadata(meta))
    elif "int" in meta:
        lo, hi = meta["int"]
        if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
            raise ConfigError(path, f"must be {allowed_text(meta)}, got {shown(value)}")
    elif "range" in meta:
        _check_number(path, value, meta)


def element_metadata(meta: Mapping[str, Any]) -> Mapping[str, Any]:
    """The metadata of one element of a pair: a pair of integers' "int_range" is its "int"
    (any other field's metadata is its own)."""
    element = {key: v for key, v in meta.items() if key not in ("pair", "int_range")}
    return element | {"int": meta["int_range"]} if "int_range" in meta else element


def check_value(path: str, value: Any) -> None:
    """Refuse a value outside the range of the field at `path` (an element of a pair too,
    "arm.n_modes[0]") with a ConfigError naming the field and its range. The rules between
    fields (a link's hub radius under its length) need a whole configuration: replace_path."""
    meta = field_metadata(path)
    _check_field(path, value, element_metadata(meta) if path.endswith("]") else meta)


def validate(config: Config) -> None:
    """Check every field of a configuration; raise ConfigError naming the field."""
    for path, value, meta in iter_fields(config):
        _check_field(path, value, meta)
    for path, limit in (("name", 100), ("description", 2000)):
        text = getattr(config, path)
        if not isinstance(text, str) or len(text) > limit:
            raise ConfigError(path, f"must be text of at most {limit} characters, got "
                                    f"{shown(text)}")
    for name in ("link1", "link2"):
        link = getattr(config.arm, name)
        if link.beam_length < MIN_BEAM_LENGTH:
            raise ConfigError(f"arm.{name}.hub_radius",
                              f"must be less than arm.{name}.length ({link.length:g} m) by "
                              f"at least {MIN_BEAM_LENGTH:g} m (the flexible span), got "
                              f"{link.hub_radius!r}")


# Paths -------------------------------------------------------------------------------------
# A value of a configuration is named by its dotted path, e.g. "maneuver.delta", with an index
# into a pair: "maneuver.target_deg[1]" (the names ConfigError uses).


def iter_fields(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any, Mapping[str, Any]]]:
    """(path, value, metadata) of every leaf field of a (nested) configuration dataclass;
    pairs are one field. Fields without a range (name, description) have empty metadata."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from iter_fields(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", value, f.metadata


def iter_changed_fields(obj: Any, other: Any, prefix: str = "",
                        ) -> Iterator[tuple[str, Any, Any, Mapping[str, Any]]]:
    """(path, value, other's value, metadata) of each leaf field in which a (nested)
    configuration dataclass differs from another of its type, in iter_fields' order; the
    parts that are equal are skipped whole."""
    for f in dataclasses.fields(obj):
        value, original = getattr(obj, f.name), getattr(other, f.name)
        if value == original:
            continue
        if dataclasses.is_dataclass(value):
            yield from iter_changed_fields(value, original, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", value, original, f.metadata


def _parse(path: str) -> list[str | int]:
    """"maneuver.target_deg[1]" -> ["maneuver", "target_deg", 1]."""
    names, bracket, index = path.partition("[")
    tokens: list[str | int] = list(names.split("."))
    if bracket:
        if not index.endswith("]") or not index[:-1].isdigit():
            raise ConfigError(path, "not a configuration path (an index is written [0] or [1])")
        tokens.append(int(index[:-1]))
    return tokens


def get_path(config: Config, path: str) -> Any:
    """The value at a path, e.g. get_path(config, "maneuver.target_deg[1]")."""
    value: Any = config
    for token in _parse(path):
        value = value[token] if isinstance(token, int) else getattr(value, token)
    return value


def _replaced(obj: Any, tokens: list[str | int], value: Any, path: str, at: str) -> Any:
    """obj (the value at path `at`) with the value at the rest of `path` (tokens) replaced;
    not validated yet."""
    if not tokens:
        if dataclasses.is_dataclass(obj) and not isinstance(value, type(obj)):
            raise ConfigError(path, "must be a table")
        return tuple(value) if isinstance(value, list) else value
    token, rest = tokens[0], tokens[1:]
    if isinstance(token, int):
        if not isinstance(obj, tuple) or token >= len(obj):
            raise ConfigError(path, f"has no element [{token}]")
        item = _replaced(obj[token], rest, value, path, f"{at}[{token}]")
        return (*obj[:token], item, *obj[token + 1:])
    if not dataclasses.is_dataclass(obj):
        raise ConfigError(at, "is a value, not a table")
    names = [f.name for f in dataclasses.fields(obj)]
    if token not in names:
        raise ConfigError(f"{at}.{token}", f"unknown key; allowed: {', '.join(names)}")
    item = _replaced(getattr(obj, token), rest, value, path, f"{at}.{token}")
    return dataclasses.replace(obj, **{token: item})


def replace_paths(config: Config, changes: Mapping[str, Any]) -> Config:
    """config with the values at these paths replaced, validated once as a whole:
    replace_paths(config, {"maneuver.delta": 0.2, "arm.link2.tip_mass": 0.5})."""
    parts = {f.name: getattr(config, f.name) for f in dataclasses.fields(Config)}
    for path, value in changes.items():
        top, *rest = _parse(path)
        if top not in parts:
            raise ConfigError(str(top), f"unknown key; allowed: {', '.join(parts)}")
        parts[top] = _replaced(parts[top], rest, value, path, str(top))
    return Config(**parts)


def replace_path(config: Config, path: str, value: Any) -> Config:
    """config with one value replaced and validated: replace_path(config, "maneuver.delta",
    0.2). Raises ConfigError naming the field and its allowed range."""
    return replace_paths(config, {path: value})


@cache
def field_metadata(path: str) -> Mapping[str, Any]:
    """The metadata (range, unit, doc, choices, int_range) of the field at a path."""
    cls: Any = Config
    meta: Mapping[str, Any] = {}
    for token in _parse(path):
        if isinstance(token, int):
            continue
        f = {f.name: f for f in dataclasses.fields(cls)}.get(token)
        if f is None:
            raise ConfigError(path, "not a configuration field")
        meta, cls = f.metadata, typing.get_type_hints(cls).get(token)
    return meta


def _flatten(data: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _flatten(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def config_from_dict(data: Mapping[str, Any]) -> Config:
    """Build and validate a Config from a nested dict (a parsed TOML document); unknown keys
    are refused by name."""
    return replace_paths(Config(), dict(_flatten(data)))


def config_to_dict(config: Config) -> dict[str, Any]:
    """The nested dict (TOML shape) of a config; tuples become lists."""
    data: dict[str, Any] = {}
    for path, value, _ in iter_fields(config):
        *tables, name = path.split(".")
        table = data
        for key in tables:
            table = table.setdefault(key, {})
        table[name] = list(value) if isinstance(value, tuple) else value
    return data


def _toml_value(value: Any) -> str:
    if isinstance(value, str):  # a JSON string is a TOML basic string, but for DEL
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def dict_to_toml(data: Mapping[str, Any], table: str = "") -> str:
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


MAX_CONFIG_BYTES = 1_000_000  # the largest configuration file read; a preset is about 1 KB
TOO_LARGE = f"larger than {MAX_CONFIG_BYTES:,} bytes (a preset is 1 KB)"  # why one is not read


def load_config(path: str | Path) -> Config:
    """Read a TOML configuration file; raises ConfigError (field named) or OSError (cannot
    open it). Only a regular file of at most MAX_CONFIG_BYTES of UTF-8 text is read: a FIFO,
    a device or a directory is refused before reading, so loading never waits or reads on."""
    source = str(path)
    return config_from_toml(_read_config_text(path, source), source)


def _open_nonblocking(path: str, flags: int) -> int:
    """os.open for open(..., opener=): opening a FIFO then does not wait for a writer."""
    return os.open(path, flags | os.O_NONBLOCK)


def _read_config_text(path: str | Path, source: str) -> str:
    with open(path, "rb", opener=_open_nonblocking) as file:
        if not stat.S_ISREG(os.fstat(file.fileno()).st_mode):
            raise ConfigError(source, "not a regular file (a FIFO or a device)")
        return config_text(file.read(MAX_CONFIG_BYTES + 1), source)


def config_text(data: bytes, source: str) -> str:
    """A configuration file's bytes as text: at most MAX_CONFIG_BYTES of UTF-8, or
    ConfigError naming `source`."""
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(source, TOO_LARGE)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(source, f"not UTF-8 text (at byte {exc.start})") from exc


def config_from_toml(text: str, source: str) -> Config:
    """A configuration from the text of a TOML file, checked as `load_config` checks a file;
    ConfigError names the field, or `source` (what the text is, e.g. its file) for text that
    is not valid TOML."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, f"not valid TOML: {exc}") from exc
    except ValueError as exc:  # int() refuses a literal of thousands of digits
        raise ConfigError(source, "not valid TOML: an integer with too many digits") from exc
    except RecursionError as exc:
        raise ConfigError(source, "not valid TOML: arrays or tables nested too deeply") from exc
    try:
        return config_from_dict(data)
    except RecursionError as exc:  # tables nested thousands deep: [a.a.a...]
        raise ConfigError(source, "tables nested too deeply") from exc


def preset_names() -> list[str]:
    """Names of the presets shipped with flexarm (assets/presets/ in the source tree)."""
    return sorted(p.name.removesuffix(".toml") for p in PRESETS.iterdir()
                  if p.name.endswith(".toml"))


def load_preset(name: str) -> Config:
    """Load a shipped preset by name (see `preset_names()`)."""
    if name not in preset_names():
        raise ConfigError("preset", f"unknown preset {name!r}; available: "
                                    f"{', '.join(preset_names())}")
    return config_from_toml(PRESETS.joinpath(f"{name}.toml").read_text(), f"preset {name}")
