"""Rendering the results: the notebooks executed with papermill, the report built with latexmk.

Both write atomically: an executed notebook or a report folder appears complete or not at all.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any, Mapping

from .store import atomic_dir

NO_LATEXMK = ("latexmk not found: the PDF was not built. Every figure and table is in "
              "paper/figures and paper/tables; install latexmk and a TeX distribution "
              "(e.g. apt-get install latexmk texlive-latex-extra) and rerun `dvc repro`.\n")


class RenderError(ValueError):
    """A notebook or report source is missing, or the report does not compile."""


def execute_notebook(src: Path, out: Path, parameters: Mapping[str, Any], cwd: Path) -> None:
    """Run the jupytext notebook ``src`` with ``parameters`` in ``cwd``; write ``out``."""
    import jupytext
    import papermill

    src, out = Path(src), Path(out)
    if not src.is_file():
        raise RenderError(f"{src}: notebook not found")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.ipynb")
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        papermill.execute_notebook(jupytext.read(src), str(tmp), parameters=dict(parameters),
                                   kernel_name="python3", language="python", cwd=str(cwd),
                                   progress_bar=False)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)


def build_report(tex: Path, out: Path) -> Path | None:
    """Build ``tex`` into the folder ``out`` (``STATUS.txt`` says how it went). -> the PDF, or
    None when latexmk is not installed (then STATUS.txt says what to install)."""
    tex, out = Path(tex), Path(out)
    if not tex.is_file():
        raise RenderError(f"{tex}: report source not found")
    latexmk = shutil.which("latexmk")
    with atomic_dir(out) as tmp:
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
