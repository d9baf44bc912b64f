"""docs/python-api.ipynb runs from top to bottom in a headless Jupyter kernel (nbclient, with
ipykernel's own "python3" kernel: nothing to fetch), and its outputs hold what it says they
do: the paper preset's tf, the sweep's table, and the report page shown inline."""

from __future__ import annotations

import re
from pathlib import Path

import nbformat
from html_page import Page
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parent.parent / "docs" / "python-api.ipynb"
CELL_TIMEOUT_S = 300


def test_the_python_api_notebook_runs_and_shows_the_report_inline(tmp_path: Path) -> None:
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    assert not any(cell.get("outputs") for cell in notebook.cells)  # stored without outputs
    # This interpreter's kernel over IPC sockets (in tmp_path): no port opened
    kernel = KernelManager(kernel_name="python3", transport="ipc",
                           ip=str(tmp_path / "kernel"))
    client = NotebookClient(notebook, km=kernel, timeout=CELL_TIMEOUT_S,
                            resources={"metadata": {"path": str(tmp_path)}})
    try:
        client.execute()
    finally:
        if kernel.has_kernel:
            kernel.shutdown_kernel(now=True)
    outputs = [output for cell in notebook.cells if cell.cell_type == "code"
               for output in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    printed = "".join(o.text for o in outputs if o.output_type == "stream"
                      and o.name == "stdout")
    assert "tf = 1.2245 s" in printed  # the paper preset's (README)
    assert re.search(r"0\.0\s+1\.1218\b", printed) and re.search(r"0\.3\s+1\.4457\b", printed)
    shown = [o.data["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert len(shown) == 1, "only the report is shown as HTML (viser printed nothing)"
    (frame,) = [attrs for tag, attrs in Page(shown[0]).elements if tag == "iframe"]
    page = Page(frame["srcdoc"] or "")
    assert page.table_with("current:")[0][1:] == ["current: tracking", "open-loop",
                                                  "nontracking"]
    saved = tmp_path / "controllers.html"  # report.save(...), in the kernel's folder
    assert saved.read_text() == frame["srcdoc"]
