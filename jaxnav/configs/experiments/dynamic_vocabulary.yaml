# experiments/dynamic_vocabulary.py: change the vocabulary after training and drive, no retraining.
# run: RunConfig settings of every head's run (short names or dotted paths); each head adds its own.
# pretrain: PretrainConfig settings of the in-domain arm (over `jaxnav encoder pretrain`'s defaults); leave
# it out for no such arm. variants: the variants driven (leave it out for every one). renamed: {copies,
# episodes}: renamed copies of the scene collected and trained on beside the office-real demonstrations;
# reworded: {copies, episodes}: the same with the names kept and the sentences reworded.
# Sizes other than tiny pin the pretraining settings their recorded results were measured with.
quick:
  about: office-real, vilt-small tokens, 300 episodes (about 20 minutes on 2 cores)
  encoder: "random:vilt-small"
  episodes: 300
  eval_episodes: 30
  run: {epochs: 120, d_model: 128, layers: 3}
  pretrain: {steps: 300, objectives: [mlm, itm, pooled_text], lr: 3.0e-4}
anchored:
  about: the quick size, its in-domain arm pretrained with `jaxnav encoder pretrain`'s defaults (about 30 minutes on 2 cores)
  encoder: "random:vilt-small"
  episodes: 300
  eval_episodes: 30
  run: {epochs: 120, d_model: 128, layers: 3}
  pretrain: {steps: 200, objectives: [mlm, itm, pooled_text, anchor], lr: 1.0e-3}
renamed:
  about: the anchored size, every head also trained on 8 renamed copies of the scene (40 episodes each), half the epochs (about 40 minutes on 2 cores)
  encoder: "random:vilt-small"
  episodes: 300
  eval_episodes: 30
  run: {epochs: 60, d_model: 128, layers: 3}
  pretrain: {steps: 200, objectives: [mlm, itm, pooled_text, anchor], lr: 1.0e-3}
  variants: [base, new waypoint, shuffled, paraphrased]
  renamed: {copies: 8, episodes: 40}
renamed-16:
  about: the renamed size's random arm alone, on 16 renamed copies (about 30 minutes on 2 cores)
  encoder: "random:vilt-small"
  episodes: 300
  eval_episodes: 30
  run: {epochs: 60, d_model: 128, layers: 3}
  variants: [base, new waypoint, shuffled, paraphrased]
  renamed: {copies: 16, episodes: 40}
reworded:
  about: the renamed size with reworded copies instead (names kept, 8 copies x 40 episodes, every task), both arms (about 30 minutes on 2 cores)
  encoder: "random:vilt-small"
  episodes: 300
  eval_episodes: 30
  run: {epochs: 60, d_model: 128, layers: 3}
  pretrain: {steps: 200, objectives: [mlm, itm, pooled_text, anchor], lr: 1.0e-3}
  variants: [base, new waypoint, shuffled, paraphrased]
  reworded: {copies: 8, episodes: 40}
tiny:
  about: seconds-long, for the test suite
  encoder: "random:vilt-tiny"
  episodes: 6
  eval_episodes: 1
  run: {epochs: 6, d_model: 32, layers: 1}
  pretrain: {steps: 3, batch_size: 4, warmup: 1}
  variants: [base, new waypoint, removed waypoint, shuffled, paraphrased, distractors +3]
  renamed: {copies: 1, episodes: 2}  # one kind of copy: the other goes through the same collect_copies
