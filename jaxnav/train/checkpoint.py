"""orbax checkpoints of a run: the newest k every N steps under last/, the best validation loss under best/.

Each checkpoint holds the parameters, the optimizer state and a JSON item with the step and the
configs, so `load_policy(run_dir)` rebuilds a policy without being told its config. orbax writes each
checkpoint to a temporary folder and renames it, so a killed run never leaves a half-written one.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from typing import Any

import jax
import orbax.checkpoint as ocp

from jaxnav.errors import ArgumentError, FileError, ResumeError, one_line
from jaxnav.policy import Policy, PolicyConfig

DAMAGED = "damaged"  # run_dir/damaged/last-<step>: checkpoints a resume could not read, kept for a look


def _manager(directory: str, **options) -> ocp.CheckpointManager:
    return ocp.CheckpointManager(
        os.path.abspath(directory),
        options=ocp.CheckpointManagerOptions(enable_async_checkpointing=False, **options),
    )


class Checkpointer:
    """Saves a TrainState plus a JSON `meta` dict; restores it to resume."""

    def __init__(self, run_dir: str, every_steps: int = 1000, keep: int = 3):
        self.run_dir = run_dir
        self.every_steps = every_steps
        self.last = _manager(os.path.join(run_dir, "last"), max_to_keep=keep)
        self._last_saved = self.last.latest_step()
        self.best = _manager(
            os.path.join(run_dir, "best"), max_to_keep=1, best_fn=lambda m: m["val_loss"], best_mode="min"
        )
        kept = self.best.best_step()
        metrics = self.best.metrics(kept) if kept is not None else None
        self._best_loss = float(metrics["val_loss"]) if metrics else None  # of what best/ holds (a resume's too)

    @staticmethod
    def _args(state, meta: dict[str, Any], step: int) -> ocp.args.Composite:
        items = dict(
            params=ocp.args.StandardSave(state.params),
            opt_state=ocp.args.StandardSave(state.opt_state),
            meta=ocp.args.JsonSave({**meta, "step": step}),
        )
        if state.model_state is not None:
            items["model_state"] = ocp.args.StandardSave(state.model_state)
        return ocp.args.Composite(**items)

    def due(self, step: int) -> bool:
        return step % self.every_steps == 0

    def save(self, state, meta: dict[str, Any], step: int, force: bool = False) -> bool:
        """Save under last/ when `step` (the host's count, so no device sync) is due, or when forced."""
        if self._last_saved == step or not (force or self.due(step)):
            return False
        self._last_saved = step
        return self.last.save(step, args=self._args(state, meta, step), force=True)

    def save_best(self, state, meta: dict[str, Any], val_loss: float, step: int) -> bool:
        """Offer a checkpoint to best/, which keeps only the lowest val_loss (the newer of equals, as
        orbax's best-N rule keeps). One that would be dropped at once is not written."""
        val_loss, held = float(val_loss), self._best_loss
        if held is not None and not math.isnan(held) and not val_loss <= held:  # a NaN loss only fills an empty best/
            return False
        self._best_loss = val_loss
        return self.best.save(step, args=self._args(state, meta, step), metrics={"val_loss": val_loss})

    def latest_step(self) -> int | None:
        return self.last.latest_step()

    def restore(self, state, step: int | None = None):
        """(state, meta) of the newest intact checkpoint under last/ (or of `step`): params, optimizer
        state and step restored into a state of the same structure.

        A checkpoint that cannot be read (an empty step folder, a cut file, a missing item) is moved to
        run_dir/damaged/ with a warning naming it and why, and the next older one is tried; when none is
        intact the resume is refused (ResumeError) with each one's reason."""
        if step is not None:
            return self._restore(state, step)
        steps = sorted(self.last.all_steps(), reverse=True)
        if not steps:
            raise FileNotFoundError(f"no checkpoint under {self.run_dir}/last to resume from")
        damaged = []
        for candidate in steps:
            try:
                restored = self._restore(state, candidate)
            except Exception as e:  # orbax raises KeyError, ValueError or a bare Exception for a damaged one
                damaged.append((candidate, one_line(e)[:200]))
                continue
            if damaged:
                self._set_aside([s for s, _ in damaged])
                why = "; ".join(f"last/{s}: {reason}" for s, reason in damaged)
                warnings.warn(
                    f"{self.run_dir}: resuming from last/{candidate}; unreadable checkpoints moved to "
                    f"{DAMAGED}/ ({why})",
                    stacklevel=2,
                )
            return restored
        why = "; ".join(f"last/{s}: {reason}" for s, reason in damaged)
        raise ResumeError(f"cannot resume {self.run_dir}: no checkpoint under last/ is intact ({why})")

    def _set_aside(self, steps: list[int]) -> None:
        """Move unreadable step folders out of last/ (orbax would list them, and refuse to save over
        them), then let the manager read the folder again."""
        if jax.process_index() == 0:
            folder = os.path.join(self.run_dir, DAMAGED)
            os.makedirs(folder, exist_ok=True)
            for step in steps:
                target = os.path.join(folder, f"last-{step}")
                while os.path.exists(target):  # set aside before, at the same step
                    target += "+"
                os.rename(os.path.join(self.run_dir, "last", str(step)), target)
        self.last.reload()
        self._last_saved = self.last.latest_step()

    def _restore(self, state, step: int):
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, state)
        items = dict(
            params=ocp.args.StandardRestore(abstract.params),
            opt_state=ocp.args.StandardRestore(abstract.opt_state),
            meta=ocp.args.JsonRestore(),
        )
        if state.model_state is not None:
            items["model_state"] = ocp.args.StandardRestore(abstract.model_state)
        out = self.last.restore(step, args=ocp.args.Composite(**items))
        restored = state.replace(params=out.params, opt_state=out.opt_state, step=out.meta["step"])
        if state.model_state is not None:
            restored = restored.replace(model_state=out.model_state)
        return restored, out.meta

    def close(self) -> None:
        self.last.wait_until_finished()
        self.best.wait_until_finished()
        self.last.close()
        self.best.close()


def checkpoint_steps(folder: str) -> list[int]:
    """The steps of the finished checkpoints in `folder` (last/ or best/), ascending: orbax writes each
    under a temporary name and renames it to its step, so they are the step-named folders."""
    return sorted(int(name) for name in os.listdir(folder) if name.isdigit()) if os.path.isdir(folder) else []


def stored_run_record(run_dir: str) -> tuple[dict[str, Any], str] | None:
    """(record, where) of what a run folder was trained with: the configs and data stored inside its
    newest checkpoint with a readable record (config.json beside them can be edited or deleted), else
    config.json; None when neither exists. Reads files only (no orbax manager: with several hosts, one
    would join a barrier the others may never reach)."""
    last = os.path.join(run_dir, "last")
    for step in reversed(checkpoint_steps(last)):
        path = os.path.join(last, str(step), "meta", "metadata")
        try:
            with open(path) as f:
                record = json.load(f)
        except (OSError, ValueError):
            continue
        return {k: v for k, v in record.items() if k not in ("step", "epoch_sums")}, path
    path = os.path.join(run_dir, "config.json")
    if os.path.isfile(path):
        with open(path) as f:
            return json.load(f), path
    return None


def load_run_meta(run_dir: str) -> dict[str, Any]:
    """What a run was trained on (fit's run_meta: encoder, data, token statistics), from its config.json."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{run_dir} holds no config.json: not a training run")
    with open(path) as f:
        return json.load(f).get("run", {})


def run_scene(run_dir: str | None, scene: str | None = None) -> str:
    """The scene a command works in: `scene` when named, else the one the run trained on (office-real
    without a run); an ArgumentError naming --scene when the run's data came from several."""
    if scene is None and run_dir is not None:
        scenes = sorted({d["scene"] for d in load_run_meta(run_dir).get("data", []) if "scene" in d})
        if len(scenes) > 1:
            raise ArgumentError(f"--scene: {run_dir} trained on several scenes ({', '.join(scenes)}); name one")
        scene = scenes[0] if scenes else None
    return scene or "office-real"


def _restore_params(run_dir: str, which: str, step: int | None) -> tuple[Any, dict]:
    """(params, meta) of a checkpoint, read straight from its folder (a read-only orbax manager would
    print three warnings a load)."""
    if which not in ("best", "last"):
        raise ArgumentError(f"--which must be 'best' or 'last', got {which!r}")
    directory = os.path.join(run_dir, which)
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"no {which}/ checkpoints in {run_dir}")
    steps = checkpoint_steps(directory)
    if step is None:
        if not steps:
            raise FileNotFoundError(f"{directory} holds no checkpoint")
        step = steps[-1]
    folder = os.path.join(os.path.abspath(directory), str(step))  # orbax takes absolute paths only
    try:
        with open(os.path.join(folder, "meta", "metadata")) as f:
            meta = json.load(f)
        with ocp.StandardCheckpointer() as checkpointer:
            params = checkpointer.restore(os.path.join(folder, "params"))
    except Exception as e:  # orbax raises ValueError, KeyError or a bare Exception for a damaged one
        raise FileError(f"{folder}: not a readable checkpoint ({one_line(e)[:200]})") from e
    return params, meta


def load_run(run_dir: str, which: str = "best", step: int | None = None) -> tuple[Policy, dict, dict, Any]:
    """(policy, variables, meta, encoder params) from one restore of a run folder; the encoder params
    are those a fine-tuned run trained, None for a run on frozen tokens."""
    params, meta = _restore_params(run_dir, which, step)
    encoder = None
    if meta.get("run", {}).get("finetuned"):
        params, encoder = params["policy"], params["encoder"]
    return Policy(PolicyConfig.from_dict(meta["policy_config"])), {"params": params}, meta, encoder


def load_policy(run_dir: str, which: str = "best", step: int | None = None) -> tuple[Policy, dict, dict]:
    """(policy, variables, meta) from a run folder; `which` is 'best' or 'last'. Of a fine-tuned run,
    the policy's part (`load_run` gives the encoder's too)."""
    return load_run(run_dir, which, step)[:3]


def load_encoder_params(run_dir: str, which: str = "best", step: int | None = None) -> Any:
    """The encoder parameters a fine-tuned run trained (None for a run on frozen tokens)."""
    return load_run(run_dir, which, step)[3]
