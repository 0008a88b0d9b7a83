"""Functional training: pure jitted steps, the paper's LR schedule, orbax checkpoints, the epoch loop."""

from jaxnav.train.checkpoint import Checkpointer, load_policy, load_run_meta
from jaxnav.train.demonstrations import DemoTrainConfig, train_on_demonstrations
from jaxnav.train.loop import FitResult, TrainConfig, fit
from jaxnav.train.optim import OptimizerConfig, make_optimizer
from jaxnav.train.schedule import ScheduleConfig, lr_schedule
from jaxnav.train.steps import TrainState, eval_step, init_params, loss_and_metrics, summarize, train_step

__all__ = [
    "Checkpointer",
    "DemoTrainConfig",
    "FitResult",
    "OptimizerConfig",
    "ScheduleConfig",
    "TrainConfig",
    "TrainState",
    "eval_step",
    "fit",
    "init_params",
    "load_policy",
    "load_run_meta",
    "loss_and_metrics",
    "lr_schedule",
    "make_optimizer",
    "summarize",
    "train_on_demonstrations",
    "train_step",
]
