# experiments/token_probe.py: how much of the prompt a random encoder's token holds, per recipe.
# variants: the recipes probed (null: every one of VARIANTS); loop: the closed-loop arm (--closed-loop),
# policies trained with the CLI's defaults but `run` on `train_episodes` (0: the probe's collection).
tiny:
  about: vilt-tiny, one seed, 4 episodes (the suite's size)
  presets: [vilt-tiny]
  seeds: [0]
  episodes: 4
  probe_images: 8
  variants: ["words, unit tables, patch as a table (the old default)", "chars, unit tables, fan_in patch x0.5"]
  loop:
    variants: ["chars, unit tables, fan_in patch x0.5"]
    seeds: [0]
    train_episodes: 0
    eval_episodes: 1
    run: {d_model: 32, layers: 1, heads: 2, epochs: 6}
quick:
  about: vilt-small and flava-small, 3 seeds, 40 episodes (about 10 minutes; --closed-loop adds hours)
  presets: [vilt-small, flava-small]
  seeds: [0, 1, 2]
  episodes: 40
  probe_images: 16
  variants: null
  loop:
    variants: ["words, unit tables, patch as a table (the old default)", "chars, unit tables, fan_in patch",
               "chars, unit tables, fan_in patch x0.5"]
    seeds: [0, 1]
    train_episodes: 150
    eval_episodes: 30
    run: {}
