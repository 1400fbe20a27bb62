"""The evaluation notebook runs from top to bottom (tiny sizes) and shows what it says."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "evaluation.ipynb"
TINY = {"TRIALS": 2, "AGENTS": [6, 7], "PA_AGENTS": [3], "GN_AGENTS": [5], "RENDER_AGENTS": 6}


def _read():
    """The notebook (nbformat is imported here: its schema validators take seconds to load,
    which every test worker would pay while collecting)."""
    import nbformat

    return nbformat.read(NOTEBOOK, as_version=4)


def _parameters_cell(nb) -> int:
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1, "the notebook needs exactly one cell tagged 'parameters'"
    return tagged[0]


def _outputs(nb, kind: str) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if kind in o.get("data", {})]


def test_parameters_cell_sets_every_size_the_test_overrides():
    nb = _read()
    source = nb.cells[_parameters_cell(nb)].source
    assert all(f"{name} = " in source for name in TINY)


def test_committed_outputs_hold_no_error():
    nb = _read()
    assert not [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]


@pytest.mark.slow
def test_notebook_executes_with_tiny_sizes_and_shows_tables_plots_and_an_animation(tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = _read()
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
    overrides = "\n".join(f"{name} = {value!r}" for name, value in TINY.items())
    nb.cells.insert(_parameters_cell(nb) + 1, nbformat.v4.new_code_cell(overrides))
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOK.parent)}}).execute()  # raises on a failing cell
    tables = [o["data"]["text/markdown"] for o in _outputs(nb, "text/markdown")]
    for policy in ("centralized", "circumcenter", "learned n=25", "learned n=0", "learned PA n=25", "flocking",
                   "learned GN n=25"):
        assert any(f"| {policy} |" in t for t in tables), policy
    rendezvous = next(t for t in tables if "| rendezvous | circumcenter |" in t)
    assert rendezvous.count("\n| rendezvous |") == 4 * len(TINY["AGENTS"])
    assert len(_outputs(nb, "image/png")) >= 4  # three results plots and the episode's frames
    assert len(_outputs(nb, "image/gif")) == 1
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "K = 7: learned n=25 converges in" in printed and "K = 3: learned" in printed
    assert "K = 5: CR centralized" in printed and "best of those without the goal" in printed
