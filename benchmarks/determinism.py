"""What changes when the arithmetic kernels change? One node, synthesized under several
kernel settings on this machine, compared with the default run.

    python benchmarks/determinism.py [--center 0 0] [--params params.yaml] [--json FILE]

A machine without AVX-512 runs other SIMD kernels: PyTorch's elementwise kernels
(``ATEN_CPU_CAPABILITY``), MKL's matrix products (``MKL_ENABLE_INSTRUCTIONS``) and OpenBLAS's
(numpy: ``OPENBLAS_CORETYPE``). Each setting below runs ``lyapgraph node`` in a fresh process
with the same params and seed; the script reports, against the default run, the largest
difference of the policy's weights, of the per-rollout reward curve and of the equilibrium,
where the two curves part, and eta, the offset and the seconds. ``repeat`` is the default
setting again: the same machine must give the same bytes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

SETTINGS = {
    "default": {},
    "repeat": {},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
             "OPENBLAS_CORETYPE": "Haswell"},
    "aten_default": {"ATEN_CPU_CAPABILITY": "default"},
    "mkl_cbwr_compatible": {"MKL_CBWR": "COMPATIBLE"},
}


def run(center: list[float], params: str, out: Path, env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "lyapgraph", "node", "--params", params,
                    "--center", *map(str, center), "--out", str(out)],
                   env={**os.environ, **env}, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def compare(a: Path, b: Path) -> dict:
    ma, mb = (json.loads((p / "node.json").read_text()) for p in (a, b))
    wa, wb = (torch.load(p / "actor.pt", weights_only=True) for p in (a, b))
    dw = max(float((wa[k] - wb[k]).abs().max()) for k in wa)
    ra, rb = (np.asarray(m["curve"]["episode_reward"], float) for m in (ma, mb))
    n = min(len(ra), len(rb))
    part = np.flatnonzero(ra[:n] != rb[:n])
    return {"same_bytes": (a / "actor.pt").read_bytes() == (b / "actor.pt").read_bytes(),
            "weights_max_diff": dw,
            "rollouts": [len(ra), len(rb)],
            "curves_part_at_rollout": int(part[0]) if len(part) else None,
            "reward_end": [float(ra[-1]), float(rb[-1])],
            "eta": [ma["radius"], mb["radius"]],
            "equilibrium_diff": float(np.linalg.norm(np.subtract(ma["equilibrium"],
                                                                mb["equilibrium"]))),
            "offset": float(np.linalg.norm(np.subtract(mb["equilibrium"], mb["center"])))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--center", nargs=2, type=float, default=[0.0, 0.0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS))
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        folders = {}
        for name in a.settings:
            folders[name] = Path(tmp) / name
            secs = run(a.center, a.params, folders[name], SETTINGS[name])
            rows[name] = {"env": SETTINGS[name], "seconds": secs}
            if name != "default":
                rows[name].update(compare(folders["default"], folders[name]))
            print(name, json.dumps(rows[name]), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps({"center": a.center, "settings": rows}, indent=1))


if __name__ == "__main__":
    main()
