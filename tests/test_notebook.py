"""The example notebook runs from top to bottom as a user runs it (in a fresh folder), so it cannot rot."""

from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "quickstart.ipynb"


def test_the_example_notebook_runs_and_shows_its_table_and_figure(tmp_path):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "\n".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "trained a small model" in text  # no model in a fresh folder: the notebook trains its own
    html = [o["data"]["text/html"] for o in outputs if o.output_type == "execute_result" and "text/html" in o.get("data", {})]
    assert any("t_des" in h and "baseline" in h and "bmpc" in h for h in html)  # the table of means per controller
    assert any("image/png" in o.get("data", {}) for o in outputs)  # Fig. 7
    assert len(list((tmp_path / "runs" / "notebook" / "recordings").rglob("*.rrd"))) == 6
