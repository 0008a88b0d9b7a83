"""Reading tracked runs back with the trackers' own formats: TensorBoard event files through tbparse
(tensorboard's reader), and an offline W&B run's .wandb log through W&B's own protobuf records."""

from __future__ import annotations

import glob
import json
import os
import struct

import pytest


def tensorboard_scalars(folder: str) -> dict[tuple[str, int], float]:
    """{(tag, step): value} of every scalar in folder's event files; a (tag, step) logged twice fails."""
    tbparse = pytest.importorskip("tbparse")
    df = tbparse.SummaryReader(folder).scalars
    pairs = list(zip(df["tag"], df["step"], strict=True))
    assert len(pairs) == len(set(pairs)), "a scalar was logged twice at one step"
    return {(t, int(s)): float(v) for t, s, v in zip(df["tag"], df["step"], df["value"], strict=True)}


def tensorboard_hparams(folder: str) -> dict[str, object]:
    tbparse = pytest.importorskip("tbparse")
    df = tbparse.SummaryReader(folder).hparams
    return dict(zip(df["tag"], df["value"], strict=True))


def wandb_records(run_folder: str) -> list:
    """The records of the one .wandb log under run_folder, parsed with wandb's protobuf schema.

    The log is LevelDB's log format as W&B writes it: a 7-byte file header, then 32 KiB blocks of
    records, each with a 7-byte header (crc32, length, type: 1 full, 2 first, 3 middle, 4 last)."""
    pb = pytest.importorskip("wandb.proto.wandb_internal_pb2")
    (path,) = glob.glob(os.path.join(run_folder, "run-*.wandb"))
    data = open(path, "rb").read()
    assert data[:4] == b":W&B"
    records, pos, part, block = [], 7, b"", 32768
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, n, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if n == 0 and kind == 0:
            break
        part += data[pos + 7 : pos + 7 + n]
        pos += 7 + n
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(part)
            records.append(record)
            part = b""
    return records


def wandb_history(run_folder: str) -> dict[int, dict[str, float]]:
    """{step: {key: value}} of the run's history rows (W&B's own _step, _runtime, ... left out)."""
    rows = {}
    for r in wandb_records(run_folder):
        if r.WhichOneof("record_type") == "history":
            items = {"/".join(i.nested_key) or i.key: json.loads(i.value_json) for i in r.history.item}
            rows[int(items["_step"])] = {k: v for k, v in items.items() if not k.startswith("_")}
    return rows


def wandb_config(run_folder: str) -> dict[str, object]:
    """The config the run was started with, as W&B stores it ({"value": ...} per key, unwrapped)."""
    for r in wandb_records(run_folder):
        if r.WhichOneof("record_type") == "run":
            config = {i.key: json.loads(i.value_json) for i in r.run.config.update}
            return {k: v["value"] if isinstance(v, dict) and "value" in v else v for k, v in config.items()}
    raise AssertionError(f"{run_folder}: no run record")


def wandb_summary(run_folder: str) -> dict[str, object]:
    out = {}
    for r in wandb_records(run_folder):
        if r.WhichOneof("record_type") == "summary":
            for i in r.summary.update:
                out["/".join(i.nested_key) or i.key] = json.loads(i.value_json)
    return out
