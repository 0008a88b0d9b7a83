"""Functional training: pure jitted steps, the paper's LR schedule, orbax checkpoints, the epoch loop,
fine-tuning the encoder with the policy, data parallelism and XLA's memory analysis of a step."""

from jaxnav.train.checkpoint import Checkpointer, load_encoder_params, load_policy, load_run, load_run_meta
from jaxnav.train.config import RunConfig
from jaxnav.train.demonstrations import RunResult, train_on_demonstrations, training_memory
from jaxnav.train.finetune import EncoderPolicy, FinetuneModel, finetune_model
from jaxnav.train.loop import FitResult, TrainConfig, fit
from jaxnav.train.memory import format_memory, step_memory
from jaxnav.train.optim import OptimizerConfig, make_optimizer
from jaxnav.train.schedule import ScheduleConfig, lr_schedule
from jaxnav.train.sharding import data_mesh, initialize_distributed
from jaxnav.train.steps import (
    TokenPolicy,
    TrainState,
    eval_step,
    init_params,
    loss_and_metrics,
    summarize,
    train_step,
)

__all__ = [
    "Checkpointer",
    "EncoderPolicy",
    "FinetuneModel",
    "FitResult",
    "OptimizerConfig",
    "RunConfig",
    "RunResult",
    "ScheduleConfig",
    "TokenPolicy",
    "TrainConfig",
    "TrainState",
    "data_mesh",
    "eval_step",
    "finetune_model",
    "fit",
    "format_memory",
    "init_params",
    "initialize_distributed",
    "load_encoder_params",
    "load_policy",
    "load_run",
    "load_run_meta",
    "loss_and_metrics",
    "lr_schedule",
    "make_optimizer",
    "step_memory",
    "summarize",
    "train_on_demonstrations",
    "train_step",
    "training_memory",
]
