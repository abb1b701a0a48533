"""The numbers the README and the report quote come from the results snapshot, not a hand."""

import json
import re
import subprocess
import sys

from conftest import ROOT

from lyapgraph.report import tables


def snapshot():
    return json.loads((ROOT / "docs" / "results.json").read_text())


def test_the_readme_results_block_is_the_snapshots():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "readme.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    block = tables.readme_block(snapshot()["scenarios"], snapshot()["date"],
                                snapshot().get("timings", []))
    assert block in (ROOT / "README.md").read_text()


def test_the_readme_block_follows_the_snapshot():
    snap = snapshot()["scenarios"]
    changed = json.loads(json.dumps(snap))
    changed["tpc"]["build"]["nodes"] = 999
    block = tables.readme_block(changed, "x")
    assert "| tpc | 999 (23) |" in block and block != tables.readme_block(snap, "x")


def test_numbers_tex_defines_every_macro_the_report_uses(tiny):
    tex = tables.numbers_tex(snapshot()["scenarios"], tiny)
    defined = set(re.findall(r"\\newcommand\{\\(\w+)\}", tex))
    report = (ROOT / "paper" / "report.tex").read_text()
    own = set(re.findall(r"\\newcommand\{\\(\w+)\}", report))
    latex = {"IfFileExists"}
    used = set(re.findall(r"\\([A-Z][A-Za-z]+)\b", report)) - own - latex
    assert used <= defined, sorted(used - defined)
    assert "\\newcommand{\\NodesTpc}{" + str(snapshot()["scenarios"]["tpc"]["build"]["nodes"]) \
        + "}" in tex


def test_the_lock_file_is_compiled_from_this_pyproject():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "lockdigest.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout
    lock = (ROOT / "requirements.lock").read_text()
    assert "--hash=sha256:" in lock and "\ntorch==" not in lock and "/opt/" not in lock
