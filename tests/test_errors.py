"""The one error path: bad values refused before any work, each an ArgumentError naming its flag."""

import math
import os

import pytest

from jaxnav.errors import ArgumentError, FileError, JaxnavError, exit_code, finite_number, one_line, positive_int
from jaxnav.settings import ConfigError, flag_names
from jaxnav.train.config import RunConfig


def test_the_hierarchy_and_what_the_command_exits_with():
    from jaxnav.data.episodes import DatasetError
    from jaxnav.encoders.pretrain import PretrainError
    from jaxnav.nav.grid import MapFileError
    from jaxnav.tracking import TrackingError
    from jaxnav.viz import ViewError

    for error in (DatasetError, MapFileError, PretrainError, TrackingError, ViewError):
        assert issubclass(error, JaxnavError) and issubclass(error, ValueError)
    assert issubclass(MapFileError, FileError) and issubclass(DatasetError, FileError)
    assert exit_code(TrackingError("x")) == 2 and exit_code(DatasetError("x")) == 1 and exit_code(OSError()) == 1
    assert one_line(ValueError("a\n  b\tc")) == "a b c" and one_line(KeyError()) == "KeyError"


@pytest.mark.parametrize(
    ("field", "value", "flag"),
    [
        ("lr", math.nan, "--lr"),
        ("lr", 0.0, "--lr"),
        ("lr", -1e-3, "--lr"),
        ("lr", math.inf, "--lr"),
        ("encoder_lr", math.nan, "--encoder-lr"),
        ("weight_decay", -0.1, "--weight-decay"),
        ("dropout", 1.0, "--dropout"),
        ("dropout", math.nan, "--dropout"),
        ("epochs", 0, "--epochs"),
        ("epochs", 2.5, "--epochs"),
        ("batch_size", 0, "--batch-size"),
        ("batch_size", True, "--batch-size"),
        ("layers", -1, "--layers"),
        ("heads", 0, "--heads"),
        ("d_model", 0, "--d-model"),
        ("max_steps", 0, "--max-steps"),
        ("checkpoint_every", 0, "--checkpoint-every"),
        ("grad_accum", 0, "--grad-accum"),
        ("max_train_steps", 0, "--max-train-steps"),
        ("devices", 0, "--devices"),
        ("max_episodes", 0, "--max-episodes"),
        ("warmup", -1, "--warmup"),
        ("reencode_options", -2, "--reencode-options"),
        ("seed", -1, "--seed"),
        ("dtype", "float16", "--dtype"),
        ("loss_average", "mean", "--loss-average"),
        ("val_fraction", 1.0, "--val-fraction"),
        ("val_fraction", math.nan, "--val-fraction"),
    ],
)
def test_every_training_number_out_of_range_names_its_flag(field, value, flag):
    """In Python the error names the field's path in the tree; `jaxnav train` renders the same error
    with the flag (the short name users type, then the path)."""
    with pytest.raises(ConfigError) as caught:
        RunConfig.of(data=("d",), **{field: value})
    path = RunConfig.ALIASES.get(field, field)
    assert str(caught.value).startswith(f"RunConfig.{path} "), str(caught.value)
    shown = caught.value.render(flag_names(RunConfig))
    assert shown.startswith(flag if "." not in path else f"{flag} ({path}) "), shown


def test_the_checks_themselves():
    assert positive_int("--n", 3) == 3 and finite_number("--x", 0.5, 0.0, 1.0) == 0.5
    for bad in (0, -3, 1.5, "2", None, False):
        with pytest.raises(ArgumentError, match="--n must be a positive integer"):
            positive_int("--n", bad)
    with pytest.raises(ArgumentError, match=r"--x must be a finite number in \[0.0, 1.0\], got nan"):
        finite_number("--x", math.nan, 0.0, 1.0)


def test_collect_export_and_reset_refuse_bad_values_before_any_work(tmp_path, virtual_dataset_folder):
    from jaxnav.data.episodes import collect
    from jaxnav.data.lerobot import export_lerobot
    from jaxnav.sim import make_env

    for episodes in (0, -3):
        with pytest.raises(ArgumentError, match="--episodes must be a positive integer"):
            collect("office-virtual", episodes, str(tmp_path / "empty"), progress=False)
    with pytest.raises(ArgumentError, match="--workers must be a positive integer"):
        collect("office-virtual", 2, str(tmp_path / "empty"), workers=0, progress=False)
    assert not os.path.exists(tmp_path / "empty")  # refused before the folder is made
    for fps in (0, -1):
        with pytest.raises(ArgumentError, match="--fps must be a positive integer"):
            export_lerobot(virtual_dataset_folder, str(tmp_path / "lerobot"), fps=fps)
    assert not os.path.exists(tmp_path / "lerobot")
    env = make_env("office-virtual")
    with pytest.raises(ArgumentError, match=r"reset\(options=\{'door_open': ...\}\) must be True or False, got 'no'"):
        env.reset(seed=0, options={"door_open": "no"})
    env.reset(seed=0, options={"door_open": False})
    assert "door" in env.hidden.present  # closed
    with pytest.raises(ArgumentError, match=r"\): office-virtual has no 'person' object"):
        env.reset(seed=0, options={"present": {"person": True}})
    env.reset(seed=0, options={"present": {"door": False, "pink_cone": True}})
    assert env.hidden.present == {"pink_cone"}


def test_eval_defaults_to_the_runs_scene_and_checks_its_report_path_first(tmp_path):
    import json

    from jaxnav.eval.closed_loop import eval_targets

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"run": {"data": [{"scene": "office-virtual"}]}}))
    assert eval_targets(str(run), None, None, "last") == (
        "office-virtual",
        str(run / "eval" / "office-virtual-last.json"),
    )
    assert eval_targets(str(run), "office-real", None, "best")[0] == "office-real"  # --scene wins
    assert eval_targets(None, None, None, "last") == ("office-real", None)  # no run: the default scene, no report
    with pytest.raises(ArgumentError, match=r"--out .* is a folder; name the report's file"):
        eval_targets(str(run), None, str(tmp_path), "last")
    blocked = tmp_path / "file"
    blocked.write_text("")
    with pytest.raises(ArgumentError, match="cannot make its folder"):
        eval_targets(str(run), None, str(blocked / "sub" / "eval.json"), "last")
    (run / "config.json").write_text(json.dumps({"run": {"data": [{"scene": "a"}, {"scene": "b"}]}}))
    with pytest.raises(ArgumentError, match=r"--scene: .* trained on several scenes \(a, b\); name one"):
        eval_targets(str(run), None, None, "last")
