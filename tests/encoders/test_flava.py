import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")  # the [hf] extra; the suite installs it

from hf_fixtures import default_size_text, images, randomize, save_flava, save_vilt  # noqa: E402

from jaxnav.data import TokenEpisode, pad_batch  # noqa: E402
from jaxnav.encoders import load_encoder  # noqa: E402
from jaxnav.encoders.checkpoint import hf_state_dict_from_params  # noqa: E402
from jaxnav.encoders.interpolate import resize_bicubic  # noqa: E402
from jaxnav.policy import Policy, PolicyConfig  # noqa: E402

TEXTS = ["go to the fridge", "if there is a pink cone , turn left into the hall ."]
OUTPUTS = ("image_embeddings", "text_embeddings", "multimodal_embeddings")


def hf_outputs(model, inputs):
    with torch.no_grad():
        return model(**{k: torch.from_numpy(np.asarray(v)) for k, v in inputs.items()})


def assert_parity(enc, model, inputs, atol=1e-5):
    ref = hf_outputs(model, inputs)
    out = enc.forward(**inputs)
    for k in OUTPUTS:
        assert out[k].shape == tuple(getattr(ref, k).shape), k
        np.testing.assert_allclose(np.asarray(out[k]), getattr(ref, k).numpy(), atol=atol, rtol=0, err_msg=k)
    with torch.no_grad():  # the contrastive projections of the unimodal CLS rows
        image_features = model.image_projection(ref.image_embeddings[:, 0]).numpy()
        text_features = model.text_projection(ref.text_embeddings[:, 0]).numpy()
    np.testing.assert_allclose(np.asarray(out["image_features"]), image_features, atol=atol, rtol=0)
    np.testing.assert_allclose(np.asarray(out["text_features"]), text_features, atol=atol, rtol=0)
    return out, ref


@pytest.mark.slow
def test_tiny_flava_matches_transformers_with_padded_text(tmp_path):
    model = save_flava(tmp_path)
    enc = load_encoder(str(tmp_path))
    assert enc.kind == "flava" and enc.dim == 32
    inputs = enc.preprocess(images(), TEXTS)
    assert inputs["attention_mask"].min() == 0
    out, ref = assert_parity(enc, model, inputs)
    tokens = enc.embed(images(), TEXTS)
    np.testing.assert_allclose(np.asarray(tokens), ref.multimodal_embeddings[:, 0].numpy(), atol=1e-5)
    pooled = load_encoder(str(tmp_path), embedding="multimodal_pooler").embed(images(), TEXTS)
    np.testing.assert_allclose(np.asarray(pooled), ref.multimodal_output.pooler_output.numpy(), atol=1e-5)


@pytest.mark.slow
def test_full_default_flava_matches_transformers(tmp_path):
    from transformers import FlavaConfig, FlavaModel

    torch.manual_seed(0)
    model = randomize(FlavaModel(FlavaConfig()), seed=1, scale=0.02).eval()
    model.save_pretrained(tmp_path)
    assert sum(p.numel() for p in model.parameters()) == 241_356_289
    enc = load_encoder(str(tmp_path))
    assert sum(x.size for x in jax.tree.leaves(enc.params)) == 241_356_289
    pixels = np.random.default_rng(0).normal(size=(2, 3, 224, 224)).astype(np.float32)
    inputs = {**default_size_text(), "pixel_values": pixels}
    assert_parity(enc, model, inputs)


@pytest.mark.parametrize("pretraining,safe", [(True, True), (True, False), (False, False)])
def test_flava_for_pretraining_and_both_formats_load(tmp_path, pretraining, safe):
    model = save_flava(tmp_path, pretraining=pretraining, safe=safe, processor=False)
    base = model.flava if pretraining else model
    enc = load_encoder(str(tmp_path))
    expected = {k: v.numpy() for k, v in base.state_dict().items() if "position_ids" not in k}
    got = hf_state_dict_from_params(enc.params)
    assert set(got) == set(expected)
    for k, v in expected.items():
        np.testing.assert_array_equal(got[k], v.reshape(got[k].shape))


@pytest.mark.slow
def test_gradients_match_torch_autograd(tmp_path):
    model = save_flava(tmp_path)
    enc = load_encoder(str(tmp_path))
    inputs = enc.preprocess(images(), TEXTS)
    w = np.random.default_rng(3).normal(size=(2, 32)).astype(np.float32)
    model.zero_grad()
    out = model(**{k: torch.from_numpy(v) for k, v in inputs.items()})
    (out.multimodal_embeddings[:, 0] * torch.from_numpy(w)).sum().backward()
    expected = {k: p.grad.numpy() for k, p in model.named_parameters() if p.grad is not None}

    def loss(params):
        return jnp.sum(enc.forward(params=params, **inputs)["multimodal_embeddings"][:, 0] * w)

    got = hf_state_dict_from_params(jax.grad(loss)(enc.params))
    scale = max(np.linalg.norm(g) for g in expected.values())
    checked = 0
    for k, g in expected.items():
        if np.linalg.norm(g) < 1e-5 * scale:  # zero in exact arithmetic: both must be ~0
            assert np.linalg.norm(got[k]) < 1e-5 * scale, k
            continue
        rel = np.linalg.norm(got[k].reshape(g.shape) - g) / np.linalg.norm(g)
        assert rel <= 1e-4, (k, rel)
        checked += 1
    assert checked > 40


@pytest.mark.slow
def test_bicubic_matches_torch_interpolate():
    rng = np.random.default_rng(0)
    grid = rng.normal(size=(14, 14, 5)).astype(np.float32)
    for out_h, out_w in [(14, 14), (20, 12), (7, 9), (28, 28)]:
        ref = (
            torch.nn.functional.interpolate(
                torch.from_numpy(grid).permute(2, 0, 1)[None], size=(out_h, out_w), mode="bicubic", align_corners=False
            )[0]
            .permute(1, 2, 0)
            .numpy()
        )
        np.testing.assert_allclose(np.asarray(resize_bicubic(jnp.asarray(grid), out_h, out_w)), ref, atol=1e-5)


@pytest.mark.slow
def test_other_image_sizes_interpolate_positions_like_hf(tmp_path):
    model = save_flava(tmp_path)
    enc = load_encoder(str(tmp_path))
    pixels = np.random.default_rng(1).normal(size=(1, 3, 96, 128)).astype(np.float32)
    out = enc.forward(input_ids=np.array([[2, 5, 6, 3]]), pixel_values=pixels)
    with torch.no_grad():
        ref = model.image_model(pixel_values=torch.from_numpy(pixels), interpolate_pos_encoding=True)
    np.testing.assert_allclose(np.asarray(out["image_embeddings"]), ref.last_hidden_state.numpy(), atol=1e-5)
    assert out["multimodal_embeddings"].shape == (1, 1 + 1 + 6 * 8 + 4, 32)
    with pytest.raises(ValueError, match="multiple of the patch"):
        enc.forward(input_ids=np.array([[2, 3]]), pixel_values=np.zeros((1, 3, 70, 64), np.float32))
    with pytest.raises(ValueError, match="positions"):
        enc.forward(input_ids=np.ones((1, 25), np.int64), pixel_values=np.zeros((1, 3, 64, 64), np.float32))
    with pytest.raises(TypeError, match="unexpected inputs"):
        enc.forward(input_ids=np.ones((1, 2), np.int64), pixel_values=pixels, pixel_mask=np.ones((1, 96, 128)))


@pytest.mark.slow
def test_vilt_and_flava_are_interchangeable_for_the_policy(tmp_path):
    save_vilt(tmp_path / "vilt")
    save_flava(tmp_path / "flava")
    for kind in ("vilt", "flava"):
        enc = load_encoder(str(tmp_path / kind))
        assert enc.kind == kind
        states = np.asarray(enc.embed(images(sizes=((96, 96),) * 3), ["go to the fridge"] * 3))
        options = np.asarray(enc.embed(images(seed=1), ["position facing the fridge and rack", "outside the lab"]))
        assert states.shape == (3, enc.dim) and options.shape == (2, enc.dim)
        batch = pad_batch([TokenEpisode(states, options, np.array([0, 1, 2]))], (4,), (2,))
        policy = Policy(PolicyConfig(d_model=16, n_layers=1, n_heads=2, max_steps=4))
        keys = ("states", "actions", "options", "option_mask", "step_mask")
        variables = policy.init(jax.random.key(0), *(batch[k] for k in keys))
        assert policy.apply(variables, *(batch[k] for k in keys)).shape == (1, 4, 3)
