import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")  # the [hf] extra; the suite installs it

from hf_fixtures import TINY_VILT, default_size_text, images, randomize, save_vilt  # noqa: E402

from jaxnav.encoders import CheckpointError, load_encoder  # noqa: E402
from jaxnav.encoders.checkpoint import hf_state_dict_from_params  # noqa: E402

TEXTS = ["go to the fridge", "if there is a pink cone , turn left into the hall ."]


@pytest.fixture
def identity_multinomial(monkeypatch):
    """HF shuffles patches with torch.multinomial; the identity gives the raster order we compute."""
    monkeypatch.setattr(torch, "multinomial", lambda x, n, replacement=False: torch.arange(n))


def hf_outputs(model, inputs):
    with torch.no_grad():
        return model(**{k: torch.from_numpy(np.asarray(v)) for k, v in inputs.items()})


def assert_parity(enc, model, inputs, atol=1e-5):
    ref = hf_outputs(model, inputs)
    out = enc.forward(**inputs)
    assert out["last_hidden_state"].shape == tuple(ref.last_hidden_state.shape)
    t = inputs["input_ids"].shape[1]
    hidden, ref_hidden = np.asarray(out["last_hidden_state"]), ref.last_hidden_state.numpy()
    np.testing.assert_allclose(np.asarray(out["pooler_output"]), ref.pooler_output.numpy(), atol=atol, rtol=0)
    np.testing.assert_allclose(hidden[:, :t], ref_hidden[:, :t], atol=atol, rtol=0)  # text rows
    np.testing.assert_allclose(hidden[:, t:], ref_hidden[:, t:], atol=atol, rtol=0)  # image rows
    return out


@pytest.mark.slow
@pytest.mark.usefixtures("identity_multinomial")
def test_tiny_vilt_matches_transformers_on_mixed_sizes_and_padded_text(tmp_path):
    model = save_vilt(tmp_path)
    enc = load_encoder(str(tmp_path))
    assert enc.kind == "vilt" and enc.dim == 32
    hf_canvas = enc.preprocess(images(sizes=((300, 500), (200, 200))), TEXTS, image_bucket=0)
    assert hf_canvas["pixel_values"].shape[2:] == (96, 128)  # HF's processor pads to the batch's largest
    assert_parity(enc, model, hf_canvas)
    inputs = enc.preprocess(images(sizes=((300, 500), (200, 200))), TEXTS)
    assert inputs["attention_mask"].min() == 0  # padded text
    assert inputs["pixel_values"].shape[2:] == (128, 128)  # and further to the bucket: more padding, same outputs
    assert_parity(enc, model, inputs)
    # The pooled output is the same whatever order HF's shuffle would have picked.
    tokens = enc.embed(images(sizes=((300, 500), (200, 200))), TEXTS)
    np.testing.assert_allclose(np.asarray(tokens), hf_outputs(model, inputs).pooler_output.numpy(), atol=1e-5)
    cls = load_encoder(str(tmp_path), embedding="cls").embed(images(sizes=((300, 500), (200, 200))), TEXTS)
    np.testing.assert_allclose(np.asarray(cls), np.asarray(enc.forward(**inputs)["last_hidden_state"][:, 0]))


@pytest.mark.slow
@pytest.mark.usefixtures("identity_multinomial")
def test_full_default_vilt_matches_transformers(tmp_path):
    from transformers import ViltConfig, ViltModel

    torch.manual_seed(0)
    model = randomize(ViltModel(ViltConfig()), seed=1, scale=0.02).eval()
    model.save_pretrained(tmp_path)
    assert sum(p.numel() for p in model.parameters()) == 111_595_008
    enc = load_encoder(str(tmp_path))
    assert sum(x.size for x in jax.tree.leaves(enc.params)) == 111_595_008
    rng = np.random.default_rng(0)
    pixel_mask = np.ones((2, 384, 576), np.int64)
    pixel_mask[1, :, 416:] = 0  # a narrower second image, padded by the processor
    pixel_mask[1, 320:, :] = 0
    inputs = {
        **default_size_text(padded_from=25),
        "pixel_values": rng.normal(size=(2, 3, 384, 576)).astype(np.float32),
        "pixel_mask": pixel_mask,
    }
    assert_parity(enc, model, inputs)


@pytest.mark.parametrize("head,safe", [(None, False), ("vqa", True), ("vqa", False), ("mlm", True)])
def test_checkpoint_formats_and_task_models(tmp_path, head, safe):
    model = save_vilt(tmp_path, head=head, safe=safe, processor=False)
    assert os.path.isfile(tmp_path / ("model.safetensors" if safe else "pytorch_model.bin"))
    enc = load_encoder(str(tmp_path))
    base = model if head is None else model.vilt
    expected = {k: v.numpy() for k, v in base.state_dict().items() if "position_ids" not in k}
    got = hf_state_dict_from_params(enc.params)
    assert set(got) == set(expected)
    for k, v in expected.items():
        np.testing.assert_array_equal(got[k], v)


def test_sharded_checkpoint(tmp_path):
    model = save_vilt(tmp_path, processor=False)
    os.remove(tmp_path / "model.safetensors")
    model.save_pretrained(tmp_path, max_shard_size="20KB")
    assert os.path.isfile(tmp_path / "model.safetensors.index.json")
    got = hf_state_dict_from_params(load_encoder(str(tmp_path)).params)
    np.testing.assert_array_equal(got["pooler.dense.weight"], model.pooler.dense.weight.detach().numpy())


@pytest.mark.slow
def test_gradients_match_torch_autograd(tmp_path):
    model = save_vilt(tmp_path)
    enc = load_encoder(str(tmp_path))
    inputs = enc.preprocess(images(sizes=((120, 200), (96, 96))), TEXTS)
    w = np.random.default_rng(3).normal(size=(2, 32)).astype(np.float32)

    torch_inputs = {k: torch.from_numpy(v) for k, v in inputs.items()}
    model.zero_grad()
    (model(**torch_inputs).pooler_output * torch.from_numpy(w)).sum().backward()
    expected = {k: p.grad.numpy() for k, p in model.named_parameters()}

    def loss(params):
        return jnp.sum(enc.forward(params=params, **inputs)["pooler_output"] * w)

    got = hf_state_dict_from_params(jax.grad(loss)(enc.params))
    checked = 0
    scale = max(np.linalg.norm(g) for g in expected.values())
    for k, g in expected.items():
        if np.linalg.norm(g) < 1e-5 * scale:  # zero in exact arithmetic (e.g. key biases): both must be ~0
            assert np.linalg.norm(got[k]) < 1e-5 * scale, k
            continue
        rel = np.linalg.norm(got[k] - g) / np.linalg.norm(g)
        assert rel <= 1e-4, (k, rel)
        checked += 1
    assert checked > 30


def test_max_image_length_takes_a_keyed_random_subset(tmp_path):
    save_vilt(tmp_path, max_image_length=10)
    enc = load_encoder(str(tmp_path))
    inputs = enc.preprocess(images(sizes=((96, 160), (96, 96))), TEXTS)
    with pytest.raises(ValueError, match="patch_key"):
        enc.forward(**inputs)
    a = enc.forward(patch_key=jax.random.key(1), **inputs)
    b = enc.forward(patch_key=jax.random.key(1), **inputs)
    c = enc.forward(patch_key=jax.random.key(2), **inputs)
    t = inputs["input_ids"].shape[1]
    assert a["last_hidden_state"].shape[1] == t + 1 + 10
    np.testing.assert_array_equal(np.asarray(a["pooler_output"]), np.asarray(b["pooler_output"]))
    assert np.abs(np.asarray(a["pooler_output"]) - np.asarray(c["pooler_output"])).max() > 1e-6


@pytest.mark.slow
def test_bad_inputs_and_checkpoints_give_clear_errors(tmp_path):
    save_vilt(tmp_path / "ok")
    enc = load_encoder(str(tmp_path / "ok"))
    inputs = enc.preprocess(images(sizes=((96, 96), (96, 96))), TEXTS)
    long_ids = np.ones((2, TINY_VILT["max_position_embeddings"] + 1), np.int64)
    with pytest.raises(ValueError, match="positions; truncate"):
        enc.forward(
            **{
                **inputs,
                "input_ids": long_ids,
                "attention_mask": np.ones_like(long_ids),
                "token_type_ids": np.zeros_like(long_ids),
            }
        )
    with pytest.raises(ValueError, match="not a multiple of the patch size"):
        enc.forward(
            **{**inputs, "pixel_values": np.zeros((2, 3, 100, 96), np.float32), "pixel_mask": np.ones((2, 100, 96))}
        )
    long_text = " ".join(["go to the fridge"] * 20)  # the processor truncates to the positions
    assert enc.embed(images(sizes=((96, 96),)), [long_text]).shape == (1, 32)

    save_vilt(tmp_path / "bad", processor=False)
    cfg_path = tmp_path / "bad" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg_path.write_text(json.dumps({**cfg, "model_type": "bert"}))
    with pytest.raises(ValueError, match="model_type 'bert'"):
        load_encoder(str(tmp_path / "bad"))
    cfg_path.write_text(json.dumps({**cfg, "hidden_size": 48, "intermediate_size": 64}))
    with pytest.raises(CheckpointError, match="has shape"):
        load_encoder(str(tmp_path / "bad"))
    cfg_path.write_text(json.dumps(cfg))

    from safetensors.numpy import load_file, save_file

    weights = load_file(tmp_path / "bad" / "model.safetensors")
    del weights["encoder.layer.1.output.dense.weight"]
    weights["extra.weight"] = np.zeros(3, np.float32)
    save_file(weights, tmp_path / "bad" / "model.safetensors")
    with pytest.raises(CheckpointError, match="missing weight 'encoder.layer.1.output.dense.weight'") as err:
        load_encoder(str(tmp_path / "bad"))
    assert "unexpected weight 'extra.weight'" in str(err.value)

    no_proc = load_encoder(str(tmp_path / "ok"))
    no_proc.processor = None
    with pytest.raises(RuntimeError, match="no processor"):
        no_proc.embed(images(sizes=((96, 96),)), ["go"])
    save_vilt(tmp_path / "bare", processor=False)
    with pytest.raises(FileNotFoundError, match="no tokenizer/processor"):
        load_encoder(str(tmp_path / "bare"), require_processor=True)
    with pytest.raises(FileNotFoundError, match="not a local folder"):
        load_encoder(str(tmp_path / "does-not-exist"))
