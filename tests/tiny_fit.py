"""The tiny policy, training config and synthetic episodes the training and tracking tests fit on."""

from jaxnav.data import synthetic_episodes
from jaxnav.policy import PolicyConfig
from jaxnav.train import OptimizerConfig, ScheduleConfig, TrainConfig

POLICY = PolicyConfig(d_model=32, n_layers=1, n_heads=4, max_steps=8)
TRAIN = TrainConfig(
    batch_size=8,
    epochs=3,
    optimizer=OptimizerConfig(schedule=ScheduleConfig(peak_lr=3e-3, warmup=1, cosine=3)),
    checkpoint_every=4,
    keep_checkpoints=2,
    step_buckets=(8,),
    option_buckets=(8,),
    progress=False,
    seed=3,
)


def episodes(n, seed):
    """n synthetic token episodes (16-d tokens, 2-6 options, 1-4 targets) drawn from seed."""
    return synthetic_episodes(n, seed, dim=16, options=(2, 6), targets=(1, 4))
