"""An HTML page as the tests read it: its elements, its text and its tables."""

from __future__ import annotations

from html.parser import HTMLParser


class Page(HTMLParser):
    """A page's elements (tag, attributes), its text outside scripts and styles, its scripts'
    text, and its tables as rows of cell texts."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.elements: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []
        self.scripts: list[str] = []
        self.tables: list[list[list[str]]] = []
        self._open: list[str] = []
        self._cell: list[str] | None = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.elements.append((tag, dict(attrs)))
        self._open.append(tag)
        if tag == "table":
            self.tables.append([])
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "script":
            self.scripts.append("")

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None and self.tables:
            self.tables[-1][-1].append(" ".join("".join(self._cell).split()))
            self._cell = None
        if tag in self._open:
            del self._open[len(self._open) - 1 - self._open[::-1].index(tag):]

    def handle_data(self, data: str) -> None:
        if self._open and self._open[-1] == "script":
            self.scripts[-1] += data
        elif not (self._open and self._open[-1] == "style"):
            self.text.append(data)
            if self._cell is not None:
                self._cell.append(data)

    @property
    def body_text(self) -> str:
        return " ".join(" ".join(self.text).split())

    def table_with(self, heading: str) -> list[list[str]]:
        """The table whose first row holds this heading."""
        return next(t for t in self.tables if t and any(heading in cell for cell in t[0]))

    def player(self) -> str:
        """The 3D player's page (the srcdoc of its iframe)."""
        (srcdoc,) = [a["srcdoc"] for tag, a in self.elements if tag == "iframe"]
        assert srcdoc is not None
        return srcdoc
