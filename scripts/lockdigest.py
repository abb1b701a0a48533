"""The lock file's record of what it was compiled from.

    python scripts/lockdigest.py [--write | --check]

The digest is a sha256 of pyproject.toml's dependencies and of the extras the lock holds
(pipeline, test, lab, ray). `make lock` writes it into requirements.lock's header (--write); the
test suite checks that it is still the pyproject's (--check): a changed dependency without a
recompiled lock fails."""

from __future__ import annotations

import hashlib
import json
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
EXTRAS = ("pipeline", "test", "lab", "ray")
TAG = "# pyproject-digest: "


def digest() -> str:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    spec = {"dependencies": project["dependencies"],
            "extras": {k: project["optional-dependencies"][k] for k in EXTRAS}}
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


HEADER = ["# Exact versions and hashes of everything `make setup` installs but torch, which it",
          "# installs first as the pinned CPU wheel (torch==2.13.0; an unpinned torch pulls "
          "CUDA).", "# Regenerate with `make lock`; a test checks that it matches "
          "pyproject.toml."]


def finished(text: str) -> str:
    """pip-compile's output made portable: no index or find-links lines (this machine's pip
    configuration supplies its own; elsewhere PyPI), no torch entry (make setup installs the
    CPU wheel first), our header and the digest."""
    out, skip = [], False
    for ln in text.splitlines():
        if ln.startswith(TAG) or ln in HEADER:
            continue
        if ln.startswith(("--extra-index-url", "--find-links", "--index-url")):
            continue
        if ln.startswith("torch=="):
            skip = True
            continue
        if skip and ln.startswith("    "):
            continue
        skip = False
        out.append(ln)
    return "\n".join([TAG + digest()] + HEADER + out) + "\n"


def recorded() -> str | None:
    for line in LOCK.read_text().splitlines():
        if line.startswith(TAG):
            return line[len(TAG):].strip()
    return None


def main() -> int:
    if "--write" in sys.argv[1:]:
        LOCK.write_text(finished(LOCK.read_text()))
        return 0
    if recorded() != digest():
        print("requirements.lock is not compiled from this pyproject.toml: run `make lock`")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
