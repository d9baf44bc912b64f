"""flexarm_core: near-minimum-time control of a flexible two-link arm (the physics only).

    >>> import flexarm_core as fc
    >>> result = fc.simulate(fc.load_preset("paper"))
    >>> result.metrics.tf_s
"""

from .config import (
    ArmParams,
    Config,
    ConfigError,
    ControllerGains,
    LinkParams,
    Maneuver,
    SimulationSettings,
    config_from_dict,
    config_to_dict,
    load_config,
    load_preset,
    preset_names,
)
from .model import ArmModel, build_model
from .reference import UnreachableTargetError
from .result import Metrics, SimResult
from .simulate import SimulationError, simulate

__version__ = "0.1.0"

__all__ = [
    "ArmModel",
    "ArmParams",
    "Config",
    "ConfigError",
    "ControllerGains",
    "LinkParams",
    "Maneuver",
    "Metrics",
    "SimResult",
    "SimulationError",
    "SimulationSettings",
    "UnreachableTargetError",
    "build_model",
    "config_from_dict",
    "config_to_dict",
    "load_config",
    "load_preset",
    "preset_names",
    "simulate",
]
