#!/usr/bin/env python3
"""Fail when anything on a PDF's pages is drawn outside the text block: what a reader sees as a
table or figure cut off at the page edge, or crowding the margin.

    python scripts/margins.py paper/build/report.pdf [--log paper/build/report.log] [--dpi 72]

How the text block is found: the document writes its layout into the LaTeX log
(``paper/layout.tex``: a ``lyapgraph-layout:`` line with \\paperwidth, \\hoffset,
\\oddsidemargin, \\topmargin, \\headheight, \\headsep, \\textwidth, \\textheight, \\footskip
... in points, as TeX holds them after geometry has set them). In the standard output routine
the text block's left edge is 1in + \\hoffset + \\oddsidemargin (\\evensidemargin on the even
pages of a two-sided document) and its top edge 1in + \\voffset + \\topmargin + \\headheight +
\\headsep; it is \\textwidth wide and \\textheight high. Allowed outside it, within the text
block's width: the running head (the \\headheight above the \\headsep), the foot (the page
number, whose baseline is \\footskip below the text block) and the depth \\maxdepth of the last
line. Every page is rasterised (pdftoppm, grayscale, link borders hidden, which do not print);
a pixel darker than white by more than a little, and more than ``--slack`` points outside the
allowed region, fails the check, which names the page, the side, how far past the edge and the
text drawn there (pdftotext of that region).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

INCH = 72.27            # TeX points in an inch; the PDF's big points: 72 an inch
BP = 72.27 / 72.0       # TeX points in a big point
KEYS = ("paperwidth", "paperheight", "hoffset", "voffset", "oddsidemargin", "evensidemargin",
        "topmargin", "headheight", "headsep", "textwidth", "textheight", "footskip", "maxdepth")


class MarginError(ValueError):
    """The layout or the pages cannot be read."""


def read_layout(log: str) -> dict[str, float]:
    """The ``lyapgraph-layout:`` line of a LaTeX log as lengths in TeX points (and twoside as
    0 or 1). The log may be wrapped at any width: lines are joined before the search."""
    m = re.search(r"lyapgraph-layout:(.*?twoside=\d)", log.replace("\n", ""))
    if m is None:
        raise MarginError("the LaTeX log holds no lyapgraph-layout line: \\input{layout} "
                          "(paper/layout.tex) in the document's preamble")
    vals = dict(re.findall(r"(\w+)=(-?\d+(?:\.\d+)?)(?:pt)?", m.group(1)))
    missing = [k for k in KEYS + ("twoside",) if k not in vals]
    if missing:
        raise MarginError(f"the lyapgraph-layout line lacks {', '.join(missing)}")
    return {k: float(v) for k, v in vals.items()}


@dataclass(frozen=True)
class Block:
    """The text block of one page and the bands allowed around it, in TeX points from the
    page's top left corner."""
    left: float
    right: float
    top: float
    bottom: float
    head_top: float      # the running head's band: head_top .. top
    foot_bottom: float   # the foot's band: bottom .. foot_bottom


def text_block(layout: dict[str, float], page: int) -> Block:
    """The text block of ``page`` (counting from 1) under the standard output routine."""
    side = "evensidemargin" if layout["twoside"] and page % 2 == 0 else "oddsidemargin"
    left = INCH + layout["hoffset"] + layout[side]
    top = INCH + layout["voffset"] + layout["topmargin"] + layout["headheight"] + \
        layout["headsep"]
    bottom = top + layout["textheight"]
    # the foot's baseline is \footskip below the text block; a page number's depth is small
    foot = bottom + layout["footskip"] + max(layout["maxdepth"], 3.0)
    return Block(left, left + layout["textwidth"], top, bottom,
                 top - layout["headsep"] - layout["headheight"], foot)


def read_pgm(path: Path) -> np.ndarray:
    """A binary (P5) 8-bit PGM image as a 2-D uint8 array."""
    data = path.read_bytes()
    m = re.match(rb"P5\s+(?:#[^\n]*\n\s*)*(\d+)\s+(\d+)\s+(\d+)\s", data)
    if m is None or int(m.group(3)) != 255:
        raise MarginError(f"{path}: not an 8-bit binary PGM")
    w, h = int(m.group(1)), int(m.group(2))
    return np.frombuffer(data, np.uint8, w * h, m.end()).reshape(h, w)


def rasterise(pdf: Path, dpi: float, folder: Path) -> list[Path]:
    """Every page of ``pdf`` as a grayscale PGM in ``folder`` (in page order)."""
    subprocess.run(["pdftoppm", "-gray", "-r", f"{dpi:g}", "-hide-annotations", str(pdf),
                    str(folder / "page")], check=True, capture_output=True)
    pages = sorted(folder.glob("page-*.pgm"), key=lambda p: int(p.stem.split("-")[-1]))
    if not pages:
        raise MarginError(f"{pdf}: pdftoppm made no pages")
    return pages


def text_in(pdf: Path, page: int, box: tuple[float, float, float, float]) -> str:
    """The text pdftotext finds on ``page`` inside ``box`` (left, top, right, bottom; TeX
    points), on one line."""
    x0, y0, x1, y1 = (v / BP for v in box)
    r = subprocess.run(["pdftotext", "-f", str(page), "-l", str(page), "-r", "72",
                        "-x", str(int(x0)), "-y", str(int(y0)), "-W", str(int(x1 - x0) + 1),
                        "-H", str(int(y1 - y0) + 1), str(pdf), "-"],
                       capture_output=True, text=True)
    return " ".join(r.stdout.split())


def outside(img: np.ndarray, dpi: float, block: Block, slack: float,
            ink: int = 250) -> list[tuple[str, float, tuple[float, float, float, float]]]:
    """What is drawn outside the allowed region of ``block``: (side, how many points past the
    edge, the drawn box in TeX points) for each side with a pixel darker than ``ink``."""
    pt = INCH / dpi                                  # TeX points a pixel
    h, w = img.shape
    ys, xs = np.nonzero(img < ink)
    if len(xs) == 0:
        return []
    # pixel centres in TeX points
    x = (xs + 0.5) * pt
    y = (ys + 0.5) * pt
    inside_x = (x >= block.left - slack) & (x <= block.right + slack)
    inside = inside_x & (y >= block.head_top - slack) & (y <= block.foot_bottom + slack)
    # between the head band and the text, and between the text and the foot, only within the
    # text block's width: that is where the head, the page number and the last line's depth go
    bad = ~inside
    found = []
    for side, sel, past in (("left", bad & (x < block.left - slack), block.left - x),
                            ("right", bad & (x > block.right + slack), x - block.right),
                            ("top", bad & inside_x & (y < block.head_top - slack),
                             block.head_top - y),
                            ("bottom", bad & inside_x & (y > block.foot_bottom + slack),
                             y - block.foot_bottom)):
        if sel.any():
            found.append((side, float(past[sel].max()),
                          (float(x[sel].min() - pt), float(y[sel].min() - pt),
                           float(x[sel].max() + pt), float(y[sel].max() + pt))))
    return found


def check(pdf: Path, log: Path, dpi: float = 72.0, slack: float = 1.5) -> list[str]:
    """One line for each page and side where ``pdf`` draws outside its text block (empty:
    every page keeps inside)."""
    layout = read_layout(log.read_text(encoding="utf-8", errors="replace"))
    problems = []
    with tempfile.TemporaryDirectory(prefix="lyapgraph-margins-") as tmp:
        for n, page in enumerate(rasterise(pdf, dpi, Path(tmp)), start=1):
            img = read_pgm(page)
            size = (img.shape[1] * INCH / dpi, img.shape[0] * INCH / dpi)
            if abs(size[0] - layout["paperwidth"]) > 2 * INCH / dpi or \
                    abs(size[1] - layout["paperheight"]) > 2 * INCH / dpi:
                problems.append(f"page {n}: {size[0]:.0f}pt x {size[1]:.0f}pt, but the layout "
                                f"is {layout['paperwidth']:.0f}pt x "
                                f"{layout['paperheight']:.0f}pt (a rotated or resized page)")
                continue
            for side, past, box in outside(img, dpi, text_block(layout, n), slack):
                what = text_in(pdf, n, box)
                problems.append(f"page {n}: drawn {past:.1f}pt past the {side} edge of the "
                                f"text block (x {box[0]:.0f}-{box[2]:.0f}pt, y {box[1]:.0f}-"
                                f"{box[3]:.0f}pt)" + (f": {what[:80]!r}" if what else ""))
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pdf", type=Path)
    ap.add_argument("--log", type=Path, help="its LaTeX log (default: beside the PDF)")
    ap.add_argument("--dpi", type=float, default=72.0)
    ap.add_argument("--slack", type=float, default=1.5,
                    help="points past the edge still allowed (anti-aliasing, side bearings)")
    a = ap.parse_args(argv)
    log = a.log or a.pdf.with_suffix(".log")
    try:
        problems = check(a.pdf, log, a.dpi, a.slack)
    except (MarginError, OSError, subprocess.CalledProcessError) as err:
        print(f"margins: {a.pdf}: {err}", file=sys.stderr)
        return 2
    for p in problems:
        print(f"margins: {a.pdf}: {p}", file=sys.stderr)
    if problems:
        return 1
    print(f"margins: {a.pdf}: every page is drawn inside its text block")
    return 0


if __name__ == "__main__":
    sys.exit(main())
