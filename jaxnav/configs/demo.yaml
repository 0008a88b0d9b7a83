# `jaxnav demo`: the mission end to end on the built-in scenes, a few minutes on 2 CPU cores.
out: checkpoints/demo
encoder: random:vilt-small
workers: 2
# Expert demonstrations collected per scene (seeds 0..N-1), and closed-loop episodes on held-out seeds.
train_episodes: {office-virtual: 100, office-real: 600}
eval_episodes: {office-virtual: 20, office-real: 40}
eval_seed: 10000
pretrain_steps: 0
# Each scene's policy: RunConfig settings (short names or dotted paths) over RunConfig's defaults.
run:
  epochs: 120
