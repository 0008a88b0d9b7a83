"""LayerNorm precision on the large common-mode values real checkpoints carry, against float64 HF."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")  # the [hf] extra; the suite installs it

from hf_fixtures import images, save_flava, save_vilt  # noqa: E402

from jaxnav.encoders import load_encoder  # noqa: E402
from jaxnav.policy.gpt import layer_norm as policy_layer_norm  # noqa: E402

TEXTS = ["go to the fridge", "if there is a pink cone , turn left into the hall ."]


def with_residual_offsets(model, offset=100.0):
    """+offset on every layer's output bias: a large mean in the residual stream, as trained models have."""
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("output.dense.bias") and "attention" not in name:
                p += offset
    return model


def float64_and_float32(model, inputs, read):
    tensors = {k: torch.from_numpy(np.asarray(v)) for k, v in inputs.items()}
    with torch.no_grad():
        ref = read(model.double()(**{k: v.double() if v.is_floating_point() else v for k, v in tensors.items()}))
        fp32 = read(model.float()(**tensors))
    return ref.numpy(), fp32.numpy()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["vilt", "flava"])
def test_outputs_with_large_residual_offsets_stay_within_twice_torch_fp32_error(tmp_path, kind):
    if kind == "vilt":
        model = save_vilt(tmp_path, hidden_size=64, intermediate_size=128)
        reads = {"pooler_output": lambda o: o.pooler_output, "last_hidden_state": lambda o: o.last_hidden_state}
    else:
        model = save_flava(tmp_path)
        reads = {k: (lambda o, k=k: getattr(o, k)) for k in ("multimodal_embeddings", "image_embeddings")}
    with_residual_offsets(model).save_pretrained(tmp_path)
    enc = load_encoder(str(tmp_path))
    inputs = enc.preprocess(images(sizes=((96, 96), (120, 200))), TEXTS, image_bucket=0)
    out = enc.forward(**inputs)
    for name, read in reads.items():
        ref, fp32 = float64_and_float32(model, inputs, read)
        torch_error = np.abs(fp32 - ref).max()
        ours = np.abs(np.asarray(out[name], np.float64) - ref).max()
        assert torch_error > 0, name
        assert ours <= 2 * torch_error, (name, ours, torch_error)


def test_policy_layer_norm_is_exact_on_a_large_mean():
    rng = np.random.default_rng(0)
    x = (1e3 + rng.normal(size=(4, 7, 128))).astype(np.float32)  # mean 1000, unit spread
    ln = policy_layer_norm(1e-5, jnp.float32, "ln")
    params = ln.init(jax.random.key(0), x)
    got = np.asarray(ln.apply(params, x), np.float64)
    x64 = x.astype(np.float64)
    ref = (x64 - x64.mean(-1, keepdims=True)) / np.sqrt(x64.var(-1, keepdims=True) + 1e-5)
    # E[x^2] - E[x]^2 in float32 loses ~1e6 * 2^-24 of a unit variance here; the exact form keeps 1e-4.
    assert np.abs(got - ref).max() < 1e-3
