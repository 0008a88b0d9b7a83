"""Configuration of the decision policy: the causal GPT and its option-scoring head."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

HeadKind = Literal["attention", "cosine", "fixed"]
DTYPES = ("float32", "bfloat16")


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """Sizes and switches of `Policy`; a plain frozen dataclass, so it hashes and serialises to JSON."""

    d_model: int = 768
    n_layers: int = 7
    n_heads: int = 12
    max_steps: int = 100  # timesteps (state/action pairs) the positional tables cover
    head: HeadKind = "attention"
    d_key: int | None = None  # width of the head's query/key projections; None means d_model
    mlp_ratio: int = 4
    dropout: float = 0.0
    layer_norm_eps: float = 1e-5
    # The compute dtype: "bfloat16" runs the matmuls in bf16 beside float32 parameters, softmax, LayerNorm
    # statistics and loss.
    dtype: str = "float32"
    # Cosine head only: a learned temperature (the fair baseline), or raw cosines as logits
    # (what the paper's code did).
    cosine_learned_temperature: bool = True
    cosine_init_temperature: float = 10.0
    # Fixed head only (a baseline): an MLP classifier over this many option positions, blind to the options.
    fixed_classes: int = 0

    def __post_init__(self) -> None:
        from jaxnav.policy.heads import HEADS

        if self.head not in HEADS:
            raise ValueError(f"PolicyConfig.head must be one of {sorted(HEADS)}, got {self.head!r}")
        if self.head == "fixed" and self.fixed_classes < 1:
            raise ValueError(
                f"PolicyConfig.fixed_classes must be positive for the fixed head, got {self.fixed_classes}"
            )
        if self.d_model % self.n_heads:
            raise ValueError(f"PolicyConfig.d_model={self.d_model} is not divisible by n_heads={self.n_heads}")
        for name in ("d_model", "n_layers", "n_heads", "max_steps", "mlp_ratio"):
            if getattr(self, name) <= 0:
                raise ValueError(f"PolicyConfig.{name} must be positive, got {getattr(self, name)}")
        if self.dtype not in DTYPES:
            raise ValueError(f"PolicyConfig.dtype must be one of {DTYPES}, got {self.dtype!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"PolicyConfig.dropout must be in [0, 1), got {self.dropout}")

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
