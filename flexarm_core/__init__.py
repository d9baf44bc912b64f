# ruff: noqa: E402  (FLEXARM_PURE_PYTHON must take effect before the submodules are imported)
"""flexarm_core: near-minimum-time control of a flexible two-link arm (the physics only).

    >>> import flexarm_core as fc
    >>> result = fc.simulate(fc.load_preset("paper"))
    >>> result.metrics.tf_s

Importing it loads numpy and no scipy: a run needs none (its roots, piecewise polynomials and
generalized eigenvalues are its own).

FLEXARM_PURE_PYTHON=1 in the environment runs the integrator's source as plain Python instead
of its compiled extension (same results, far slower: for debugging and for comparison).
"""

import importlib.util
import os
import sys
from pathlib import Path


def _load_integrator_source() -> None:
    """Import integrator.py itself as flexarm_core.integrator, before anything imports the
    compiled extension of that name."""
    spec = importlib.util.spec_from_file_location(
        f"{__name__}.integrator", Path(__file__).with_name("integrator.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)


if os.environ.get("FLEXARM_PURE_PYTHON") == "1":
    _load_integrator_source()

from .config import (
    ArmParams,
    Config,
    ConfigError,
    ControllerGains,
    LinkParams,
    Maneuver,
    SimulationSettings,
    config_from_dict,
    config_from_toml,
    config_to_dict,
    config_to_toml,
    get_path,
    iter_changed_fields,
    iter_fields,
    load_config,
    load_preset,
    preset_names,
    replace_path,
    replace_paths,
)
from .minimum_time import MinimumTimeError
from .model import ArmModel, build_model
from .reference import UnreachableTargetError
from .result import Metrics, Series, SimResult
from .simulation import RunBudget, SimulationError, reference_times, run_budget, simulate
from .sweeps import Sweep, SweepResult, sweep
from .tune import Tune, TuneResult, tune_gains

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
    "MinimumTimeError",
    "RunBudget",
    "Series",
    "SimResult",
    "SimulationError",
    "SimulationSettings",
    "Sweep",
    "SweepResult",
    "Tune",
    "TuneResult",
    "UnreachableTargetError",
    "build_model",
    "config_from_dict",
    "config_from_toml",
    "config_to_dict",
    "config_to_toml",
    "get_path",
    "iter_changed_fields",
    "iter_fields",
    "load_config",
    "load_preset",
    "preset_names",
    "reference_times",
    "replace_path",
    "replace_paths",
    "run_budget",
    "simulate",
    "sweep",
    "tune_gains",
]
