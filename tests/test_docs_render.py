"""The docs' figures against their results files (docs/render.py), and what docs/results and
checkpoints/ may hold: only what a doc cites."""
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("docs_render", ROOT / "docs" / "render.py")
render = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(render)

FIGURE = ('<!-- figure: docs/results/learned_rendezvous/results.csv policy=centralized num_agents=100 '
          'format="{convergence_rate:.0f}%" -->{text}<!-- /figure -->')


def test_every_doc_equals_its_results_files():
    problems = []
    for path in render.docs(ROOT):
        _, stale = render.render_text(path.read_text(), str(path.relative_to(ROOT)), ROOT)
        problems += [f"{path.relative_to(ROOT)}:{line}: {what}" for line, what in stale]
    assert not problems, "run `python docs/render.py`:\n" + "\n".join(problems)


def test_the_results_folders_notes_are_rendered_too():
    """The check covers each results folder's README (the user docs alone are what cites)."""
    notes = set(render.docs(ROOT)) - set(render.docs(ROOT, notes=False))
    assert ROOT / "docs" / "results" / "wrapper_shares" / "README.md" in notes
    assert all(p.relative_to(ROOT).parts[:2] == ("docs", "results") for p in notes)
    assert any(render.RESULTS.search(p.read_text()) for p in notes)


def test_the_docs_hold_rendered_blocks():
    """The check is not vacuous: the README and the guide quote figures through markers."""
    for name in ("README.md", "docs/guide.md", "docs/experiments.md"):
        assert render.RESULTS.search((ROOT / name).read_text()), name


def test_a_planted_wrong_figure_fails_the_check(tmp_path):
    doc = tmp_path / "README.md"
    text = (ROOT / "README.md").read_text()
    good = FIGURE.replace("{text}", "100%")
    doc.write_text(text + f"\nThe expert at K = 100: {good}\n")
    assert render.render_text(doc.read_text(), "README.md", ROOT)[1] == []
    planted = text + "\nThe expert at K = 100: " + FIGURE.replace("{text}", "97%") + "\n"
    doc.write_text(planted)
    line = planted.count("\n", 0, planted.index("97%")) + 1
    stale = render.render_text(planted, "README.md", ROOT)[1]
    assert [n for n, _ in stale] == [line] and "'97%'" in stale[0][1] and "'100%'" in stale[0][1]
    # the command line: exit status 1, naming the file and the line; rendering repairs it
    run = subprocess.run([sys.executable, str(ROOT / "docs" / "render.py"), "--check", str(doc)],
                         capture_output=True, text=True)
    assert run.returncode == 1 and f"{doc}:{line}: stale figure" in run.stdout
    assert subprocess.run([sys.executable, str(ROOT / "docs" / "render.py"), str(doc)]).returncode == 0
    assert "-->100%<!--" in doc.read_text() and "97%" not in doc.read_text()


def test_a_count_is_the_number_of_rows_that_hold_the_condition():
    rows = [{"cr": 100.0}, {"cr": 95.0}, {"cr": 90.0}, {"cr": float("nan")}]
    assert render.figure(rows, {"count": "cr>=95", "format": "{count} of {total}"}) == "2 of 4"
    assert render.figure(rows, {"count": "cr<95"}) == "1"
    assert render.figure(rows, {"count": "cr>100"}) == "0"


def test_a_mean_averages_the_field_over_the_rows_and_refuses_a_missing_value():
    rows = [{"cr": 100.0}, {"cr": 95.0}, {"cr": 60.0}]
    assert render.figure(rows, {"mean": "cr", "format": "{mean:.1f} over {total}"}) == "85.0 over 3"
    with pytest.raises(render.RenderError, match="a row has no number there"):
        render.figure([*rows, {"cr": float("nan")}], {"mean": "cr"})
    with pytest.raises(render.RenderError, match="no field 'speed'"):
        render.figure(rows, {"mean": "speed"})


def test_a_changed_table_cell_fails_the_check():
    text = (ROOT / "README.md").read_text()
    m = render.RESULTS.search(text)
    cell = re.search(r"\| (\d+) / ", m["body"])
    wrong = text[: m.start("body") + cell.start(1)] + "1" + cell[1] + text[m.start("body") + cell.end(1):]
    stale = render.render_text(wrong, "README.md", ROOT)[1]
    assert len(stale) == 1 and stale[0][0] == text.count("\n", 0, m.start()) + 1


@pytest.mark.parametrize("marker, message", [
    ("<!-- figure: docs/results/nothing_here/results.csv format=x -->1<!-- /figure -->", "no results file"),
    ("<!-- figure: docs/results/learned_rendezvous/results.csv polcy=centralized -->1<!-- /figure -->",
     "has no column 'polcy'"),
    ("<!-- figure: docs/results/learned_rendezvous/results.csv policy=nobody -->1<!-- /figure -->", "no row"),
    ("<!-- figure: docs/results/learned_rendezvous/results.csv policy=centralized num_agents=10 "
     'format="{speed}" -->1<!-- /figure -->', "no field 'speed'"),
    ("<!-- figure: docs/results/learned_rendezvous/results.csv policy=centralized -->1<!-- /figure -->",
     "4 rows match"),
    ('<!-- figure: docs/results/learned_rendezvous/results.csv format="{x -->1<!-- /figure -->', "bad marker"),
    ('<!-- figure: docs/results/learned_rendezvous/results.csv count="convergence_rate~95" -->1<!-- /figure -->',
     "give count=FIELD>=NUMBER"),
    ('<!-- figure: docs/results/learned_rendezvous/results.csv count="speed>=1" -->1<!-- /figure -->',
     "no field 'speed'"),
    ("<!-- results: docs/results/learned_rendezvous/results.csv -->\n| a |\n", "without its other half"),
])
def test_a_bad_marker_is_a_one_line_error_naming_file_and_line(tmp_path, marker, message):
    text = "# A doc\n\nSome text.\n" + marker + "\n"
    with pytest.raises(render.RenderError) as err:
        render.render_text(text, "doc.md", ROOT)
    assert str(err.value).startswith("doc.md:4: ") and message in str(err.value)
    assert "\n" not in str(err.value)
    doc = tmp_path / "doc.md"
    doc.write_text(text)
    run = subprocess.run([sys.executable, str(ROOT / "docs" / "render.py"), "--check", str(doc)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.strip().count("\n") == 0 and f"{doc}:4: " in run.stderr


def _cited(root: Path) -> tuple[set[str], set[str]]:
    """The folders under docs/results that README.md and docs/*.md cite, directly or through a
    cited folder's README.md or report.md; and every folder there."""
    folders = {p.name for p in (root / "docs" / "results").iterdir() if p.is_dir()}
    texts = [p.read_text() for p in render.docs(root, notes=False)]
    cited: set[str] = set()
    while True:
        new = {f for f in folders - cited if any(re.search(rf"(results/|\.\./){re.escape(f)}(?!\w)", t) for t in texts)}
        if not new:
            return cited, folders
        cited |= new
        texts = [p.read_text() for f in new for name in ("README.md", "report.md")
                 if (p := root / "docs" / "results" / f / name).is_file()]


def _unnamed_checkpoints(root: Path) -> set[str]:
    text = "\n".join(p.read_text() for p in render.docs(root, notes=False))
    return {p.name for p in (root / "checkpoints").glob("*.pt") if not re.search(rf"(?<!\w){re.escape(p.name)}", text)}


def test_every_results_folder_is_cited():
    cited, folders = _cited(ROOT)
    assert folders - cited == set(), "cite these folders in a doc, or remove them"


def test_every_checkpoint_is_named_in_the_docs():
    assert _unnamed_checkpoints(ROOT) == set()


def test_the_citation_checks_find_an_uncited_folder_and_checkpoint(tmp_path):
    (tmp_path / "docs" / "results" / "cited").mkdir(parents=True)
    (tmp_path / "docs" / "results" / "through_cited").mkdir()
    (tmp_path / "docs" / "results" / "orphan").mkdir()
    (tmp_path / "docs" / "results" / "cited" / "README.md").write_text("see ../through_cited")
    (tmp_path / "README.md").write_text("[x](docs/results/cited/README.md), `checkpoints/a.pt`")
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "a.pt").write_bytes(b"")
    (tmp_path / "checkpoints" / "b.pt").write_bytes(b"")
    cited, folders = _cited(tmp_path)
    assert folders - cited == {"orphan"}
    assert _unnamed_checkpoints(tmp_path) == {"b.pt"}


def test_a_malformed_csv_row_is_a_one_line_error_naming_its_line(tmp_path):
    folder = tmp_path / "docs" / "results" / "broken"
    folder.mkdir(parents=True)
    (folder / "results.csv").write_text("policy,convergence_rate\nexpert,100\ndefault, seed 0,95\n")
    text = "<!-- figure: docs/results/broken/results.csv policy=expert format=\"{convergence_rate:.0f}\" -->1<!-- /figure -->\n"
    with pytest.raises(render.RenderError, match=r"docs/results/broken/results.csv:3: a row with another number"):
        render.render_text(text, "doc.md", tmp_path)
