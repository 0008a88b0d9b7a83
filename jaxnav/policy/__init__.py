"""The decision policy: a causal GPT over state/action tokens and an option-scoring head.

policy = Policy(PolicyConfig(d_model=64, n_layers=2, n_heads=4, max_steps=32))
logits = policy.apply(variables, states, actions, options, option_mask, step_mask)  # [B, T, K + 1]
dec = Decoder(policy.config, variables, options[0], option_mask[0])  # one episode, incremental
"""

from jaxnav.policy.config import PolicyConfig
from jaxnav.policy.decoder import Decoder
from jaxnav.policy.heads import attention_score_logits
from jaxnav.policy.policy import Policy

__all__ = ["Decoder", "Policy", "PolicyConfig", "attention_score_logits"]
