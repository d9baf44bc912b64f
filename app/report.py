"""A report of a run as one self-contained HTML page, to open in any browser offline: the 3D
arm playing the maneuver (app/report_scene.py), the Results panel's tables and charts
(results_text.py, app/report_charts.py), every parameter with its unit and every metric (as a
recording's configuration document: app/tables.py), the warnings and the flexarm version; with
the runs kept beside it, theirs too; for a lesson step, the lesson's text above the run with
its questions and an answer box under each, to type into and print.

`flexarm report` writes one, the explorer's "Download report (.html)" makes one in a worker
process (`report_file`), and app/notebook.py shows one inline in Jupyter.

The page fetches nothing: its scripts, styles and data are inline, and its content security
policy lets it load nothing from elsewhere. Every user text (labels, the configuration's name
and description) is escaped: HTML escaped where the page writes it, Markdown- and
HTML-escaped (labels.markdown_text) where it goes through Markdown, which is rendered with raw
HTML off. Importing this module imports no viser: only making a page's 3D player does.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from datetime import datetime
from functools import cache
from html import escape

from markdown_it import MarkdownIt

import flexarm_core as fc

from .chart_data import LineStyle
from .explorer.results_text import comparison_markdown, metrics_markdown, other_references
from .labels import markdown_text
from .lessons import RESULTS_HEADING, Lesson
from .report_charts import arm_from_above, charts_html, legend
from .report_scene import MAGNIFICATION, scene_page
from .runs import KeptRun
from .style import ELBOW, GHOST, SHOULDER, hex_color
from .tables import metric_table, parameter_table
from .units import UNITS

QUESTIONS_HEADING = "## Questions"
QUESTION = re.compile(r"^(\d+)\. ", re.MULTILINE)  # a question of the list, and its number
# What the page may load: nothing but what it holds (inline scripts and styles, data: and
# blob: URIs). The 3D player's client evaluates code and compiles WebAssembly (its zstd
# decoder), and fetches its WebAssembly and environment map from data: URIs.
CONTENT_POLICY = ("default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval' "
                  "'wasm-unsafe-eval' blob:; style-src 'unsafe-inline'; img-src data: blob:; "
                  "font-src data:; media-src data: blob:; worker-src blob:; "
                  "connect-src data: blob:; frame-src 'self' blob: data: about:")


@cache
def _markdown() -> MarkdownIt:
    """CommonMark with tables, raw HTML shown as text, and no images (nothing to fetch)."""
    return MarkdownIt("commonmark", {"html": False}).enable("table").disable("image")


def markdown_html(text: str) -> str:
    """Markdown as HTML (raw HTML in it shown as text)."""
    return _markdown().render(text)


def report_html(result: fc.SimResult, label: str | None = None, kept: Sequence[KeptRun] = (),
                lesson: tuple[Lesson, int] | None = None, units: str = "si") -> str:
    """The report page of a run (named `label`, if given), the runs kept beside it and, for a
    lesson step (lesson, step number from 1), the lesson's text and questions above them; its
    results and charts in "si" or "paper" units (app/units.py)."""
    cfg, shown = result.config, UNITS[units]
    name = label or cfg.name
    title = f"flexarm: {cfg.name}" + (f" · {label}" if label else "")
    sections = [
        _header(result, label, kept),
        *([] if lesson is None else [lesson_section(*lesson)]),
        _player_section(result, kept),
        _section("Results", markdown_html(metrics_markdown(result, other_references(cfg), shown))
                 + markdown_html(comparison_markdown(name, result, kept, shown))),
        _section("Charts", f'<div class="charts">{charts_html(result, kept, shown)}</div>'),
        _section("Parameters", markdown_html("\n".join(parameter_table(cfg)))
                 + _differences(result, kept)),
        _section("Every metric", markdown_html("\n".join(metric_table(
            [(markdown_text(name), result.metrics),
             *((markdown_text(k.label), k.result.metrics) for k in kept)])))),
    ]
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f'<meta http-equiv="Content-Security-Policy" content="{CONTENT_POLICY}">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{escape(title)}</title><style>{STYLE}</style></head><body><main>"
            + "".join(sections)
            + f"<footer>Made by flexarm {escape(fc.__version__)} on "
              f"{datetime.now().astimezone():%Y-%m-%d %H:%M %Z}. This page is one file: it "
              "needs no network and nothing installed.</footer>"
            + f"</main><script>{SCRIPT}</script></body></html>")


def report_file(result: fc.SimResult, label: str | None = None, kept: Sequence[KeptRun] = (),
                lesson: tuple[Lesson, int] | None = None, units: str = "si") -> bytes:
    """The report page as the bytes of a file (UTF-8): the explorer's download."""
    return report_html(result, label, kept, lesson, units).encode()


def _section(heading: str, body: str) -> str:
    slug = re.sub(r"[^a-z]+", "-", heading.lower()).strip("-")
    return f'<section id="{slug}"><h2>{escape(heading)}</h2>{body}</section>'


def _header(result: fc.SimResult, label: str | None, kept: Sequence[KeptRun]) -> str:
    cfg = result.config
    facts = [("configuration", cfg.name)]
    if label:
        facts.append(("run", label))
    if kept:
        facts.append(("compared with", "; ".join(k.label for k in kept)))
    facts.append(("software", f"flexarm {fc.__version__}"))
    rows = "".join(f"<dt>{escape(key)}</dt><dd>{escape(value)}</dd>" for key, value in facts)
    return (f"<header><h1>flexarm report: {escape(cfg.name)}</h1>"
            f'<p class="description">{escape(cfg.description)}</p><dl>{rows}</dl></header>')


def _player_section(result: fc.SimResult, kept: Sequence[KeptRun]) -> str:
    """The 3D player (on screen) and the arm from above (in print)."""
    lines = [LineStyle("link 1", hex_color(SHOULDER), width=3),
             LineStyle("link 2", hex_color(ELBOW), width=3),
             LineStyle("rigid reference (ghost)", hex_color(GHOST), width=1.5),
             *(LineStyle(f"kept: {k.label}", hex_color(k.color), width=3) for k in kept)]
    player = (f'<iframe class="player" title="The arm in 3D" '
              f'srcdoc="{escape(scene_page(result, kept, MAGNIFICATION))}"></iframe>'
              f'<p class="screen-only note">Drag to turn the view, scroll to zoom; play, '
              f"pause, the time and the speed are below the view. Deflections ×"
              f"{MAGNIFICATION:g}.</p>")
    print_view = f'<div class="print-only">{arm_from_above(result, MAGNIFICATION)}</div>'
    return _section("The maneuver", player + legend(lines) + print_view)


def _differences(result: fc.SimResult, kept: Sequence[KeptRun]) -> str:
    """The parameters each kept run has other than the run's, or nothing without kept runs."""
    if not kept:
        return ""
    mine = {path: value for path, value, meta in fc.iter_fields(result.config) if "doc" in meta}
    rows = []
    for run in kept:
        changed = [(path, value, meta.get("unit", ""))
                   for path, value, meta in fc.iter_fields(run.result.config)
                   if "doc" in meta and value != mine[path]]
        rows += [f"| {markdown_text(run.label)} | `{path}` | {_shown(value)} | "
                 f"{_shown(mine[path])} | {unit} |" for path, value, unit in changed]
        if not changed:
            rows.append(f"| {markdown_text(run.label)} | (none) | | | |")
    return ("<h3>The kept runs' parameters that differ</h3>" + markdown_html("\n".join([
        "| kept run | parameter | its value | this run's | unit |", "|---|---|---|---|---|",
        *rows])))


def _shown(value: object) -> str:
    return ", ".join(map(str, value)) if isinstance(value, tuple) else str(value)


def lesson_section(lesson: Lesson, step: int) -> str:
    """A lesson's text for a step's run: its sections up to "What you should see" (the run
    below shows it), its questions each with an answer box, and a box for a name."""
    body = lesson.markdown.split(f"\n{RESULTS_HEADING}\n", 1)[0]
    before, questions, after = _questions(body)
    count = len(lesson.steps)
    return (f'<section id="lesson" class="lesson"><p class="step">Lesson {lesson.number}, step '
            f"{step} of {count}: {escape(lesson.step(step).title)}</p>"
            '<p class="name"><label>Name <input type="text" autocomplete="off"></label></p>'
            + markdown_html(before) + questions + markdown_html(after) + "</section>")


def _questions(body: str) -> tuple[str, str, str]:
    """(the text before the questions, the questions as HTML with an answer box each, the text
    after them) of a lesson's text."""
    start = body.find(f"\n{QUESTIONS_HEADING}\n")
    if start < 0:
        return body, "", ""
    rest = body[start + len(QUESTIONS_HEADING) + 2:]
    end = re.search(r"^#{1,2} ", rest, re.MULTILINE)
    items, after = (rest, "") if end is None else (rest[:end.start()], rest[end.start():])
    found = list(QUESTION.finditer(items))
    intro = items[:found[0].start()] if found else items
    answers = []
    for match, following in zip(found, [*found[1:], None], strict=True):
        number = match.group(1)
        text = items[match.end():following.start() if following else len(items)]
        answers.append(f'<li value="{number}">{markdown_html(text)}<textarea rows="4" '
                       f'aria-label="Answer to question {number}"></textarea></li>')
    html = (f"<h2>Questions</h2>{markdown_html(intro)}"
            f'<ol class="questions">{"".join(answers)}</ol>')
    return body[:start], html, after


STYLE = """
:root { color-scheme: light; --ink: #212529; --muted: #5c636a; --rule: #dee2e6; }
body { margin: 0; font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: var(--ink); background: #fff; }
main { max-width: 1180px; margin: 0 auto; padding: 1em 1.5em 3em; }
h1 { font-size: 1.6em; margin: 0.2em 0; } h2 { font-size: 1.25em; margin: 1.4em 0 0.5em;
  border-bottom: 1px solid var(--rule); padding-bottom: 0.2em; } h3 { font-size: 1.05em; }
header .description { color: var(--muted); margin: 0 0 0.5em; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 0.1em 1em; margin: 0; }
dt { color: var(--muted); } dd { margin: 0; overflow-wrap: anywhere; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; display: block;
        overflow-x: auto; }
th, td { border: 1px solid var(--rule); padding: 0.25em 0.5em; text-align: left;
         vertical-align: top; overflow-wrap: anywhere; }
th { background: #f1f3f5; }
code { font-size: 0.92em; } pre { background: #f8f9fa; padding: 0.6em; overflow-x: auto; }
.player { width: 100%; height: 540px; border: 1px solid var(--rule); display: block; }
.note { color: var(--muted); font-size: 0.85em; margin: 0.3em 0; }
.legend { list-style: none; padding: 0; margin: 0.3em 0; display: flex; flex-wrap: wrap;
          gap: 0.1em 1em; font-size: 0.82em; }
.legend li { display: flex; align-items: center; gap: 0.35em; }
.charts { display: grid; grid-template-columns: repeat(auto-fill, minmax(520px, 1fr));
          gap: 1em 1.5em; }
figure { margin: 0; break-inside: avoid; } figcaption { font-weight: 600; font-size: 0.9em; }
.chart > svg, .arm-from-above svg { width: 100%; height: auto; display: block; }
.arm-from-above svg { max-width: 520px; } .arm-from-above figcaption { font-weight: normal; }
svg .plot { fill: none; stroke: #adb5bd; } svg .grid { stroke: #e9ecef; }
svg text { font-size: 10.5px; fill: var(--muted); }
svg .lines polyline { fill: none; stroke-linejoin: round; }
svg .cursor { stroke: #495057; stroke-width: 1; }
.readout { min-height: 1.3em; font-size: 0.8em; color: var(--muted);
           font-variant-numeric: tabular-nums; }
.lesson { border: 1px solid var(--rule); border-radius: 6px; padding: 0.5em 1.2em 1em;
          margin: 1em 0; background: #fcfcfd; }
.lesson .step { font-weight: 600; color: var(--muted); }
.questions li { margin-bottom: 0.8em; }
textarea, input[type=text] { font: inherit; border: 1px solid #adb5bd; border-radius: 4px;
  padding: 0.3em; box-sizing: border-box; }
textarea { width: 100%; min-height: 5.5em; resize: vertical; } .name input { width: 22em; }
footer { margin-top: 2em; color: var(--muted); font-size: 0.85em; }
.print-only { display: none; }
@media print {
  body { font-size: 11pt; } main { max-width: none; padding: 0; }
  .screen-only, .player, .readout, svg .cursor { display: none !important; }
  .print-only { display: block; }
  .charts { display: block; } .chart { margin-bottom: 1em; }
  table { display: table; } tr, figure, .questions li { break-inside: avoid; }
  textarea { resize: none; overflow: visible; }
  h2 { break-after: avoid; }
}
"""

SCRIPT = """
for (const figure of document.querySelectorAll("figure.chart")) {
  const json = figure.querySelector("script.chart-data");
  if (!json) continue;
  const data = JSON.parse(json.textContent), svg = figure.querySelector("svg");
  const cursor = svg.querySelector(".cursor"), readout = figure.querySelector(".readout");
  const [x0, , x1] = data.box, [lo, hi] = data.range;
  const show = (event) => {
    const point = new DOMPoint(event.clientX, event.clientY)
      .matrixTransform(svg.getScreenCTM().inverse());
    if (point.x < x0 || point.x > x1) { hide(); return; }
    const t = lo + (point.x - x0) / (x1 - x0) * (hi - lo);
    let a = 0, b = data.x.length - 1;
    while (b - a > 1) { const m = (a + b) >> 1; if (data.x[m] < t) a = m; else b = m; }
    const i = t - data.x[a] < data.x[b] - t ? a : b;
    const at = x0 + (data.x[i] - lo) / (hi - lo) * (x1 - x0);
    cursor.setAttribute("x1", at); cursor.setAttribute("x2", at);
    cursor.setAttribute("visibility", "visible");
    const values = data.labels.map((label, k) => data.y[k][i] === null ? null :
      label + " " + data.y[k][i]).filter((text) => text !== null);
    readout.textContent = "t = " + data.x[i] + " s: " + values.join(" · ");
  };
  const hide = () => { cursor.setAttribute("visibility", "hidden"); readout.textContent = ""; };
  svg.addEventListener("pointermove", show);
  svg.addEventListener("pointerleave", hide);
}
for (const box of document.querySelectorAll("textarea")) {
  box.addEventListener("input", () => {
    box.style.height = "auto"; box.style.height = box.scrollHeight + 2 + "px";
  });
}
"""
