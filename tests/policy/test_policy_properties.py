"""Properties of the policy's logits (hypothesis): options permute the columns, padding changes nothing."""

import functools

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxnav.policy import Policy, PolicyConfig

D = 16


@functools.cache
def model(head):
    policy = Policy(PolicyConfig(d_model=32, n_layers=2, n_heads=4, max_steps=8, head=head))
    z = np.zeros((1, 2, D), np.float32)
    variables = policy.init(jax.random.key(0), z, z, z, np.ones((1, 2), bool), np.ones((1, 2), bool))
    leaves, tree = jax.tree.flatten(variables)
    keys = jax.random.split(jax.random.key(1), len(leaves))
    leaves = [x + 0.1 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys, strict=True)]
    return policy, jax.tree.unflatten(tree, leaves)


def episode(seed, t, k):
    r = np.random.default_rng(seed)
    states = r.normal(size=(1, t, D)).astype(np.float32)
    options = r.normal(size=(1, k, D)).astype(np.float32)
    actions = options[:, r.integers(0, k, size=t)]
    return states, actions, options


@settings(max_examples=12, deadline=None)
@given(
    head=st.sampled_from(["attention", "cosine"]),
    t=st.integers(1, 4),
    k=st.integers(1, 5),
    pad_t=st.integers(0, 3),
    pad_k=st.integers(0, 3),
    seed=st.integers(0, 10_000),
    data=st.data(),
)
@pytest.mark.slow
def test_logits_follow_the_options_and_ignore_padding(head, t, k, pad_t, pad_k, seed, data):
    policy, variables = model(head)
    states, actions, options = episode(seed, t, k)
    base = np.asarray(policy.apply(variables, states, actions, options, np.ones((1, k), bool), np.ones((1, t), bool)))

    perm = np.array(data.draw(st.permutations(range(k))))
    permuted = np.asarray(
        policy.apply(variables, states, actions, options[:, perm], np.ones((1, k), bool), np.ones((1, t), bool))
    )
    np.testing.assert_allclose(permuted[..., :k], base[..., perm], atol=1e-4)  # columns follow the options
    np.testing.assert_allclose(permuted[..., k], base[..., k], atol=1e-4)  # EOS stays last

    r = np.random.default_rng(seed + 1)

    def pad(x, n, axis):  # random values where the masks say padding
        return np.concatenate([x, r.normal(size=(*x.shape[:axis], n, *x.shape[axis + 1 :])).astype(np.float32)], axis)

    option_mask = np.arange(k + pad_k)[None] < k
    step_mask = np.arange(t + pad_t)[None] < t
    padded = np.asarray(
        policy.apply(
            variables, pad(states, pad_t, 1), pad(actions, pad_t, 1), pad(options, pad_k, 1), option_mask, step_mask
        )
    )
    np.testing.assert_allclose(padded[:, :t, :k], base[..., :k], atol=1e-4)
    np.testing.assert_allclose(padded[:, :t, k + pad_k], base[..., k], atol=1e-4)
    assert (padded[:, :t, k : k + pad_k] < -1e8).all()  # padded options can never be chosen
