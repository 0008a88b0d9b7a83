"""Incremental decoding of one episode with a key/value cache.

Each `observe` and each `act` feeds exactly one token through the GPT into a fixed-size cache, so a
decision costs the same at step 100 as at step 1 and the history is never recomputed.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.policy.config import PolicyConfig
from jaxnav.policy.gpt import Cache, empty_cache
from jaxnav.policy.policy import ACTION, STATE, Policy


@functools.cache
def _compiled(config: PolicyConfig):
    """Jitted pieces shared by every Decoder of one config, so a new episode compiles nothing."""
    policy = Policy(config)

    @jax.jit
    def keys(variables, options):
        return policy.apply(variables, options, method=Policy.option_keys)

    @functools.partial(jax.jit, donate_argnums=(1,))
    def observe(variables, cache, step, state, keys, option_mask):
        hidden, cache = policy.apply(variables, state, STATE, step, cache, method=Policy.decode_token)
        logits = policy.apply(variables, hidden[:, None], keys, option_mask, method=Policy.score)
        return logits[0, 0], cache

    @functools.partial(jax.jit, donate_argnums=(1,))
    def act(variables, cache, step, action):
        _, cache = policy.apply(variables, action, ACTION, step, cache, method=Policy.decode_token)
        return cache

    return keys, observe, act


def new_cache(config: PolicyConfig, batch: int = 1, variables: Any = None) -> Cache:
    """Key/value buffers for a whole episode of `max_steps` state/action pairs."""
    head_dim = config.d_model // config.n_heads
    cache = empty_cache(config.n_layers, batch, 2 * config.max_steps, config.n_heads, head_dim)
    # Placed as the caches the steps return will be (they follow the parameters' sharding, e.g. the
    # replicated mesh of a restored training checkpoint), so the first step compiles the only version.
    leaf = jax.tree.leaves(variables)[0] if variables is not None else None
    return jax.device_put(cache, leaf.sharding if isinstance(leaf, jax.Array) else jax.devices()[0])


class Decoder:
    """Runs a trained Policy on one episode, one decision at a time.

    dec = Decoder(policy.config, variables, options [K, D], option_mask [K])
    logits = dec.observe(state [D])   # [K + 1], column K is EOS
    dec.act(k)                         # the option taken; k == K ends the episode
    """

    def __init__(self, config: PolicyConfig, variables: Any, options: Any, option_mask: Any | None = None):
        self.config = config
        self.variables = variables
        self._keys_fn, self._observe_fn, self._act_fn = _compiled(self.config)
        self.options: jax.Array | None = None
        self._awaiting_action = False
        self.set_options(options, option_mask)
        self._cache = new_cache(self.config, variables=variables)
        self.step = 0  # the timestep of the next state
        self.done = False

    def set_options(self, options: Any, option_mask: Any | None = None) -> None:
        """Take the next decisions over another vocabulary (options [K', D]), keeping the history.

        The cache holds the states and the tokens of the options taken, never the vocabulary itself, so
        a waypoint added, removed or renamed between two decisions changes only the keys scored against."""
        if self._awaiting_action:
            raise RuntimeError("set_options() between observe() and act(); change the options between decisions")
        options = jnp.asarray(options)
        if options.ndim != 2:
            raise ValueError(f"Decoder takes one episode's options [K, D], got shape {options.shape}")
        if self.options is not None and options.shape[1] != self.options.shape[1]:
            raise ValueError(f"options must be {self.options.shape[1]} wide, got shape {options.shape}")
        k = options.shape[0]
        mask = np.ones(k, bool) if option_mask is None else np.asarray(option_mask, bool)
        if mask.shape != (k,):
            raise ValueError(f"option_mask must have shape ({k},), got {mask.shape}")
        self.options = options
        self._mask = mask
        self._options = np.asarray(options)  # host copies: indexing them compiles nothing
        self.option_mask = jnp.asarray(mask)[None]
        self._keys = self._keys_fn(self.variables, options[None])

    @property
    def num_options(self) -> int:
        return self.options.shape[0]

    def observe(self, state: Any) -> jax.Array:
        """Append state s_t and return the logits [K + 1] for the action at step t."""
        if self.done:
            raise RuntimeError("the episode has ended (EOS was taken); start a new Decoder")
        if self._awaiting_action:
            raise RuntimeError("observe() called twice without act(); each state needs an action")
        if self.step >= self.config.max_steps:
            raise RuntimeError(f"episode exceeds PolicyConfig.max_steps={self.config.max_steps}")
        state = jnp.asarray(state, self.options.dtype)
        if state.shape != self.options.shape[1:]:
            raise ValueError(f"state must have shape {self.options.shape[1:]}, got {state.shape}")
        logits, self._cache = self._observe_fn(
            self.variables, self._cache, jnp.int32(self.step), state[None], self._keys, self.option_mask
        )
        self._awaiting_action = True
        return logits

    def act(self, k: int) -> None:
        """Append the option taken at this step; k == K (EOS) ends the episode."""
        if not self._awaiting_action:
            raise RuntimeError("act() needs a preceding observe()")
        k = int(k)
        if not 0 <= k <= self.num_options:
            raise ValueError(f"action {k} is outside 0..{self.num_options} (K options + EOS)")
        self._awaiting_action = False
        if k == self.num_options:
            self.done = True
            return
        if not self._mask[k]:
            raise ValueError(f"action {k} is a padded option")
        self._cache = self._act_fn(self.variables, self._cache, jnp.int32(self.step), self._options[k][None])
        self.step += 1
