import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "experiments"))

from synthetic_task import SyntheticTask, run_synthetic  # noqa: E402


@pytest.mark.slow
def test_attention_policy_learns_the_synthetic_task_and_transfers_to_unseen_vocabularies(tmp_path):
    # A smaller run than experiments/synthetic_task.py (which reaches >= 99%); the bar here is lower.
    task = SyntheticTask(train_episodes=6000, val_episodes=200, unseen_episodes=200)
    result = run_synthetic(str(tmp_path / "run"), epochs=4, task=task, progress=False)
    assert result["val"]["step_accuracy"] >= 0.95
    assert result["unseen"]["step_accuracy"] >= 0.95  # 9 to 16 options, more than any training episode
