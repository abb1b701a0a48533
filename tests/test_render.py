"""The rendering stages as a user meets them: which outputs count as ours (only what we mark),
a failing notebook cell or LaTeX run told in one line with the evidence kept, boxes past the
text block failing the report and named, the leftovers of a killed run cleaned, and Ctrl-C
ending a notebook run with exit 130 and one line."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lyapgraph.kit import render
from lyapgraph.kit.cli import main
from lyapgraph.core.store import StoreError, write_marker

ROOT = Path(__file__).resolve().parents[1]
needs_latexmk = pytest.mark.skipif(shutil.which("latexmk") is None, reason="latexmk not installed")


def one_error_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("lyapgraph: error: "), err
    return err[0]


# ------------------------------------------------------------------ ours only by our marks

def test_a_report_folder_is_ours_only_by_its_marker(tmp_path):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "STATUS.txt").write_text("chapter 3 to do\n")
    (thesis / "thesis.pdf").write_bytes(b"%PDF-1.5 mine")
    latexish = tmp_path / "latexish"        # names the old guess took for a report's
    latexish.mkdir()
    for name in ("STATUS.txt", "report.pdf", "report.log", "report.aux"):
        (latexish / name).write_text("mine")
    for mine in (thesis, latexish):
        with pytest.raises(StoreError, match="refusing to replace"):
            render.check_report_folder(mine)
    other = tmp_path / "node"
    other.mkdir()
    write_marker(other, "node")
    with pytest.raises(StoreError, match="refusing to replace"):
        render.check_report_folder(other)
    (tmp_path / "empty").mkdir()
    ours = tmp_path / "ours"
    ours.mkdir()
    (ours / "STATUS.txt").write_text("built with latexmk\n")
    write_marker(ours, "report")
    for free in (tmp_path / "empty", tmp_path / "absent", ours):
        render.check_report_folder(free)
    assert (thesis / "thesis.pdf").read_bytes() == b"%PDF-1.5 mine"


def test_an_executed_notebook_is_ours_only_by_its_metadata(tmp_path):
    nb = {"cells": [], "nbformat": 4, "nbformat_minor": 5,
          "metadata": {"papermill": {"output_path": str(tmp_path / ".x.ipynb.tmp.ipynb")}}}
    theirs = tmp_path / "x.ipynb"
    theirs.write_text(json.dumps(nb))
    with pytest.raises(StoreError, match="refusing to replace"):
        render.check_notebook_output(theirs)
    nb["metadata"]["lyapgraph"] = {"source": "x.py", "parameters": {}}
    ours = tmp_path / "y.ipynb"
    ours.write_text(json.dumps(nb))
    render.check_notebook_output(ours)


def test_a_notebook_page_is_ours_only_by_the_mark_we_write(tmp_path):
    import nbformat
    mentions = tmp_path / "a.html"         # a page that names lyapgraph is not ours
    mentions.write_text('<html><head></head><body class="jp-Notebook">lyapgraph notes</body>')
    with pytest.raises(StoreError, match="refusing to replace"):
        render.check_notebook_output(tmp_path / "a.ipynb")
    page = render.notebook_html(nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_markdown_cell(render.PAGE_MARK)]))
    (tmp_path / "b.html").write_text(page)
    render.check_notebook_output(tmp_path / "b.ipynb")
    # the mark must open the head: quoted in a page's body it does not count
    (tmp_path / "c.html").write_text(f"<html><head></head><body>{render.PAGE_MARK}</body>")
    with pytest.raises(StoreError, match="refusing to replace"):
        render.check_notebook_output(tmp_path / "c.ipynb")


# ------------------------------------------------------------------ notebooks

BOOM = '''# %%
x = 1

# %% [markdown]
# a note

# %%
y = x + 1
raise ValueError("boom")
'''


def test_a_failing_cell_is_one_line_and_the_partial_notebook_is_kept(tmp_path, capsys):
    src = tmp_path / "boom.py"
    src.write_text(BOOM)
    out = tmp_path / "out" / "boom.ipynb"
    assert main(["notebook", str(src), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    kept = out.with_suffix(".failed.ipynb")
    for part in (str(src), "cell 3 of 3", "line 8", "y = x + 1", "ValueError: boom",
                 f"kept at {kept}"):
        assert part in line, line
    assert "PapermillExecutionError" not in line and len(line) < 300
    assert not out.exists() and not out.with_suffix(".html").exists()
    nb = json.loads(kept.read_text())
    assert nb["metadata"]["lyapgraph"]["failed"] is True
    assert any(o.get("ename") == "ValueError" for c in nb["cells"] for o in c.get("outputs", []))
    assert sorted(p.name for p in out.parent.iterdir()) == [kept.name]   # no temporaries
    # fixed, the notebook runs, and the record of the failure goes
    src.write_text(BOOM.replace('raise ValueError("boom")', "print(y)"))
    assert main(["notebook", str(src), "--out", str(out)]) == 0
    assert out.is_file() and out.with_suffix(".html").is_file() and not kept.exists()
    assert render._is_notebook_page(out.with_suffix(".html"))


def test_leftovers_of_a_killed_notebook_run_are_cleaned(tmp_path):
    src = tmp_path / "ok.py"
    src.write_text("# %%\nx = 1\n")
    out = tmp_path / "ok.ipynb"
    left = [tmp_path / ".ok.ipynb.tmp.ipynb", tmp_path / ".ok.ipynb.tmp.kernel.log",
            tmp_path / ".ok.html.tmp.abc123"]
    for p in left:
        p.write_text("half")
    other = tmp_path / ".notes.txt.tmp.1"      # not this output's: left alone
    other.write_text("mine")
    render.execute_notebook(src, out, {}, tmp_path)
    assert not any(p.exists() for p in left) and other.read_text() == "mine"


def test_an_interrupt_in_the_kernel_is_an_interrupt(monkeypatch, tmp_path):
    """The kernel's own KeyboardInterrupt (a Ctrl-C sent to its process group) comes back as
    a failed cell from papermill: it is raised as KeyboardInterrupt, not reported as an error."""
    import papermill
    from papermill.exceptions import PapermillExecutionError

    def interrupted(*a, **kw):
        raise PapermillExecutionError(1, 1, "import time\ntime.sleep(60)", "KeyboardInterrupt",
                                      "", [])
    monkeypatch.setattr(papermill, "execute_notebook", interrupted)
    src = tmp_path / "nb.py"
    src.write_text("# %%\nimport time\ntime.sleep(60)\n")
    with pytest.raises(KeyboardInterrupt):
        render.execute_notebook(src, tmp_path / "nb.ipynb", {}, tmp_path)


def test_ctrl_c_during_a_notebook_ends_with_130_and_one_line(tmp_path):
    started = tmp_path / "started"
    src = tmp_path / "slow.py"
    src.write_text(f"# %%\nimport pathlib, time\npathlib.Path({str(started)!r}).touch()\n"
                   "time.sleep(120)\n")
    out = tmp_path / "slow.ipynb"
    env = dict(os.environ, MPLBACKEND="Agg")
    # SIGINT as a terminal's Ctrl-C delivers it (a test runner may start us with it ignored)
    proc = subprocess.Popen([sys.executable, "-m", "lyapgraph", "notebook", str(src), "--out",
                             str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 90
        while not started.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert started.exists(), proc.communicate(timeout=30)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 130, err
    assert len(lines) == 1 and lines[0].startswith("lyapgraph: "), err
    assert not out.exists() and not any(".tmp." in p.name for p in tmp_path.iterdir())


# ------------------------------------------------------------------ the LaTeX log

LOG = r"""This is pdfTeX, Version 3.141592653
(./report.tex
LaTeX2e <2022-11-01>
(/usr/share/texlive/texmf-dist/tex/latex/base/article.cls (/usr/share/size11.clo))
(./tables/numbers.tex) [1{/var/lib/texmf/fonts/map/pdftex/updmap/pdftex.map}]
(./tables/wide.tex
Overfull \hbox (56.2pt too wide) in alignment at lines 6--20
 [] [] (unbalanced [] [] 

)
Package hyperref Warning: Token not allowed (Unicode):
(hyperref)                removing `math shift' on input line 40.

Overfull \hbox (0.5pt too wide) in paragraph at lines 41--42
[]\OT1/cmr/m/n/10.95 text (

Overfull \hbox (12.0pt too wide) in paragraph at lines 50--50
[][]

! Undefined control sequence.
l.52 \oops
          
)
"""


def test_the_log_says_in_which_file_each_box_and_error_is():
    events = render.log_events(LOG)
    assert [(e.kind, e.file, e.lines) for e in events] == [
        ("hbox", "./tables/wide.tex", (6, 20)), ("hbox", "./report.tex", (41, 42)),
        ("hbox", "./report.tex", (50, 50)), ("!", "./report.tex", (52, 52))]
    assert [e.points for e in events[:3]] == [56.2, 0.5, 12.0]


def test_boxes_past_the_text_block_are_named_by_their_table_or_figure(tmp_path):
    (tmp_path / "tables").mkdir()
    (tmp_path / "tables" / "wide.tex").write_text(
        "\\begin{table}[H]\n\\centering\n\\caption{Wide}\n\\label{tab:wide}\n"
        + "row \\\\\n" * 20 + "\\end{table}\n")
    report = ["x"] * 60
    report[30:34] = ["\\section{Results}", "\\begin{figure}[H]", "\\includegraphics{fig_a}",
                     "\\caption{A}\\label{fig:a}\\end{figure}"]
    report[49] = "a long line"
    (tmp_path / "report.tex").write_text("\n".join(report))
    boxes = render.overfull_boxes(LOG, tmp_path)
    assert boxes == ["tab:wide (tables/wide.tex lines 6-20): 56.2pt too wide",
                     "a paragraph of section 'Results' (report.tex line 50): 12.0pt too wide"]
    assert render.describe_lines(tmp_path, "./report.tex", (33, 33)).startswith("fig:a ")
    assert render.first_error(LOG, tmp_path).startswith(
        "! Undefined control sequence. at a paragraph of section 'Results' (report.tex line 52)")


# ------------------------------------------------------------------ the report

def write_doc(folder: Path, body: str, preamble: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    tex = folder / "doc.tex"
    tex.write_text("\\documentclass[11pt]{article}\n\\usepackage[margin=2.2cm]{geometry}\n"
                   f"\\usepackage{{float,natbib}}\n{preamble}\\begin{{document}}\n{body}\n"
                   "\\end{document}\n")
    return tex


def test_leftovers_of_a_killed_report_are_cleaned_at_the_next_run(tmp_path, monkeypatch):
    monkeypatch.setattr(render.shutil, "which", lambda name: None)   # no TeX needed here
    tex = write_doc(tmp_path / "src", "hello")
    out = tmp_path / "build"
    for name in (".build.tmp.abc", ".build.old.def"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "report.aux").write_text("half")
    (tmp_path / ".build.tmp.x1").write_text("half")
    (tmp_path / ".thesis.tmp.1").mkdir()      # another output's: not this command's
    assert render.build_report(tex, out) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == [".thesis.tmp.1", "build", "src"]
    assert render._is_report_folder(out)


@needs_latexmk
def test_a_latex_error_names_the_first_error_and_keeps_the_log(tmp_path, capsys):
    src = tmp_path / "src"
    tex = write_doc(src, "Fine.\n\\input{part}\n")
    (src / "part.tex").write_text("line one\n\\undefinedthing\n")
    out = tmp_path / "build"
    assert main(["report", str(tex), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    kept = tmp_path / "build.failed.log"
    for part in ("! Undefined control sequence.", "part.tex line 2", "l.2 \\undefinedthing",
                 f"kept at {kept}"):
        assert part in line, line
    assert "Latexmk" not in line and len(line) < 300
    assert "! Undefined control sequence." in kept.read_text()
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == \
        ["build.failed.log", "src"]
    # fixed, it builds, and the kept log of the failure goes
    (src / "part.tex").write_text("line one\n")
    assert main(["report", str(tex), "--out", str(out)]) == 0
    assert (out / "doc.pdf").is_file() and not kept.exists()


@needs_latexmk
def test_a_users_file_where_the_log_would_be_kept_is_left_alone(tmp_path, capsys):
    tex = write_doc(tmp_path / "src", "\\undefinedthing")
    mine = tmp_path / "build.failed.log"
    mine.write_text("my notes\n")
    assert main(["report", str(tex), "--out", str(tmp_path / "build")]) == 2
    line = one_error_line(capsys)
    assert mine.read_text() == "my notes\n"
    kept = Path(line.split("kept at ")[1].split(";")[0])
    assert kept.is_file() and kept.parent != tmp_path
    shutil.rmtree(kept.parent)


@needs_latexmk
def test_a_box_past_the_text_block_fails_the_report_naming_it(tmp_path, capsys, monkeypatch):
    src = tmp_path / "src"
    (src / "tables").mkdir(parents=True)
    (src / "tables" / "wide.tex").write_text(
        "\\begin{table}[H]\n\\centering\n\\caption{A wide one}\n\\label{tab:wide}\n"
        "\\begin{tabular}{llll}\n" + " & ".join(["a very long cell of a wide table"] * 4)
        + " \\\\\n" + " & ".join(["another very long cell, wider still"] * 4)
        + " \\\\\n\\end{tabular}\n\\end{table}\n")
    body = ("\\input{tables/wide}\n\\begin{figure}[H]\n\\rule{1.2\\linewidth}{2pt}\n"
            "\\caption{Too wide}\\label{fig:wide}\n\\end{figure}\n"
            # half a point over: below the threshold, a rounding, not a cut-off table
            "\\noindent\\rule{\\dimexpr\\linewidth+0.5pt\\relax}{1pt}\n")
    write_doc(src, body)
    monkeypatch.chdir(tmp_path)       # the paths a user types, as dvc.yaml's stage does
    assert main(["report", "src/doc.tex", "--out", "build"]) == 2
    line = one_error_line(capsys)
    for part in ("src/doc.tex: the LaTeX log is kept at build.failed.log; 2 box(es) run past "
                 "the text block: tab:wide (tables/wide.tex lines", "fig:wide (doc.tex line",
                 "pt too wide"):
        assert part in line, line
    assert not (tmp_path / "build").exists() and len(line) < 300


@needs_latexmk
def test_the_bibliography_builds_and_an_unknown_citation_fails(tmp_path, capsys):
    src = tmp_path / "src"
    tex = write_doc(src, "As \\citet{known} show.\n\\bibliographystyle{plainnat}\n"
                         "\\bibliography{refs}\n")
    (src / "refs.bib").write_text("@book{known, author={A. Author}, title={T}, "
                                  "publisher={P}, year={2000}}\n")
    out = tmp_path / "build"
    assert render.build_report(tex, out) == out / "doc.pdf"
    text = subprocess.run(["pdftotext", str(out / "doc.pdf"), "-"], capture_output=True,
                          text=True).stdout if shutil.which("pdftotext") else "Author"
    assert "Author" in text
    tex.write_text(tex.read_text().replace("\\citet{known}", "\\citet{known,unknownkey}"))
    assert main(["report", str(tex), "--out", str(out)]) == 2
    assert "citations the bibliography lacks: unknownkey" in one_error_line(capsys)
    assert (out / "doc.pdf").is_file()           # the last good build stays


# ------------------------------------------------------------------ the sources

def bib_entries() -> dict[str, dict[str, str]]:
    import re
    text = (ROOT / "paper" / "references.bib").read_text()
    out = {}
    for key, body in re.findall(r"@\w+\{([^,\s]+),(.*?)\n\}", text, re.S):
        fields = dict(re.findall(r"(\w+)\s*=\s*\{((?:[^{}]|\{[^{}]*\})*)\}", body))
        out[key] = {k: " ".join(v.replace("{", "").replace("}", "").split())
                    for k, v in fields.items()}
    return out


def test_every_citation_of_the_report_is_in_the_bibliography_and_every_entry_is_cited():
    import re
    report = (ROOT / "paper" / "report.tex").read_text()
    cited = {k.strip() for group in re.findall(r"\\cite[tp]?\*?\{([^}]*)\}", report)
             for k in group.split(",")}
    assert cited == set(bib_entries())
    assert "\\bibliography{references}" in report


def test_citation_cff_and_the_readme_list_the_bibliographys_works():
    import yaml
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    works = [cff["preferred-citation"]] + cff["references"]
    norm = lambda t: " ".join(t.replace("-", " ").lower().split())   # noqa: E731
    bib = bib_entries()
    assert sorted(norm(w["title"]) for w in works) == sorted(norm(e["title"]) for e in bib.values())
    for w in works:     # the same year, and the same first author, for every work
        e = next(e for e in bib.values() if norm(e["title"]) == norm(w["title"]))
        assert str(w["year"]) == e["year"], w["title"]
        assert e["author"].startswith(w["authors"][0]["family-names"].replace("ć", "{\\'c}")), \
            w["title"]
    readme = (ROOT / "README.md").read_text().split("## Citing, licence")[1]
    assert "paper/references.bib" in readme and "arXiv:2311.17587" in readme
    for e in bib.values():
        surname = e["author"].split(",")[0]
        assert surname in readme, surname


def test_no_notebook_parses_a_result_file_itself():
    """The notebooks read results through kit.results' loaders (typed, validated), never with
    json themselves."""
    import ast
    for nb in sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.py")):
        names = {a.name.split(".")[0] for n in ast.walk(ast.parse(nb.read_text()))
                 if isinstance(n, (ast.Import, ast.ImportFrom))
                 for a in (n.names if isinstance(n, ast.Import) else [ast.alias(n.module)])}
        assert "json" not in names, nb.name


def test_the_report_folders_exist_once_named(tmp_path, monkeypatch):
    """A fresh clone has no paper/figures, paper/tables or paper/systems; a notebook that
    DVC happens to run first still writes its figure (the smoke pipeline's graph notebook once
    ran before the one that made the folder)."""
    import lyapgraph.kit.paths as paths
    monkeypatch.setenv("LYAPGRAPH_ROOT", str(tmp_path))
    for where, sub in ((paths.figures, "figures"), (paths.tables, "tables"),
                       (paths.systems, "systems")):
        assert not (tmp_path / "paper" / sub).exists()
        f = where("x.txt")
        assert f == tmp_path / "paper" / sub / "x.txt" and f.parent.is_dir()
        f.write_text("ok")
