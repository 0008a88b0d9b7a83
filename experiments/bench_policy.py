"""Decision latency: the KV-cache Decoder against recomputing the whole history each step.

    python experiments/bench_policy.py   # CPU, jitted, medians; writes experiments/results/bench_policy.md

d = 768 and 6/7/8 GPT layers (the paper's sizes), 12 heads, 5 options. "Decoder" is one `observe`
(the state token through the cache, then the head); "recompute" is `Policy.apply` over all t steps.
"""

import os
import platform

import jax
import jax.numpy as jnp
import numpy as np
from common import median_ms, save_table

from jaxnav.policy import Decoder, Policy, PolicyConfig

HISTORY = (1, 10, 50, 100)
LAYERS = (6, 7, 8)
D, K, REPEATS = 768, 5, 30


def warm_median_ms(fn):
    fn()  # compile
    return median_ms(fn, REPEATS)


def bench(n_layers):
    cfg = PolicyConfig(d_model=D, n_layers=n_layers, n_heads=12, max_steps=128)
    policy = Policy(cfg)
    r = np.random.default_rng(0)
    options = jnp.asarray(r.normal(size=(K, D)), jnp.float32)
    states = jnp.asarray(r.normal(size=(1, max(HISTORY), D)), jnp.float32)
    variables = policy.init(
        jax.random.key(0),
        states[:, :1],
        states[:, :1],
        options[None],
        jnp.ones((1, K), bool),
        jnp.ones((1, 1), bool),
    )
    full = jax.jit(policy.apply)
    rows = []
    dec = Decoder(policy.config, variables, options)
    for t in HISTORY:
        while dec.step < t - 1:  # fill the cache with t - 1 state/action pairs
            dec.observe(states[0, dec.step])
            dec.act(dec.step % K)

        def decode():
            logits, dec._cache = dec._observe_fn(
                dec.variables,
                dec._cache,
                jnp.int32(dec.step),
                states[:, dec.step],
                dec._keys,
                dec.option_mask,
            )
            logits.block_until_ready()

        s, a = states[:, :t], jnp.broadcast_to(options[0], (1, t, D))
        masks = (options[None], jnp.ones((1, K), bool), jnp.ones((1, t), bool))

        def recompute(s=s, a=a, masks=masks):
            full(variables, s, a, *masks).block_until_ready()

        rows.append((t, warm_median_ms(decode), warm_median_ms(recompute)))
    return rows


def main():
    lines = [
        f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "",
        "| layers | history t | Decoder (ms) | recompute (ms) | speed-up | Decoder t / t=1 |",
        "|---|---|---|---|---|---|",
    ]
    for n_layers in LAYERS:
        rows = bench(n_layers)
        base = rows[0][1]
        for t, dec_ms, full_ms in rows:
            speedup, flat = full_ms / dec_ms, dec_ms / base
            lines.append(f"| {n_layers} | {t} | {dec_ms:.2f} | {full_ms:.2f} | {speedup:.1f}x | {flat:.2f} |")
    save_table("bench_policy", lines)


if __name__ == "__main__":
    main()
