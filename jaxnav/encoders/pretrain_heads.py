"""ViLT with its pretraining heads, in transformers' own layout, plus jaxnav's pooled-text head.

    model = ViltPretrainModel(config)
    out = model.apply({"params": params}, **vilt_inputs)   # mlm_logits [B, T, V], itm_logits [B], ...

Parameter names follow the HF classes, so `write_checkpoint` puts them where transformers looks:
- `mlm_score.*`: `ViltForMaskedLM`'s head (dense -> gelu -> LayerNorm, then a decoder whose weight is
  the word-embedding table, tied as HF ties it, and whose bias is `mlm_score.decoder.bias`);
- `rank_output.*`: `ViltForImageAndTextRetrieval`'s image-text score (one logit from the pooled token),
  the head image-text matching trains;
- `pooled_text.*`: jaxnav's own. The policy sees only the pooled token, so this head rebuilds every
  text token from the pooled token alone (a learned query per position, no attention to the sequence):
  its loss is low only when the pooled token holds the whole prompt. transformers ignores its keys.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxnav.encoders.layers import matmul_precision
from jaxnav.encoders.vilt import ViltConfig, ViltModel

HEADS = ("mlm_score", "rank_output", "pooled_text")


class PredictionTransform(nn.Module):
    """HF's ViltPredictionHeadTransform: dense -> exact gelu -> LayerNorm. Its LayerNorm starts at a
    scale of 1/sqrt(d): the decoder is the word-embedding table, whose rows a random encoder draws with
    unit entries, so a unit scale would start the logits sqrt(d) wide and the loss far above log(V)."""

    config: ViltConfig

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        d = self.config.hidden_size
        x = nn.Dense(d, name="dense")(x)
        x = jax.nn.gelu(x, approximate=False)
        scale = nn.initializers.constant(d**-0.5)
        return nn.LayerNorm(epsilon=self.config.layer_norm_eps, scale_init=scale, name="LayerNorm")(x)


class TiedDecoder(nn.Module):
    """logits = x @ word_embeddings.T + bias (HF's `mlm_score.decoder`, weight tied to the table)."""

    vocab_size: int

    @nn.compact
    def __call__(self, x: jax.Array, table: jax.Array) -> jax.Array:
        bias = self.param("bias", nn.initializers.zeros, (self.vocab_size,))
        return x @ table.T + bias


class MLMHead(nn.Module):
    """HF's ViltMLMHead (`mlm_score`): transform, then the tied decoder."""

    config: ViltConfig

    @nn.compact
    def __call__(self, text: jax.Array, table: jax.Array) -> jax.Array:
        return TiedDecoder(self.config.vocab_size, name="decoder")(
            PredictionTransform(self.config, name="transform")(text), table
        )


class PooledTextHead(nn.Module):
    """Every text position's token from the pooled token alone: position t's logits come from
    transform(dense(pooled) + query_t) through the tied decoder; nothing else of the sequence is seen."""

    config: ViltConfig

    @nn.compact
    def __call__(self, pooled: jax.Array, length: int, table: jax.Array) -> jax.Array:
        cfg = self.config
        queries = self.param("queries", nn.initializers.normal(1.0), (cfg.max_position_embeddings, cfg.hidden_size))
        h = nn.Dense(cfg.hidden_size, name="dense")(pooled)[:, None] + queries[None, :length]  # [B, T, d]
        return TiedDecoder(cfg.vocab_size, name="decoder")(PredictionTransform(cfg, name="transform")(h), table)


class ViltPretrainModel(nn.Module):
    """`vilt` (the encoder) and the three heads. Returns the encoder's outputs plus mlm_logits
    [B, T, V] (text rows of the last hidden state), itm_logits [B] and pooled_text_logits [B, T, V]."""

    config: ViltConfig
    dtype: Any = jnp.float32
    precision: str | None = "highest"

    @nn.compact
    def __call__(self, **inputs: Any) -> dict[str, Any]:
        cfg = self.config
        out = ViltModel(cfg, self.dtype, self.precision, name="vilt")(**inputs)
        table = self.variables["params"]["vilt"]["embeddings"]["text_embeddings"]["word_embeddings"]["embedding"]
        t = inputs["input_ids"].shape[1]
        with matmul_precision(self.precision):
            mlm = MLMHead(cfg, name="mlm_score")(out["last_hidden_state"][:, :t], table)
            itm = nn.Dense(1, name="rank_output")(out["pooler_output"])[:, 0]
            rebuilt = PooledTextHead(cfg, name="pooled_text")(out["pooler_output"], t, table)
        return {**out, "mlm_logits": mlm, "itm_logits": itm, "pooled_text_logits": rebuilt}
