"""Jupyter for real: the server opens notebooks/explore.py as a notebook (jupytext), a changed
cell saves back to the .py, and the notebook runs on a real kernel against a small build."""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

from conftest import ROOT, TINY

pytest.importorskip("jupyter_server")
nbclient = pytest.importorskip("nbclient")
nbformat = pytest.importorskip("nbformat")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    """A repo-shaped folder (dvc.yaml, tiny params, the gpc fixture build, the notebooks) and
    a Jupyter server on a loopback port serving it."""
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    shutil.copytree(ROOT / "tests" / "fixtures" / "gpc", root / "data" / "gpc")
    shutil.copy(ROOT / "dvc.yaml", root / "dvc.yaml")
    shutil.copy(TINY, root / "params.yaml")
    port, token = free_port(), "lyapgraph-test"
    env = {**os.environ, "LYAPGRAPH_ROOT": str(root), "JUPYTER_RUNTIME_DIR": str(tmp_path),
           "MPLBACKEND": "module://matplotlib_inline.backend_inline"}   # Jupyter's, not make's
    cmd = [sys.executable, "-m", "jupyter_server", "--no-browser", f"--port={port}",
           "--ServerApp.ip=127.0.0.1", f"--IdentityProvider.token={token}",
           f"--ServerApp.root_dir={root}"] + (["--allow-root"] if os.geteuid() == 0 else [])
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(120):
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=1)
                break
            except OSError:
                time.sleep(0.25)
        else:
            pytest.fail("the Jupyter server did not start")
        yield root, base, token, env
    finally:
        proc.terminate()
        proc.wait(10)


def api(base, token, path, method="GET", body=None):
    req = urllib.request.Request(f"{base}/api/contents/{path}?token={token}" + (
        "&type=notebook&content=1" if method == "GET" else ""), method=method,
        data=None if body is None else json.dumps(body).encode(),
        headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def test_explore_opens_as_a_notebook_saves_back_and_runs_on_a_kernel(lab):
    root, base, token, env = lab
    got = api(base, token, "notebooks/explore.py")
    assert got["type"] == "notebook"
    nb = nbformat.from_dict(got["content"])
    assert nb.cells[0].cell_type == "markdown" and "# Explore" in nb.cells[0].source
    (params,) = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    params.source = params.source.replace("start = [-4.0, 4.0]", "start = [1.3, 1.2]").replace(
        "goal = [4.0, 4.0]", "goal = [1.0, 1.0]")
    # a user's change, saved through the server, lands in the paired .py file
    api(base, token, "notebooks/explore.py", "PUT",
        {"type": "notebook", "format": "json", "content": nb})
    assert "start = [1.3, 1.2]" in (root / "notebooks" / "explore.py").read_text()
    # and the notebook runs on a real kernel against the build
    old = dict(os.environ)
    os.environ.update(env)
    try:
        nbclient.NotebookClient(nb, kernel_name="python3", timeout=300,
                                resources={"metadata": {"path": str(root)}}).execute()
    finally:
        os.environ.clear()
        os.environ.update(old)
    outs = [o for c in nb.cells for o in c.get("outputs", [])]
    text = "".join(o.get("text", "") for o in outs)
    assert "reached True" in text, text
    assert any("image/png" in o.get("data", {}) for o in outs)      # the figure, inline
