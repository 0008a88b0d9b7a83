import dataclasses
import json
import os

import jax
import numpy as np
import pytest
from tiny_fit import POLICY, TRAIN, episodes

from jaxnav.data import pad_batch
from jaxnav.errors import ResumeError
from jaxnav.eval import evaluate_policy
from jaxnav.policy import Policy
from jaxnav.train import (
    OptimizerConfig,
    ScheduleConfig,
    TokenPolicy,
    TrainConfig,
    TrainState,
    fit,
    init_params,
    load_policy,
    loss_and_metrics,
    make_optimizer,
    train_step,
)
from jaxnav.train.steps import summarize


@pytest.mark.slow
def test_loss_and_metrics_match_a_brute_force_computation():
    r = np.random.default_rng(0)
    batch = pad_batch(episodes(4, 0), (8,), (8,))
    logits = r.normal(size=(4, 8, 9)).astype(np.float32)
    loss, m = loss_and_metrics(logits, batch, "step")
    episode_loss, _ = loss_and_metrics(logits, batch, "episode")
    ce, correct, ep_ok, per_episode = [], 0, 0, []
    for i in range(4):
        valid = np.append(batch["option_mask"][i], True)
        all_right = True
        for t in np.flatnonzero(batch["step_mask"][i]):
            z = logits[i, t][valid]
            label = batch["labels"][i, t]
            j = np.flatnonzero(valid).tolist().index(label)
            ce.append(np.log(np.exp(z - z.max()).sum()) + z.max() - z[j])
            ok = np.argmax(np.where(valid, logits[i, t], -np.inf)) == label
            correct += ok
            all_right &= ok
        ep_ok += all_right
        per_episode.append(np.mean(ce[len(ce) - int(batch["step_mask"][i].sum()) :]))
    assert float(loss) == pytest.approx(np.mean(ce), rel=1e-5)
    assert float(episode_loss) == pytest.approx(np.mean(per_episode), rel=1e-5)
    assert abs(np.mean(per_episode) - np.mean(ce)) > 1e-3  # the two averages really differ here
    assert int(m["steps"]) == len(ce) and int(m["correct"]) == correct
    assert int(m["episodes"]) == 4 and int(m["episodes_correct"]) == ep_ok
    # What is logged as "loss" is what the optimizer minimized, and both averages are there by name.
    for average, objective in (("step", np.mean(ce)), ("episode", np.mean(per_episode))):
        row = summarize(m, average)
        assert row["loss"] == pytest.approx(objective, rel=1e-5)
    assert row["step_loss"] == pytest.approx(np.mean(ce), rel=1e-5)
    assert row["episode_loss"] == pytest.approx(np.mean(per_episode), rel=1e-5)


@pytest.mark.slow
def test_the_logged_training_loss_is_the_optimized_objective(tmp_path):
    """fit's train "loss" is the epoch's mean of the minimized loss: with one batch an epoch, no dropout
    and a learning rate of 1e-12 (the parameters move by ~1e-12), the objective that loss_and_metrics
    computes on that batch with the trained parameters."""
    train, policy = episodes(8, 2), dataclasses.replace(POLICY, dropout=0.0)
    cfg = dataclasses.replace(
        TRAIN, epochs=1, batch_size=8, optimizer=OptimizerConfig(schedule=ScheduleConfig(1e-12, 0, 1))
    )
    result = fit(policy, cfg, train, [], str(tmp_path / "run"))
    batch = pad_batch(train, (8,), (8,))
    logits = TokenPolicy(Policy(policy))({"params": result.state.params}, batch)
    logged = result.history[0]["train"]
    assert logged["loss"] == pytest.approx(float(loss_and_metrics(logits, batch, "episode")[0]), rel=1e-5)
    assert logged["loss"] != pytest.approx(logged["step_loss"], rel=1e-3)


def _state(frozen=()):
    policy = Policy(POLICY)
    batch = pad_batch(episodes(8, 1), (8,), (8,))
    params = init_params(policy, batch, jax.random.key(0))
    cfg = OptimizerConfig(schedule=ScheduleConfig(peak_lr=3e-3, warmup=0, cosine=1000), frozen=frozen)
    tx = make_optimizer(cfg, params, steps_per_epoch=1)
    state = TrainState.create(apply_fn=TokenPolicy(policy), params=params, tx=tx, frozen=frozen)
    return state, {k: v[None] for k, v in batch.items()}  # one micro-batch


@pytest.mark.slow
def test_train_step_lowers_the_loss_on_a_fixed_batch():
    state, batch = _state()
    losses = []
    for _ in range(30):
        state, m = train_step(state, batch, jax.random.key(1))
        losses.append(float(m["loss_sum"] / m["steps"]))
    assert losses[-1] < 0.5 * losses[0]


@pytest.mark.slow
def test_frozen_subtrees_do_not_move():
    state, batch = _state(frozen=("gpt", "head/query"))
    before = jax.tree.map(np.asarray, state.params)
    for _ in range(3):
        state, _ = train_step(state, batch, jax.random.key(1))
    after = state.params
    np.testing.assert_array_equal(after["gpt"]["block_0"]["fc"]["kernel"], before["gpt"]["block_0"]["fc"]["kernel"])
    np.testing.assert_array_equal(after["head"]["query"]["kernel"], before["head"]["query"]["kernel"])
    assert np.abs(np.asarray(after["head"]["key"]["kernel"]) - before["head"]["key"]["kernel"]).max() > 0
    with pytest.raises(ValueError, match="match no parameter"):
        make_optimizer(OptimizerConfig(frozen=("encoder",)), state.params)


def _flat(params):
    return [np.asarray(x) for x in jax.tree.leaves(params)]


@pytest.mark.slow
def test_stopping_and_resuming_is_bitwise_identical(tmp_path):
    train, val = episodes(40, 0), episodes(8, 1)
    total = TRAIN.epochs * 5  # 40 episodes / batch 8
    straight = fit(POLICY, TRAIN, train, val, str(tmp_path / "straight"))
    half = dataclasses.replace(TRAIN, max_train_steps=7)  # stops mid-epoch, off the save interval
    first = fit(POLICY, half, train, val, str(tmp_path / "resumed"))
    assert int(first.state.step) == 7
    resumed = fit(POLICY, TRAIN, train, val, str(tmp_path / "resumed"))
    assert int(resumed.state.step) == int(straight.state.step) == total
    # Each epoch logged once, with the same numbers as the run that never stopped (epoch 1 was split).
    rows = [[json.loads(x) for x in open(tmp_path / name / "metrics.jsonl")] for name in ("straight", "resumed")]
    assert [r["epoch"] for r in rows[1]] == [0, 1, 2]
    assert all(r["system"]["step_time_s"] > 0 for r in rows[1])
    numbers = lambda rs: [{k: v for k, v in r.items() if k != "system"} for r in rs]  # noqa: E731 (timings differ)
    assert numbers(rows[0]) == numbers(rows[1]) == numbers(straight.history)
    for a, b in zip(_flat(straight.state.params), _flat(resumed.state.params), strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(_flat(straight.state.opt_state), _flat(resumed.state.opt_state), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_run_folder_has_log_checkpoints_and_a_loadable_policy(tmp_path):
    run = str(tmp_path / "run")
    train, val = episodes(40, 0), episodes(8, 1)
    result = fit(POLICY, TRAIN, train, val, run)
    lines = [json.loads(x) for x in open(os.path.join(run, "metrics.jsonl"))]
    assert [x["epoch"] for x in lines] == [0, 1, 2]
    assert all("val" in x and 0 <= x["val"]["step_accuracy"] <= 1 for x in lines)
    assert sorted(os.listdir(os.path.join(run, "last"))) == ["12", "15"]  # keep the last 2
    assert len(os.listdir(os.path.join(run, "best"))) == 1
    best_epoch = min(lines, key=lambda x: x["val"]["loss"])
    policy, variables, meta = load_policy(run, "best")
    assert policy.config == POLICY
    assert meta["step"] == best_epoch["step"]
    last_policy, last_vars, _ = load_policy(run, "last")
    for a, b in zip(_flat(result.state.params), _flat(last_vars["params"]), strict=True):
        np.testing.assert_array_equal(a, b)
    metrics = evaluate_policy(last_policy, last_vars, val, 8, step_buckets=(8,), option_buckets=(8,))
    assert metrics["step_accuracy"] == pytest.approx(lines[-1]["val"]["step_accuracy"])
    with pytest.raises(FileNotFoundError, match="no best/"):
        load_policy(str(tmp_path / "nothing"))


def test_fit_rejects_an_empty_dataset(tmp_path):
    with pytest.raises(ValueError, match="at least one training episode"):
        fit(POLICY, TRAIN, [], [], str(tmp_path))


def _record_paths(run: str) -> list[str]:
    last = os.path.join(run, "last")
    return [os.path.join(last, step, "meta", "metadata") for step in sorted(os.listdir(last))]


def _stored_records(run: str) -> list[dict]:
    """The run records orbax keeps inside each checkpoint of last/ (without their step)."""
    records = [json.load(open(path)) for path in _record_paths(run)]
    return [{k: v for k, v in r.items() if k not in ("step", "epoch_sums")} for r in records]


def _store_records(run: str, record: dict) -> None:
    """Replace the record inside every checkpoint (keeping each one's step), as an older jaxnav wrote it."""
    for path in _record_paths(run):
        kept = {k: v for k, v in json.load(open(path)).items() if k in ("step", "epoch_sums")}
        json.dump({**record, **kept}, open(path, "w"))


@pytest.mark.slow
def test_a_resume_with_another_config_or_data_is_refused(tmp_path):
    run = str(tmp_path / "run")
    train, val = episodes(16, 0), episodes(4, 1)
    fit(POLICY, dataclasses.replace(TRAIN, max_train_steps=3), train, val, run, run_meta={"data": "a"})
    with pytest.raises(ValueError, match=r"policy_config.n_layers: 1 -> 2"):
        fit(dataclasses.replace(POLICY, n_layers=2), TRAIN, train, val, run, run_meta={"data": "a"})
    with pytest.raises(ValueError, match=r"run.data: 'a' -> 'b'"):
        fit(POLICY, TRAIN, train, val, run, run_meta={"data": "b"})
    with pytest.raises(ValueError, match=rf"train_config.batch_size: {TRAIN.batch_size} -> 2"):
        fit(POLICY, dataclasses.replace(TRAIN, batch_size=2), train, val, run, run_meta={"data": "a"})
    with pytest.raises(ResumeError, match="already holds a run: continue it with --resume"):
        fit(POLICY, TRAIN, train, val, run, resume=False, run_meta={"data": "a"})
    assert int(fit(POLICY, TRAIN, train, val, run, run_meta={"data": "a"}).state.step) == TRAIN.epochs * 2
    stored = _stored_records(run)[0]  # a run stored before two fields existed:
    del stored["policy_config"]["dropout"], stored["train_config"]["batch_size"]
    _store_records(run, stored)
    with pytest.raises(ValueError, match=r"train_config.batch_size: None -> 8") as refused:
        fit(POLICY, TRAIN, train, val, run, run_meta={"data": "a"})  # batch_size 8 is not the default 32
    assert "dropout" not in str(refused.value)  # dropout 0.0 is its default: what the old run trained with
    stored["train_config"]["batch_size"] = TRAIN.batch_size
    _store_records(run, stored)
    newer = {"data": "a", "added": 1}  # run_meta gained a field since; accepted only at its default
    with pytest.raises(ValueError, match=r"run.added: None -> 1"):
        fit(POLICY, TRAIN, train, val, run, run_meta=newer, run_meta_defaults={"added": 2})
    resumed = fit(POLICY, TRAIN, train, val, run, run_meta=newer, run_meta_defaults={"added": 1})
    assert int(resumed.state.step) == TRAIN.epochs * 2
    crashed = tmp_path / "crashed"  # killed before its first checkpoint: an empty last/, no run to refuse
    os.makedirs(crashed / "last")
    one_step = dataclasses.replace(TRAIN, max_train_steps=1)
    assert int(fit(POLICY, one_step, train, val, str(crashed), resume=False).state.step) == 1


@pytest.mark.slow
def test_step_buckets_are_capped_at_max_steps_and_longer_episodes_refused(tmp_path):
    from jaxnav.data import TokenEpisode
    from jaxnav.train.loop import capped_buckets

    assert capped_buckets((2, 4, 8, 16, 32, 64, 128), 70) == (2, 4, 8, 16, 32, 64, 70)
    assert capped_buckets((8, 16), 8) == (8,)
    r = np.random.default_rng(0)
    long = TokenEpisode(
        r.normal(size=(9, 16)).astype(np.float32), r.normal(size=(3, 16)).astype(np.float32), np.array([0] * 8 + [3])
    )
    fits = TokenEpisode(long.states[:7], long.options, np.array([0] * 6 + [3]))
    wide = dataclasses.replace(TRAIN, step_buckets=(2, 4, 16, 128), epochs=1)
    result = fit(POLICY, wide, [fits], [], str(tmp_path / "ok"))  # a 7-step episode pads to 8, not 16
    assert int(result.state.step) == 1
    with pytest.raises(ValueError, match=r"max_steps=8 \(index, steps\): \[\(1, 9\)\]"):
        fit(POLICY, wide, [fits, long], [], str(tmp_path / "long"))


def test_default_epochs_cover_the_schedule():
    schedule = ScheduleConfig(warmup=10, cosine=100, constant=5, rounds=2)
    assert TrainConfig(optimizer=OptimizerConfig(schedule=schedule)).total_epochs == 225
    assert TrainConfig(epochs=3).total_epochs == 3


def test_checkpoints_take_the_step_from_the_host(tmp_path):
    from jaxnav.train import Checkpointer

    state, _ = _state()
    ckpt = Checkpointer(str(tmp_path), every_steps=5)
    no_device_step = state.replace(step=None)  # reading state.step would fail
    assert not ckpt.save(no_device_step, {}, 3)
    assert ckpt.save(no_device_step, {}, 5) and ckpt.save(no_device_step, {}, 7, force=True)
    ckpt.close()
    assert sorted(os.listdir(tmp_path / "last")) == ["5", "7"]


def test_best_keeps_what_orbax_keeps_when_offered_every_epoch_and_writes_only_improvements(tmp_path):
    """best/ against orbax's own best-N rule offered every loss (NaN and ties included); a resumed
    Checkpointer knows the loss best/ already holds."""
    import orbax.checkpoint as ocp

    from jaxnav.train import Checkpointer

    state, _ = _state()
    losses = [3.0, float("nan"), 2.0, 2.5, 1.0, 1.0, 4.0]
    ckpt = Checkpointer(str(tmp_path / "ours"), every_steps=1000)
    written = [ckpt.save_best(state, {}, loss, step) for step, loss in enumerate(losses, 1)]
    ckpt.close()
    assert written == [True, False, True, False, True, True, False]
    every = ocp.CheckpointManager(
        str(tmp_path / "orbax"),
        options=ocp.CheckpointManagerOptions(max_to_keep=1, best_fn=lambda m: m["val_loss"], best_mode="min"),
    )
    for step, loss in enumerate(losses, 1):
        every.save(step, args=ocp.args.Composite(meta=ocp.args.JsonSave({})), metrics={"val_loss": loss})
    every.wait_until_finished()
    assert os.listdir(tmp_path / "ours" / "best") == [str(every.best_step())] == ["6"]
    resumed = Checkpointer(str(tmp_path / "ours"), every_steps=1000)
    assert not resumed.save_best(state, {}, 1.5, 8) and resumed.save_best(state, {}, 0.5, 9)
    resumed.close()
    assert os.listdir(tmp_path / "ours" / "best") == ["9"]


@pytest.mark.slow
def test_episode_accuracy_counts_only_real_episodes_and_their_valid_steps():
    eps = episodes(3, 5)
    batch = pad_batch(eps, (8,), (8,), batch_size=5)  # two empty rows
    labels, step_mask = batch["labels"], batch["step_mask"]
    logits = np.full((5, 8, 9), -5.0, np.float32)
    np.put_along_axis(logits, labels[..., None], 5.0, axis=-1)  # every step right...
    last = int(step_mask[1].sum()) - 1
    logits[1, last] = -logits[1, last]  # ...but episode 1's last valid step
    logits[0, int(step_mask[0].sum()) :] = -logits[0, int(step_mask[0].sum()) :]  # wrong only on padding
    _, m = loss_and_metrics(logits, batch)
    assert int(m["episodes"]) == 3  # the empty rows are not episodes
    assert int(m["episodes_correct"]) == 2  # 0 (padding ignored) and 2; not 1
    assert int(m["steps"]) == int(step_mask.sum()) and int(m["correct"]) == int(step_mask.sum()) - 1


@pytest.mark.slow
def test_fit_starts_from_given_parameters_and_refuses_other_shapes(tmp_path):
    train, val = episodes(24, 0), episodes(8, 1)
    first = fit(POLICY, TRAIN, train, val, str(tmp_path / "first"))
    warm = fit(POLICY, TRAIN, train, val, str(tmp_path / "warm"), initial_params=first.state.params)
    assert warm.history[0]["train"]["loss"] < first.history[0]["train"]["loss"] - 0.05  # it kept what it learned
    other = dataclasses.replace(POLICY, d_model=64)
    with pytest.raises(ValueError, match="initial parameters do not fit"):
        fit(other, TRAIN, train, val, str(tmp_path / "other"), initial_params=first.state.params)


def test_init_from_and_finetune_are_refused_together():
    from jaxnav.train import RunConfig

    with pytest.raises(ValueError, match="RunConfig.init_from .* not with RunConfig.finetune"):
        RunConfig.of(data=("d",), init_from="runs/virtual", finetune=True)


@pytest.mark.slow
def test_a_cut_last_line_of_metrics_does_not_block_a_resume_and_a_damaged_log_is_named(tmp_path):
    from jaxnav.errors import FileError

    train, val = episodes(40, 0), episodes(8, 1)
    run = tmp_path / "run"
    fit(POLICY, dataclasses.replace(TRAIN, max_train_steps=7), train, val, str(run))  # epoch 0's row, then step 7
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"epoch": 1, "step": 10, "tra')  # a kill while appending epoch 1's row
    with pytest.warns(UserWarning, match=r"metrics.jsonl:2: the last line was cut"):
        resumed = fit(POLICY, TRAIN, train, val, str(run))
    assert [r["epoch"] for r in resumed.history] == [0, 1, 2]
    assert [json.loads(x)["epoch"] for x in open(run / "metrics.jsonl")] == [0, 1, 2]
    lines = open(run / "metrics.jsonl").read().splitlines()
    (run / "metrics.jsonl").write_text("\n".join([lines[0], "garbage", *lines[1:]]) + "\n")
    with pytest.raises(FileError, match=r"metrics.jsonl:2: not a JSON row .* damaged before its end"):
        fit(POLICY, TRAIN, train, val, str(run))


def _stopped_run(tmp_path, name: str) -> tuple[str, TrainConfig, list, list]:
    """A run stopped at step 8 of 12, with checkpoints at steps 4, 6 and 8."""
    cfg = dataclasses.replace(TRAIN, epochs=6, checkpoint_every=2, keep_checkpoints=3)
    train, val = episodes(16, 0), episodes(4, 1)
    run = str(tmp_path / name)
    fit(POLICY, dataclasses.replace(cfg, max_train_steps=8), train, val, run)
    assert sorted(os.listdir(os.path.join(run, "last")), key=int) == ["4", "6", "8"]
    return run, cfg, train, val


def _damage(run: str, how: str) -> None:
    last = os.path.join(run, "last")
    if how == "empty step folder":
        os.makedirs(os.path.join(last, "999"))
    elif how == "cut arrays":
        for root, _, files in os.walk(os.path.join(last, "8", "params")):
            for name in files:
                if os.path.basename(root) == "d":  # the array data orbax's OCDBT store reads
                    with open(os.path.join(root, name), "r+b") as f:
                        f.truncate(10)
    elif how == "missing item":
        import shutil

        shutil.rmtree(os.path.join(last, "8", "opt_state"))


# Reading the cut arrays fails in one of tensorstore's threads, which then posts its answer to the event
# loop orbax has already closed: Python reports that as unraisable. The resume itself is what is checked.
CUT_READ = pytest.mark.filterwarnings("ignore:Exception ignored in:pytest.PytestUnraisableExceptionWarning")


@pytest.mark.slow
@pytest.mark.parametrize("how", ["empty step folder", pytest.param("cut arrays", marks=CUT_READ), "missing item"])
def test_a_resume_falls_back_to_the_newest_intact_checkpoint(tmp_path, how):
    run, cfg, train, val = _stopped_run(tmp_path, "run")
    straight = fit(POLICY, cfg, train, val, str(tmp_path / "straight"))
    _damage(run, how)
    bad = "999" if how == "empty step folder" else "8"
    with pytest.warns(UserWarning, match=rf"resuming from last/{8 if bad == '999' else 6}; .* \(last/{bad}: "):
        resumed = fit(POLICY, cfg, train, val, run)
    assert os.listdir(os.path.join(run, "damaged")) == [f"last-{bad}"]  # kept, out of orbax's way
    assert int(resumed.state.step) == 12
    for a, b in zip(_flat(straight.state.params), _flat(resumed.state.params), strict=True):
        np.testing.assert_array_equal(a, b)
    rows = [json.loads(x) for x in open(os.path.join(run, "metrics.jsonl"))]
    assert [r["epoch"] for r in rows] == list(range(6))  # each epoch once


@pytest.mark.slow
def test_no_intact_checkpoint_and_the_checkpoints_own_record_refuse_a_resume(tmp_path):
    run, cfg, train, val = _stopped_run(tmp_path, "run")
    os.remove(os.path.join(run, "config.json"))  # the record inside the checkpoints still holds
    with pytest.raises(ResumeError, match=r"last/8/meta/metadata in train_config.batch_size: 8 -> 4"):
        fit(POLICY, dataclasses.replace(cfg, batch_size=4), train, val, run)
    json.dump({"policy_config": {}, "train_config": {}, "run": {}}, open(os.path.join(run, "config.json"), "w"))
    with pytest.raises(ResumeError, match=r"policy_config.n_layers: 1 -> 2"):  # an edited config.json neither
        fit(dataclasses.replace(POLICY, n_layers=2), cfg, train, val, run)
    for step in ("4", "6", "8"):
        import shutil

        shutil.rmtree(os.path.join(run, "last", step, "params"))
    before = sorted(os.listdir(os.path.join(run, "last")))
    with pytest.raises(ResumeError, match=r"no checkpoint under last/ is intact \(last/8: .*; last/6: .*; last/4: "):
        fit(POLICY, cfg, train, val, run)
    assert sorted(os.listdir(os.path.join(run, "last"))) == before  # nothing moved when nothing can resume


def test_a_resume_accepts_a_re_spelled_data_path_and_shows_where_values_differ(tmp_path, monkeypatch):
    from jaxnav.errors import ResumeError
    from jaxnav.train.demonstrations import COMMAND_PATHS
    from jaxnav.train.loop import check_resumable

    monkeypatch.chdir(tmp_path)
    stored = {"run": {"command": {"data": ["data"], "cache": None, "init_from": "runs/a"}, "seeds": [1, 2]}}
    for data in (["./data/"], [str(tmp_path / "data")]):
        new = {"run": {"command": {"data": data, "cache": None, "init_from": str(tmp_path / "runs" / "a")}}}
        check_resumable(stored, "config.json", {"run": {**new["run"], "seeds": [1, 2]}}, None, COMMAND_PATHS)
    with pytest.raises(ResumeError, match="run.command.data"):
        check_resumable(stored, "config.json", {"run": {**stored["run"], "command": {"data": ["other"]}}})
    long_a, long_b = {"run": {"seeds": list(range(40))}}, {"run": {"seeds": [*range(30), 99, *range(31, 40)]}}
    with pytest.raises(ResumeError) as refused:
        check_resumable(long_a, "config.json", long_b)
    shown = str(refused.value).split("run.seeds: ")[1]
    before, after = shown.split(" -> ")
    assert before != after and "30" in before and "99" in after  # the part where they differ, not the prefix


@pytest.mark.slow
def test_loading_a_run_warns_nothing_and_names_a_damaged_checkpoint(tmp_path, caplog, monkeypatch):
    import logging

    from jaxnav.errors import FileError

    run = str(tmp_path / "run")
    fit(POLICY, TRAIN, episodes(16, 0), episodes(4, 1), run)
    monkeypatch.chdir(tmp_path)  # a relative run folder, as a user types it (orbax wants absolute paths)
    with caplog.at_level(logging.WARNING):
        _, _, meta = load_policy("run", "last")
    assert meta["step"] == 6 and [r.getMessage() for r in caplog.records] == []  # orbax's read-only notes
    import shutil

    shutil.rmtree(os.path.join(run, "last", "6", "params"))
    with pytest.raises(FileError, match=r"last/6: not a readable checkpoint"):
        load_policy(run, "last")
    assert load_policy(run, "last", step=4)[2]["step"] == 4
