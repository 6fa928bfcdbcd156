"""Every notebook runs top to bottom (converted from its jupytext script, run with nbclient).

The notebooks are ``notebooks/*.py`` in jupytext's percent format; each runs at a small
setting (a minute or two on a laptop CPU; the quickstart about 45 s of CPU time, and it checks
that a thrombus formed).
"""

from pathlib import Path

import jupytext
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.py"))
# about a minute of CPU or more each: run with -m slow (test_validation covers the same physics)
SLOW = {"validation", "sweep", "fitting", "ensembles"}


def _param(path):
    marks = [pytest.mark.slow] if path.stem in SLOW else []
    return pytest.param(path, id=path.stem, marks=marks)


@pytest.mark.parametrize("path", [_param(p) for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    notebook = jupytext.read(path)
    client = NotebookClient(
        notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": tmp_path}}
    )
    client.execute()
    errors = [
        out
        for cell in notebook.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("output_type") == "error"
    ]
    assert not errors
