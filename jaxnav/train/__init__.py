"""Functional training: pure jitted steps, the paper's LR schedule, orbax checkpoints, the epoch loop."""

from jaxnav.train.checkpoint import Checkpointer, load_policy
from jaxnav.train.loop import FitResult, TrainConfig, fit
from jaxnav.train.optim import OptimizerConfig, make_optimizer
from jaxnav.train.schedule import ScheduleConfig, lr_schedule
from jaxnav.train.steps import TrainState, eval_step, init_params, loss_and_metrics, summarize, train_step

__all__ = [
    "Checkpointer",
    "FitResult",
    "OptimizerConfig",
    "ScheduleConfig",
    "TrainConfig",
    "TrainState",
    "eval_step",
    "fit",
    "init_params",
    "load_policy",
    "loss_and_metrics",
    "lr_schedule",
    "make_optimizer",
    "summarize",
    "train_step",
]
