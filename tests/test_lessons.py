"""The lessons in assets/labs/: every number a lesson quotes comes from a run of its step (so
a change to the physics that changes an answer fails here) and is in the text of the screen the
lesson points to as the lesson writes it (tests/test_lesson_screens.py finds it there in the
browser), every lesson file is checked when read, and `flexarm lesson` lists and prints them."""

from __future__ import annotations

from functools import cache

import pytest
from cli_run import run_flexarm

import flexarm_core as fc
from app.explorer.results_text import (
    comparison_markdown,
    frequencies_markdown,
    metrics_markdown,
    other_references,
)
from app.explorer.run_queue import describe_failure
from app.lessons import (
    ARM_TAB,
    COMPARISON,
    RESULTS,
    STATUS_LINE,
    Lesson,
    LessonError,
    find_lesson,
    last_digit,
    lessons,
    measure,
    metric_names,
    numbers_in,
    parse_lesson,
)
from app.runs import KeptRun

LESSONS = lessons()
STEPS = [(lesson.number, step) for lesson in LESSONS for step in range(1, len(lesson.steps) + 1)]


@cache
def outcome(number: int, step: int) -> fc.SimResult | fc.UnreachableTargetError:
    """The run of a lesson's step, or the error of a step that fails by design (each run once
    per test session)."""
    lesson = find_lesson(number)
    assert lesson is not None
    return lesson.outcome(step)


def measured(number: int, step: int) -> dict[str, float]:
    """What the run of a lesson's step shows."""
    return measure(outcome(number, step))


def results_section(lesson: Lesson) -> str:
    return lesson.markdown.split("## What you should see", 1)[1].split("\n## ", 1)[0]


def test_nine_lessons_in_the_order_a_course_takes_them() -> None:
    assert [lesson.number for lesson in LESSONS] == [1, 2, 3, 4, 5, 6, 7, 8, 9]
    titles = [lesson.title for lesson in LESSONS]
    assert titles[0].startswith("The rigid reference") and "fails" in titles[5]
    assert "minimum time" in titles[6].lower()
    assert "root-moment feedback" in titles[7].lower()
    assert "class" in titles[8].lower()  # the one for a class with its instructor
    for lesson in LESSONS:
        assert lesson.preset in fc.preset_names()
        assert lesson.steps and lesson.expectations, lesson.source
        assert lesson.markdown.startswith(f"# {lesson.title}\n"), lesson.source
        assert "+++" not in lesson.markdown
        for heading in ("## Background", "## Steps in the explorer", "## Questions",
                        "## What you should see"):
            assert heading in lesson.markdown, (lesson.source, heading)


@pytest.mark.parametrize(("number", "step"), STEPS, ids=[f"lesson{n}-step{s}" for n, s in STEPS])
def test_every_quoted_number_comes_from_the_run(number: int, step: int) -> None:
    lesson = find_lesson(number)
    assert lesson is not None
    got = measured(number, step)
    wrong = [f"{e.metric}: the lesson says {e.value:g} ± {e.tolerance:g}, the run gives "
             f"{got.get(e.metric)!r}" for e in lesson.expected(step) if not e.met_by(got)]
    assert not wrong, f"{lesson.source}, step {step}: " + "; ".join(wrong)


@pytest.mark.parametrize("lesson", LESSONS, ids=[lesson.source for lesson in LESSONS])
def test_what_you_should_see_quotes_every_expected_number(lesson: Lesson) -> None:
    quoted = numbers_in(results_section(lesson))
    for e in lesson.expectations:
        shown = [token for token in quoted if float(token) == e.value]
        assert shown, f"{lesson.source}: {e.metric} = {e.value:g} is not in the text"
        assert any(last_digit(token) >= e.tolerance / 10 for token in shown), (
            f"{lesson.source}: {e.metric} is quoted with more digits than ± {e.tolerance:g}")


def screen_text(lesson: Lesson, step: int, screen: str) -> str:
    """The text the explorer shows on a screen after a lesson's step, made as the explorer
    makes it (session.py): the Results panel's metrics, the comparison table (this step's run
    current, the steps' before it kept), the Arm tab's frequencies or the status line."""
    shown = outcome(lesson.number, step)
    if screen == STATUS_LINE:
        assert isinstance(shown, fc.UnreachableTargetError)
        return describe_failure(shown)
    assert isinstance(shown, fc.SimResult)
    if screen == RESULTS:
        return metrics_markdown(shown, other_references(shown.config))
    if screen == ARM_TAB:
        return frequencies_markdown(shown.model.modes1, shown.model.modes2)
    assert screen == COMPARISON
    kept = [KeptRun(f"step {before}", outcome(lesson.number, before), (0, 0, 0))
            for before in range(1, step)]
    return comparison_markdown(f"step {step}", shown, kept)


@pytest.mark.parametrize("lesson", LESSONS, ids=[lesson.source for lesson in LESSONS])
def test_every_quoted_number_is_written_as_its_screen_shows_it(lesson: Lesson) -> None:
    """Each expected value, as the lesson writes it (same unit, same digits), is a number of
    the text its screen shows; a comparison's numbers are in the table after the last step."""
    last = len(lesson.steps)
    missing = [f"step {e.step}: {e.metric} = {e.quoted} on {e.screen}"
               for e in lesson.expectations
               if e.quoted not in numbers_in(screen_text(
                   lesson, last if e.screen == COMPARISON else e.step, e.screen))]
    assert not missing, f"{lesson.source}: not shown as quoted: " + "; ".join(missing)


def test_a_small_value_keeps_its_significant_digits_on_screen() -> None:
    """The ZVD-shaped minimum-time run leaves 4.9 µm at link 1's tip: the Results panel and the
    comparison table show 0.00491 mm (not 0.005, or 0.000), as lesson 7 quotes it."""
    lesson = find_lesson(7)
    assert lesson is not None
    (residual,) = [e for e in lesson.expected(4) if e.metric == "residual_tip_deflection_m_1"]
    assert (residual.quoted, residual.scale) == ("0.00491", 1e3)
    assert 4.85e-6 < measured(7, 4)["residual_tip_deflection_m_1"] < 4.95e-6
    assert "| residual tip deflection [mm] | 0.00491 |" in screen_text(lesson, 4, RESULTS)
    assert "| 0.0802 / 0.109 | 0.141 / " in screen_text(lesson, 4, COMPARISON)
    assert "| 0.00491 / " in screen_text(lesson, 4, COMPARISON)


def test_the_step_that_fails_by_design_reports_where_the_reference_rests() -> None:
    lesson = find_lesson(6)
    assert lesson is not None and lesson.step(1).fails == "UnreachableTargetError"
    with pytest.raises(fc.UnreachableTargetError) as caught:
        fc.simulate(lesson.config(1))
    assert caught.value.reached_deg is not None
    assert measure(caught.value) == pytest.approx(measured(6, 1))
    assert lesson.config(2).maneuver.reference == "joint"


def test_a_step_is_the_preset_with_its_values_set() -> None:
    lesson = find_lesson(3)
    assert lesson is not None
    config = lesson.config(2)
    preset = fc.load_preset(lesson.preset)
    assert config.maneuver.target_deg == (90.0, 10.0)
    assert config.controller.kind == "nontracking"
    assert config.arm == preset.arm and config.maneuver.delta == preset.maneuver.delta
    assert lesson.config(3).simulation.settle == 10.0
    with pytest.raises(IndexError, match="steps 1-3"):
        lesson.config(4)
    assert find_lesson(10) is None


GOOD = """+++
number = 9
title = "A test lesson"
preset = "paper"

[[steps]]
title = "Smooth"
values = { "maneuver.delta" = 0.2, "maneuver.target_deg[1]" = 20.0 }
expect = [{ metric = "tf_s", value = 1.25, tolerance = 0.01 }]
+++
# A test lesson

## What you should see

tf = 1.25 s.
"""


def test_a_valid_lesson_reads_back() -> None:
    lesson = parse_lesson(GOOD, "test.md")
    assert (lesson.number, lesson.title, lesson.preset) == (9, "A test lesson", "paper")
    assert lesson.steps[0].values == {"maneuver.delta": 0.2, "maneuver.target_deg[1]": 20.0}
    assert lesson.config(1).maneuver.target_deg == (45.0, 20.0)
    (e,) = lesson.expectations
    assert (e.step, e.metric, e.value, e.tolerance) == (1, "tf_s", 1.25, 0.01)
    assert e.met_by({"tf_s": 1.255}) and not e.met_by({"tf_s": 1.3})
    assert not e.met_by({"tf_s": float("nan")}) and not e.met_by({})
    assert lesson.markdown.startswith("# A test lesson\n")


@pytest.mark.parametrize(("old", "new", "field", "says"), [
    ('"maneuver.delta" = 0.2', '"maneuver.dleta" = 0.2', "steps[1].values", "maneuver.dleta"),
    ('"maneuver.delta" = 0.2', '"maneuver.delta" = -1.0', "steps[1].values", "maneuver.delta"),
    ('metric = "tf_s"', 'metric = "tf"', "steps[1].expect[1].metric", "no metric 'tf'"),
    ('metric = "tf_s"', 'metric = "link1_frequencies_hz_3"', "steps[1].expect[1].metric",
     "link1_frequencies_hz_2"),
    ("value = 1.25", "value = 1.26", "steps[1].expect[1].value", "does not quote 1.26"),
    ("tolerance = 0.01", "tolerance = 0.5", "steps[1].expect[1].value", "tolerance 0.5"),
    ("tolerance = 0.01", "tolerance = 0.0", "steps[1].expect[1].tolerance", "must be > 0"),
    ("value = 1.25", 'value = "1.25"', "steps[1].expect[1].value", "must be float"),
    ('preset = "paper"', 'preset = "papper"', "preset", "unknown preset"),
    ('title = "Smooth"', 'titel = "Smooth"', "steps[1].titel", "unknown key"),
    ('title = "Smooth"', 'title = "Smooth"\nfails = "Oops"', "steps[1].fails", "must be one of"),
    ("number = 9", "number = 0", "number", "1 or more"),
    ("# A test lesson", "# Another title", "title", "# A test lesson"),
    ("## What you should see", "## Results", "text", "What you should see"),
    ('preset = "paper"', "preset = ", "front matter", "not valid TOML"),
    ("+++\nnumber", "number", "front matter", "between two '+++' lines"),
    ('metric = "tf_s"', 'metric = "max_tip_deflection_m_1"', "steps[1].expect[1].unit",
     "needs unit = 'mm'"),
    ("tolerance = 0.01", 'tolerance = 0.01, unit = "ms"', "steps[1].expect[1].unit",
     "tf_s needs no unit"),
    ("tolerance = 0.01", 'tolerance = 0.01, screen = "Arm"', "steps[1].expect[1].screen",
     "must be one of Results, comparison, Arm tab for this step, got 'Arm'"),
    ("tolerance = 0.01", 'tolerance = 0.01, screen = "status line"',
     "steps[1].expect[1].screen", "must be one of Results, comparison, Arm tab"),
])
def test_a_broken_lesson_file_is_refused_naming_the_file_and_the_field(
        old: str, new: str, field: str, says: str) -> None:
    assert old in GOOD
    with pytest.raises(LessonError) as caught:
        parse_lesson(GOOD.replace(old, new, 1), "broken.md")
    assert caught.value.source == "broken.md" and caught.value.field == field
    assert str(caught.value).startswith(f"broken.md: {field}: ") and says in str(caught.value)


def test_a_step_without_expectations_is_checked_too() -> None:
    step = '\n[[steps]]\ntitle = "Heavy"\nvalues = { "arm.link2.tip_mass" = 500.0 }\n+++'
    with pytest.raises(LessonError, match=r"^late.md: steps\[2\].values: arm.link2.tip_mass"):
        parse_lesson(GOOD.replace("\n+++\n# A", step + "\n# A", 1), "late.md")


def test_the_metrics_a_lesson_may_quote_are_those_a_run_gives() -> None:
    lesson = find_lesson(1)
    assert lesson is not None
    assert set(measured(1, 1)) == metric_names(lesson.config(1))
    assert "link2_frequencies_hz_2" in metric_names(lesson.config(1))
    assert "warnings" not in metric_names(lesson.config(1))


def test_the_reported_angles_are_the_only_metrics_of_a_failing_step() -> None:
    text = GOOD.replace('title = "Smooth"', 'title = "Smooth"\nfails = "UnreachableTargetError"')
    with pytest.raises(LessonError, match="reached_deg_1, reached_deg_2"):
        parse_lesson(text, "failing.md")
    lesson = parse_lesson(text.replace('metric = "tf_s"', 'metric = "reached_deg_1"'), "ok.md")
    with pytest.raises(LessonError, match=r"steps\[1\].fails.*succeeded"):
        lesson.run(1)


def test_written_numbers_and_their_last_digit() -> None:
    assert numbers_in("g13 = −0.75, tf 1.2245 s, 8.0e-5 m, (90°, 10°).") == [
        "-0.75", "1.2245", "8.0e-5", "90", "10"]
    assert last_digit("1.2245") == pytest.approx(1e-4)
    assert last_digit("8.0e-5") == pytest.approx(1e-6)
    assert last_digit("45") == 1.0


def flexarm(args: list[str]) -> tuple[int, str, str]:
    """`flexarm ARGS` in this process: exit status, stdout, stderr."""
    done = run_flexarm(args)
    return done.returncode, done.stdout, done.stderr


def test_flexarm_lesson_list_and_show() -> None:
    status, out, err = flexarm(["lesson", "list"])
    assert (status, err) == (0, "")
    assert out.splitlines() == [f"{lesson.number}. {lesson.title}" for lesson in LESSONS]
    status, out, err = flexarm(["lesson", "show", "4"])
    assert (status, err) == (0, "")
    assert out == find_lesson(4).markdown
    assert out.startswith("# Root-moment feedback") and "+++" not in out


@pytest.mark.parametrize("args", [["lesson", "show", "10"], ["lesson", "show", "x"],
                                  ["lesson", "show"], ["lesson", "list", "2"]])
def test_flexarm_lesson_refuses_a_bad_number_in_one_line(args: list[str]) -> None:
    status, out, err = flexarm(args)
    assert status == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("flexarm: error: lesson "), err


@pytest.mark.parametrize("digits", [400, 5000], ids=["400 digits", "5000 digits"])
def test_flexarm_lesson_refuses_a_huge_number_naming_the_lessons(digits: int) -> None:
    """int() refuses to read more than 4300 digits; the lesson's number is never read so."""
    status, out, err = flexarm(["lesson", "show", "9" * digits])
    assert status == 2 and out == ""
    numbers = ", ".join(str(lesson.number) for lesson in LESSONS)
    assert len(err.splitlines()) == 1 and err.startswith(
        f"flexarm: error: lesson show N: N must be one of {numbers}, got '999"), err
    assert len(err) < 200  # the number is quoted cut short


def test_flexarm_lesson_show_reads_the_number_as_written() -> None:
    assert flexarm(["lesson", "show", "04"]) == flexarm(["lesson", "show", "4"])
