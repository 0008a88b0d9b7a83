"""HF-style model outputs: a dict whose entries are also attributes (`out.pooler_output`) and a pytree,
so `forward` can be returned from a jitted function."""

from __future__ import annotations

from typing import Any

import jax


class ModelOutput(dict):
    """out["last_hidden_state"] and out.last_hidden_state."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(f"the output has no {name!r}; it has {sorted(self)}") from None


jax.tree_util.register_pytree_with_keys(
    ModelOutput,
    lambda out: ([(jax.tree_util.DictKey(k), v) for k, v in out.items()], tuple(out)),
    lambda keys, values: ModelOutput(zip(keys, values, strict=True)),
)


def as_model_output(out: dict[str, Any]) -> ModelOutput:
    """Nested dicts (the towers of FLAVA) become ModelOutputs too."""
    return ModelOutput({k: as_model_output(v) if isinstance(v, dict) else v for k, v in out.items()})
