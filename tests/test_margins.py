"""The page check (scripts/margins.py) and the report's wide tables as a reader sees them.

How the margin is found: the document writes its layout into the LaTeX log
(paper/layout.tex, a ``lyapgraph-layout:`` line of \\paperwidth, \\oddsidemargin,
\\textwidth, ... in points); the text block's left edge is 1in + \\hoffset + \\oddsidemargin,
its top 1in + \\voffset + \\topmargin + \\headheight + \\headsep, and it is \\textwidth by
\\textheight. The foot below it (the page number, \\footskip down) and the head above are allowed
within its width. Each page is rasterised with pdftoppm and any ink outside fails.

The documents here use the report's own preamble (paper/report.tex up to \\begin{document}), so
the layout and packages are the report's; a planted over-wide table must fail, the report's
comparison and spread tables, at the widest values a build writes, must pass, and LaTeX must
log no overfull box for them.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lyapgraph.kit import render
from lyapgraph.report import tables

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("margins", ROOT / "scripts" / "margins.py")
margins = importlib.util.module_from_spec(spec)
sys.modules["margins"] = margins          # its dataclasses look their module up
spec.loader.exec_module(margins)

needs_tex = pytest.mark.skipif(
    not all(shutil.which(t) for t in ("pdflatex", "pdftoppm", "pdftotext")),
    reason="pdflatex and poppler-utils not installed (make tex)")

LOG_LINE = ("lyapgraph-layout: paperwidth=614.295pt, paperheight=794.96999pt, hoffset=0.0pt, "
            "voffset=0.0pt, oddsidemargin=-9.67403pt, evensidemargin=-9.67403pt, "
            "topmargin=-46.67403pt, headheight=12.0pt, headsep=25.0pt, textwidth=489.10307pt, "
            "textheight=669.77806pt, footskip=30.0pt, maxdepth=5.5pt, twoside=0")


def test_the_layout_is_read_from_a_log_wrapped_at_any_width():
    wrapped = "\n".join(LOG_LINE[i:i + 79] for i in range(0, len(LOG_LINE), 79))
    lay = margins.read_layout(f"junk\n{wrapped}\nmore\n")
    assert lay["textwidth"] == pytest.approx(489.10307) and lay["twoside"] == 0
    b = margins.text_block(lay, 1)
    # the 2.2cm margins of paper/report.tex: 62.6pt each side of the 614pt letter page
    assert b.left == pytest.approx(62.596, abs=0.01)
    assert b.right == pytest.approx(614.295 - 62.596, abs=0.01)
    assert b.top == pytest.approx(62.596, abs=0.01)
    assert b.bottom == pytest.approx(794.97 - 62.596, abs=0.01)
    with pytest.raises(margins.MarginError, match="layout"):
        margins.read_layout("no layout here")


def test_ink_outside_the_block_is_found_on_each_side_and_the_foot_is_allowed():
    lay = margins.read_layout(LOG_LINE)
    dpi = 72.27                       # one pixel a TeX point
    page = np.full((795, 614), 255, np.uint8)
    b = margins.text_block(lay, 1)
    page[100:700, 70:540] = 0         # text inside
    page[int(b.bottom) + 20, 300] = 0  # the page number, in the foot
    assert margins.outside(page, dpi, b, 1.5) == []
    page[300:310, 540:600] = 0        # a table cut off at the right
    page[int(b.bottom) + 20, 20] = 0  # ink in the foot, but left of the block
    found = {side: past for side, past, _ in margins.outside(page, dpi, b, 1.5)}
    assert set(found) == {"right", "left"}
    assert found["right"] == pytest.approx(600 - b.right, abs=1.5)


def preamble() -> str:
    """The report's preamble without the generated numbers it inputs."""
    head = (ROOT / "paper" / "report.tex").read_text().split("\\begin{document}")[0]
    return "\n".join(ln for ln in head.splitlines() if "tables/numbers" not in ln)


def build(folder: Path, body: str) -> tuple[Path, str]:
    """Compile a document of the report's preamble and ``body`` in ``folder`` (two runs, for
    the references) -> the PDF and the log."""
    shutil.copy(ROOT / "paper" / "layout.tex", folder / "layout.tex")
    (folder / "doc.tex").write_text(
        f"{preamble()}\n\\begin{{document}}\n{body}\n\\end{{document}}\n")
    env = {"max_print_line": "100000", "PATH": "/usr/bin:/bin:/usr/local/bin"}
    for _ in range(2):
        subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "doc.tex"],
                       cwd=folder, capture_output=True, env=env, check=True)
    return folder / "doc.pdf", (folder / "doc.log").read_text(errors="replace")


WIDE = ("\\begin{table}[H]\\centering\\caption{Planted}\\label{tab:planted}\n"
        "\\begin{tabular}{lllll}\n" + " & ".join(["a cell wide enough to matter"] * 5)
        + " \\\\\n\\end{tabular}\\end{table}\n")


@needs_tex
def test_a_planted_over_wide_table_fails_the_page_check(tmp_path):
    pdf, log = build(tmp_path, "Some text.\n\n" + WIDE)
    problems = margins.check(pdf, tmp_path / "doc.log")
    assert len(problems) == 1 and problems[0].startswith("page 1: drawn "), problems
    assert "past the right edge" in problems[0] and "wide enough to" in problems[0]
    # and LaTeX's log says the same of it, by name
    assert [b.split(" (")[0] for b in render.overfull_boxes(log, tmp_path)] == ["tab:planted"]
    assert margins.main([str(pdf)]) == 1


def widest_metrics() -> dict:
    """Metrics with the longest strings a build writes into the comparison table: six query
    paths of two digits, four-digit times, a three-digit plan time."""
    queries = [{"path_nodes": n, "reached": True, "plan_ms": 123.4}
               for n in (17, 15, 16, 15, 14, 13)]
    return {s: {"nodes": 135, "coverage": 0.9999, "strongly_connected": False,
                "synthesis_seconds": 12345.0, "new_goal_seconds": 1234.0,
                "queries": queries if s.startswith("gpc") else queries[:1]}
            for s in ("tpc", "tpc_obstacle", "gpc", "gpc_obstacle")}


@needs_tex
def test_the_reports_wide_tables_fit_the_page(tmp_path):
    """Tables 5 and 6 of the report (TPC, GPC and one policy; the seed spread) at their
    widest: no overfull box in the log, nothing past the text block on the pages."""
    (tmp_path / "tables").mkdir()
    baseline = json.loads((ROOT / "data" / "baseline" / "metrics.json").read_text())
    baseline.update(r_in=0.0512, goal=[-4.25, 4.25], timesteps=12345678)
    (tmp_path / "tables" / "comparison.tex").write_text(
        tables.comparison_table(widest_metrics(), baseline))
    (tmp_path / "tables" / "comparison3.tex").write_text(
        tables.comparison_table(widest_metrics()))
    spread = json.loads((ROOT / "data" / "spread" / "summary.json").read_text())
    for sc in spread["scenarios"].values():       # wider than any build so far
        sc["reward_start"].update(mean=-1234.5, min=-1289.5, max=-1180.1)
        sc["edges"].update(mean=1234.0, min=1200.0, max=1300.0)
    (tmp_path / "tables" / "spread.tex").write_text(tables.spread_table(spread))
    pdf, log = build(tmp_path, "\\tabfile{comparison.tex}\n\\tabfile{comparison3.tex}\n"
                               "\\tabfile{spread.tex}\n")
    assert "not rendered" not in subprocess.run(["pdftotext", str(pdf), "-"],
                                                capture_output=True, text=True).stdout
    assert render.overfull_boxes(log, tmp_path) == []
    assert margins.check(pdf, tmp_path / "doc.log") == []


def test_a_stacked_cell_keeps_its_columns_alignment():
    t = tables._tabular("c", "tab:x", ["a", "b"], [["x\ny", "1"], [], ["z", "2\n[3, 4]"]],
                        "l>{\\raggedleft\\arraybackslash}X", width="\\linewidth")
    assert "\\begin{tabular}[t]{@{}l@{}}x \\\\\\relax y\\end{tabular} & 1 \\\\" in t
    assert "\\begin{tabular}[t]{@{}r@{}}2 \\\\\\relax [3, 4]\\end{tabular}" in t
    assert "\\addlinespace" in t and "\\begin{tabularx}{\\linewidth}" in t
