"""Fine-tuning the encoder with the policy; gradient accumulation; bf16; frozen parts cost nothing."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxnav.data import synthetic_episodes
from jaxnav.data.episodes import read_dataset
from jaxnav.policy import PolicyConfig
from jaxnav.train import OptimizerConfig, ScheduleConfig, TrainConfig, fit, step_memory
from jaxnav.train.finetune import finetune_model

POLICY = PolicyConfig(d_model=32, n_layers=1, n_heads=4, max_steps=8)
SCHEDULE = ScheduleConfig(peak_lr=3e-3, warmup=1, cosine=3)


def config(**changes) -> TrainConfig:
    base = TrainConfig(
        batch_size=2,
        epochs=3,
        optimizer=OptimizerConfig(schedule=SCHEDULE, group_lr=(("encoder", 1e-3),)),
        step_buckets=(4,),
        option_buckets=(2,),
        progress=False,
        seed=1,
    )
    return dataclasses.replace(base, **changes)


@pytest.fixture(scope="module")
def setup(tiny_encoder_folder, virtual_dataset_folder):
    from jaxnav.encoders import load_encoder

    encoder = load_encoder(tiny_encoder_folder, require_processor=True)
    return encoder, read_dataset(virtual_dataset_folder)


def _model(setup, reencode_every=0):
    encoder, dataset = setup
    return finetune_model(encoder, POLICY, [(dataset, [0, 1, 2, 3], [4, 5])], None, reencode_every, False)


def _max_change(a, b) -> float:
    return max(jax.tree.leaves(jax.tree.map(lambda x, y: float(np.abs(np.asarray(x) - np.asarray(y)).max()), a, b)))


@pytest.mark.slow
def test_fine_tuning_moves_the_encoder_and_freezing_keeps_it_bitwise(setup, tmp_path):
    encoder, _ = setup
    before = jax.tree.map(np.asarray, encoder.params)
    model, train, val = _model(setup)
    tuned = fit(POLICY, config(), train, val, str(tmp_path / "tuned"), model=model)
    assert _max_change(tuned.state.params["encoder"], before) > 1e-4
    assert int(tuned.state.model_state["reencodes"]) == 6  # N = 0: with gradient, every one of the 6 steps
    assert tuned.history[-1]["val"]["steps"] == sum(e.num_steps for e in val)

    frozen_cfg = config(optimizer=OptimizerConfig(schedule=SCHEDULE, frozen=("encoder",)))
    model, train, val = _model(setup)
    frozen = fit(POLICY, frozen_cfg, train, val, str(tmp_path / "frozen"), model=model)
    jax.tree.map(np.testing.assert_array_equal, jax.tree.map(np.asarray, frozen.state.params["encoder"]), before)
    assert _max_change(frozen.state.params["policy"], tuned.state.params["policy"]) > 1e-4
    # Nothing of the encoder's backward pass is compiled into the frozen step.
    flops = {}
    for name, cfg in (("tuned", config()), ("frozen", frozen_cfg)):
        flops[name] = step_memory(model, POLICY, cfg, train)["flops"]
    assert flops["frozen"] < 0.6 * flops["tuned"]


@pytest.mark.slow
def test_options_are_re_encoded_at_the_set_rate_with_the_encoder_of_their_step(setup, tmp_path):
    """N = 4 over six steps re-encodes at steps 0 and 4; N = 6 only at step 0, with the initial encoder,
    so the tokens held after six steps are the loaded encoder's though the encoder itself has moved."""
    encoder, dataset = setup
    counts, results = {}, {}
    for every in (4, 6):
        model, train, _ = _model(setup, every)
        result = fit(POLICY, config(), train, [], str(tmp_path / str(every)), model=model)  # 2 steps x 3 epochs
        counts[every], results[every] = int(result.state.model_state["reencodes"]), result
    assert counts == {4: 2, 6: 1}
    # Stopped after step 3 and resumed: the held tokens and their count come back with the checkpoint.
    model, train, _ = _model(setup, 4)
    fit(POLICY, config(max_train_steps=3), train, [], str(tmp_path / "resumed"), model=model)
    model, train, _ = _model(setup, 4)
    resumed = fit(POLICY, config(), train, [], str(tmp_path / "resumed"), model=model)
    assert int(resumed.state.model_state["reencodes"]) == 2
    straight = results[4].state.model_state["option_tokens"]
    np.testing.assert_array_equal(np.asarray(resumed.state.model_state["option_tokens"]), np.asarray(straight))
    held = np.asarray(result.state.model_state["option_tokens"])
    images = [o.image() for o in dataset.options]
    direct = np.asarray(encoder.embed(images, [o.description for o in dataset.options]))
    np.testing.assert_allclose(held, direct, atol=1e-5)
    assert _max_change(result.state.params["encoder"], encoder.params) > 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("average", ["episode", "step"])
def test_gradient_accumulation_equals_one_big_batch(tmp_path, average):
    train = synthetic_episodes(19, 0, dim=16, options=(2, 6), targets=(1, 4))  # a last batch of 3
    cfg = TrainConfig(
        batch_size=8,
        epochs=3,
        loss_average=average,
        optimizer=OptimizerConfig(schedule=SCHEDULE),
        step_buckets=(4, 8),
        option_buckets=(8,),
        progress=False,
    )
    accum = (1, 2, 4)
    runs = {a: fit(POLICY, dataclasses.replace(cfg, grad_accum=a), train, [], str(tmp_path / str(a))) for a in accum}

    def without_key_bias(params):  # see test_parallel: its gradient is float noise that Adam amplifies
        return {**params, "head": {**params["head"], "key": {"kernel": params["head"]["key"]["kernel"]}}}

    ref = without_key_bias(runs[1].state.params)
    for a in accum[1:]:
        np.testing.assert_allclose(
            [r["train"]["loss"] for r in runs[a].history], [r["train"]["loss"] for r in runs[1].history], rtol=1e-6
        )
        assert runs[a].history[-1]["step"] == runs[1].history[-1]["step"] == 9  # optimizer steps, not micro-steps
        assert _max_change(without_key_bias(runs[a].state.params), ref) <= 1e-5


@pytest.mark.slow
def test_bfloat16_trains_within_a_stated_tolerance_of_float32(tmp_path):
    train = synthetic_episodes(32, 0, dim=16, options=(2, 6), targets=(1, 4))
    cfg = TrainConfig(
        batch_size=8,
        epochs=6,
        optimizer=OptimizerConfig(schedule=ScheduleConfig(peak_lr=3e-3, warmup=1, cosine=5)),
        step_buckets=(4, 8),
        option_buckets=(8,),
        progress=False,
    )
    runs = {
        dtype: fit(dataclasses.replace(POLICY, dtype=dtype), cfg, train, [], str(tmp_path / dtype))
        for dtype in ("float32", "bfloat16")
    }
    losses = {k: np.asarray([r["train"]["loss"] for r in v.history]) for k, v in runs.items()}
    assert losses["float32"][-1] < losses["float32"][0]
    # bf16 keeps 8 mantissa bits (relative error ~0.4% a product): within 3% of the fp32 loss every epoch.
    np.testing.assert_allclose(losses["bfloat16"], losses["float32"], rtol=0.03)
    assert np.abs(losses["bfloat16"] - losses["float32"]).max() > 0  # it really computed in bf16
    assert {x.dtype for x in jax.tree.leaves(runs["bfloat16"].state.params)} == {np.dtype(np.float32)}


@pytest.mark.slow
def test_memory_analysis_reports_the_four_figures(tmp_path):
    train = synthetic_episodes(4, 0, dim=16, options=(2, 6), targets=(1, 4))
    cfg = TrainConfig(batch_size=2, optimizer=OptimizerConfig(schedule=SCHEDULE), progress=False)
    small, big = (step_memory(None, dataclasses.replace(POLICY, n_layers=n), cfg, train) for n in (1, 4))
    for figures in (small, big):
        assert (
            figures["total"] == figures["arguments"] + figures["outputs"] + figures["temporaries"] - figures["aliased"]
        )
        assert figures["parameters"] <= figures["arguments"]
    assert big["parameters"] > 2 * small["parameters"] and big["total"] > small["total"]


@pytest.mark.slow
def test_fine_tuned_tokens_are_standardized_by_the_token_statistics(setup):
    """The options the encoder re-encodes are (token - mean) / std, as the cached tokens of a frozen run."""
    from jaxnav.data.batching import batch_shape
    from jaxnav.data.tokens import TokenStats

    encoder, dataset = setup
    images = [o.image() for o in dataset.options]
    direct = np.asarray(encoder.embed(images, [o.description for o in dataset.options]), np.float64)
    rng = np.random.default_rng(0)
    stats = TokenStats(direct.mean(0).astype(np.float32), rng.uniform(0.5, 2.0, direct.shape[1]).astype(np.float32))
    model, train, _ = finetune_model(encoder, POLICY, [(dataset, [0, 1], [])], stats, 4, False)
    params = model.init(model.pad(train, 2, *batch_shape(train, (4,), (2,))), jax.random.key(0))
    state = model.refresh(params, model.init_state(params), jax.numpy.int32(0))
    np.testing.assert_allclose(np.asarray(state["option_tokens"]), stats.apply(direct), atol=1e-4)


@pytest.mark.slow
def test_a_fine_tuned_bf16_encoder_is_evaluated_in_the_runs_dtype(setup):
    """The evaluation's encoder (`Encoder.with_params`, as PolicyAgent builds it) gives the tokens the
    trained EncoderPolicy computes in bf16; in float32 it would give other tokens."""
    import jax.numpy as jnp

    encoder, dataset = setup
    episode = dataset.episodes[0]
    n = min(3, len(episode.state_paths))
    model, _, _ = finetune_model(encoder, dataclasses.replace(POLICY, dtype="bfloat16"), [(dataset, [0], [])], None)
    inputs = {k: v[:n] for k, v in model.states.items()}  # episode 0's first n states
    zeros, ones = np.zeros(encoder.dim, np.float32), np.ones(encoder.dim, np.float32)
    # Jitted, as the training step is: eager bf16 rounds after every op, and would differ as much as fp32.
    trained = np.asarray(
        jax.jit(lambda p: model.module.apply({"params": {"encoder": p}}, inputs, zeros, ones, method="encode"))(
            encoder.params
        )
    )
    images = [episode.image(t) for t in range(n)]
    evaluated = {
        dtype: np.asarray(encoder.with_params(encoder.params, dtype).embed(images, [episode.prompt] * n), np.float32)
        for dtype in (jnp.bfloat16, jnp.float32)
    }
    bf16_error = np.abs(evaluated[jnp.bfloat16] - trained).max()
    fp32_error = np.abs(evaluated[jnp.float32] - trained).max()
    assert bf16_error < 0.25 * fp32_error  # left: bf16 rounding where XLA fuses the two programs differently
