"""The Encoder's HF-facing API: traceable forward, shape buckets, HF's input and output conventions,
matmul precision, and save_pretrained back to transformers."""

import jax
import numpy as np
import pytest

torch = pytest.importorskip("torch")  # the [hf] extra; the suite installs it

from hf_fixtures import images, save_flava, save_vilt  # noqa: E402

from jaxnav.encoders import load_encoder  # noqa: E402
from jaxnav.encoders.outputs import ModelOutput  # noqa: E402

TEXTS = ["go to the fridge", "if there is a pink cone , turn left into the hall ."]
SAVERS = {"vilt": save_vilt, "flava": save_flava}
POOLED = {"vilt": "pooler_output", "flava": "multimodal_pooler_output"}


@pytest.fixture
def identity_multinomial(monkeypatch):
    """HF shuffles ViLT's patches with torch.multinomial; the identity gives the raster order we compute."""
    monkeypatch.setattr(torch, "multinomial", lambda x, n, replacement=False: torch.arange(n))


def hf_forward(model, inputs, **kwargs):
    tensors = {k: None if v is None else torch.from_numpy(np.asarray(v)) for k, v in inputs.items()}
    with torch.no_grad():
        return model(**tensors, **kwargs)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["vilt", "flava"])
def test_forward_traces_under_jit_with_the_eager_outputs(tmp_path, kind):
    SAVERS[kind](tmp_path)
    enc = load_encoder(str(tmp_path))
    inputs = enc.preprocess(images(sizes=((300, 500), (200, 200))), TEXTS)
    eager = enc.forward(**inputs)
    traced = jax.jit(lambda p, x: enc.forward(params=p, **x))(enc.params, inputs)
    assert isinstance(traced, ModelOutput)
    np.testing.assert_allclose(np.asarray(traced[POOLED[kind]]), np.asarray(eager[POOLED[kind]]), atol=1e-6)
    hidden = "last_hidden_state" if kind == "vilt" else "multimodal_embeddings"
    n = eager[hidden].shape[1]  # ViLT under jit keeps every patch of the canvas; the extra rows are padding
    assert traced[hidden].shape[1] >= n
    np.testing.assert_allclose(np.asarray(traced[hidden])[:, :n], np.asarray(eager[hidden]), atol=1e-6)


@pytest.mark.slow
def test_max_image_length_is_honoured_under_jit(tmp_path):
    save_vilt(tmp_path, max_image_length=10)
    enc = load_encoder(str(tmp_path))
    inputs = enc.preprocess(images(sizes=((96, 160), (96, 96))), TEXTS)
    key = jax.random.key(3)
    eager = enc.forward(patch_key=key, **inputs)
    traced = jax.jit(lambda p, x, k: enc.forward(params=p, patch_key=k, **x))(enc.params, inputs, key)
    t = inputs["input_ids"].shape[1]
    assert traced.last_hidden_state.shape[1] == eager.last_hidden_state.shape[1] == t + 1 + 10
    np.testing.assert_allclose(np.asarray(traced.pooler_output), np.asarray(eager.pooler_output), atol=1e-6)


@pytest.mark.usefixtures("identity_multinomial")
def test_one_compile_per_bucket_and_the_outputs_unchanged(tmp_path):
    model = save_vilt(tmp_path)
    enc = load_encoder(str(tmp_path))
    # Three prompt lengths and three image sizes (two orientations), all inside one text and one image bucket.
    batches = [
        (images(seed=s, sizes=sizes), texts)
        for s, (sizes, texts) in enumerate(
            [
                (((96, 96), (96, 96)), ["go", "go to the fridge"]),
                (((300, 500), (200, 200)), TEXTS),
                (((500, 300), (120, 100)), ["turn left", "go to the hall"]),
            ]
        )
    ]
    for imgs, texts in batches:
        inputs = enc.preprocess(imgs, texts)
        assert inputs["input_ids"].shape[1] == 16 and inputs["pixel_values"].shape[2:] == (128, 128)
        ours = enc.forward(**inputs)
        hf_inputs = enc.processor(images=imgs, text=texts, return_tensors="np", padding=True)  # HF's own shapes
        ref = hf_forward(model, {k: hf_inputs[k] for k in inputs})
        np.testing.assert_allclose(np.asarray(ours.pooler_output), ref.pooler_output.numpy(), atol=1e-5)
        n_text = int(hf_inputs["input_ids"].shape[1])  # the text rows HF has; ours are padded beyond
        np.testing.assert_allclose(
            np.asarray(ours.last_hidden_state)[:, :n_text], ref.last_hidden_state[:, :n_text].numpy(), atol=1e-5
        )
    assert enc.compiles() == 1
    # The same architecture loaded again (an evaluation reloading its run) runs the compiled program;
    # other weights change the tokens, not the program.
    from jaxnav.encoders.encoder import compiled_forward

    programs = compiled_forward(enc.module)._cache_size()
    again = load_encoder(str(tmp_path))
    other = again.with_params(jax.tree.map(lambda p: p * 0.5, again.params))
    inputs = enc.preprocess(*batches[0])
    np.testing.assert_array_equal(np.asarray(again.embed(*batches[0])), np.asarray(enc.embed(*batches[0])))
    assert not np.allclose(np.asarray(other.forward(**inputs).pooler_output), enc.forward(**inputs).pooler_output)
    assert compiled_forward(enc.module)._cache_size() == programs and again.compiles() == 1


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["vilt", "flava"])
def test_embed_pads_the_batch_to_its_bucket_without_changing_a_token(tmp_path, kind):
    """Five to eight waypoints embed with one compile (bucket 8); each row is the token it has alone."""
    from jaxnav.encoders.encoder import batch_bucket

    SAVERS[kind](tmp_path)
    enc = load_encoder(str(tmp_path))
    pictures = images(sizes=((96, 96),) * 8)
    texts = [f"go to the room {i} ." for i in range(8)]
    alone = [np.asarray(enc.embed(pictures[i : i + 1], texts[i : i + 1]))[0] for i in range(8)]
    compiled = enc.compiles()
    for rows in (5, 6, 7, 8):
        tokens = np.asarray(enc.embed(pictures[:rows], texts[:rows]))
        assert tokens.shape == (rows, enc.dim)
        np.testing.assert_allclose(tokens, np.stack(alone[:rows]), atol=1e-5)
    assert enc.compiles() == compiled + 1
    assert [batch_bucket(n) for n in (1, 2, 3, 5, 8, 9, 64, 65, 130)] == [1, 2, 4, 8, 8, 16, 64, 128, 192]


@pytest.mark.slow
@pytest.mark.usefixtures("identity_multinomial")
def test_hf_defaults_for_missing_inputs_and_every_hidden_state(tmp_path):
    model = save_vilt(tmp_path)
    enc = load_encoder(str(tmp_path))
    rng = np.random.default_rng(0)
    inputs = {
        "input_ids": rng.integers(5, 20, size=(2, 7)),
        "attention_mask": None,
        "token_type_ids": None,
        "pixel_values": rng.normal(size=(2, 3, 96, 128)).astype(np.float32),
        "pixel_mask": None,
    }
    ours = enc.forward(output_hidden_states=True, **inputs)
    ref = hf_forward(model, inputs, output_hidden_states=True)
    assert len(ours.hidden_states) == len(ref.hidden_states) == 3  # the embeddings and both layers
    for got, want in zip(ours.hidden_states, ref.hidden_states, strict=True):
        np.testing.assert_allclose(np.asarray(got), want.numpy(), atol=1e-5)
    np.testing.assert_allclose(np.asarray(ours.pooler_output), ref.pooler_output.numpy(), atol=1e-5)
    assert "hidden_states" not in enc.forward(**inputs)  # as HF: only when asked
    assert ours.pooler_output is ours["pooler_output"]
    with pytest.raises(AttributeError, match="no 'logits'"):
        _ = ours.logits


@pytest.mark.slow
def test_flava_hidden_states_of_every_tower(tmp_path):
    model = save_flava(tmp_path)
    enc = load_encoder(str(tmp_path))
    inputs = enc.preprocess(images(), TEXTS)
    ours = enc.forward(output_hidden_states=True, **inputs)
    ref = hf_forward(model, inputs, output_hidden_states=True)
    for tower in ("image_output", "text_output"):
        got, want = ours[tower], getattr(ref, tower)
        assert len(got.hidden_states) == len(want.hidden_states) == 3, tower
        for a, b in zip(got.hidden_states, want.hidden_states, strict=True):
            np.testing.assert_allclose(np.asarray(a), b.numpy(), atol=1e-5, err_msg=tower)
        np.testing.assert_allclose(np.asarray(got.pooler_output), want.pooler_output.numpy(), atol=1e-5)
    # HF's FlavaModel never returns the multimodal tower's states; ours end where its final LayerNorm starts.
    mm = ours.multimodal_output.hidden_states
    assert len(mm) == 2
    with torch.no_grad():
        final = model.multimodal_model.layernorm(torch.from_numpy(np.array(mm[-1]))).numpy()
    np.testing.assert_allclose(final, ref.multimodal_embeddings.numpy(), atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["vilt", "flava"])
def test_matmuls_run_at_the_precision_asked_for(tmp_path, kind):
    SAVERS[kind](tmp_path, processor=False)
    rng = np.random.default_rng(0)
    side = 96 if kind == "vilt" else 64
    inputs = {"input_ids": rng.integers(5, 20, size=(1, 5)), "pixel_values": np.zeros((1, 3, side, side), np.float32)}
    for precision, expected in (("highest", "HIGHEST"), ("default", "DEFAULT")):
        enc = load_encoder(str(tmp_path), precision=precision)
        hlo = jax.jit(lambda p, x, enc=enc: enc.forward(params=p, **x)).lower(enc.params, inputs).as_text()
        dots = hlo.count("stablehlo.dot_general")
        assert dots > 10 and hlo.count(f"precision = [{expected}, {expected}]") == dots, precision


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["vilt", "flava"])
def test_save_pretrained_loads_in_transformers_with_the_same_outputs(tmp_path, kind):
    import transformers

    SAVERS[kind](tmp_path / "hf")
    enc = load_encoder(str(tmp_path / "hf"))
    key = jax.random.key(0)
    enc.params = jax.tree.map(lambda x: x + 0.01 * jax.random.normal(key, x.shape), enc.params)  # "fine-tuned"
    enc.save_pretrained(str(tmp_path / "tuned"))
    model_cls = {"vilt": transformers.ViltModel, "flava": transformers.FlavaModel}[kind]
    model, info = model_cls.from_pretrained(str(tmp_path / "tuned"), output_loading_info=True)
    assert not info["missing_keys"] and not info["unexpected_keys"] and not info["mismatched_keys"], info
    processor = {"vilt": transformers.ViltProcessor, "flava": transformers.FlavaProcessor}[kind]
    inputs = processor.from_pretrained(str(tmp_path / "tuned"))(
        images=images(), text=TEXTS, return_tensors="np", padding="max_length", max_length=16
    )
    inputs = {k: v for k, v in inputs.items() if k in enc.input_keys}
    ref = hf_forward(model.eval(), inputs)
    np.testing.assert_allclose(
        np.asarray(enc.forward(**inputs)[POOLED[kind]]),
        getattr(ref, POOLED[kind]) if kind == "vilt" else ref.multimodal_output.pooler_output,
        atol=1e-5,
    )
    again = load_encoder(str(tmp_path / "tuned"))
    for a, b in zip(jax.tree.leaves(again.params), jax.tree.leaves(enc.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
