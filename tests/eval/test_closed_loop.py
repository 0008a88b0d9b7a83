import dataclasses
import json
import os

import numpy as np
import pytest

from jaxnav.data.episodes import read_dataset
from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop, summarize_agent


def _record(seed, success, length, template="goto"):
    return {
        "seed": seed,
        "success": success,
        "path_length": length,
        "template": template,
        "collisions": 0,
        "decisions": 2,
        "choices": [{"ms": 1.0}, {"ms": 3.0}],
    }


def _untimed(record: dict) -> dict:
    """An episode's record without its decision timings, which differ from run to run."""
    return {**record, "choices": [{k: v for k, v in c.items() if k != "ms"} for c in record["choices"]]}


def test_summaries_follow_the_definitions():
    expert = [_record(0, True, 4.0), _record(1, True, 2.0), _record(2, True, 5.0, "cone")]
    policy = [_record(0, True, 8.0), _record(1, False, 1.0), _record(2, True, 5.0, "cone")]
    s = summarize_agent(policy, expert)
    assert s["success_rate"] == pytest.approx(2 / 3)
    assert s["spl"] == pytest.approx((4.0 / 8.0 + 0.0 + 1.0) / 3)  # failures count 0
    assert s["decision_ms"] == pytest.approx(2.0) and s["decisions"] == 2
    assert s["by_template"] == {
        "cone": {"episodes": 1, "success_rate": 1.0},
        "goto": {"episodes": 2, "success_rate": 0.5},
    }


@pytest.mark.slow
def test_random_and_expert_on_the_same_seeds_serial_and_parallel(forbid_worker_processes):
    cfg = EvalConfig(scene="office-virtual", episodes=4, seed=500, agents=("random", "expert"), progress=False)
    serial = evaluate_closed_loop(cfg)
    assert serial["expert"]["success_rate"] == 1.0 and serial["expert"]["spl"] == 1.0
    assert serial["random"]["success_rate"] < 1.0
    assert set(serial) == {"scene", "episodes", "seed", "random", "expert", "records"}
    parallel = evaluate_closed_loop(EvalConfig(**{**cfg.__dict__, "workers": 2}))

    def strip(report):
        return [
            {k: v for k, v in r.items() if k != "choices"} | {"chosen": [c["index"] for c in r["choices"]]}
            for a in ("random", "expert")
            for r in report["records"][a]
        ]

    assert strip(parallel) == strip(serial)
    assert [r["seed"] for r in serial["records"]["random"]] == [500, 501, 502, 503]
    # One episode is driven in this process, whatever --workers asks: a worker would only add its start.
    forbid_worker_processes()
    one = evaluate_closed_loop(dataclasses.replace(cfg, episodes=1, agents=("expert",), workers=2))
    assert [_untimed(r) for r in one["records"]["expert"]] == [_untimed(serial["records"]["expert"][0])]


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="agents"):
        evaluate_closed_loop(EvalConfig(agents=("oracle",)))
    with pytest.raises(ValueError, match="needs a run"):
        evaluate_closed_loop(EvalConfig(scene="office-virtual", episodes=1, agents=("policy",), progress=False))
    with pytest.raises(ValueError, match="episodes"):
        evaluate_closed_loop(EvalConfig(episodes=0))


@pytest.mark.slow
def test_the_whole_loop_through_the_python_api(tiny_encoder_folder, tmp_path):
    """Collect (fixture), encode, train, evaluate on held-out seeds: far above the random policy."""
    from jaxnav.data.episodes import collect
    from jaxnav.train.config import RunConfig
    from jaxnav.train.demonstrations import train_on_demonstrations

    data = str(tmp_path / "virtual")
    collect("office-virtual", 80, data, seed=0, progress=False)
    cfg = RunConfig.of(
        data=(data,), encoder=tiny_encoder_folder, out=str(tmp_path / "run"), epochs=40, progress=False
    )
    result = train_on_demonstrations(cfg)
    assert result.train_episodes + result.val_episodes == 80
    (record,) = json.load(open(tmp_path / "run" / "config.json"))["run"]["data"]  # what trained on what
    dataset = read_dataset(data)
    finished = {j for j, e in enumerate(dataset.episodes) if e.success}
    assert record["scene"] == dataset.scene == "office-virtual" and record["path"] == os.path.abspath(data)
    assert set(record["train"]) | set(record["val"]) == finished and not set(record["train"]) & set(record["val"])
    assert len(record["val"]) == round(0.2 * len(finished)) == result.val_episodes
    assert record["excluded"] == len(dataset.episodes) - len(finished) == result.excluded
    assert result.fit.history[-1]["train"]["step_accuracy"] > 0.9
    held_out = EvalConfig(run=cfg.out, scene="office-virtual", episodes=8, seed=9000, progress=False)
    report = evaluate_closed_loop(held_out)
    assert report["policy"]["success_rate"] >= report["random"]["success_rate"] + 0.5, report
    assert report["policy"]["decision_ms"] > 0
    chosen = report["records"]["policy"][0]["choices"]
    assert chosen[-1]["option"] == "EOS" or report["records"]["policy"][0]["truncated"]
    assert all(abs(sum(c["probabilities"]) - 1) < 1e-3 for c in chosen)
    assert np.isfinite(report["policy"]["spl"])
    # One agent drives every episode of a worker, encoding the scene's options and compiling its first
    # decision once: the records equal those of a fresh agent for each episode.
    from jaxnav.eval.closed_loop import PolicyAgent, run_episode
    from jaxnav.sim import make_env

    env, agent = make_env("office-virtual"), PolicyAgent(cfg.out, "last")
    encoded = []
    embed_options = agent.policy.embed_options
    agent.policy.embed_options = lambda options: encoded.append(len(options)) or embed_options(options)
    for seed in (9000, 9001, 9002):
        kept = _untimed(run_episode(env, agent, seed))
        assert kept == _untimed(run_episode(env, PolicyAgent(cfg.out, "last"), seed))
        assert kept == _untimed(report["records"]["policy"][seed - 9000])
    assert len(encoded) == 1


def test_the_success_interval_is_scipys_wilson_interval():
    from scipy.stats import binomtest

    from jaxnav.eval.closed_loop import wilson_interval

    for k, n in ((0, 5), (3, 5), (40, 40), (29, 40), (1, 1)):
        expected = binomtest(k, n).proportion_ci(0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx([expected.low, expected.high], abs=1e-6)
    expert = [_record(i, True, 1.0) for i in range(4)]
    policy = [_record(i, i < 3, 1.0) for i in range(4)]
    low, high = summarize_agent(policy, expert)["success_interval"]
    assert low < 0.75 < high


def test_an_evaluation_whose_records_cannot_fit_is_refused_before_any_episode(monkeypatch):
    """With the host's available memory made tiny, `jaxnav eval` names --episodes before driving anything."""
    from jaxnav.errors import ArgumentError
    from jaxnav.train import memory

    monkeypatch.setattr(memory, "host_available_bytes", lambda: 1024)  # 1 KiB: less than one record set
    cfg = EvalConfig(scene="office-virtual", episodes=3, agents=("random",), progress=False)
    with pytest.raises(ArgumentError, match=r"^--episodes 3: the report's records would need"):
        evaluate_closed_loop(cfg)
    monkeypatch.setattr(memory, "host_available_bytes", lambda: 2**40)
    assert evaluate_closed_loop(dataclasses.replace(cfg, episodes=1))["random"]["episodes"] == 1
