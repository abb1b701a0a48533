"""Rendering the results: the notebooks executed with papermill, the report built with latexmk.

Both write atomically: an executed notebook or a report folder appears complete or not at all.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any, Mapping

from .store import atomic_dir, check_output, folder_of_kind, peek_json, write_marker, write_text

REPORT_NAMES = frozenset({"STATUS.txt", ".lyapgraph"})
LATEX_SUFFIXES = (".pdf", ".aux", ".log", ".fls", ".fdb_latexmk", ".out", ".toc", ".bbl",
                  ".blg", ".synctex.gz")

NO_LATEXMK = ("latexmk not found: the PDF was not built. Every figure and table is in "
              "paper/figures and paper/tables; install latexmk and a TeX distribution "
              "(e.g. apt-get install latexmk texlive-latex-extra) and rerun `dvc repro`.\n")


class RenderError(ValueError):
    """A notebook or report source is missing, or the report does not compile."""


def _is_executed_notebook(path: Path) -> bool:
    """An .ipynb this module wrote: marked in its metadata, or (written before the mark)
    executed by papermill into this module's temporary name."""
    nb = peek_json(path)
    meta = nb.get("metadata") if isinstance(nb, dict) else None
    if not isinstance(meta, dict):
        return False
    out = str((meta.get("papermill") or {}).get("output_path") or "")
    return "lyapgraph" in meta or out.endswith(".tmp.ipynb")


def check_notebook_output(out: Path) -> None:
    """The executed notebook and its HTML page beside it may be written (or replaced: only
    files lyapgraph wrote)."""
    check_output(out, "executed notebook", False, _is_executed_notebook)
    check_output(Path(out).with_suffix(".html"), "notebook page", False, _is_notebook_page)


def _is_notebook_page(path: Path) -> bool:
    """An HTML page nbconvert made of a notebook lyapgraph executed."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            head = fh.read(2_000_000)
    except OSError:
        return False
    return "jp-Notebook" in head and "lyapgraph" in head


def _is_report_folder(path: Path) -> bool:
    if folder_of_kind("report", REPORT_NAMES)(path):
        return True
    names = [e.name for e in path.iterdir()]   # written before the mark: STATUS.txt + LaTeX's
    return "STATUS.txt" in names and all(n in REPORT_NAMES or n.endswith(LATEX_SUFFIXES)
                                         for n in names)


def check_report_folder(out: Path) -> None:
    check_output(out, "report folder", True, _is_report_folder)


INLINE = "module://matplotlib_inline.backend_inline"


def execute_notebook(src: Path, out: Path, parameters: Mapping[str, Any], cwd: Path) -> None:
    """Run the jupytext notebook ``src`` with ``parameters`` in ``cwd``; write ``out``
    (marked as lyapgraph's in its metadata)."""
    import jupytext
    import nbformat
    import papermill

    src, out = Path(src), Path(out)
    if not src.is_file():
        raise RenderError(f"{src}: notebook not found")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.ipynb")
    # the kernel draws with matplotlib's inline backend, so every figure a cell makes is in
    # the executed notebook too (Agg, which make and CI set for scripts, would keep none)
    os.environ["MPLBACKEND"] = INLINE
    try:
        nb = papermill.execute_notebook(jupytext.read(src), str(tmp),
                                        parameters=dict(parameters), kernel_name="python3",
                                        language="python", cwd=str(cwd), progress_bar=False)
        nb.metadata["lyapgraph"] = {"source": src.name, "parameters": dict(parameters)}
        nbformat.write(nb, str(tmp))
        html = notebook_html(nb)
        os.replace(tmp, out)
        write_text(out.with_suffix(".html"), html)     # to browse without a kernel
    finally:
        tmp.unlink(missing_ok=True)


def notebook_html(nb: Any) -> str:
    """An executed notebook as one self-contained HTML page (nbconvert; figures inline)."""
    from nbconvert import HTMLExporter
    body, _ = HTMLExporter(embed_images=True).from_notebook_node(nb)
    return body


def build_report(tex: Path, out: Path) -> Path | None:
    """Build ``tex`` into the folder ``out`` (``STATUS.txt`` says how it went). -> the PDF, or
    None when latexmk is not installed (then STATUS.txt says what to install)."""
    tex, out = Path(tex), Path(out)
    if not tex.is_file():
        raise RenderError(f"{tex}: report source not found")
    latexmk = shutil.which("latexmk")
    with atomic_dir(out) as tmp:
        write_marker(tmp, "report")
        if latexmk is None:
            (tmp / "STATUS.txt").write_text(NO_LATEXMK)
            return None
        r = subprocess.run([latexmk, "-pdf", "-interaction=nonstopmode", "-halt-on-error",
                            f"-outdir={tmp.resolve()}", tex.name], cwd=tex.parent,
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RenderError(f"latexmk failed on {tex}:\n" + r.stdout[-2000:])
        (tmp / "STATUS.txt").write_text("built with latexmk\n")
    return out / tex.with_suffix(".pdf").name
