"""Evaluation: teacher-forced metrics (closed-loop evaluation joins once the simulator exists)."""

from jaxnav.eval.teacher_forced import evaluate, evaluate_policy

__all__ = ["evaluate", "evaluate_policy"]
