"""The config tree's machinery (jaxnav.settings): dotted names, aliases, files, generated flags, and
errors that name a field from wherever it was set."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

import pytest
import yaml

from jaxnav.demo import DemoConfig
from jaxnav.policy import PolicyConfig
from jaxnav.settings import (
    CONFIGS,
    ConfigError,
    UnknownFields,
    add_flags,
    build,
    flag_names,
    given,
    leaves,
    load_settings,
    to_dict,
)
from jaxnav.train.config import RunConfig
from jaxnav.train.loop import TrainConfig


def _parse(argv: list[str]) -> RunConfig:
    parser = argparse.ArgumentParser()
    made = add_flags(parser, RunConfig)
    return build(RunConfig, given(parser.parse_args(argv), made))


def test_dotted_paths_and_short_names_set_the_same_field():
    a = build(RunConfig, {"data": ("d",), "policy.n_layers": 6, "train.optimizer.schedule.peak_lr": 1e-3})
    b = RunConfig.of(data="d", layers=6, lr=1e-3)
    assert a == b and a.policy.n_layers == 6 and a.train.optimizer.schedule.peak_lr == 1e-3
    # the rest of each section keeps the tree's defaults, not the section class's own
    assert a.policy.d_model == RunConfig.policy.d_model != PolicyConfig.d_model
    assert a.train.batch_size == RunConfig.train.batch_size != TrainConfig.batch_size


def test_an_error_in_a_section_names_the_field_from_the_root():
    with pytest.raises(ConfigError) as caught:
        RunConfig.of(data="d", **{"policy.d_model": 30, "policy.n_heads": 4})
    e = caught.value
    assert e.fields == ("policy.d_model", "policy.n_heads")
    assert str(e) == "RunConfig.policy.d_model 30 is not divisible by RunConfig.policy.n_heads 4"
    assert e.render(flag_names(RunConfig)) == (
        "--d-model (policy.d_model) 30 is not divisible by --heads (policy.n_heads) 4"
    )
    with pytest.raises(ConfigError, match=r"^PolicyConfig.n_layers must be a positive integer"):
        PolicyConfig(n_layers=0)  # built directly, the section names itself
    with pytest.raises(UnknownFields) as unknown:
        build(RunConfig, {"data": ("d",), "policy.layers": 2, "train.optimizer.nope": 1, "typo": 0})
    assert unknown.value.names == ["policy.layers", "train.optimizer.nope", "typo"]


def test_every_leaf_is_one_flag_with_its_comment_as_help():
    parser = argparse.ArgumentParser()
    made = add_flags(parser, RunConfig)
    paths = [leaf.path for leaf in made]
    assert len(paths) == len(set(paths))
    everything = {leaf.path for leaf in leaves(RunConfig)}
    # only what a command line cannot type is left to files: the optimizer's (prefix, lr) pairs
    assert everything - set(paths) == {"train.optimizer.group_lr"}
    actions = {a.dest: a for a in parser._actions}
    assert "--policy.n_layers" in actions["policy.n_layers"].option_strings
    assert "--layers" in actions["policy.n_layers"].option_strings
    assert actions["policy.n_layers"].help.startswith("GPT blocks (default 3)")
    assert actions["val_fraction"].help.startswith("of each dataset's episodes, held out for validation")
    assert actions["policy.head"].choices == ("attention", "cosine", "fixed")


def test_flags_parse_as_the_python_api_builds():
    cfg = _parse(["--data", "a,b", "--out", "r", "--policy.n_layers", "5", "--heads", "2", "--d-model", "32",
                  "--no-standardize", "--finetune", "--train.step_buckets", "4,16", "--lr", "0.01"])  # fmt: skip
    assert cfg == RunConfig.of(
        data=("a", "b"), out="r", layers=5, heads=2, d_model=32, standardize=False, finetune=True,
        lr=0.01, **{"train.step_buckets": (4, 16)},
    )  # fmt: skip
    assert _parse(["--data", "a"]) == RunConfig(data=("a",))  # nothing given: the defaults


def test_nested_dotted_and_short_name_files_agree(tmp_path):
    nested = {"data": ["d"], "policy": {"n_layers": 2}, "train": {"optimizer": {"schedule": {"warmup": 2}}}}
    dotted = {"data": ["d"], "policy.n_layers": 2, "train.optimizer.schedule.warmup": 2}
    short = {"data": ["d"], "layers": 2, "warmup": 2}  # a config file written before the tree
    built = []
    for i, doc in enumerate((nested, dotted, short)):
        path = tmp_path / f"c{i}.yaml"
        path.write_text(yaml.safe_dump(doc))
        built.append(RunConfig.from_file(str(path)))
    assert built[0] == built[1] == built[2] == RunConfig.of(data="d", layers=2, warmup=2)
    json_path = tmp_path / "c.json"
    json_path.write_text(json.dumps(to_dict(built[0])))  # the whole tree written out reads back the same
    assert RunConfig.from_file(str(json_path)) == built[0]


def test_every_shipped_config_loads():
    names = sorted(f for f in os.listdir(CONFIGS) if f.endswith(".yaml"))
    assert {"demo.yaml", "demo_quick.yaml"} <= set(names)
    demo, quick = DemoConfig.load(), DemoConfig.load(quick=True)
    assert demo.train_episodes.keys() == quick.train_episodes.keys()
    assert sum(quick.train_episodes.values()) < sum(demo.train_episodes.values())
    assert demo.run_config("d").train.epochs == load_settings(os.path.join(CONFIGS, "demo.yaml"))["run.epochs"]
    assert DemoConfig.load(quick=True, encoder="random:vilt-small").encoder == "random:vilt-small"
    with pytest.raises(ConfigError, match="workers"):
        DemoConfig.load(workers=0)
    with pytest.raises(ConfigError, match="RunConfig.policy.n_layers"):
        dataclasses.replace(demo, run={"layers": 0})
