"""The shape of the code and of what is installed: no import cycles, one home per controller
kind, and a wheel that works outside the source tree (presets included)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

from flexarm_core.config import CONTROLLER_KINDS
from flexarm_core.controller import CONTROL_LAWS

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("app", "flexarm_core")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, name: str) -> set[str]:
    """The project modules a module imports, at the top level or inside functions."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    return found


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}
    return {name: {m for m in imports_of(path, name) if m in modules and m != name}
            for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of imports as [a, b, ..., a], or None (depth-first search)."""
    state: dict[str, str] = {}  # "open" while on the current path, then "done"
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        path.append(node)
        for child in sorted(graph[node]):
            if state.get(child) == "open":
                return [*path[path.index(child):], child]
            if child not in state and (cycle := visit(child)):
                return cycle
        state[node] = "done"
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_import_walk_finds_a_cycle_when_there_is_one() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_module_imports_itself_through_others() -> None:
    graph = import_graph()
    assert "app.explorer.session" in graph["app.explorer.server"]  # the walk sees imports
    assert "flexarm_core.controller" in graph["flexarm_core.simulation"]
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph) or [])


MAX_CLASS_LINES = 300  # a class a newcomer can read in one sitting


def test_no_class_in_the_app_is_over_300_lines() -> None:
    """The explorer's parts stay small: a class that grows past this splits into parts."""
    long = [f"{path.relative_to(ROOT)}: {node.name}, {node.end_lineno - node.lineno + 1} lines"
            for path in sorted((ROOT / "app").rglob("*.py"))
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.ClassDef)
            and node.end_lineno - node.lineno + 1 > MAX_CLASS_LINES]
    assert not long, long


def test_every_controller_kind_has_its_control_law() -> None:
    assert tuple(CONTROL_LAWS) == CONTROLLER_KINDS


def test_a_wheel_runs_outside_the_source_tree(tmp_path: Path) -> None:
    """Build the wheel, install it into a fresh environment (its dependencies are taken from
    this one's site-packages, without the editable checkout) and simulate a shipped preset
    from a directory that is not the checkout."""
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--quiet", "-w", str(wheels), str(ROOT)], check=True, timeout=600)
    (wheel,) = wheels.glob("flexarm-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"flexarm_core/presets/paper.toml", "flexarm_core/py.typed"} <= names
    env_dir = tmp_path / "env"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; "
                                "print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # The dependencies: this environment's site-packages as a plain path (its .pth files, the
    # editable install among them, are not read from there).
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                    "--no-deps", "--quiet", str(wheel)], check=True, timeout=300)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(python), "-c", "import flexarm_core; print(flexarm_core.__file__)"],
                           cwd=outside, env=env, capture_output=True, text=True, check=True)
    assert Path(where.stdout.strip()).is_relative_to(site), where.stdout  # the wheel's copy
    run = subprocess.run([str(env_dir / "bin" / "flexarm"), "simulate", "--preset", "paper",
                          "--json"], cwd=outside, env=env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    assert '"tf_s": 1.22' in run.stdout
    listed = subprocess.run([str(python), "-c", "import flexarm_core as fc; "
                             "print(fc.preset_names())"], cwd=outside, env=env,
                            capture_output=True, text=True, check=True)
    assert "de-luca-siciliano-1991" in listed.stdout and "paper" in listed.stdout
