"""Checkpoints as Hugging Face writes them, beyond a random default model: legacy config keys, optional
parameters, list sizes, hub repos with two weight formats, partial processor files, ignored heads, and
loading one tensor at a time."""

import json
import logging
import os
import sys
import tracemalloc
import types

import jax
import numpy as np
import pytest

torch = pytest.importorskip("torch")  # the [hf] extra; the suite installs it

from hf_fixtures import images, randomize, save_vilt, tiny_flava_config  # noqa: E402
from safetensors.numpy import load_file  # noqa: E402

from jaxnav.encoders import CheckpointError, load_encoder  # noqa: E402
from jaxnav.encoders.checkpoint import TensorStore, hub_download_patterns, params_from_state_dict  # noqa: E402
from jaxnav.encoders.encoder import KINDS, init_params  # noqa: E402

TEXTS = ["go to the fridge", "turn left"]


def flava_parity(folder, model, height, width):
    enc = load_encoder(str(folder))
    rng = np.random.default_rng(0)
    inputs = {"input_ids": rng.integers(5, 20, size=(2, 6)), "pixel_values": rng.normal(size=(2, 3, height, width))}
    inputs["pixel_values"] = inputs["pixel_values"].astype(np.float32)
    with torch.no_grad():
        ref = model(**{k: torch.from_numpy(v) for k, v in inputs.items()})
    np.testing.assert_allclose(
        np.asarray(enc.forward(**inputs).multimodal_embeddings), ref.multimodal_embeddings.numpy(), atol=1e-5
    )
    return enc


def save_hf_flava(folder, **overrides):
    from transformers import FlavaModel

    torch.manual_seed(0)
    model = randomize(FlavaModel(tiny_flava_config(**overrides)), seed=0).eval()
    model.save_pretrained(folder)
    return model


@pytest.mark.slow
def test_flava_legacy_config_dicts_take_precedence_as_in_transformers(tmp_path):
    from transformers import FlavaConfig

    model = save_hf_flava(tmp_path)
    path = tmp_path / "config.json"
    cfg = json.loads(path.read_text())
    cfg["text_config_dict"] = dict(cfg["text_config"])
    cfg["text_config"]["num_hidden_layers"] = 5  # stale: HF reads the _dict's 2
    cfg["image_config_dict"] = {"num_hidden_layers": 2}
    cfg["image_config"]["num_hidden_layers"] = 7
    path.write_text(json.dumps(cfg))
    hf = FlavaConfig.from_pretrained(str(tmp_path))
    assert hf.text_config.num_hidden_layers == hf.image_config.num_hidden_layers == 2
    enc = flava_parity(tmp_path, model, 64, 64)
    assert enc.config.text.num_hidden_layers == enc.config.image.num_hidden_layers == 2


@pytest.mark.slow
def test_flava_without_a_mask_token_and_with_a_list_image_size(tmp_path):
    tower = dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64)
    image = dict(tower, image_size=[64, 96], patch_size=16, mask_token=False)
    model = save_hf_flava(tmp_path, image_config=image)
    assert "image_model.embeddings.mask_token" not in model.state_dict()
    enc = flava_parity(tmp_path, model, 64, 96)
    assert "mask_token" not in enc.params["image_model"]["embeddings"]
    with pytest.raises(ValueError, match="not square"):  # other sizes would need a non-square resize
        enc.forward(input_ids=np.ones((1, 3), np.int64), pixel_values=np.zeros((1, 3, 96, 96), np.float32))


def test_vilt_with_a_list_image_size(tmp_path):
    save_vilt(tmp_path / "int")
    cfg = json.loads((tmp_path / "int" / "config.json").read_text())
    save_vilt(tmp_path / "list")
    (tmp_path / "list" / "config.json").write_text(json.dumps({**cfg, "image_size": [96, 96]}))
    a, b = load_encoder(str(tmp_path / "int")), load_encoder(str(tmp_path / "list"))
    assert a.config == b.config
    (tmp_path / "list" / "config.json").write_text(json.dumps({**cfg, "image_size": [96, 128]}))
    with pytest.raises(ValueError, match="image_size \\[96, 128\\] is not square"):
        load_encoder(str(tmp_path / "list"))


def test_a_hub_repo_with_both_formats_downloads_only_safetensors(tmp_path, monkeypatch):
    save_vilt(tmp_path / "repo")
    calls = []

    def snapshot_download(repo_id, allow_patterns):
        calls.append(allow_patterns)
        return str(tmp_path / "repo")

    files = ["config.json", "model.safetensors", "pytorch_model.bin", "tokenizer.json", "processor_config.json"]
    hub = types.SimpleNamespace(list_repo_files=lambda repo_id: files, snapshot_download=snapshot_download)
    monkeypatch.setitem(sys.modules, "huggingface_hub", hub)
    assert load_encoder("someone/vilt").kind == "vilt"
    assert "*.safetensors" in calls[0] and "*.bin" not in calls[0]
    assert hub_download_patterns(["config.json", "pytorch_model.bin"])[-1] == "*.bin"
    hub.list_repo_files = lambda repo_id: (_ for _ in ()).throw(OSError("offline"))
    with pytest.raises(FileNotFoundError, match="could not be fetched: offline"):
        load_encoder("someone/vilt")


@pytest.mark.slow
def test_a_tokenizer_without_an_image_processor(tmp_path, caplog):
    save_vilt(tmp_path)
    os.remove(tmp_path / "processor_config.json")
    with caplog.at_level(logging.WARNING, logger="jaxnav.encoders"):
        enc = load_encoder(str(tmp_path))
    assert enc.processor is None
    assert "no image processor (preprocessor_config.json / processor_config.json)" in caplog.text
    with pytest.raises(FileNotFoundError, match="no image processor"):
        load_encoder(str(tmp_path), require_processor=True)
    inputs = {"input_ids": np.array([[2, 5, 3]]), "pixel_values": np.zeros((1, 3, 96, 96), np.float32)}
    assert enc.forward(**inputs).pooler_output.shape == (1, 32)  # the model still runs on model inputs


def test_ignored_task_head_keys_are_listed_in_a_warning(tmp_path, caplog):
    model = save_vilt(tmp_path, head="vqa", processor=False)
    heads = [k for k in model.state_dict() if not k.startswith("vilt.")]
    with caplog.at_level(logging.WARNING, logger="jaxnav.encoders"):
        load_encoder(str(tmp_path))
    assert f"{len(heads)} checkpoint keys are not part of vilt" in caplog.text
    assert all(repr(k) in caplog.text for k in heads)


@pytest.mark.parametrize("safe", [True, False])
def test_loading_holds_the_parameters_once(tmp_path, safe):
    save_vilt(tmp_path, safe=safe, processor=False, hidden_size=64, intermediate_size=256)
    config = KINDS["vilt"].config_from_hf(json.loads((tmp_path / "config.json").read_text()))
    abstract = jax.eval_shape(lambda: init_params("vilt", config))
    sizes = [4 * x.size for x in jax.tree.leaves(abstract)]
    tracemalloc.start()
    params = params_from_state_dict(TensorStore(str(tmp_path)), abstract, KINDS["vilt"].ignore)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    if safe:  # the whole state dict alone is 1x the parameters (torch's .bin tensors are not traced here)
        assert peak < 0.75 * sum(sizes), (peak, sum(sizes))
    reference = load_file(tmp_path / "model.safetensors") if safe else torch.load(tmp_path / "pytorch_model.bin")
    np.testing.assert_array_equal(
        np.asarray(params["pooler"]["dense"]["kernel"]), np.asarray(reference["pooler.dense.weight"]).T
    )


@pytest.mark.slow
def test_images_keep_their_outputs_through_the_bucket(tmp_path):
    save_vilt(tmp_path)
    enc = load_encoder(str(tmp_path))
    a = enc.embed(images(sizes=((96, 96), (96, 160))), TEXTS)
    b = enc.forward(**enc.preprocess(images(sizes=((96, 96), (96, 160))), TEXTS, image_bucket=0)).pooler_output
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6)


def test_half_precision_and_damaged_safetensors(tmp_path):
    model = save_vilt(tmp_path, processor=False)
    model.to(torch.bfloat16).save_pretrained(tmp_path)  # as a hub repo may store it
    enc = load_encoder(str(tmp_path))
    expected = model.pooler.dense.weight.detach().float().numpy()
    np.testing.assert_array_equal(np.asarray(enc.params["pooler"]["dense"]["kernel"]), expected.T)
    path = tmp_path / "model.safetensors"
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(CheckpointError, match="truncated"):
        load_encoder(str(tmp_path))
    path.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not json at all!")
    with pytest.raises(CheckpointError, match="header is not JSON"):
        load_encoder(str(tmp_path))
