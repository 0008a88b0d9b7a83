"""The simulator as a remote robot: `jaxnav eval --server` makes the choices in-process evaluation makes."""

import json

import numpy as np
import pytest

from jaxnav.cli import main
from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop


@pytest.mark.slow
def test_eval_through_the_server_equals_in_process_eval_episode_by_episode(server, served_run, tmp_path):
    common = dict(scene="office-virtual", episodes=4, seed=20_000, agents=("policy",), progress=False)
    local = evaluate_closed_loop(EvalConfig(run=served_run, **common))
    out = tmp_path / "remote.json"
    assert main(["eval", "--server", server.url, "--episodes", "4", "--seed", "20000", "--agents", "policy",
                 "--out", str(out), "--no-pictures"]) == 0  # fmt: skip
    report = json.loads(out.read_text())
    assert report["scene"] == "office-virtual"  # the server's own scene, unnamed
    assert report["server"]["run"] == served_run and report["server"]["url"] == server.url
    remote = [json.loads(line) for line in out.with_suffix(".episodes.jsonl").read_text().splitlines()]
    assert len(remote) == len(local["records"]["policy"]) == 4
    decisions = 0
    for r, here in zip(remote, local["records"]["policy"], strict=True):
        assert r["seed"] == here["seed"] and r["success"] == here["success"]
        assert [c["option"] for c in r["choices"]] == [c["option"] for c in here["choices"]]
        for a, b in zip(r["choices"], here["choices"], strict=True):
            np.testing.assert_allclose(a["probabilities"], b["probabilities"], atol=1e-4)  # rounded to 4 places
        decisions += len(r["choices"])
    assert decisions > 4  # episodes of more than one decision were compared
    assert report["policy"]["success_rate"] == local["policy"]["success_rate"]
