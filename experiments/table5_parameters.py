"""The paper's Table 5: its 12 d^2 parameter estimate beside the exact counts of our modules and of HF's.

    python experiments/table5_parameters.py           # HF's default ViLT/FLAVA configs, d = 768: ~1 min
    python experiments/table5_parameters.py --quick   # tiny sizes, a smoke test

Writes experiments/results/table5_parameters.{md,json}. The paper's estimate: 12 d^2 a transformer layer
(4 d^2 attention, 8 d^2 MLP), plus V d for FLAVA's trainable text embeddings, 2 d^2 for the
attention-score head (d = 768, V = 30000). The exact counts come from our Flax modules (shapes only,
`jax.eval_shape`), and for the encoders also from transformers' own ViltModel / FlavaModel (the
reference our ports must equal; `transformers` is needed for those rows).
"""

import argparse
import dataclasses

import jax
import numpy as np
from common import experiment_size, save_json, save_table, size_flags

from jaxnav.encoders.encoder import KINDS, init_params
from jaxnav.policy import Policy, PolicyConfig

VOCAB = 30_000


def count(tree) -> int:
    return int(sum(np.prod(x.shape) for x in jax.tree.leaves(tree)))


def encoder_counts(hf_config) -> tuple[int, int]:
    """(ours, HF's) parameter counts of a transformers config, without the task heads."""
    import transformers

    kind = hf_config.model_type
    ours = count(jax.eval_shape(lambda: init_params(kind, KINDS[kind].config_from_hf(hf_config.to_dict()))))
    model = {"vilt": transformers.ViltModel, "flava": transformers.FlavaModel}[kind](hf_config)
    return ours, sum(p.numel() for p in model.parameters())


def policy_counts(d: int, layers: int, heads: int) -> dict[str, int]:
    """Parameters of the GPT blocks, the head, and the whole policy (embeddings, EOS, final LN)."""
    cfg = PolicyConfig(d_model=d, n_layers=layers, n_heads=heads, max_steps=100)
    x = np.zeros((1, 2, d), np.float32)
    params = jax.eval_shape(
        lambda: Policy(cfg).init(jax.random.key(0), x, x, x, np.ones((1, 2), bool), np.ones((1, 2), bool))["params"]
    )
    blocks = {k: v for k, v in params["gpt"].items() if k.startswith("block_")}
    return {"gpt_blocks": count(blocks), "head": count(params["head"]), "policy": count(params)}


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/table5_parameters.yaml)."""

    d_model: int  # the width of every tower and of the policy
    heads: int  # attention heads
    layers: tuple[int, ...]  # GPT depths counted
    towers: dict[str, int] = dataclasses.field(default_factory=dict)  # layers per tower; empty: HF's defaults


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "table5_parameters")
    args = parser.parse_args()
    import transformers

    size, sized = experiment_size("table5_parameters", Size, args, default="default")
    d, heads, layers, towers = sized.d_model, sized.heads, sized.layers, sized.towers
    if towers:
        tower = dict(hidden_size=d, num_attention_heads=heads, intermediate_size=4 * d)
        vilt = transformers.ViltConfig(num_hidden_layers=towers["vilt"], **tower)
        flava = transformers.FlavaConfig(
            text_config=dict(num_hidden_layers=towers["flava_text"], **tower),
            image_config=dict(num_hidden_layers=towers["flava_image"], **tower),
            multimodal_config=dict(num_hidden_layers=towers["flava_multimodal"], **tower),
            hidden_size=d,
            projection_dim=d,
        )
    else:
        vilt, flava = transformers.ViltConfig(), transformers.FlavaConfig()
    n_vilt = vilt.num_hidden_layers
    n_flava = sum(c.num_hidden_layers for c in (flava.text_config, flava.image_config, flava.multimodal_config))
    layer = 12 * d * d
    rows = []
    for name, cfg, estimate in (
        ("ViLT", vilt, n_vilt * layer),
        ("FLAVA", flava, n_flava * layer + VOCAB * d),
    ):
        ours, hf = encoder_counts(cfg)
        rows.append({"module": name, "paper_estimate": estimate, "ours": ours, "transformers": hf})
    for n in layers:
        counts = policy_counts(d, n, heads)
        rows.append({"module": f"GPT, {n} layers", "paper_estimate": n * layer, "ours": counts["gpt_blocks"]})
        rows.append({"module": f"whole policy, {n} layers", "paper_estimate": None, "ours": counts["policy"]})
    rows.append({"module": "attention-score head", "paper_estimate": 2 * d * d, "ours": counts["head"]})
    name = "table5_parameters" + ("" if size == "default" else f"_{size}")
    save_json(name, {"d": d, "vocab": VOCAB, "rows": rows})

    def m(x):
        return "-" if x is None else f"{x / 1e6:.2f} M"

    lines = ["| module | paper's estimate | ours (exact) | transformers (exact) |", "|---|---|---|---|"]
    lines += [
        f"| {r['module']} | {m(r['paper_estimate'])} | {m(r['ours'])} | {m(r.get('transformers'))} |" for r in rows
    ]
    lines += [
        "",
        f"d = {d}, V = {VOCAB} for the estimate. 'whole policy' adds the input projection (none when the token "
        "width equals d), the modality and position tables (100 steps), the EOS token and the final LayerNorm.",
    ]
    save_table(name, lines)


if __name__ == "__main__":
    main()
