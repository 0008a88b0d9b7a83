"""Evaluation: teacher-forced metrics on token episodes, and closed-loop runs in the simulator.

metrics = evaluate_policy(policy, variables, episodes)                    # step / episode accuracy
report = evaluate_closed_loop(EvalConfig(run="runs/real", scene="office-real"))  # policy / random / expert
"""

from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop
from jaxnav.train.teacher_forced import evaluate, evaluate_policy

__all__ = ["EvalConfig", "evaluate", "evaluate_closed_loop", "evaluate_policy"]
