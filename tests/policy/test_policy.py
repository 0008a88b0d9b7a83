import math

import flax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.policy import Decoder, Policy, PolicyConfig

B, T, K, D = 3, 6, 5, 24


def make_inputs(seed=0, b=B, t=T, k=K, d=D):
    r = np.random.default_rng(seed)
    states = r.normal(size=(b, t, d)).astype(np.float32)
    options = r.normal(size=(b, k, d)).astype(np.float32)
    labels = r.integers(0, k, size=(b, t))
    actions = np.take_along_axis(options, labels[..., None], axis=1)
    option_mask = np.ones((b, k), bool)
    step_mask = np.ones((b, t), bool)
    return states, actions, options, option_mask, step_mask, labels


@pytest.fixture(scope="module", params=["attention", "cosine"])
def model(request):
    cfg = PolicyConfig(d_model=32, n_layers=2, n_heads=4, max_steps=16, head=request.param)
    policy = Policy(cfg)
    s, a, o, om, sm, _ = make_inputs()
    variables = policy.init(jax.random.key(0), s, a, o, om, sm)
    # Perturb every parameter away from its init so no symmetry hides a bug.
    leaves, tree = jax.tree.flatten(variables)
    keys = jax.random.split(jax.random.key(1), len(leaves))
    leaves = [x + 0.05 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys, strict=True)]
    return policy, jax.tree.unflatten(tree, leaves)


@pytest.mark.slow
def test_shapes_and_padded_options_get_large_negative_logits(model):
    policy, v = model
    s, a, o, om, sm, _ = make_inputs()
    om[1, 3:] = False
    logits = policy.apply(v, s, a, o, om, sm)
    assert logits.shape == (B, T, K + 1)
    assert np.all(np.asarray(logits[1, :, 3:K]) <= -1e8)
    assert np.all(np.abs(np.asarray(logits[0])) < 1e6)
    assert np.all(np.abs(np.asarray(logits[1, :, K])) < 1e6)  # EOS is never padded


def test_permuting_options_permutes_logit_columns(model):
    policy, v = model
    s, a, o, om, sm, _ = make_inputs()
    perm = np.array([3, 0, 4, 1, 2])
    base = policy.apply(v, s, a, o, om, sm)
    permuted = policy.apply(v, s, a, o[:, perm], om, sm)
    np.testing.assert_allclose(permuted[..., :K], base[..., perm], atol=1e-5)
    np.testing.assert_allclose(permuted[..., K], base[..., K], atol=1e-5)


@pytest.mark.slow
def test_padding_options_and_steps_changes_no_other_logit(model):
    policy, v = model
    s, a, o, om, sm, _ = make_inputs()
    base = np.asarray(policy.apply(v, s, a, o, om, sm))
    r = np.random.default_rng(5)
    pad_k, pad_t = 3, 4
    o2 = np.concatenate([o, r.normal(size=(B, pad_k, D)).astype(np.float32)], axis=1)
    om2 = np.concatenate([om, np.zeros((B, pad_k), bool)], axis=1)
    s2 = np.concatenate([s, r.normal(size=(B, pad_t, D)).astype(np.float32)], axis=1)
    a2 = np.concatenate([a, r.normal(size=(B, pad_t, D)).astype(np.float32)], axis=1)
    sm2 = np.concatenate([sm, np.zeros((B, pad_t), bool)], axis=1)
    padded = np.asarray(policy.apply(v, s2, a2, o2, om2, sm2))
    np.testing.assert_allclose(padded[:, :T, :K], base[..., :K], atol=1e-5)
    np.testing.assert_allclose(padded[:, :T, K + pad_k], base[..., K], atol=1e-5)


def test_padding_is_honoured_even_inside_the_sequence(model):
    # A masked step in the middle must be invisible to later steps' attention.
    policy, v = model
    s, a, o, om, sm, _ = make_inputs()
    sm[:, 2] = False
    base = np.asarray(policy.apply(v, s, a, o, om, sm))
    s[:, 2] += 3.0
    a[:, 2] -= 2.0
    changed = np.asarray(policy.apply(v, s, a, o, om, sm))
    np.testing.assert_allclose(changed[:, 3:], base[:, 3:], atol=1e-5)


def test_logits_at_step_t_do_not_depend_on_the_future(model):
    policy, v = model
    s, a, o, om, sm, _ = make_inputs()
    base = np.asarray(policy.apply(v, s, a, o, om, sm))
    for t in range(T):
        s2, a2 = s.copy(), a.copy()
        a2[:, t:] += 1.0  # a_t is not visible at step t, nor anything later
        s2[:, t + 1 :] -= 1.0
        out = np.asarray(policy.apply(v, s2, a2, o, om, sm))
        np.testing.assert_allclose(out[:, : t + 1], base[:, : t + 1], atol=1e-5)
        if t + 1 < T:
            assert np.abs(out[:, t + 1 :] - base[:, t + 1 :]).max() > 1e-3  # the future does move


@pytest.mark.slow
def test_decoder_reproduces_apply_step_by_step(model):
    policy, v = model
    s, a, o, om, sm, labels = make_inputs()
    om[0, 4] = False
    labels[0] = np.minimum(labels[0], 3)
    a[0] = o[0, labels[0]]
    full = np.asarray(policy.apply(v, s, a, o, om, sm))
    dec = Decoder(policy.config, v, o[0], om[0])
    for t in range(T):
        logits = np.asarray(dec.observe(s[0, t]))
        np.testing.assert_allclose(logits, full[0, t], atol=1e-5)
        dec.act(labels[0, t])
    assert dec.step == T


@pytest.mark.slow
def test_decoder_options_changed_between_decisions_match_the_full_forward_over_the_new_set(model):
    """Adding, removing and renaming waypoints mid-episode: each decision equals the uncached forward of
    the whole history (states and the tokens of the options taken) scored against that moment's set."""
    import dataclasses

    policy, v = model
    s, _, o, *_ = make_inputs(seed=3, k=7)
    pool = o[0]  # [7, D]: the vocabulary's sets below are drawn from these tokens
    sets = [[0, 1, 2], [0, 1, 2, 5], [5, 2, 0], [2, 6], [2, 6, 3, 4, 1]]  # add, reorder, remove, add
    # Its own compiled steps (no dropout at decoding), so the other tests' compile counts stand.
    dec = Decoder(dataclasses.replace(policy.config, dropout=0.25), v, pool[sets[0]])
    taken = []  # [t] tokens of the options taken
    for t, chosen in enumerate(sets):
        if t:
            dec.set_options(pool[chosen])
        logits = np.asarray(dec.observe(s[0, t]))
        k = t % len(chosen)
        taken.append(pool[chosen[k]])
        actions = np.stack(taken)[None]  # [1, t + 1, D]; the last action is never read for step t
        options = pool[chosen][None]
        masks = np.ones((1, len(chosen)), bool), np.ones((1, t + 1), bool)
        full = policy.apply(v, s[:1, : t + 1], actions, options, *masks)
        np.testing.assert_allclose(logits, np.asarray(full)[0, t], atol=1e-5)
        dec.act(k)
    with pytest.raises(ValueError, match="wide"):
        dec.set_options(pool[:, :-1])
    dec.observe(s[0, len(sets)])
    with pytest.raises(RuntimeError, match="between decisions"):
        dec.set_options(pool[:2])


def test_decoder_compiles_once_however_long_the_history(model):
    policy, v = model
    s, _, o, *_ = make_inputs()
    dec = Decoder(policy.config, v, o[0])
    for t in range(T):
        dec.observe(s[0, t])
        dec.act(t % K)
    dec2 = Decoder(policy.config, v, o[1])  # a new episode reuses the compiled steps
    dec2.observe(s[1, 0])
    assert dec._observe_fn is dec2._observe_fn
    assert dec._observe_fn._cache_size() == 1
    assert dec._act_fn._cache_size() == 1


@pytest.mark.slow
def test_decoder_compiles_once_with_parameters_restored_onto_a_mesh(model):
    """A training checkpoint restores its parameters replicated on the run's mesh; the fresh cache
    must be placed like the caches the steps return, or the second observe compiles again."""
    import dataclasses

    from jaxnav.train.sharding import data_mesh, replicate

    policy, v = model
    config = dataclasses.replace(policy.config, dropout=0.125)  # its own compiled steps (no dropout at decoding)
    s, _, o, *_ = make_inputs()
    dec = Decoder(config, replicate(v, data_mesh(1)), o[0])
    for t in range(3):
        dec.observe(s[0, t])
        dec.act(t % K)
    assert dec._observe_fn._cache_size() == 1
    assert dec._act_fn._cache_size() == 1


def test_decoder_rejects_misuse(model):
    policy, v = model
    s, _, o, *_ = make_inputs()
    dec = Decoder(policy.config, v, o[0])
    with pytest.raises(RuntimeError, match="needs a preceding observe"):
        dec.act(0)
    dec.observe(s[0, 0])
    with pytest.raises(RuntimeError, match="twice"):
        dec.observe(s[0, 1])
    with pytest.raises(ValueError, match="outside"):
        dec.act(K + 1)
    dec.act(K)  # EOS
    assert dec.done
    with pytest.raises(RuntimeError, match="ended"):
        dec.observe(s[0, 1])
    with pytest.raises(ValueError, match="shape"):
        Decoder(policy.config, v, o)


def test_no_parameter_depends_on_the_number_of_options(model):
    policy, _ = model
    shapes = []
    for k in (2, 9):
        s, a, o, om, sm, _ = make_inputs(k=k)
        v = jax.eval_shape(policy.init, jax.random.key(0), s, a, o, om, sm)
        shapes.append(jax.tree.map(lambda x: x.shape, v))
    assert shapes[0] == shapes[1]


@pytest.mark.slow
def test_attention_head_is_scaled_dot_product_of_projections():
    cfg = PolicyConfig(d_model=32, n_layers=1, n_heads=4, max_steps=8, d_key=16)
    policy = Policy(cfg)
    s, a, o, om, sm, _ = make_inputs()
    v = policy.init(jax.random.key(3), s, a, o, om, sm)
    logits = np.asarray(policy.apply(v, s, a, o, om, sm))
    # Recompute the head by hand from the GPT's hidden states at the state positions.
    p = v["params"]
    pred = np.asarray(policy.apply(v, s, a, o, om, sm, method=lambda m, *x: _hidden(m, *x)))
    q = pred @ np.asarray(p["head"]["query"]["kernel"]) + np.asarray(p["head"]["query"]["bias"])
    opts = np.concatenate([o, np.broadcast_to(np.asarray(p["eos"]["token"]), (B, 1, D))], axis=1)
    k = opts @ np.asarray(p["head"]["key"]["kernel"]) + np.asarray(p["head"]["key"]["bias"])
    expected = np.einsum("btd,bkd->btk", q, k) / np.sqrt(16)
    np.testing.assert_allclose(logits, expected, rtol=1e-4, atol=1e-4)


def _hidden(m, states, actions, options, option_mask, step_mask):
    """The GPT output at the state positions, through the module's own layers."""
    b, t, _ = states.shape
    steps = jnp.arange(t)
    s = m.project_in(states) + m.modality[0] + m.state_pos[steps]
    a = m.project_in(actions) + m.modality[1] + m.action_pos[steps]
    tokens = jnp.stack([s, a], axis=2).reshape(b, 2 * t, -1)
    mask = jnp.tril(jnp.ones((2 * t, 2 * t), bool))[None, None]
    return m.gpt(tokens, mask)[0][:, 0::2]


@pytest.mark.slow
def test_cosine_heads_learned_and_raw():
    s, a, o, om, sm, _ = make_inputs()
    raw = Policy(
        PolicyConfig(d_model=D, n_layers=1, n_heads=4, max_steps=8, head="cosine", cosine_learned_temperature=False)
    )
    v = raw.init(jax.random.key(0), s, a, o, om, sm)
    assert "project_in" not in v["params"]  # D == d_model: no projection
    logits = np.asarray(raw.apply(v, s, a, o, om, sm))
    assert np.all(np.abs(logits) <= 1.0 + 1e-5)
    learned = Policy(PolicyConfig(d_model=D, n_layers=1, n_heads=4, max_steps=8, head="cosine"))
    v2 = learned.init(jax.random.key(0), s, a, o, om, sm)
    np.testing.assert_allclose(float(jnp.exp(v2["params"]["head"]["log_temperature"])), 10.0, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(learned.apply(v2, s, a, o, om, sm)), 10.0 * logits, rtol=1e-4, atol=1e-5)


def test_config_validation():
    with pytest.raises(ValueError, match="head"):
        PolicyConfig(head="dot")
    with pytest.raises(ValueError, match="divisible"):
        PolicyConfig(d_model=30, n_heads=4)
    cfg = PolicyConfig(d_model=32, n_layers=1, n_heads=4, max_steps=4)
    assert PolicyConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        PolicyConfig.from_dict({"width": 3})
    policy = Policy(cfg)
    s, a, o, om, sm, _ = make_inputs(t=5)
    with pytest.raises(ValueError, match="max_steps"):
        policy.init(jax.random.key(0), s, a, o, om, sm)


@pytest.mark.slow
def test_fixed_class_head_scores_positions_not_options():
    """The baseline: its logits ignore the option tokens, and positions past its classes are never chosen."""
    cfg = PolicyConfig(d_model=32, n_layers=1, n_heads=4, max_steps=4, head="fixed", fixed_classes=3)
    policy = Policy(cfg)
    r = np.random.default_rng(0)
    states = jnp.asarray(r.normal(size=(1, 2, 16)), jnp.float32)
    options = jnp.asarray(r.normal(size=(1, 5, 16)), jnp.float32)
    masks = (jnp.ones((1, 5), bool), jnp.ones((1, 2), bool))
    variables = policy.init(jax.random.key(0), states, states, options, *masks)
    logits = np.asarray(policy.apply(variables, states, states, options, *masks))
    assert logits.shape == (1, 2, 6) and np.all(logits[..., 3:5] <= -1e8)
    other = np.asarray(policy.apply(variables, states, states, options[:, ::-1] * 3.0, *masks))
    np.testing.assert_array_equal(other[..., :3], logits[..., :3])  # blind to which option is where
    fewer = np.asarray(policy.apply(variables, states, states, options[:, :2], jnp.ones((1, 2), bool), masks[1]))
    assert fewer.shape == (1, 2, 3)  # two options (fewer than its classes) and EOS
    np.testing.assert_array_equal(fewer[..., :2], logits[..., :2])
    np.testing.assert_array_equal(fewer[..., 2], logits[..., 5])
    assert variables["params"]["head"]["hidden"]["kernel"].shape == (32, 32)  # the MLP keeps the model width
    with pytest.raises(ValueError, match="fixed_classes"):
        PolicyConfig(head="fixed")


@pytest.mark.slow
def test_initialization_is_gpt2s():
    """Dense kernels N(0, 0.02), the residual projections N(0, 0.02 / sqrt(2 n_layers)), biases zero,
    LayerNorm scales one."""
    cfg = PolicyConfig(d_model=256, n_layers=3, n_heads=4, max_steps=4)
    s, a, o, om, sm, _ = make_inputs(t=2)
    params = Policy(cfg).init(jax.random.key(0), s, a, o, om, sm)["params"]
    kernels = {"/".join(k): np.asarray(v) for k, v in flax.traverse_util.flatten_dict(params).items()}
    assert sum(k.endswith(("/proj/kernel", "fc_proj/kernel")) for k in kernels) == 2 * cfg.n_layers
    for name, value in kernels.items():
        if name.endswith("bias"):
            assert not value.any(), name
        elif name.endswith("scale"):
            assert (value == 1).all(), name
        elif name.endswith("kernel") and value.size >= 4096:
            residual = name.endswith(("/proj/kernel", "fc_proj/kernel"))
            expected = 0.02 / math.sqrt(2 * cfg.n_layers) if residual else 0.02
            assert abs(value.std() - expected) < 0.05 * expected, (name, value.std(), expected)


@pytest.mark.slow
def test_bfloat16_policy_computes_every_layer_in_bfloat16_from_float32_parameters():
    """dtype="bfloat16" reaches every matmul (the GPT's included); parameters stay float32 and the
    logits come out of the float32 masking."""
    cfg = PolicyConfig(d_model=32, n_layers=2, n_heads=4, max_steps=8, dtype="bfloat16")
    s, a, o, om, sm, _ = make_inputs(d=32)
    policy = Policy(cfg)
    variables = policy.init(jax.random.key(0), s, a, o, om, sm)
    assert {x.dtype for x in jax.tree.leaves(variables)} == {jnp.dtype(jnp.float32)}
    logits, state = policy.apply(
        variables, s, a, o, om, sm, capture_intermediates=lambda mdl, _: isinstance(mdl, flax.linen.Dense)
    )
    dense = flax.traverse_util.flatten_dict(state["intermediates"])
    assert sum(k[:2] == ("gpt", "block_1") for k in dense) == 4  # qkv, proj, fc, fc_proj
    assert {"/".join(k): v[0].dtype for k, v in dense.items()} == {"/".join(k): jnp.dtype(jnp.bfloat16) for k in dense}
    assert logits.dtype == jnp.float32
