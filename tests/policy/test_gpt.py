"""The GPT against an independent NumPy transformer (float64), written out from the GPT-2 equations."""

import math

import jax
import numpy as np
import pytest

from jaxnav.policy.gpt import CausalTransformer


def layer_norm(x, p, eps):
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    return (x - mu) / np.sqrt(var + eps) * p["scale"] + p["bias"]


def gelu_tanh(x):
    return 0.5 * x * (1 + np.tanh(math.sqrt(2 / math.pi) * (x + 0.044715 * x**3)))


def dense(x, p):
    return x @ p["kernel"] + p["bias"]


def numpy_gpt(params, x, mask, n_layers, n_heads, eps):
    """x [B, L, d], mask [B, 1, L, L] bool -> [B, L, d]."""
    params = jax.tree.map(lambda a: np.asarray(a, np.float64), params)
    x = np.asarray(x, np.float64)
    b, length, d = x.shape
    dh = d // n_heads
    for i in range(n_layers):
        p = params[f"block_{i}"]
        h = dense(layer_norm(x, p["ln_1"], eps), p["attn"]["qkv"]).reshape(b, length, 3, n_heads, dh)
        q, k, v = (h[:, :, j].transpose(0, 2, 1, 3) for j in range(3))  # [B, H, L, dh]
        scores = q @ k.transpose(0, 1, 3, 2) / math.sqrt(dh)
        scores = np.where(mask, scores, -np.inf)
        w = np.exp(scores - scores.max(-1, keepdims=True))
        w /= w.sum(-1, keepdims=True)
        y = (w @ v).transpose(0, 2, 1, 3).reshape(b, length, d)
        x = x + dense(y, p["attn"]["proj"])
        x = x + dense(gelu_tanh(dense(layer_norm(x, p["ln_2"], eps), p["fc"])), p["fc_proj"])
    return layer_norm(x, params["ln_f"], eps)


@pytest.mark.slow
def test_causal_transformer_matches_numpy_attention_with_its_scale():
    b, length, d, heads, layers = 2, 6, 32, 4, 2
    model = CausalTransformer(layers, heads)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(b, length, d)).astype(np.float32)
    valid = np.ones((b, length), bool)
    valid[1, 4:] = False
    mask = np.tril(np.ones((length, length), bool))[None, None] & valid[:, None, None, :]
    params = model.init(jax.random.key(0), x, mask)["params"]
    # Realistic activations: weights far from the 0.02 init, so attention is peaked and the scale matters.
    params = jax.tree.map(lambda a: a + rng.normal(scale=0.3, size=a.shape).astype(np.float32), params)
    ours, _ = model.apply({"params": params}, x, mask)
    reference = numpy_gpt(params, x, mask, layers, heads, 1e-5)
    np.testing.assert_allclose(np.asarray(ours), reference, atol=2e-4, rtol=0)
