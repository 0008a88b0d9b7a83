"""ViLT and FLAVA with their pretraining heads, in transformers' own layouts, plus jaxnav's pooled-text head.

    model = ViltPretrainModel(config)      # or FlavaPretrainModel(config)
    out = model.apply({"params": params}, **inputs)   # mlm_logits [B, T, V], itm_logits [B], ...

Both return the same three outputs, so one step trains either (pretrain.py). Parameter names follow the
HF classes, so `write_checkpoint` puts them where transformers looks. ViLT (`vilt.*`):
- `mlm_score.*`: `ViltForMaskedLM`'s head (dense -> gelu -> LayerNorm, then a decoder whose weight is
  the word-embedding table, tied as HF ties it, and whose bias is `mlm_score.decoder.bias`);
- `rank_output.*`: `ViltForImageAndTextRetrieval`'s image-text score (one logit from the pooled token),
  the head image-text matching trains.
FLAVA (`flava.*`, `FlavaForPreTraining`'s heads):
- `mmm_text_head.*`: masked multimodal modelling of text (HF's `mmm_text_logits`: the text rows of the
  multimodal encoder, dense -> gelu -> LayerNorm -> its own decoder), FLAVA's MLM once an image is there;
- `itm_head.*`: image-text matching (a pooler on the multimodal CLS row, then two classes); the logit
  trained is class 1's minus class 0's, so its sigmoid is HF's softmax probability of a match.
Both:
- `pooled_text.*`: jaxnav's own. The policy sees only the pooled token, so this head rebuilds every
  text token from that token alone (a learned query per position, no attention to the sequence): its
  loss is low only when the token holds the whole prompt. transformers ignores its keys.
- `view_caption.*`: jaxnav's own, built when the objective is trained (`caption_length` given): the
  same kind of head rebuilds the caption of what the camera saw from the token of (state image, prompt),
  so the token must keep the view beside the prompt. transformers ignores its keys too.
"""

from __future__ import annotations

from typing import Any, ClassVar

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxnav.encoders.flava import FlavaConfig, FlavaModel
from jaxnav.encoders.layers import matmul_precision
from jaxnav.encoders.vilt import ViltConfig, ViltModel

HF_INIT = nn.initializers.normal(0.02)  # transformers' initializer_range, for FLAVA's heads as HF draws them


class PredictionTransform(nn.Module):
    """HF's Vilt/FlavaPredictionHeadTransform: dense -> exact gelu -> LayerNorm. Before a tied decoder
    (the word-embedding table, whose rows a random encoder draws with unit entries) its LayerNorm starts
    at a scale of 1/sqrt(d), as a unit scale would start the logits sqrt(d) wide and the loss far above
    log(V); before a decoder of its own (FLAVA's) it starts as HF draws it."""

    config: Any  # ViltConfig, or FLAVA's text FlavaTowerConfig
    tied: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        d = self.config.hidden_size
        x = nn.Dense(d, name="dense", **({} if self.tied else {"kernel_init": HF_INIT}))(x)
        x = jax.nn.gelu(x, approximate=False)
        scale = nn.initializers.constant(d**-0.5 if self.tied else 1.0)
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

    config: Any  # ViltConfig, or FLAVA's text FlavaTowerConfig

    @nn.compact
    def __call__(self, pooled: jax.Array, length: int, table: jax.Array) -> jax.Array:
        cfg = self.config
        queries = self.param("queries", nn.initializers.normal(1.0), (cfg.max_position_embeddings, cfg.hidden_size))
        h = nn.Dense(cfg.hidden_size, name="dense")(pooled)[:, None] + queries[None, :length]  # [B, T, d]
        return TiedDecoder(cfg.vocab_size, name="decoder")(PredictionTransform(cfg, name="transform")(h), table)


def view_caption(config: Any, token: jax.Array, length: int | None, table: jax.Array) -> dict[str, jax.Array]:
    """{"view_caption_logits": [B, length, V]} rebuilt from the token, or {} when length is None (the
    objective is not trained, and the head is not built)."""
    if length is None:
        return {}
    return {"view_caption_logits": PooledTextHead(config, name="view_caption")(token, length, table)}


class ViltPretrainModel(nn.Module):
    """`vilt` (the encoder) and the three heads. Returns the encoder's outputs plus mlm_logits
    [B, T, V] (text rows of the last hidden state), itm_logits [B] and pooled_text_logits [B, T, V]."""

    config: ViltConfig
    dtype: Any = jnp.float32
    precision: str | None = "highest"
    base: ClassVar[str] = "vilt"  # the encoder's parameters, and its checkpoint prefix
    heads: ClassVar[tuple[str, ...]] = ("mlm_score", "rank_output", "pooled_text", "view_caption")
    architecture: ClassVar[str] = "ViltForMaskedLM"  # what the saved folder's config.json names
    saved_config: ClassVar[dict[str, Any]] = {}  # fields the saved config.json sets beside the encoder's

    @nn.compact
    def __call__(self, caption_length: int | None = None, **inputs: Any) -> dict[str, Any]:
        cfg = self.config
        out = ViltModel(cfg, self.dtype, self.precision, name="vilt")(**inputs)
        table = self.variables["params"]["vilt"]["embeddings"]["text_embeddings"]["word_embeddings"]["embedding"]
        t = inputs["input_ids"].shape[1]
        with matmul_precision(self.precision):
            mlm = MLMHead(cfg, name="mlm_score")(out["last_hidden_state"][:, :t], table)
            itm = nn.Dense(1, name="rank_output")(out["pooler_output"])[:, 0]
            rebuilt = PooledTextHead(cfg, name="pooled_text")(out["pooler_output"], t, table)
            extra = view_caption(cfg, out["pooler_output"], caption_length, table)
        return {**out, "mlm_logits": mlm, "itm_logits": itm, "pooled_text_logits": rebuilt, **extra}


class FlavaMaskedPredictionHead(nn.Module):
    """HF's FlavaMaskedPredictionHead: the transform, then its own decoder (weight and bias) [.., V]."""

    config: Any

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        x = PredictionTransform(self.config, tied=False, name="transform")(x)
        return nn.Dense(self.config.vocab_size, kernel_init=HF_INIT, name="decoder")(x)


class FlavaPooler(nn.Module):
    hidden_size: int

    @nn.compact
    def __call__(self, rows: jax.Array) -> jax.Array:
        return jnp.tanh(nn.Dense(self.hidden_size, kernel_init=HF_INIT, name="dense")(rows[:, 0]))


class FlavaITMHead(nn.Module):
    """HF's FlavaITMHead: the pooler on the multimodal CLS row, then two classes [B, 2]."""

    hidden_size: int

    @nn.compact
    def __call__(self, multimodal: jax.Array) -> jax.Array:
        pooled = FlavaPooler(self.hidden_size, name="pooler")(multimodal)
        return nn.Dense(2, kernel_init=HF_INIT, name="seq_relationship")(pooled)


class FlavaPretrainModel(nn.Module):
    """`flava` (the encoder) and the heads; the same outputs as ViltPretrainModel. The pooled-text head
    reads the multimodal CLS row, FLAVA's token (the `multimodal_cls` embedding)."""

    config: FlavaConfig
    dtype: Any = jnp.float32
    precision: str | None = "highest"
    base: ClassVar[str] = "flava"
    heads: ClassVar[tuple[str, ...]] = ("mmm_text_head", "itm_head", "pooled_text", "view_caption")
    architecture: ClassVar[str] = "FlavaForPreTraining"
    saved_config: ClassVar[dict[str, Any]] = {"init_codebook": False}  # no image codebook: MIM is not trained

    @nn.compact
    def __call__(self, caption_length: int | None = None, **inputs: Any) -> dict[str, Any]:
        cfg = self.config
        out = FlavaModel(cfg, self.dtype, self.precision, name="flava")(**inputs)
        table = self.variables["params"]["flava"]["text_model"]["embeddings"]["word_embeddings"]["embedding"]
        t = inputs["input_ids"].shape[1]
        multimodal = out["multimodal_embeddings"]  # [B, 1 + 1 + P + T, d]: the text rows are the last T
        with matmul_precision(self.precision):
            mlm = FlavaMaskedPredictionHead(cfg.text, name="mmm_text_head")(multimodal[:, -t:])
            pair = FlavaITMHead(cfg.multimodal.hidden_size, name="itm_head")(multimodal)
            rebuilt = PooledTextHead(cfg.text, name="pooled_text")(multimodal[:, 0], t, table)
            extra = view_caption(cfg.text, multimodal[:, 0], caption_length, table)
        return {**out, "mlm_logits": mlm, "itm_logits": pair[:, 1] - pair[:, 0], "pooled_text_logits": rebuilt,
                **extra}  # fmt: skip
