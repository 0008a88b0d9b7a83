"""Section 7.2 of the paper: decision latency (encoder + policy) against GPT layers and history length.

    python experiments/latency.py           # ViLT at HF's default size, d = 768, 6/7/8 layers: ~5 min on 2 cores
    python experiments/latency.py --quick   # tiny sizes, a smoke test
    python experiments/latency.py --encoder dandelin/vilt-b32-mlm   # the real weights (same shapes, same times)

Writes experiments/results/latency.{md,json,png}. "Compressed" is what jaxnav does: each moment becomes
one token when it is observed, so a decision encodes one (state image, prompt) pair and feeds one token
through the Decoder's key/value cache, whatever the history. "Full multimodal" is the alternative the
paper measured at +0.07 s a pair: every decision re-encodes all t past (image, prompt) pairs and runs
the policy over the whole history again. Times are medians of `--repeats` jitted calls after a
warm-up, each setting timed in turn; real state images of office-real, the encoder's own processor
included. The encoder dominates a compressed decision, so its run-to-run spread (about +-20% here)
is larger than the difference between 6, 7 and 8 layers.
"""

import argparse
import dataclasses
import os
import platform

import jax
import jax.numpy as jnp
import numpy as np
from common import RESULTS, experiment_size, save_figure, save_json, save_table, size_flags, warm_median_ms

from jaxnav.data.episodes import collect
from jaxnav.encoders import load_encoder
from jaxnav.policy import Decoder, Policy, PolicyConfig

PAPER_MS_PER_PAIR = 70.0


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/latency.yaml)."""

    encoder: str  # random:<preset>, a folder or a hub id
    layers: tuple[int, ...]  # GPT depths timed
    d_model: int  # the policy's width
    heads: int  # the policy's attention heads
    histories: tuple[int, ...]  # history lengths of a compressed (cached) decision
    full_histories: tuple[int, ...]  # (image, prompt) pairs a full multimodal decision re-encodes
    repeats: int  # timed calls per setting (median and min)


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "latency")
    parser.add_argument("--encoder", help="overrides the size's encoder")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "latency"))
    parser.add_argument("--data", help="an office-real collection to take state images from")
    parser.add_argument("--repeats", type=int, help="overrides the size's repeats")
    args = parser.parse_args()
    size, sized = experiment_size("latency", Size, args, default="default")
    layers, width, heads = sized.layers, sized.d_model, sized.heads
    histories, full_histories = sized.histories, sized.full_histories
    repeats, encoder_name = args.repeats or sized.repeats, args.encoder or sized.encoder
    data = args.data or os.path.join(args.out, "data", "office-real")
    dataset = collect("office-real", 2, data, seed=0, progress=False) if not args.data else None
    if dataset is None:
        from jaxnav.data.episodes import read_dataset

        dataset = read_dataset(data)
    encoder = load_encoder(encoder_name, require_processor=True)
    image, prompt = dataset.episodes[0].image(0), dataset.episodes[0].prompt
    options = np.asarray(encoder.embed([o.image() for o in dataset.options], [o.description for o in dataset.options]))
    k, d = options.shape

    def encode(t: int) -> jax.Array:
        return jax.block_until_ready(encoder.embed([image] * t, [prompt] * t))

    encode_ms = {t: warm_median_ms(lambda t=t: encode(t), repeats) for t in sorted({1, *full_histories})}
    rows = []
    for n_layers in layers:
        cfg = PolicyConfig(d_model=width, n_layers=n_layers, n_heads=heads, max_steps=max(histories) + 1)
        policy = Policy(cfg)
        tokens = jnp.asarray(np.random.default_rng(0).normal(size=(1, max(histories), d)), jnp.float32)
        masks = (jnp.asarray(options)[None], jnp.ones((1, k), bool))
        variables = policy.init(jax.random.key(0), tokens[:, :1], tokens[:, :1], *masks, jnp.ones((1, 1), bool))
        full = jax.jit(policy.apply)
        decoder = Decoder(cfg, variables, options)
        for t in histories:
            while decoder.step < t - 1:
                decoder.observe(tokens[0, decoder.step])
                decoder.act(decoder.step % k)

            def step(decoder=decoder):
                token = encoder.embed([image], [prompt])[0]
                logits, decoder._cache = decoder._observe_fn(
                    decoder.variables,
                    decoder._cache,
                    jnp.int32(decoder.step),
                    token[None],
                    decoder._keys,
                    decoder.option_mask,
                )
                jax.block_until_ready(logits)

            rows.append(
                {"layers": n_layers, "history": t, "variant": "compressed", "ms": warm_median_ms(step, repeats)}
            )
        for t in full_histories:
            s = tokens[:, :t]

            def recompute(t=t, s=s, full=full, variables=variables, masks=masks):
                encode(t)
                jax.block_until_ready(full(variables, s, s, *masks, jnp.ones((1, t), bool)))

            rows.append(
                {
                    "layers": n_layers,
                    "history": t,
                    "variant": "full multimodal",
                    "ms": warm_median_ms(recompute, repeats),
                }
            )
        print(rows[-1], flush=True)
    slopes = {}
    for n_layers in layers:
        full_rows = [r for r in rows if r["layers"] == n_layers and r["variant"] == "full multimodal"]
        slopes[n_layers] = float(np.polyfit([r["history"] for r in full_rows], [r["ms"] for r in full_rows], 1)[0])
    setting = {
        "encoder": encoder_name,
        "policy": f"d {width}, {heads} heads",
        "options": k,
        "repeats": repeats,
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "paper": "ViLT under 0.23 s a decision, FLAVA under 0.35 s (GPU); full multimodal history +0.07 s a pair",
    }
    name = "latency" + ("" if size == "default" else f"_{size}")
    save_json(name, {"setting": setting, "encode_ms": encode_ms, "rows": rows, "full_ms_per_pair": slopes})
    _plot(rows, layers, os.path.join(RESULTS, f"{name}.png"))
    lines = ["| GPT layers | history | compressed (ms) | full multimodal (ms) |", "|---|---|---|---|"]
    for n_layers in layers:
        by = {(r["variant"], r["history"]): r["ms"] for r in rows if r["layers"] == n_layers}
        for t in sorted({t for _, t in by}):
            c, f = by.get(("compressed", t)), by.get(("full multimodal", t))
            lines.append(
                f"| {n_layers} | {t} | {'-' if c is None else f'{c:.1f}'} | {'-' if f is None else f'{f:.1f}'} |"
            )
    lines += [
        "",
        "Full multimodal history costs "
        + ", ".join(f"{slopes[n]:.0f} ms" for n in layers)
        + f" a pair ({', '.join(map(str, layers))} layers; the paper: {PAPER_MS_PER_PAIR:.0f} ms on its GPU). "
        + f"Encoding one state: {encode_ms[1]:.1f} ms.",
        "",
        "Setting: " + "; ".join(f"{k}: {v}" for k, v in setting.items()) + ".",
    ]
    save_table(name, lines)


def _plot(rows, layers, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for n_layers in layers:
        for variant, style in (("compressed", "-o"), ("full multimodal", "--s")):
            rs = [r for r in rows if r["layers"] == n_layers and r["variant"] == variant]
            ax.plot([r["history"] for r in rs], [r["ms"] for r in rs], style, label=f"{variant}, {n_layers} layers")
    ax.set_xlabel("history (state/action pairs)")
    ax.set_ylabel("decision latency (ms)")
    ax.set_xscale("log")
    ax.legend(fontsize=7)
    save_figure(fig, path)


if __name__ == "__main__":
    main()
