"""Repo-relative locations, resolved from one place (never from a notebook's cwd).

The root is ``$LYAPGRAPH_ROOT`` if set, else the nearest folder at or above the current
directory holding both ``dvc.yaml`` and ``params.yaml``, else the checkout this package sits in.
"""

from __future__ import annotations

import os
from pathlib import Path


def root() -> Path:
    env = os.environ.get("LYAPGRAPH_ROOT")
    if env:
        return Path(env).resolve()
    for d in [Path.cwd(), *Path.cwd().parents, *Path(__file__).resolve().parents]:
        if (d / "dvc.yaml").is_file() and (d / "params.yaml").is_file():
            return d
    raise FileNotFoundError("cannot find the lyapgraph repo root (a folder with dvc.yaml and "
                            "params.yaml); set LYAPGRAPH_ROOT")


def data(*parts: str) -> Path:
    return root().joinpath("data", *parts)


def _report_folder(name: str) -> Path:
    """paper/<name>, created if missing: the notebooks write their figures and tables there
    in whatever order DVC runs them, and a fresh clone has none of these folders."""
    folder = root() / "paper" / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def figures(name: str) -> Path:
    """A figure of the paper's pipeline for the report (paper/figures, created if missing)."""
    return _report_folder("figures") / name


def tables(name: str) -> Path:
    """A table of the paper's pipeline for the report (paper/tables, created if missing)."""
    return _report_folder("tables") / name


def systems(name: str) -> Path:
    """A figure or table of the systems pipeline (systems/dvc.yaml) for the report
    (paper/systems, created if missing): kept apart from paper/figures and paper/tables,
    which the default pipeline's report stage depends on, so that its `dvc repro` never pulls
    the systems pipeline in."""
    return _report_folder("systems") / name
