# experiments/finetune_vs_frozen.py: the encoder fine-tuned with the policy against frozen, bf16 against fp32.
# run: RunConfig settings of every arm's run (short names or dotted paths); each arm adds its own.
# pretrain: PretrainConfig settings of the in-domain arms (over `jaxnav encoder pretrain`'s defaults); leave
# it out for no such arms.
# Sizes other than tiny pin the pretraining settings their recorded results were measured with.
default:
  about: office-real, 150 episodes (about 25 minutes on 2 cores)
  encoder: "random:vilt-tiny"
  episodes: 150
  eval_episodes: 40
  run: {epochs: 120, encoder_lr: 3.0e-4}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
quick:
  about: a smoke-test size (a few minutes)
  encoder: "random:vilt-tiny"
  episodes: 12
  eval_episodes: 6
  run: {epochs: 6, encoder_lr: 3.0e-4}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
