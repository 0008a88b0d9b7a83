# experiments/name_retrieval.py: held-out place names found in the frozen tokens by a linear map.
# pretrain: PretrainConfig settings of the in-domain arm (over `jaxnav encoder pretrain`'s defaults); leave
# it out for no such arm. Sizes other than tiny pin the pretraining settings their results were measured with.
quick:
  about: office-real, vilt-small, random and in-domain (dynamic_vocabulary's anchored arm), 300 episodes (minutes on 2 cores)
  encoder: "random:vilt-small"
  episodes: 300
  frames: 6
  ridge: 10.0
  pretrain: {steps: 200, objectives: [mlm, itm, pooled_text, anchor], lr: 1.0e-3}
tiny:
  about: seconds-long, for the test suite
  encoder: "random:vilt-tiny"
  episodes: 4
  frames: 2
  ridge: 10.0
  pretrain: {steps: 3, batch_size: 4, warmup: 1}
