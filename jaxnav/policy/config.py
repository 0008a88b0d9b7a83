"""Configuration of the decision policy: the causal GPT and its option-scoring head."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, get_args

from jaxnav.policy.heads import HEADS
from jaxnav.settings import check_choice, check_int, check_number, refuse

HeadKind = Literal["attention", "cosine", "fixed"]
Dtype = Literal["float32", "bfloat16"]
DTYPES: tuple[str, ...] = get_args(Dtype)


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """Sizes and switches of `Policy`; a plain frozen dataclass, so it hashes and serialises to JSON."""

    d_model: int = 768  # the GPT's width (the encoder's tokens are projected to it)
    n_layers: int = 7  # GPT blocks
    n_heads: int = 12  # attention heads per block
    max_steps: int = 100  # timesteps (state/action pairs) the positional tables cover
    head: HeadKind = "attention"  # how options are scored: "attention", "cosine" or "fixed" (a baseline)
    d_key: int | None = None  # width of the head's query/key projections; None means d_model
    mlp_ratio: int = 4  # the MLP's hidden width over d_model
    dropout: float = 0.0  # dropout in the GPT's blocks, in [0, 1)
    layer_norm_eps: float = 1e-5  # LayerNorm's epsilon
    # The compute dtype: "bfloat16" runs the matmuls in bf16 beside float32 parameters, softmax, LayerNorm
    # statistics and loss.
    dtype: Dtype = "float32"
    # Cosine head only: a learned temperature (the fair baseline), or raw cosines as logits
    # (what the paper's code did).
    cosine_learned_temperature: bool = True
    cosine_init_temperature: float = 10.0  # cosine head: the learned temperature's start
    # Fixed head only (a baseline): an MLP classifier over this many option positions, blind to the options.
    fixed_classes: int = 0

    def __post_init__(self) -> None:

        check_choice(self, "head", tuple(HEADS))
        for name in ("d_model", "n_layers", "n_heads", "max_steps", "mlp_ratio"):
            check_int(self, name)
        check_int(self, "d_key", optional=True)
        check_int(self, "fixed_classes", low=0)
        if self.head == "fixed" and self.fixed_classes < 1:
            refuse(self, "the fixed head classifies option positions: give their number, {fixed_classes}",
                   "fixed_classes")  # fmt: skip
        if self.d_model % self.n_heads:
            text = f"{{d_model}} {self.d_model} is not divisible by {{n_heads}} {self.n_heads}"
            refuse(self, text, "d_model", "n_heads")
        check_choice(self, "dtype", DTYPES)
        check_number(self, "dropout", 0.0, 0.99)
        check_number(self, "layer_norm_eps", above=0.0)
        check_number(self, "cosine_init_temperature", above=0.0)

    @property
    def key_dim(self) -> int:
        return self.d_key or self.d_model

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolicyConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown PolicyConfig fields: {sorted(unknown)}")
        return cls(**d)
