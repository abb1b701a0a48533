"""Rendering the results: the notebooks executed with papermill, the report built with latexmk.

Both write atomically: an executed notebook or a report folder appears complete or not at all.
A failure ends in one line that names what failed (the notebook's cell and its exception, the
first LaTeX error and its input line, every box that runs past the text block) and where the
evidence is kept: the partial notebook beside the output as ``NAME.failed.ipynb``, the LaTeX log
beside the report folder as ``NAME.failed.log``. Temporaries that a killed run of the same
command left beside its output are removed when it runs again.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from ..core.store import (atomic_dir, check_output, marker_kind, peek_json, recover, write_marker,
                          write_text)

NO_LATEXMK = ("latexmk not found: the PDF was not built. Every figure and table is in "
              "paper/figures and paper/tables; install latexmk and a TeX distribution "
              "(e.g. apt-get install latexmk texlive-latex-extra) and rerun `dvc repro`.\n")

PAGE_MARK = '<meta name="lyapgraph" content="executed notebook">'
"""The first element of the head of every notebook page this module writes: what marks a page
as ours (a page that merely mentions lyapgraph is not)."""

OVERFULL_PT = 1.0
"""A box more than this many points too wide (or too high) fails the report: it is drawn past
the text block, where a reader sees it cut or crowding the margin."""

FAILED_LOG_HEAD = "% lyapgraph report: the LaTeX log of a failed build of "
"""The first line of a kept ``NAME.failed.log``: what marks it as ours, to replace next time."""


class RenderError(ValueError):
    """A notebook or report source is missing, a notebook cell fails, or the report does not
    compile or runs past its text block."""


# ------------------------------------------------------------------ which outputs are ours

def _is_executed_notebook(path: Path) -> bool:
    """An .ipynb this module wrote: marked ``lyapgraph`` in its metadata (nothing else counts:
    a user's notebook that papermill executed is not ours)."""
    nb = peek_json(path)
    meta = nb.get("metadata") if isinstance(nb, dict) else None
    return isinstance(meta, dict) and isinstance(meta.get("lyapgraph"), dict)


def _is_notebook_page(path: Path) -> bool:
    """An HTML page this module wrote: :data:`PAGE_MARK` opens its head."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return re.search(r"<head[^>]*>\s*" + re.escape(PAGE_MARK), head) is not None


def check_notebook_output(out: Path) -> None:
    """The executed notebook and its HTML page beside it may be written (or replaced: only
    files lyapgraph wrote)."""
    check_output(out, "executed notebook", False, _is_executed_notebook)
    check_output(Path(out).with_suffix(".html"), "notebook page", False, _is_notebook_page)


def _is_report_folder(path: Path) -> bool:
    """A report folder this module wrote: its marker says so (a folder that merely holds a
    STATUS.txt and LaTeX's files is a user's)."""
    return marker_kind(path) == "report"


def check_report_folder(out: Path) -> None:
    """The report folder may be written: absent, empty or marked as a report."""
    check_output(out, "report folder", True, _is_report_folder)


# ------------------------------------------------------------------ notebooks

INLINE = "module://matplotlib_inline.backend_inline"


def _quiet_kernel_manager(log: Path) -> type:
    """A kernel manager whose kernel writes its own stderr (its start-up warnings, the
    traceback of a socket closed under it by Ctrl-C) to ``log`` instead of the terminal: a
    cell's output goes to the notebook either way, and a failure is reported in one line."""
    from jupyter_client.manager import AsyncKernelManager

    class QuietKernelManager(AsyncKernelManager):
        async def start_kernel(self, **kw: Any) -> None:
            fh = open(log, "ab")
            try:
                kw.setdefault("stderr", fh)
                await super().start_kernel(**kw)
            finally:
                fh.close()    # the kernel holds its own descriptor

    return QuietKernelManager


def _first_line(source: str) -> str:
    lines = [ln.strip() for ln in source.splitlines() if ln.strip()]
    first = lines[0] if lines else "(empty)"
    return first if len(first) <= 60 else first[:57] + "..."


def _source_cell(src_nb: Any, src_text: str, source: str) -> tuple[int, int, int | None]:
    """Where an executed cell's ``source`` is in the source notebook: (its number counting
    from 1, the number of cells, its first line in the .py file or None)."""
    cells = src_nb.cells
    n = next((i for i, c in enumerate(cells) if c.source == source), None)
    if n is None:
        return 0, len(cells), None
    lines = src_text.splitlines()
    head = next((ln for ln in source.splitlines() if ln.strip()), "")
    marks = [i for i, ln in enumerate(lines) if ln.startswith("# %%")]
    start = marks[n] if n < len(marks) and len(marks) == len(cells) else 0
    line = next((i + 1 for i in range(start, len(lines)) if head and lines[i] == head), None)
    return n + 1, len(cells), line


def _keep_failed(tmp: Path, failed: Path, src: Path, parameters: Mapping[str, Any]) -> Path | None:
    """Move the partially executed notebook papermill left at ``tmp`` to ``failed`` (marked as
    ours, so the next failure may replace it; a user's file there is left alone) -> its path,
    or None when there is none to keep."""
    import nbformat
    if not tmp.is_file():
        return None
    if failed.exists() and not _is_executed_notebook(failed):
        return None
    try:
        nb = nbformat.read(str(tmp), as_version=4)
        nb.metadata["lyapgraph"] = {"source": src.name, "parameters": dict(parameters),
                                    "failed": True}
        nbformat.write(nb, str(tmp))
        os.replace(tmp, failed)
    except (OSError, ValueError):
        return None
    return failed


def execute_notebook(src: Path, out: Path, parameters: Mapping[str, Any], cwd: Path) -> None:
    """Run the jupytext notebook ``src`` with ``parameters`` in ``cwd``; write ``out``
    (marked as lyapgraph's in its metadata) and its HTML page beside it.

    A failing cell raises :class:`RenderError` in one line naming the cell and its exception;
    the partial notebook is kept as ``OUT.failed.ipynb`` (the message says where). Ctrl-C,
    here or inside the kernel, raises KeyboardInterrupt."""
    import jupytext
    import nbformat
    import papermill
    from papermill.exceptions import PapermillExecutionError

    src, out = Path(src), Path(out)
    if not src.is_file():
        raise RenderError(f"{src}: notebook not found")
    out.parent.mkdir(parents=True, exist_ok=True)
    recover(out)                     # a killed run's temporaries of both outputs
    recover(out.with_suffix(".html"))
    tmp = out.with_name(f".{out.name}.tmp.ipynb")
    kernel_log = out.with_name(f".{out.name}.tmp.kernel.log")
    failed = out.with_suffix(".failed.ipynb")
    src_text = src.read_text(encoding="utf-8")
    src_nb = jupytext.reads(src_text, fmt="py:percent")
    # the kernel draws with matplotlib's inline backend, so every figure a cell makes is in
    # the executed notebook too (Agg, which make and CI set for scripts, would keep none)
    os.environ["MPLBACKEND"] = INLINE
    try:
        try:
            nb = papermill.execute_notebook(
                jupytext.reads(src_text, fmt="py:percent"), str(tmp),
                parameters=dict(parameters), kernel_name="python3", language="python",
                cwd=str(cwd), progress_bar=False,
                kernel_manager_class=_quiet_kernel_manager(kernel_log))
        except PapermillExecutionError as err:
            if err.ename == "KeyboardInterrupt":      # the kernel got the Ctrl-C
                raise KeyboardInterrupt from None
            kept = _keep_failed(tmp, failed, src, parameters)
            raise _cell_error(src, src_nb, src_text, err, kept) from None
        except (RuntimeError, TimeoutError) as err:   # the kernel died or never answered
            raise _kernel_error(src, err, kernel_log) from None
        nb.metadata["lyapgraph"] = {"source": src.name, "parameters": dict(parameters)}
        nbformat.write(nb, str(tmp))
        html = notebook_html(nb)
        os.replace(tmp, out)
        write_text(out.with_suffix(".html"), html)     # to browse without a kernel
        if failed.is_file() and _is_executed_notebook(failed):
            failed.unlink()                            # the failure it recorded is gone
    finally:
        tmp.unlink(missing_ok=True)
        kernel_log.unlink(missing_ok=True)


def _cell_error(src: Path, src_nb: Any, src_text: str, err: Any, kept: Path | None
                ) -> RenderError:
    """A failing cell in one line: which cell of the source, its first line, the exception,
    and where the partial notebook is kept."""
    n, total, line = _source_cell(src_nb, src_text, err.source)
    where = (f"cell {n} of {total}" if n else "the injected parameters cell") + \
        (f", line {line}" if line else "")
    evalue = " ".join(str(err.evalue).split())
    return RenderError(
        f"{src}: {where} ({_first_line(err.source)}) raised {err.ename}: "
        f"{evalue[:120]}; " + (f"the executed notebook is kept at {kept}" if kept
                               else "no executed notebook was kept"))


def _kernel_error(src: Path, err: Exception, kernel_log: Path) -> RenderError:
    """A kernel that died or never answered, in one line with its log's last words."""
    tail = ""
    if kernel_log.is_file():
        lines = [ln for ln in kernel_log.read_text(errors="replace").splitlines()
                 if ln.strip() and "WARNING" not in ln]
        tail = f"; the kernel's last words: {lines[-1].strip()[:100]}" if lines else ""
    return RenderError(f"{src}: the kernel failed ({type(err).__name__}: "
                       f"{' '.join(str(err).split())[:100]}){tail}")


def notebook_html(nb: Any) -> str:
    """An executed notebook as one self-contained HTML page (nbconvert; figures inline), its
    head opened by :data:`PAGE_MARK`."""
    from nbconvert import HTMLExporter
    body, _ = HTMLExporter(embed_images=True).from_notebook_node(nb)
    marked, n = re.subn(r"<head[^>]*>", lambda m: m.group(0) + PAGE_MARK, body, count=1)
    return marked if n else f"<html><head>{PAGE_MARK}</head><body>{body}</body></html>"


# ------------------------------------------------------------------ the LaTeX log

@dataclass(frozen=True)
class LogEvent:
    """One thing the LaTeX log reports: an error (``kind`` "!") or an overfull box ("hbox",
    "vbox"), in the input file ``file`` (as the log names it) at ``lines``."""
    kind: str
    text: str
    file: str
    lines: tuple[int, int] | None
    points: float = 0.0
    context: str = ""


_FILE = re.compile(r"\(([^\s(){}<>\[\]\"']+\.[A-Za-z0-9]+)")
_OVERFULL = re.compile(r"^Overfull \\([hv])box \((\d+(?:\.\d+)?)pt too (?:wide|high)\)"
                       r"(?: (?:in paragraph|in alignment|detected) at lines? (\d+)(?:--(\d+))?)?")
_LINE = re.compile(r"^l\.(\d+) ?(.*)")


def log_events(log: str) -> list[LogEvent]:
    """The errors and overfull boxes of a LaTeX log, each in the input file the log had open
    there (its stack of ``(file ... )`` groups; build with ``max_print_line`` large, as
    :func:`build_report` does, so no file name is broken across lines). The box content and
    error context TeX prints after each message are skipped, so their parentheses do not
    count."""
    events: list[LogEvent] = []
    stack: list[str | None] = []
    lines = log.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        top = next((f for f in reversed(stack) if f), "")
        m = _OVERFULL.match(line)
        if m:
            a = int(m.group(3)) if m.group(3) else None
            b = int(m.group(4) or m.group(3)) if m.group(3) else None
            events.append(LogEvent(m.group(1) + "box", line.strip(), top,
                                   (a, b) if a is not None else None, float(m.group(2))))
            i += 1
            while i < len(lines) and lines[i].strip():     # the box's content
                i += 1
            continue
        if line.startswith("!"):
            context, j = "", i + 1
            where: tuple[int, int] | None = None
            while j < len(lines) and j < i + 40:
                lm = _LINE.match(lines[j])
                if lm:
                    where = (int(lm.group(1)), int(lm.group(1)))
                    context = lm.group(2).strip()
                    break
                j += 1
            events.append(LogEvent("!", line.strip(), top, where, context=context))
            i = j + 1
            continue
        pos = 0
        while pos < len(line):
            c = line[pos]
            if c == "(":
                fm = _FILE.match(line, pos)
                if fm:
                    stack.append(fm.group(1))
                    pos = fm.end()
                    continue
                stack.append(None)
            elif c == ")" and stack:
                stack.pop()
            pos += 1
        i += 1
    return events


_FLOAT = re.compile(r"\\(begin|end)\{(figure|table|sidewaystable|sidewaysfigure|longtable)"
                    r"\*?\}")


def _source_of(tex_dir: Path, name: str) -> list[str] | None:
    for cand in (tex_dir / name, tex_dir / f"{name}.tex"):
        if cand.is_file():
            return cand.read_text(encoding="utf-8", errors="replace").splitlines()
    return None


def describe_lines(tex_dir: Path, file: str, lines: tuple[int, int] | None) -> str:
    """What a reader calls the thing at ``lines`` of the input ``file``: the label of the
    figure or table around it (else what it includes: its graphics, its tables), else the
    section it is in; then the file and lines."""
    rel = file[2:] if file.startswith("./") else file
    at = f"{rel} lines {lines[0]}-{lines[1]}" if lines and lines[0] != lines[1] else \
        f"{rel} line {lines[0]}" if lines else rel
    src = _source_of(tex_dir, file)
    if src is None or lines is None:
        return at
    a = max(0, min(lines[0], len(src)) - 1)
    depth, begin = 0, None
    for k in range(a, -1, -1):
        for m in reversed(list(_FLOAT.finditer(src[k]))):
            if m.group(1) == "end":
                depth += 1
            elif depth:
                depth -= 1
            else:
                begin = k
                break
        if begin is not None:
            break
    if begin is not None:
        end = next((k for k in range(begin, len(src)) if re.search(r"\\end\{(figure|table|"
                    r"sidewaystable|sidewaysfigure|longtable)\*?\}", src[k])), len(src) - 1)
        block = "\n".join(src[begin:end + 1])
        label = re.search(r"\\label\{([^}]*)\}", block)
        if label:
            return f"{label.group(1)} ({at})"
        inc = re.findall(r"\\(?:includegraphics(?:\[[^]]*\])?|tabfile|input)\{([^}]*)\}", block)
        if inc:
            return f"the float with {', '.join(inc)} ({at})"
    section = None
    for k in range(a, -1, -1):
        sm = re.search(r"\\(?:sub)*section\*?\{([^}]*)", src[k])
        if sm:
            section = sm.group(1)
            break
    if rel.startswith("tables/") or section is None:
        return at
    return f"a paragraph of section '{section}' ({at})"


def overfull_boxes(log: str, tex_dir: Path, limit: float = OVERFULL_PT) -> list[str]:
    """Every box of the log more than ``limit`` points past the text block, as "what (file
    lines): N pt too wide" (what: the table's or figure's label, see :func:`describe_lines`;
    a \\vbox is "too high")."""
    found = []
    for e in log_events(log):
        if e.kind in ("hbox", "vbox") and e.points > limit:
            how = "wide" if e.kind == "hbox" else "high"
            what = describe_lines(tex_dir, e.file, e.lines) if e.file else "a page"
            found.append(f"{what}: {e.points:.1f}pt too {how}")
    return found


def first_error(log: str, tex_dir: Path) -> str | None:
    """The log's first error line with its input line, e.g. "! Undefined control sequence.
    at tables/x.tex line 3 (\\foo)"; None when the log holds no error."""
    for e in log_events(log):
        if e.kind == "!":
            where = f" at {describe_lines(tex_dir, e.file, e.lines)}" if e.file else ""
            ctx = f" (l.{e.lines[0]} {e.context[-60:]})" if e.lines else ""
            return f"{e.text}{where}{ctx}"
    return None


def undefined_citations(log: str) -> list[str]:
    """The citation keys the log says are undefined (they print as [?] in the PDF)."""
    return sorted(set(re.findall(r"Citation [`']([^'`]+)' on page \d+ undefined", log)))


# ------------------------------------------------------------------ the report

def _keep_log(log: Path, tex: Path, out: Path) -> Path | None:
    """Copy LaTeX's ``log`` to ``OUT.failed.log`` beside the report folder (replacing only a
    log kept there before; a user's file of that name is left alone and the log goes to a new
    temporary folder) -> where it is, or None when LaTeX wrote none."""
    if not log.is_file():
        return None
    text = FAILED_LOG_HEAD + f"{tex}\n" + log.read_text(encoding="utf-8", errors="replace")
    kept = out.with_name(f"{out.name}.failed.log")
    if kept.exists():
        try:
            ours = kept.is_file() and kept.open(errors="replace").readline().startswith(
                FAILED_LOG_HEAD)
        except OSError:
            ours = False
        if not ours:
            kept = Path(tempfile.mkdtemp(prefix="lyapgraph-report-")) / log.name
    try:
        write_text(kept, text)
    except (OSError, ValueError):
        kept = Path(tempfile.mkdtemp(prefix="lyapgraph-report-")) / log.name
        kept.write_text(text)
    return kept


def _drop_kept_log(out: Path) -> None:
    kept = out.with_name(f"{out.name}.failed.log")
    try:
        if kept.is_file() and kept.open(errors="replace").readline().startswith(FAILED_LOG_HEAD):
            kept.unlink()
    except OSError:
        pass


def _latexmk_reason(output: str) -> str:
    """latexmk's own reason when LaTeX logged no error (a failed bibtex run, a missing file)."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    why = [ln for ln in lines if re.search(r"error|not found|failed|couldn't", ln, re.I)]
    return (why or lines or ["no output"])[0][:160]


def build_report(tex: Path, out: Path) -> Path | None:
    """Build ``tex`` into the folder ``out`` (``STATUS.txt`` says how it went). -> the PDF, or
    None when latexmk is not installed (then STATUS.txt says what to install).

    The build fails (:class:`RenderError`, ``out`` left as it was, the LaTeX log kept as
    ``OUT.failed.log``) on a LaTeX error, on a citation the bibliography lacks, and on any box
    more than :data:`OVERFULL_PT` past the text block, naming the table or figure."""
    tex, out = Path(tex), Path(out)
    if not tex.is_file():
        raise RenderError(f"{tex}: report source not found")
    latexmk = shutil.which("latexmk")   # atomic_dir removes a killed run's temporaries
    # one log line per TeX line, so a file name or a message is never broken across lines
    env = dict(os.environ, max_print_line="100000")
    with atomic_dir(out) as tmp:
        write_marker(tmp, "report")
        if latexmk is None:
            (tmp / "STATUS.txt").write_text(NO_LATEXMK)
            return None
        r = subprocess.run([latexmk, "-pdf", "-interaction=nonstopmode", "-halt-on-error",
                            f"-outdir={tmp.resolve()}", tex.name], cwd=tex.parent,
                           capture_output=True, text=True, env=env)
        log_file = tmp / tex.with_suffix(".log").name
        log = log_file.read_text(encoding="utf-8", errors="replace") if log_file.is_file() else ""
        problem = None
        if r.returncode != 0:
            err = first_error(log, tex.parent)
            problem = (f"LaTeX error {err}" if err else
                       f"latexmk failed ({_latexmk_reason(r.stdout + r.stderr)})")
        elif undefined_citations(log):
            problem = ("citations the bibliography lacks: "
                       + ", ".join(undefined_citations(log)))
        elif overfull_boxes(log, tex.parent):
            boxes = overfull_boxes(log, tex.parent)
            problem = (f"{len(boxes)} box(es) run past the text block: " + "; ".join(boxes))
        if problem is not None:
            kept = _keep_log(log_file, tex, out)
            where = f"the LaTeX log is kept at {kept}" if kept else "LaTeX wrote no log"
            raise RenderError(f"{tex}: {where}; {problem}")
        (tmp / "STATUS.txt").write_text("built with latexmk\n")
    _drop_kept_log(out)
    return out / tex.with_suffix(".pdf").name

