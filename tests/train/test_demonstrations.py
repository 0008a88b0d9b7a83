import json

import pytest

from jaxnav.train.demonstrations import DemoTrainConfig


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
def test_a_config_file_then_the_command_line(tmp_path, suffix):
    """`jaxnav train --config F`: the file's fields, the command line's on top, one dataset as a string."""
    path = tmp_path / f"train{suffix}"
    fields = {"data": "data/real", "epochs": 7, "head": "cosine"}
    path.write_text(json.dumps(fields) if suffix == ".json" else "data: data/real\nepochs: 7\nhead: cosine\n")
    cfg = DemoTrainConfig.from_file(str(path), epochs=9)
    assert cfg.data == ("data/real",) and cfg.epochs == 9 and cfg.head == "cosine"
    assert cfg.layers == DemoTrainConfig(data=("d",)).layers  # absent fields keep their defaults
    empty = tmp_path / f"empty{suffix}"
    empty.write_text("{}" if suffix == ".json" else "")
    assert DemoTrainConfig.from_file(str(empty), data=("d",)) == DemoTrainConfig(data=("d",))
    with pytest.raises(ValueError, match="names no dataset"):
        DemoTrainConfig.from_file(str(empty))
    path.write_text(json.dumps({"epoch": 3}) if suffix == ".json" else "epoch: 3\n")
    with pytest.raises(ValueError, match=r"unknown fields \['epoch'\]"):
        DemoTrainConfig.from_file(str(path))
