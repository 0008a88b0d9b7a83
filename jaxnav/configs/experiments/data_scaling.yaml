# experiments/data_scaling.py: closed-loop success against the number of demonstration episodes.
# run: RunConfig settings of every run (short names or dotted paths) over the demo's defaults.
# pretrain: PretrainConfig settings of the in-domain arm (over `jaxnav encoder pretrain`'s defaults); leave
# it out for no such arm.
# Sizes other than tiny pin the pretraining settings their recorded results were measured with.
default:
  about: office-real, 75/150/300/600 episodes (about 15 minutes on 2 cores)
  encoder: "random:vilt-small"
  sizes: [75, 150, 300, 600]
  eval_episodes: 40
  run: {epochs: 120}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
full:
  about: 10/30/100/300/1000 episodes, the range the paper asks for (about an hour)
  encoder: "random:vilt-small"
  sizes: [10, 30, 100, 300, 1000]
  eval_episodes: 40
  run: {epochs: 120}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
quick:
  about: a smoke-test size (a minute)
  encoder: "random:vilt-tiny"
  sizes: [10, 20]
  eval_episodes: 4
  run: {epochs: 10}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
tiny:
  about: 2 and 4 episodes, one closed-loop episode (the test suite's size)
  encoder: "random:vilt-tiny"
  sizes: [2, 4]
  eval_episodes: 1
  run: {epochs: 6, d_model: 32, layers: 1, heads: 2}
  pretrain: {steps: 3, batch_size: 4, warmup: 1}
