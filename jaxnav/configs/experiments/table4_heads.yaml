# experiments/table4_heads.py: the attention-score head against the cosine head, several seeds.
# run: RunConfig settings of every run (short names or dotted paths); each head and seed adds its own.
# pretrain: PretrainConfig settings of the in-domain arm (over `jaxnav encoder pretrain`'s defaults); leave
# it out for no such arm.
# Sizes other than tiny pin the pretraining settings their recorded results were measured with.
tiny:
  about: office-virtual, 4 episodes, 1 seed (seconds; the test suite's size)
  encoder: "random:vilt-tiny"
  episodes: {office-virtual: 4}
  seeds: 1
  eval_episodes: 1
  run: {epochs: 3, warmup: 1, d_model: 32, layers: 1, heads: 4}
  pretrain: {steps: 3, batch_size: 4, warmup: 1}
quick:
  about: vilt-tiny, 40/20 episodes, 3 seeds (about 10 minutes on 2 cores)
  encoder: "random:vilt-tiny"
  episodes: {office-real: 40, office-virtual: 20}
  seeds: 3
  eval_episodes: 10
  run: {epochs: 40, warmup: 1, d_model: 64, layers: 2, heads: 4}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
full:
  about: the paper's sizes (a GPU; --encoder a folder where no hub is reachable)
  encoder: "random:vilt-small"
  episodes: {office-real: 77, office-virtual: 100}
  seeds: 5
  eval_episodes: 40
  run: {epochs: 120, warmup: 5, d_model: 768, layers: 7, heads: 12}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
