"""experiments/gpu_check.py's parts that need no accelerator and no compile (its dry run: test_tables)."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "experiments"))

from gpu_check import fresh_run_folders  # noqa: E402


def test_a_rerun_with_the_same_work_folder_gets_run_folders_no_run_has_used(tmp_path):
    work = str(tmp_path / "work")
    first = fresh_run_folders(work)
    for out in first:  # what the first check's training leaves there
        os.makedirs(out)
        open(os.path.join(out, "config.yaml"), "w").close()
    second = fresh_run_folders(work)
    assert len(set(first + second)) == 4
    assert all(os.path.dirname(p).startswith(work) and not os.path.exists(p) for p in second)
