# experiments/table2_sim_to_real.py: office-virtual then office-real, against office-real alone.
# run: RunConfig settings of every run (short names or dotted paths).
tiny:
  about: vilt-tiny, 4 + 4 episodes, a small policy (seconds; the test suite's size)
  encoder: "random:vilt-tiny"
  episodes: {office-real: 4, office-virtual: 4}
  eval_episodes: 1
  run: {epochs: 6, d_model: 32, layers: 1, heads: 2}
quick:
  about: vilt-small tokens, 150 real + 100 virtual episodes (about 6 minutes on 2 cores)
  encoder: "random:vilt-small"
  episodes: {office-real: 150, office-virtual: 100}
  eval_episodes: 40
  run: {epochs: 60, d_model: 128, layers: 3, heads: 4}
full:
  about: the paper's encoder (--encoder a folder where no hub is reachable), its 77 real episodes
  encoder: "dandelin/vilt-b32-mlm"
  episodes: {office-real: 77, office-virtual: 100}
  eval_episodes: 40
  run: {epochs: 120, d_model: 128, layers: 3, heads: 4}
