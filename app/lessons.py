"""The lessons: labs an instructor can print or project, each tied to runs of the tool.

A lesson is one Markdown file in assets/labs/ (installed as the package data app.labs). It
starts with a TOML front matter between two `+++` lines that names its preset, the steps (each
the preset with some configuration values set) and the numbers its text quotes:

    +++
    number = 1
    title = "The rigid reference: δ and tf"
    preset = "paper"

    [[steps]]
    title = "Bang-bang: δ = 0"
    values = { "maneuver.delta" = 0.0 }    # configuration paths as flexarm_core names them
    expect = [                              # metric: a key of sweeps.metric_columns
        { metric = "tf_s", value = 1.1218, tolerance = 0.0005 },
        { metric = "residual_tip_deflection_m_2", value = 0.154, unit = "mm", tolerance = 0.005 },
    ]
    +++
    # The rigid reference: δ and tf
    ...
    ## What you should see
    ... tf = 1.1218 s ... 0.154 mm ...

Steps count from 1; each is the preset with its values set (not the step before it). A step
whose run fails by design names its error (`fails = "UnreachableTargetError"`); its
expectations are then the angles the error reports, "reached_deg_1" and "reached_deg_2".

A lesson quotes every number as the explorer shows it, in the same unit and the same digits
(results_text.py), and so does its front matter: a value and its tolerance are in the unit shown,
which a metric shown in another unit than its own names (`unit = "mm"` for the tip deflections,
`"%"` for the peak torque ratio: SHOWN_UNITS). An expectation's `screen` says where the explorer
shows it (SCREENS): the Results panel's metrics (the default), the comparison table after the
lesson's last step (the run of each step before it kept, as lesson 7 has them kept), the modal
frequencies of the Arm tab, or the status line (for a step that fails, and only then; its
default).

Every lesson is checked when it is read: each step's values on the preset (replace_paths), each
metric's name, unit and screen, and that the "What you should see" section quotes each expected
value as written in the front matter, with no digit finer than a tenth of its tolerance. An
error names the file and the field. tests/test_lessons.py runs every step and checks each quoted
number against the run (so a change to the physics that changes a lesson's answer fails there)
and against the text of its screen; tests/test_lesson_screens.py finds it on that screen in
the browser.
"""

from __future__ import annotations

import itertools
import math
import re
import threading
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from typing import Any

import flexarm_core as fc
from flexarm_core.sweeps import metric_columns, metric_names

from .explorer.results_text import shown_unit

LABS = files("app.labs")  # package data: assets/labs/ in the source tree
FENCE = "+++"  # the line before and after the front matter
RESULTS_HEADING = "## What you should see"
# The errors a step may fail with by design, and the values each reports.
ERROR_METRICS = {"UnreachableTargetError": ("reached_deg_1", "reached_deg_2")}
# Where the explorer shows the numbers a lesson quotes (an expectation's `screen`).
RESULTS, COMPARISON, ARM_TAB, STATUS_LINE = "Results", "comparison", "Arm tab", "status line"
SCREENS = (RESULTS, COMPARISON, ARM_TAB, STATUS_LINE)
# A number as the text writes it: 1.2245, -0.75, 8.0e-5 (not the 13 of "g13").
NUMBER = re.compile(r"(?<![\w.\-])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


class LessonError(ValueError):
    """A lesson file that does not hold a valid lesson; names the file and the field."""

    def __init__(self, source: str, field: str, message: str) -> None:
        super().__init__(f"{source}: {field}: {message}")
        self.source = source
        self.field = field


@dataclass(frozen=True)
class Step:
    """One step of a lesson: the preset with `values` set (configuration path -> value)."""

    title: str
    values: dict[str, Any]
    fails: str | None = None  # the error class its run raises by design (ERROR_METRICS)


@dataclass(frozen=True)
class Expectation:
    """A number the lesson quotes: `metric` of the run of step `step` (counted from 1) is
    `value` within `tolerance`, both in the unit the explorer shows it in (`scale` of them to
    the metric's own unit: 1e3 for a metric in m shown in mm). The lesson writes it as `quoted`
    and the explorer shows it on `screen` (one of SCREENS)."""

    step: int
    metric: str  # a key of metric_columns, or one of ERROR_METRICS for a step that fails
    value: float
    tolerance: float
    quoted: str = ""  # as "What you should see" writes it, to the most digits: "0.0491"
    screen: str = RESULTS
    scale: float = 1.0

    def met_by(self, measured: Mapping[str, float]) -> bool:
        """Whether a run's measured values (see `measure`, in the metrics' own units) agree
        with this one."""
        got = measured.get(self.metric)
        return got is not None and abs(got * self.scale - self.value) <= self.tolerance


ANSWER_HEADING = "## What you should see"  # what a lesson's answer section begins with


@dataclass(frozen=True)
class Lesson:
    """A lesson: its steps, the numbers it quotes and its text (Markdown, without the front
    matter; it begins with `# title`)."""

    number: int
    title: str
    preset: str
    steps: tuple[Step, ...]
    expectations: tuple[Expectation, ...]
    markdown: str
    source: str  # the file it was read from

    @property
    def text(self) -> str:
        """The lesson without its answer (`answer`)."""
        return self.markdown.partition(ANSWER_HEADING)[0].rstrip() + "\n"

    @property
    def answer(self) -> str:
        """Its "What you should see" section, the answer to its questions ("" if none)."""
        _, heading, answer = self.markdown.partition(ANSWER_HEADING)
        return heading + answer if heading else ""

    def step(self, number: int) -> Step:
        """Step `number`, counted from 1."""
        if not 1 <= number <= len(self.steps):
            raise IndexError(f"lesson {self.number} has steps 1-{len(self.steps)}, not {number}")
        return self.steps[number - 1]

    def config(self, step: int) -> fc.Config:
        """The configuration of a step (counted from 1): the preset with its values set."""
        return fc.replace_paths(fc.load_preset(self.preset), self.step(step).values)

    def expected(self, step: int) -> tuple[Expectation, ...]:
        """The expectations of one step."""
        return tuple(e for e in self.expectations if e.step == step)

    def run(self, step: int) -> dict[str, float]:
        """Simulate a step and return what it measures (see `measure`). A step that fails by
        design gives the values its error reports; any other outcome raises."""
        return measure(self.outcome(step))

    def outcome(self, step: int) -> fc.SimResult | fc.UnreachableTargetError:
        """Simulate a step: its result, or the error of a step that fails by design; any
        other outcome raises."""
        expected_error = self.step(step).fails
        try:
            result = fc.simulate(self.config(step))
        except fc.UnreachableTargetError as exc:
            if expected_error != type(exc).__name__:
                raise
            return exc
        if expected_error is not None:
            raise LessonError(self.source, f"steps[{step}].fails",
                              f"the run should fail with {expected_error}, but it succeeded")
        return result


def measure(outcome: fc.SimResult | fc.UnreachableTargetError) -> dict[str, float]:
    """The values a run shows, by metric name: the metric columns of a result (a missing
    settling time is NaN), or the angles where an unreachable target's reference comes to rest
    (reached_deg_1, reached_deg_2; NaN if it does not come to rest)."""
    if isinstance(outcome, fc.UnreachableTargetError):
        reached = outcome.reached_deg or (math.nan, math.nan)
        names = ERROR_METRICS["UnreachableTargetError"]
        return {name: float(v) for name, v in zip(names, reached, strict=True)}
    return {k: v for k, v in metric_columns(outcome.metrics).items() if isinstance(v, float)}


def lessons() -> list[Lesson]:
    """The lessons shipped with flexarm, by number."""
    return list(_shipped())


def find_lesson(number: int) -> Lesson | None:
    """The shipped lesson with this number, or None."""
    return next((lesson for lesson in _shipped() if lesson.number == number), None)


def _shipped() -> tuple[Lesson, ...]:
    """Every lesson file of the package, read and checked once, by number (0.15 s): the
    first tabs of a class, opened at once, ask together, and wait for one of them to read."""
    with _READING:
        return _read_shipped()


_READING = threading.Lock()


@cache
def _read_shipped() -> tuple[Lesson, ...]:
    found = sorted((parse_lesson(path.read_text(encoding="utf-8"), path.name)
                    for path in LABS.iterdir() if path.name.endswith(".md")),
                   key=lambda lesson: lesson.number)
    for before, after in itertools.pairwise(found):
        if before.number == after.number:
            raise LessonError(after.source, "number",
                              f"lesson {after.number} is also {before.source}")
    return tuple(found)


def parse_lesson(text: str, source: str) -> Lesson:
    """Read and check one lesson file's text; raises LessonError naming `source` and the field."""
    front, body = _split(text.replace("\r\n", "\n"), source)
    try:
        data = tomllib.loads(front)
    except tomllib.TOMLDecodeError as exc:
        raise LessonError(source, "front matter", f"not valid TOML: {exc}") from exc
    _check_keys(data, {"number", "title", "preset", "steps"}, source, "")
    number = _typed(data, "number", int, source, "number")
    if number < 1:
        raise LessonError(source, "number", f"must be 1 or more, got {number}")
    title = _typed(data, "title", str, source, "title")
    if not body.lstrip("\n").startswith(f"# {title}\n"):
        raise LessonError(source, "title", f"the text must begin with the heading '# {title}'")
    preset = _typed(data, "preset", str, source, "preset")
    if preset not in fc.preset_names():
        raise LessonError(source, "preset", f"unknown preset {preset!r}; available: "
                                            f"{', '.join(fc.preset_names())}")
    items = _tables(data, "steps", source, "steps")
    if not items:
        raise LessonError(source, "steps", "a lesson needs at least one step ([[steps]])")
    steps = tuple(_step(item, source, f"steps[{i}]") for i, item in enumerate(items, start=1))
    lesson = Lesson(number, title, preset, steps, (), body, source)
    metrics = [_step_metrics(lesson, i) for i in range(1, len(steps) + 1)]
    section = _results_section(body, source)
    expectations = tuple(
        _expectation(expect, source, i, metrics[i - 1], steps[i - 1].fails is not None,
                     section, f"steps[{i}].expect[{j}]")
        for i, item in enumerate(items, start=1)
        for j, expect in enumerate(_tables(item, "expect", source, f"steps[{i}].expect"),
                                   start=1))
    return Lesson(number, title, preset, steps, expectations, body, source)


def _split(text: str, source: str) -> tuple[str, str]:
    """(front matter, body) of a lesson file."""
    lines = text.split("\n")
    if lines[0] != FENCE or FENCE not in lines[1:]:
        raise LessonError(source, "front matter",
                          f"the file must begin with a TOML front matter between two "
                          f"'{FENCE}' lines")
    end = lines.index(FENCE, 1)
    return "\n".join(lines[1:end]), "\n".join(lines[end + 1:])


def _check_keys(data: Mapping[str, Any], allowed: set[str], source: str, prefix: str) -> None:
    """Refuse a key that is not allowed, named as prefix + key (e.g. "steps[2].valuse")."""
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise LessonError(source, f"{prefix}{unknown[0]}",
                          f"unknown key; allowed: {', '.join(sorted(allowed))}")


def _typed(data: Mapping[str, Any], key: str, kind: type, source: str, field: str) -> Any:
    """data[key], which must be there and of this type (an int counts as a float)."""
    if key not in data:
        raise LessonError(source, field, "missing")
    value = data[key]
    number = kind is float and isinstance(value, int)
    if isinstance(value, bool) or not (isinstance(value, kind) or number):
        raise LessonError(source, field, f"must be {kind.__name__}, got {value!r}")
    return float(value) if number else value


def _tables(data: Mapping[str, Any], key: str, source: str, field: str) -> list[dict[str, Any]]:
    """data[key], an array of tables (empty if missing)."""
    items = data.get(key, [])
    if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
        raise LessonError(source, field, "must be an array of tables")
    return items


def _step(item: dict[str, Any], source: str, field: str) -> Step:
    _check_keys(item, {"title", "values", "fails", "expect"}, source, f"{field}.")
    title = _typed(item, "title", str, source, f"{field}.title")
    values = dict(_flatten(_typed(item, "values", dict, source, f"{field}.values")))
    fails = item.get("fails")
    if fails is not None and fails not in ERROR_METRICS:
        raise LessonError(source, f"{field}.fails",
                          f"must be one of {', '.join(ERROR_METRICS)}, got {fails!r}")
    return Step(title, values, fails)


def _step_metrics(lesson: Lesson, step: int) -> set[str]:
    """The metric names a run of this step gives; checks the step's values on the preset."""
    try:
        config = lesson.config(step)
    except fc.ConfigError as exc:
        raise LessonError(lesson.source, f"steps[{step}].values", str(exc)) from exc
    fails = lesson.step(step).fails
    return set(ERROR_METRICS[fails]) if fails else metric_names(config)


def _flatten(values: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(path, value) of a table of values: {maneuver = {delta = 0.1}} as "maneuver.delta"."""
    for key, value in values.items():
        if isinstance(value, dict):
            yield from _flatten(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _results_section(body: str, source: str) -> str:
    """The text of the "What you should see" section (up to the next heading of its level)."""
    lines = body.split("\n")
    if RESULTS_HEADING not in lines:
        raise LessonError(source, "text", f"has no '{RESULTS_HEADING}' section")
    start = lines.index(RESULTS_HEADING) + 1
    end = next((i for i in range(start, len(lines)) if re.match(r"#{1,2} ", lines[i])),
               len(lines))
    return "\n".join(lines[start:end])


def _expectation(item: dict[str, Any], source: str, step: int, metrics: set[str],
                 fails: bool, section: str, field: str) -> Expectation:
    """One expectation of a step, checked: its metric is one of `metrics`, in the unit and on
    a screen the explorer shows it in (a step that `fails` on the status line, and only such
    a step), and the results section quotes its value."""
    _check_keys(item, {"metric", "value", "tolerance", "unit", "screen"}, source, f"{field}.")
    metric = _typed(item, "metric", str, source, f"{field}.metric")
    if metric not in metrics:
        raise LessonError(source, f"{field}.metric", f"no metric {metric!r}; a run of this "
                                                     f"step has {', '.join(sorted(metrics))}")
    unit, scale = shown_unit(metric) or (None, 1.0)
    if item.get("unit") != unit:
        says = "no unit: the explorer shows it in its own" if unit is None else (
            f"unit = {unit!r}: the explorer shows it in {unit}")
        raise LessonError(source, f"{field}.unit", f"{metric} needs {says}")
    screen = item.get("screen", STATUS_LINE if fails else RESULTS)
    if screen not in SCREENS or (screen == STATUS_LINE) != fails:
        allowed = [STATUS_LINE] if fails else [s for s in SCREENS if s != STATUS_LINE]
        raise LessonError(source, f"{field}.screen",
                          f"must be one of {', '.join(allowed)} for this step, got {screen!r}")
    value = _typed(item, "value", float, source, f"{field}.value")
    tolerance = _typed(item, "tolerance", float, source, f"{field}.tolerance")
    if not tolerance > 0:
        raise LessonError(source, f"{field}.tolerance", f"must be > 0, got {tolerance}")
    quotes = [token for token in numbers_in(section)
              if float(token) == value and last_digit(token) >= tolerance / 10]
    if not quotes:
        raise LessonError(source, f"{field}.value",
                          f"'{RESULTS_HEADING[3:]}' does not quote {value:g} with a last digit "
                          f"of at least a tenth of the tolerance {tolerance:g}")
    quoted = min(quotes, key=last_digit)  # 90.000 of "arm ends at 90.000", not the target 90
    return Expectation(step, metric, value, tolerance, quoted, screen, scale)


def numbers_in(text: str) -> list[str]:
    """The numbers a text writes, as written ("−" read as a minus sign)."""
    return NUMBER.findall(text.replace("−", "-"))


def last_digit(token: str) -> float:
    """The place value of a written number's last digit: 1.2245 -> 1e-4, 8.0e-5 -> 1e-6."""
    mantissa, _, exponent = token.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)
