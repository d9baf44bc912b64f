"""The report page (app/report.py): what it holds of a run, its kept runs and a lesson step,
hostile text shown as text, nothing fetched from elsewhere, its size; `flexarm report`; the
explorer's "Download report (.html)"; and `show` for notebooks. The page in a browser is
tests/test_browser.py's; the example notebook is run by tests/test_notebook.py."""

from __future__ import annotations

import base64
import html
import json
import math
import re
from functools import cache
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zstandard
from cli_run import run_flexarm
from html_page import Page

import flexarm_core as fc
from app import style
from app.chart_data import CHARTS, KEPT_LABELS
from app.lessons import find_lesson, lessons
from app.notebook import show
from app.report import report_html
from app.report_scene import FRAMES_PER_S, MAX_ARM_FRAMES, frame_times
from app.runs import MAX_KEPT, KeptRun
from app.style import KEPT
from flexarm_core.result import SERIES_INFO

HOSTILE = "<script>alert(1)</script>"
# The only http:// the page may hold: XML namespace names (a name, never fetched).
NAMESPACES = {"http://www.w3.org/2000/svg", "http://www.w3.org/1999/xhtml",
              "http://www.w3.org/1999/xlink", "http://www.w3.org/1998/Math/MathML",
              "http://www.w3.org/XML/1998/namespace", "http://www.w3.org/2000/xmlns/"}


@cache
def paper() -> fc.SimResult:
    return fc.simulate(fc.load_preset("paper"))


def with_delta(delta: float) -> fc.SimResult:
    return fc.simulate(fc.replace_path(fc.load_preset("paper"), "maneuver.delta", delta))


def kept_runs(*pairs: tuple[str, fc.SimResult]) -> list[KeptRun]:
    return [KeptRun(label, run, color) for (label, run), color in zip(pairs, KEPT, strict=False)]


def recorded_scene(player: str) -> dict:
    """What viser's page plays: the scene recording inside it (base64 of a zstd frame of
    [8-byte length][msgpack of durationSeconds, messages, ...][buffers])."""
    data = re.search(r'window\.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', player)
    assert data is not None, "the player holds no scene"
    raw = base64.b64decode(data[1])
    inner = zstandard.ZstdDecompressor().decompress(raw[8:],
                                                    max_output_size=int.from_bytes(raw[:8],
                                                                                   "little"))
    length = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8:8 + length])


def test_each_kept_run_has_a_colour_of_its_own_and_no_quantitys() -> None:
    """As many colours as a tab keeps runs, each far (in RGB) from the others and from every
    joint's and quantity's colour, so a kept run is never read as another or as a series."""
    named = {name: value for name, value in vars(style).items() if name.isupper()
             and isinstance(value, tuple) and len(value) == 3 and isinstance(value[0], int)}
    assert {"SHOULDER", "ELBOW", "PEAK", "PAYLOAD"} <= set(named)
    assert len(set(KEPT)) == MAX_KEPT
    for i, color in enumerate(KEPT):
        for other in (*KEPT[i + 1:], *named.values()):
            assert math.dist(color, other) >= 60, (color, other)


def test_a_report_shows_the_run_and_each_kept_run_with_its_tf_and_label() -> None:
    runs = {"δ = 0": with_delta(0.0), "δ = 0.3": with_delta(0.3)}
    page = Page(report_html(paper(), "the paper's δ", kept_runs(*runs.items())))
    compared = page.table_with("current: the paper's δ")
    assert compared[0][1:] == ["current: the paper's δ", "δ = 0", "δ = 0.3"]
    tf_row = next(row for row in compared if row[0] == "tf [s]")
    # The paper preset's tf (README, lesson 1) and the kept runs' own
    assert tf_row[1:] == ["1.2245", *(f"{r.metrics.tf_s:.4f}" for r in runs.values())]
    assert tf_row[2] == "1.1218" and tf_row[3] == "1.4457"  # lesson 1's quoted values
    assert "tf = 1.2245 s" in page.body_text
    every = page.table_with("metric")
    assert every[0] == ["metric", "the paper's δ", "δ = 0", "δ = 0.3"]
    # The 3D view's legend and the charts' name each kept run
    assert "kept: δ = 0.3" in page.body_text
    assert "δ = 0: θ1" in page.body_text


def test_every_series_of_a_chart_is_in_the_charts_unit() -> None:
    """A chart converts its series with one factor (units.on_screen of its unit)."""
    for chart in CHARTS:
        assert {SERIES_INFO[name].unit for name in chart.series} == {chart.unit}, chart.title


def test_a_kept_runs_joints_differ_by_line_and_its_runs_by_colour() -> None:
    """In every chart's legend, as drawn: the two series of a kept run (shoulder and elbow,
    link 1 and link 2) in the run's one colour, the first solid and the second dashed; two
    kept runs in two colours."""
    runs = {"δ = 0": with_delta(0.0), "δ = 0.3": with_delta(0.3)}
    html = report_html(paper(), "the paper's δ", kept_runs(*runs.items()))
    items = re.findall(r'<li><svg[^>]*><line [^>]*stroke="(#[0-9a-f]{6})"[^>]*?'
                       r'(stroke-dasharray="[^"]+")?/></svg>([^<]+)</li>', html)
    for chart in CHARTS:
        if len(chart.kept) != 2:
            continue
        colours = []
        for label in runs:
            (first, second) = [(colour, dash) for colour, dash, name in items
                               if name.startswith(f"{label}: ")
                               and name.removeprefix(f"{label}: ") in
                               {KEPT_LABELS[n] for n in chart.kept}][:2]
            assert first[0] == second[0], (chart.title, label)
            assert first[1] == "" and second[1] != "", (chart.title, label)
            colours.append(first[0])
        assert colours[0] != colours[1], chart.title


def test_a_report_lists_every_parameter_with_its_unit_and_the_version() -> None:
    config = fc.load_preset("paper")
    page = Page(report_html(paper()))
    table = page.table_with("parameter")
    shown = {row[0]: row[1:] for row in table[1:]}
    for path, _, meta in fc.iter_fields(config):
        if "doc" in meta:
            assert path in shown, path
            assert shown[path][1] == meta.get("unit", ""), path
    assert shown["maneuver.delta"][0] == "0.1"
    assert f"flexarm {fc.__version__}" in page.body_text
    assert "No warnings." in page.body_text


def test_the_differences_of_the_kept_runs_are_listed() -> None:
    slow = fc.simulate(fc.replace_paths(fc.load_preset("paper"),
                                        {"maneuver.delta": 0.2, "controller.g13": -0.5}))
    page = Page(report_html(paper(), None, kept_runs(("slower", slow))))
    table = page.table_with("kept run")
    assert sorted(row[1:4] for row in table[1:]) == [
        ["controller.g13", "-0.5", "-0.25"], ["maneuver.delta", "0.2", "0.1"]]


def test_hostile_labels_and_names_show_as_text() -> None:
    name, description = '<img src=x onerror="alert(2)">', "</p><b>bold</b> & <!-- more"
    config = fc.replace_paths(fc.load_preset("paper"),
                              {"name": name, "description": description})
    result = fc.simulate(config)
    kept = kept_runs((f"{HOSTILE} | *x* [a](javascript:alert(3))", with_delta(0.2)),
                     ("</script><script>alert(4)</script>", with_delta(0.3)))
    text = report_html(result, HOSTILE, kept)
    page = Page(text)
    tags = {tag for tag, _ in page.elements}
    assert "img" not in tags and "b" not in tags and "a" not in tags
    # The page's own scripts only: its one script and each time chart's data, as JSON
    kinds = [attrs.get("type") for tag, attrs in page.elements if tag == "script"]
    assert kinds == [*["application/json"] * len(CHARTS), None]
    for script in page.scripts[:-1]:
        assert HOSTILE in "".join(json.loads(script)["labels"])
    body = page.body_text
    for shown in (name, HOSTILE, "</script><script>alert(4)</script>"):
        assert shown in body, shown
    assert " ".join(description.split()) in body
    compared = page.table_with("current:")
    assert compared[0][1:] == [f"current: {HOSTILE}",
                               f"{HOSTILE} | *x* [a](javascript:alert(3))",
                               "</script><script>alert(4)</script>"]
    assert html.unescape(re.search(r"<title>(.*?)</title>", text)[1]) == \
        f"flexarm: {name} · {HOSTILE}"


def test_the_page_loads_nothing_from_elsewhere() -> None:
    text = report_html(paper(), None, kept_runs(("δ = 0.3", with_delta(0.3))))
    page = Page(text)
    player = page.player()
    for document in (text, player):
        assert set(re.findall(r"https?://[^\s\"'<>)&]*", document)) <= NAMESPACES
    for tag, attrs in Page(text).elements + Page(player).elements:
        for key in ("src", "href", "data", "poster", "action"):
            value = attrs.get(key)
            assert value is None or value.startswith(("data:", "blob:", "#")), (tag, key, value)
    (policy,) = [a["content"] for tag, a in page.elements
                 if tag == "meta" and a.get("http-equiv") == "Content-Security-Policy"]
    assert policy.startswith("default-src 'none';") and "connect-src data: blob:" in policy


def test_the_player_plays_the_longest_run_with_the_frames_playback_needs() -> None:
    longer = with_delta(0.3)  # 0.22 s longer than the paper preset
    scene = recorded_scene(Page(report_html(paper(), None,
                                            kept_runs(("δ = 0.3", longer)))).player())
    assert scene["durationSeconds"] == pytest.approx(longer.t[-1])
    times = sorted({t for t, _ in scene["messages"]})
    assert times[0] == 0.0 and times[-1] == pytest.approx(longer.t[-1])
    # 30 frames a second at the player's slowest speed, 0.5x: a frame each 1/60 s at most
    assert np.diff(times).max() <= 1 / 60 + 1e-9
    moved = [m for _, m in scene["messages"] if m.get("type") == "SceneNodeUpdateMessage"]
    assert {m["name"] for m in moved} >= {"/arm/beams", "/ghost", "/kept_arms/0"}


def test_frames_are_bounded_however_long_and_many_the_runs() -> None:
    for end, arms in ((3.225, 1), (3.225, 5), (0.01, 5), (120.0, 1), (120.0, 5)):
        times = frame_times(end, arms)
        assert times[0] == 0.0 and times[-1] == end and len(times) >= 2
        assert len(times) * arms <= MAX_ARM_FRAMES
        if end * FRAMES_PER_S * arms < MAX_ARM_FRAMES:  # short enough for every frame
            assert np.diff(times).max() <= 1 / FRAMES_PER_S + 1e-12
    assert len(frame_times(120.0, 5)) == MAX_ARM_FRAMES // 5


def slowest(delta: float) -> fc.SimResult:
    """A run near the longest allowed (tf + settle <= 120 s): peak torques 2300 times lower."""
    base = fc.load_preset("paper")
    return fc.simulate(fc.replace_paths(base, {
        "simulation.settle": 60.0, "maneuver.delta": delta,
        "maneuver.eta_ddot_max": tuple(u / 2300 for u in base.maneuver.eta_ddot_max)}))


def test_a_report_is_a_few_mb_and_with_four_kept_runs_at_most_20() -> None:
    four = kept_runs(*((f"δ = {d}", with_delta(d)) for d in (0.0, 0.15, 0.2, 0.3)))
    sizes = {"paper": len(report_html(paper()).encode()),
             "paper + 4": len(report_html(paper(), None, four).encode())}
    long = [slowest(d) for d in (0.1, 0.0, 0.2, 0.3, 0.4)]
    assert long[0].t[-1] > 110
    sizes["slowest + 4"] = len(report_html(long[0], None, kept_runs(
        *((f"run {i}", r) for i, r in enumerate(long[1:])))).encode())
    print({name: f"{size / 1e6:.1f} MB" for name, size in sizes.items()})
    assert sizes["paper"] <= 3e6
    assert sizes["paper + 4"] <= 20e6 and sizes["slowest + 4"] <= 20e6


def lesson_questions(markdown: str) -> list[str]:
    """The numbers of a lesson's questions, as its Markdown writes them."""
    section = markdown.split("## Questions\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^(\d+)\. ", section, re.MULTILINE)


def test_a_lesson_steps_report_has_its_text_and_a_box_for_each_question() -> None:
    lesson = find_lesson(1)
    assert lesson is not None
    result = fc.simulate(lesson.config(2))
    page = Page(report_html(result, None, (), (lesson, 2)))
    body = page.body_text
    assert f"Lesson 1, step 2 of {len(lesson.steps)}: {lesson.steps[1].title}" in body
    assert "Why does δ = 0 give the minimum time" in body  # a question's text
    boxes = [a for tag, a in page.elements if tag == "textarea"]
    numbers = lesson_questions(lesson.markdown)
    assert len(numbers) >= 3 and [b["aria-label"] for b in boxes] == [
        f"Answer to question {n}" for n in numbers]
    assert "What you should see" not in body  # the answers are the run's, below
    (expected,) = [e for e in lesson.expected(2) if e.metric == "tf_s"]
    assert f"tf = {expected.value:.4f} s" in body


def test_report_writes_the_page_of_a_preset_and_of_compared_runs(tmp_path: Path) -> None:
    out = tmp_path / "paper.html"
    ran = run_flexarm(["report", "--preset", "paper", "-o", str(out)])
    assert ran.returncode == 0, ran.stderr
    assert str(out) in ran.stdout and "MB" in ran.stdout
    assert "tf = 1.2245 s" in Page(out.read_text()).body_text
    out = tmp_path / "shapers.html"
    ran = run_flexarm(["report", "--preset", "paper", "--vary", "maneuver.shaper=none,zv,zvd",
                       "-o", str(out)])
    assert ran.returncode == 0, ran.stderr
    compared = Page(out.read_text()).table_with("current:")
    assert compared[0][1:] == ["current: shaper = none", "shaper = zv", "shaper = zvd"]
    tf = next(row for row in compared if row[0] == "tf [s]")
    assert tf[1] == "1.2245" and float(tf[1]) < float(tf[2]) < float(tf[3])  # shapers add


def test_report_of_a_lesson_step(tmp_path: Path) -> None:
    out = tmp_path / "lesson.html"
    ran = run_flexarm(["report", "--lesson", "1", "--step", "3", "-o", str(out)])
    assert ran.returncode == 0, ran.stderr
    body = Page(out.read_text()).body_text
    assert "Lesson 1, step 3 of 3: Smoother: δ = 0.3 s" in body
    assert "tf = 1.4457 s" in body  # what the lesson says step 3 shows


@pytest.mark.parametrize(("args", "message"), [
    (["--lesson", "99"], "--lesson: must be one of "
                         f"{', '.join(str(lesson.number) for lesson in lessons())}, got 99"),
    (["--lesson", "1", "--step", "9"], "--step: lesson 1 has steps 1-3, got 9"),
    (["--lesson", "1", "--preset", "paper"], "--lesson: give no --preset or --config"),
    (["--preset", "paper", "--step", "2"], "--step: a lesson's step, given with --lesson N"),
    (["--preset", "paper", "--vary", f"maneuver.delta=0:0.3:{2 + MAX_KEPT}"],
     f"--vary: {2 + MAX_KEPT} runs; a recording or a report compares at most {1 + MAX_KEPT}"),
    (["--preset", "paper", "--vary", "maneuver.delat=0,1"], "maneuver.delat"),
    (["--preset", "nope"], "nope"),
])
def test_report_refuses_bad_arguments_with_one_line(args: list[str], message: str,
                                                    tmp_path: Path) -> None:
    out = tmp_path / "x.html"
    ran = run_flexarm(["report", *args, "-o", str(out)])
    assert ran.returncode == 2
    assert message in ran.stderr and len(ran.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_report_says_when_it_cannot_write(tmp_path: Path) -> None:
    out = tmp_path / "missing" / "x.html"
    ran = run_flexarm(["report", "--preset", "paper", "-o", str(out)])
    assert ran.returncode == 2
    assert ran.stderr.strip() == (f"flexarm: error: --output: cannot write {out}: No such "
                                  "file or directory")


def test_show_displays_the_report_inline_and_saves_it(tmp_path: Path) -> None:
    report = show({"paper": paper(), "δ = 0.3": with_delta(0.3)})
    inline = report._repr_html_()
    assert inline.count("<iframe") == 1  # the page is inside it, escaped: one iframe here
    page = Page(inline)
    (srcdoc,) = [a["srcdoc"] for tag, a in page.elements if tag == "iframe"]
    assert srcdoc == report.html
    assert Page(srcdoc).table_with("current:")[0][1:] == ["current: paper", "δ = 0.3"]
    assert "MB" in repr(report) and len(repr(report)) < 100
    saved = report.save(tmp_path / "r.html")
    assert saved.read_text() == report.html
    with pytest.raises(ValueError, match=f"up to {1 + MAX_KEPT}"):
        show([paper()] * (2 + MAX_KEPT))
    with pytest.raises(TypeError):
        show(["not a run"])
