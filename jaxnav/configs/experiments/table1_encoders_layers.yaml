# experiments/table1_encoders_layers.py: ViLT and FLAVA x GPT depths on office-real.
# run: RunConfig settings of every run (short names or dotted paths).
# pretrain: PretrainConfig settings of the in-domain arms (over `jaxnav encoder pretrain`'s defaults); leave
# it out for no such arms.
# Sizes other than tiny pin the pretraining settings their recorded results were measured with.
tiny:
  about: ViLT, 1 and 2 layers, 4 episodes (seconds; the test suite's size)
  encoders: {ViLT: "random:vilt-tiny"}
  depths: [1, 2]
  episodes: 4
  eval_episodes: 1
  run: {epochs: 6, d_model: 32, heads: 2}
  pretrain: {steps: 3, batch_size: 4, warmup: 1}
quick:
  about: random-init tiny encoders, 150 episodes (about 10 minutes on 2 cores)
  encoders: {ViLT: "random:vilt-tiny", FLAVA: "random:flava-tiny"}
  depths: [6, 7, 8]
  episodes: 150
  eval_episodes: 20
  run: {epochs: 120, d_model: 128, heads: 4}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
full:
  about: the paper's encoders (--vilt/--flava a folder where no hub is reachable), 77 episodes
  encoders: {ViLT: "dandelin/vilt-b32-mlm", FLAVA: "facebook/flava-full"}
  depths: [6, 7, 8]
  episodes: 77
  eval_episodes: 40
  run: {epochs: 120, d_model: 768, heads: 12}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
