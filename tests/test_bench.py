"""The benchmark: its reference is the paper's setup, and it reports every setup it ran."""

import json

from lyapgraph.kit.bench import reference_config
from lyapgraph.kit.cli import main



def test_reference_is_the_papers_setup(tiny):
    ref = reference_config(tiny.node)
    assert (ref.ppo.vec_env, ref.ppo.update, ref.ppo.early_stop) == ("dummy", "sb3", False)
    assert ref.lyapunov.restarts == 0
    # everything else is the same node configuration
    assert ref.ppo.total_timesteps == tiny.node.ppo.total_timesteps
    assert ref.lyapunov.hidden == tiny.node.lyapunov.hidden and ref.roa == tiny.node.roa


def test_bench_runs_every_setup(tmp_path, capsys, tiny_dict):
    import yaml
    d = {**tiny_dict, "node": {**tiny_dict["node"], "ppo": {**tiny_dict["node"]["ppo"],
                                                           "update": "batched", "stack": 2}}}
    params = tmp_path / "params.yaml"          # the default update, as params.yaml has it
    params.write_text(yaml.safe_dump(d))
    out = tmp_path / "b"
    assert main(["bench", "--params", str(params), "--center", "0.5", "0.5",
                 "--ablation-steps", "1024", "--stack-nodes", "2", "--out", str(out)]) == 0
    res = json.loads((out / "bench.json").read_text())
    ab = {(r["update"], r["vec_env"]): r for r in res["ablation"]}
    stack = [k for k in ab if k[0].startswith("batched")]
    assert len(stack) == 1 and ab[stack[0]]["steps_per_second"] > 0
    assert set(ab) - set(stack) == {(u, v) for u in ("sb3", "fused") for v in ("dummy", "numpy")}
    assert ab["sb3", "dummy"]["same_policy_as_sb3"] is None
    assert ab["fused", "dummy"]["same_policy_as_sb3"] is False   # its own rounding
    assert all(r["deterministic_return"] < 0 for r in ab.values())
    rows = {r["setup"]: r for r in res["rows"]}
    assert set(rows) == {"reference", "ours"}
    for r in rows.values():
        assert r["wall"] > 0 and r["ppo"] > 0 and 0 <= r["audit_pass"] <= 1
    st = {r["update"]: r for r in res["stack"]}
    assert set(st) == {"fused", "batched", "warm"} and all(r["nodes"] == 2 for r in st.values())
    # the warm row starts each node from the other's batched node: fewer steps, and every
    # node its cold twin had accepted (a rejected warm node falls back to that twin)
    assert st["warm"]["timesteps_mean"] < st["batched"]["timesteps_mean"]
    assert st["warm"]["accepted"] >= st["batched"]["accepted"]
    assert "batched, warm start" in (out / "bench.md").read_text()
    assert all(not r["audit_pass_min"] < 0 and not r["audit_pass_min"] > 1   # or NaN: no ball
               and r["wall_per_node"] > 0 for r in st.values())
    md = (out / "bench.md").read_text()
    assert "ratio b/a" in md and "bit-identical" in md and "x fused" in md
    assert "ratio b/a" in capsys.readouterr().out
