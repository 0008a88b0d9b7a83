# experiments/pretrain_in_domain.py: in-domain pretraining against the random encoder it starts from.
# pretrain: PretrainConfig settings (the rest are `jaxnav encoder pretrain`'s defaults); run: RunConfig
# settings of each closed-loop policy (the rest are the CLI's defaults).
# Sizes other than tiny pin the pretraining settings their recorded results were measured with.
tiny:
  about: vilt-tiny, 4 episodes, one seed, 3 pretraining steps (the suite's size)
  preset: vilt-tiny
  episodes: 4
  seeds: [0]
  probe_images: 8
  eval_episodes: 1
  pretrain: {steps: 3, batch_size: 4, warmup: 1}
  run: {d_model: 32, layers: 1, heads: 2, epochs: 6}
quick:
  about: vilt-small, 150 office-real episodes, 3 seeds, 300 pretraining steps, 30 evaluation episodes
  preset: vilt-small
  episodes: 150
  seeds: [0, 1, 2]
  probe_images: 16
  eval_episodes: 30
  pretrain: {steps: 300, batch_size: 16, warmup: 20, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
  run: {}
demo:
  about: vilt-small, the demo's 600 office-real episodes and 40 evaluation episodes, 3 seeds, `jaxnav encoder pretrain`'s defaults (over an hour)
  preset: vilt-small
  episodes: 600
  seeds: [0, 1, 2]
  probe_images: 16
  eval_episodes: 40
  pretrain: {steps: 200, batch_size: 16, warmup: 20, objectives: [mlm, itm, pooled_text, anchor], lr: 1.0e-3}
  run: {}
demo-virtual:
  about: vilt-small, the demo's 100 office-virtual episodes and 20 evaluation episodes, 3 seeds, `jaxnav encoder pretrain`'s defaults
  scene: office-virtual
  preset: vilt-small
  episodes: 100
  seeds: [0, 1, 2]
  probe_images: 16
  eval_episodes: 20
  pretrain: {steps: 200, batch_size: 16, warmup: 20, objectives: [mlm, itm, pooled_text, anchor], lr: 1.0e-3}
  run: {}
