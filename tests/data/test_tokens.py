import json
import os
import shutil

import jax
import numpy as np
import pytest

from jaxnav.data.episodes import DatasetError, collect, read_dataset
from jaxnav.data.tokens import TokenStats, encode_dataset
from jaxnav.encoders import load_encoder


class CountingEncoder:
    """Wraps an Encoder and counts its embed calls and the distinct input shapes the model saw."""

    def __init__(self, encoder):
        self.inner, self.calls, self.shapes = encoder, 0, set()
        self.kind, self.embedding, self.folder = encoder.kind, encoder.embedding, encoder.folder

    def fingerprint(self):
        return self.inner.fingerprint()

    def embed(self, images, texts):
        self.calls += 1
        inputs = self.inner.preprocess(images, texts)
        self.shapes.add(tuple(sorted((k, v.shape) for k, v in inputs.items())))
        return self.inner.embed(images, texts)


@pytest.fixture(scope="module")
def encoder(tiny_encoder_folder):
    return load_encoder(tiny_encoder_folder, require_processor=True)


@pytest.mark.slow
def test_a_second_run_makes_no_encoder_call_and_gives_the_same_tokens(virtual_dataset_folder, encoder, tmp_path):
    dataset = read_dataset(virtual_dataset_folder)
    first = CountingEncoder(encoder)
    tokens = encode_dataset(dataset, first, str(tmp_path), batch_size=4, progress=False)
    n_items = len(dataset.options) + sum(len(e.actions) for e in dataset.episodes)
    assert first.calls == -(-n_items // 4)
    assert len(first.shapes) == 1  # fixed batch and text bucket: one compiled shape
    second = CountingEncoder(encoder)
    again = encode_dataset(dataset, second, str(tmp_path), batch_size=4, progress=False)
    assert second.calls == 0
    np.testing.assert_array_equal(again.options, tokens.options)
    for a, b in zip(again.states, tokens.states, strict=True):
        np.testing.assert_array_equal(a, b)
    # The cached tokens are the encoder's own tokens of each (image, text) pair.
    e = dataset.episodes[1]
    direct = np.asarray(encoder.embed(e.images(), [e.prompt] * len(e.actions)))
    np.testing.assert_allclose(tokens.states[1], direct, atol=1e-5)
    episodes = tokens.token_episodes()
    assert [list(t.labels) for t in episodes] == [list(e.actions) for e in dataset.episodes]
    assert [list(t.labels) for t in tokens.token_episodes([-1, 0])] == [list(dataset.episodes[-1].actions),
                                                                         list(dataset.episodes[0].actions)]  # fmt: skip
    with pytest.raises(IndexError, match=r"\[6, 7, 8, 9\] are outside the 6 encoded episodes"):
        tokens.token_episodes(range(10))


def test_encoding_a_built_in_dataset_compiles_once_per_shape_bucket(
    virtual_dataset_folder, tiny_encoder_folder, tmp_path
):
    fresh = load_encoder(tiny_encoder_folder, require_processor=True)  # nothing compiled yet
    counting = CountingEncoder(fresh)
    encode_dataset(read_dataset(virtual_dataset_folder), counting, str(tmp_path), batch_size=8, progress=False)
    assert counting.calls >= 3
    assert fresh.compiles() == len(counting.shapes) <= 2  # one per (text bucket, image bucket) met


@pytest.mark.slow
def test_another_encoder_gets_its_own_cache(virtual_dataset_folder, encoder, tmp_path):
    dataset = read_dataset(virtual_dataset_folder)
    a = encode_dataset(dataset, encoder, str(tmp_path), batch_size=8, progress=False)
    other = load_encoder(encoder.folder, require_processor=True)
    other.params = jax.tree.map(lambda v: v * 1.5, other.params)  # fine-tuned weights, the same config
    b = encode_dataset(dataset, other, str(tmp_path), batch_size=8, progress=False)
    assert a.cache_dir != b.cache_dir and sorted(os.listdir(tmp_path)) == sorted(
        os.path.basename(d) for d in (a.cache_dir, b.cache_dir)
    )
    assert not np.allclose(a.options, b.options)


def test_a_corrupt_cache_is_an_error_naming_the_file(virtual_dataset_folder, encoder, tmp_path):
    dataset = read_dataset(virtual_dataset_folder)
    tokens = encode_dataset(dataset, encoder, str(tmp_path), batch_size=8, progress=False)
    npz = os.path.join(tokens.cache_dir, "tokens.npz")
    with open(npz, "r+b") as f:
        f.truncate(100)
    with pytest.raises(DatasetError, match="tokens.npz"):
        encode_dataset(dataset, encoder, str(tmp_path), batch_size=8, progress=False)
    meta = os.path.join(tokens.cache_dir, "meta.json")
    open(meta, "w").write("{half")
    with pytest.raises(DatasetError, match="meta.json"):
        encode_dataset(dataset, encoder, str(tmp_path), batch_size=8, progress=False)


@pytest.mark.slow
def test_an_extended_collection_is_encoded_again(virtual_dataset_folder, encoder, tmp_path):
    root = str(tmp_path / "grow")
    shutil.copytree(virtual_dataset_folder, root)
    shutil.rmtree(os.path.join(root, "tokens"), ignore_errors=True)
    first = encode_dataset(read_dataset(root), encoder, batch_size=8, progress=False)
    assert first.cache_dir.startswith(os.path.join(root, "tokens"))
    collect("office-virtual", 7, root, seed=0, progress=False)
    grown = encode_dataset(read_dataset(root), encoder, batch_size=8, progress=False)
    assert len(grown.states) == 7 and grown.cache_dir == first.cache_dir
    with open(os.path.join(grown.cache_dir, "meta.json")) as f:
        assert json.load(f)["encoder_fingerprint"] == encoder.fingerprint()


def test_a_changed_later_state_is_encoded_again(virtual_dataset_folder, encoder, tmp_path):
    from PIL import Image

    root = str(tmp_path / "edited")
    shutil.copytree(virtual_dataset_folder, root)
    shutil.rmtree(os.path.join(root, "tokens"), ignore_errors=True)
    first = encode_dataset(read_dataset(root), encoder, batch_size=8, progress=False)
    episode = next(e for e in read_dataset(root).episodes if len(e.state_paths) > 1)
    last = episode.state_paths[-1]  # not the first state: the fingerprint must cover every state
    Image.fromarray(255 - np.asarray(Image.open(last))).save(last)
    again = encode_dataset(read_dataset(root), encoder, batch_size=8, progress=False)
    i = [e.id for e in read_dataset(root).episodes].index(episode.id)
    assert not np.allclose(first.states[i][-1], again.states[i][-1])  # re-encoded, not the stale token
    np.testing.assert_allclose(first.states[i][0], again.states[i][0], atol=1e-5)


@pytest.mark.slow
def test_several_datasets_share_a_cache_folder_without_overwriting(virtual_dataset_folder, encoder, tmp_path):
    other = str(tmp_path / "other")
    collect("office-virtual", 2, other, seed=40, progress=False)
    cache = str(tmp_path / "cache")
    datasets = [read_dataset(virtual_dataset_folder), read_dataset(other)]
    first = [encode_dataset(d, encoder, cache, batch_size=8, progress=False) for d in datasets]
    assert first[0].cache_dir != first[1].cache_dir and len(os.listdir(cache)) == 2
    counting = CountingEncoder(encoder)
    second = [encode_dataset(d, counting, cache, batch_size=8, progress=False) for d in datasets]
    assert counting.calls == 0  # each read its own cache back
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.options, b.options)


def test_token_stats_standardize_states_and_options():
    from jaxnav.data.batching import TokenEpisode

    rng = np.random.default_rng(0)
    options = rng.normal(3.0, 2.0, (4, 8)).astype(np.float32)
    episodes = [
        TokenEpisode(rng.normal(3.0, 2.0, (t, 8)).astype(np.float32), options, np.array([0] * (t - 1) + [4]))
        for t in (2, 3, 5)
    ]
    stats = TokenStats.of(episodes)
    everything = np.concatenate([e.states for e in episodes] + [options])  # the shared vocabulary counted once
    np.testing.assert_allclose(stats.mean, everything.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats.std, everything.std(0), rtol=1e-4)
    z = stats.apply(everything)
    np.testing.assert_allclose(z.mean(0), 0, atol=1e-5)
    np.testing.assert_allclose(z.std(0), 1, atol=1e-4)
    again = TokenStats.from_dict(json.loads(json.dumps(stats.to_dict())))
    assert again.apply(options).tolist() == stats.apply(options).tolist()
    assert again.mean.dtype == again.std.dtype == z.dtype == np.float32


def test_token_stats_count_each_vocabulary_once_and_guard_constant_dimensions():
    from jaxnav.data.batching import TokenEpisode

    rng = np.random.default_rng(1)
    a, b = rng.normal(0.0, 1.0, (3, 4)), rng.normal(5.0, 1.0, (2, 4))  # two scenes' vocabularies
    states = [rng.normal(size=(2, 4)) for _ in range(3)]
    for s in states:
        s[:, 0] = 7.0  # one dimension never varies
    a[:, 0] = b[:, 0] = 7.0
    eps = [
        TokenEpisode(states[0], a, np.array([0, 3])),
        TokenEpisode(states[1], b, np.array([1, 2])),
        TokenEpisode(states[2], a, np.array([2, 3])),
    ]
    stats = TokenStats.of(eps, eps=1e-3)
    everything = np.concatenate([*states, a, b]).astype(np.float64)  # float64 reference, a counted once
    np.testing.assert_allclose(stats.mean, everything.mean(0), rtol=1e-6)
    np.testing.assert_allclose(stats.std, everything.std(0) + 1e-3, rtol=1e-6)  # eps added, never taken away
    np.testing.assert_array_equal(stats.apply(states[0])[:, 0], 0.0)
    with pytest.raises(ValueError, match="at least one episode"):
        TokenStats.of([])
