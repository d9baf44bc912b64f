"""A short command imports only what it uses: `flexarm simulate` loads neither the explorer
(viser) nor the figures (matplotlib) nor the recordings (rerun) nor scipy nor a type checker,
and `import flexarm_core` loads none of these until a function needs them."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
from pathlib import Path

import pytest

from app import cli, launch
from app.explorer import server
from flexarm_core import sweeps

ROOT = Path(__file__).resolve().parent.parent
# A fresh interpreter runs the code, then prints the top-level names of every module it
# imported as one JSON line after whatever the code printed.
REPORT_MODULES = ("\nimport json, sys\n"
                  "print(json.dumps(sorted({name.partition('.')[0] for name in sys.modules}"
                  " | set(sys.modules))))\n")


def modules_after(code: str) -> tuple[list[str], set[str]]:
    """(the lines `code` printed, the modules imported once it ran) in a fresh interpreter."""
    done = subprocess.run([sys.executable, "-c", code + REPORT_MODULES], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    *printed, modules = done.stdout.splitlines()
    return printed, set(json.loads(modules))


def test_simulate_imports_no_explorer_figures_or_recordings() -> None:
    printed, modules = modules_after(
        "from app import cli\ncli.main(['simulate', '--preset', 'paper', '--json'])")
    metrics = json.loads(printed[0])  # the command ran to its output
    assert 0.5 < metrics["tf_s"] < 3.0 and metrics["reference_tf_s"]["minimum-time"] > 0
    assert "tyro" in modules and "numpy" in modules  # the report sees imports
    assert sorted(modules & {"viser", "matplotlib", "rerun", "rerun_bindings", "rerun_cli"}) == []
    # nor scipy: the roots and eigenvalues a run needs are the core's own (roots.py, model.py)
    assert "scipy" not in modules
    # nor the type checker tyro reaches for with options typed `X | None` (about 0.1 s)
    assert "typeguard" not in modules


def test_importing_the_physics_or_running_it_loads_no_scipy() -> None:
    printed, modules = modules_after(
        "import flexarm_core as fc\nprint(fc.simulate(fc.load_preset('paper')).metrics.tf_s)")
    assert 0.5 < float(printed[0]) < 3.0 and "numpy" in modules  # it ran; imports are seen
    assert "scipy" not in modules


def test_the_serve_command_takes_the_explorers_options() -> None:
    """cli.serve imports the explorer only when it runs, so it declares the options itself
    (with their help): they are the explorer's, with its defaults, passed on by name."""
    def options(function: object) -> list[tuple[str, object]]:
        return [(p.name, p.default) for p in inspect.signature(function).parameters.values()]

    assert options(cli.serve) == options(server.serve)


def test_the_console_script_imports_only_the_standard_library_before_the_command() -> None:
    _, modules = modules_after("import app.launch")
    assert "app.launch" in modules  # the report sees imports
    assert sorted(modules & {"numpy", "scipy", "flexarm_core", "tyro", "app.cli"}) == []
    assert launch.WORKER_PRELOAD == sweeps.WORKER_PRELOAD  # the server the workers fork from


@pytest.mark.parametrize(("args", "local"), [
    (["sweep", "--preset", "paper", "--vary", "maneuver.delta=0:0.3:4", "-o", "out"], True),
    (["tune", "--preset", "paper", "-o", "out"], True),
    (["sweep", "--vary", "maneuver.delta=0.1", "--scheduler", "tcp://h:8786", "-o", "o"], False),
    (["tune", "--scheduler=tcp://h:8786", "-o", "out"], False),
    (["sweep", "--help"], False),
    (["simulate", "--preset", "paper"], False),
    (["serve"], False),
    ([], False),
])
def test_a_sweep_or_tune_on_local_workers_starts_their_server_first(args: list[str],
                                                                    local: bool) -> None:
    assert launch.uses_local_workers(args) == local
