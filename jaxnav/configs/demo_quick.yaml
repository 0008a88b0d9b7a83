# `jaxnav demo --quick`: a tiny encoder, few episodes and epochs (a smoke test, not a result).
out: checkpoints/demo
encoder: random:vilt-tiny
workers: 2
train_episodes: {office-virtual: 8, office-real: 12}
eval_episodes: {office-virtual: 3, office-real: 4}
eval_seed: 10000
pretrain_steps: 0
run:
  epochs: 10
