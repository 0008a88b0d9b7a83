import numpy as np
import pytest

from jaxnav.data import TokenEpisode, bucket_size, iterate_batches, pad_batch, synthetic_episodes


def episode(t, k, d=4, seed=0, eos=True):
    r = np.random.default_rng(seed)
    labels = r.integers(0, k, size=t)
    if eos:
        labels[-1] = k
    return TokenEpisode(r.normal(size=(t, d)).astype(np.float32), r.normal(size=(k, d)).astype(np.float32), labels)


def test_pad_batch_masks_and_maps_eos_to_the_last_padded_column():
    eps = [episode(3, 2, seed=1), episode(5, 5, seed=2)]
    b = pad_batch(eps, step_buckets=(4, 8), option_buckets=(4, 8))
    assert b["states"].shape == (2, 8, 4) and b["options"].shape == (2, 8, 4)
    assert b["step_mask"].sum(1).tolist() == [3, 5]
    assert b["option_mask"].sum(1).tolist() == [2, 5]
    assert b["labels"][0, 2] == 8 and b["labels"][1, 4] == 8  # EOS -> K_bucket
    for i, e in enumerate(eps):
        for t in range(e.num_steps - 1):
            np.testing.assert_array_equal(b["actions"][i, t], e.options[e.labels[t]])
            assert b["labels"][i, t] == e.labels[t]
        assert not b["actions"][i, e.num_steps - 1 :].any()  # EOS and padding carry no token
    assert not b["states"][0, 3:].any()


def test_pad_batch_fills_whole_empty_rows_to_batch_size():
    b = pad_batch([episode(2, 2)], (2,), (2,), batch_size=4)
    assert b["states"].shape[0] == 4
    assert b["step_mask"][1:].sum() == 0


def test_bucket_and_episode_errors_name_the_problem():
    assert bucket_size(5, (2, 4, 8)) == 8
    with pytest.raises(ValueError, match="exceeds the largest bucket 8"):
        bucket_size(9, (2, 4, 8))
    r = np.random.default_rng(0)
    with pytest.raises(ValueError, match="EOS"):
        TokenEpisode(r.normal(size=(3, 4)), r.normal(size=(2, 4)), np.array([2, 0, 1]))
    with pytest.raises(ValueError, match=r"labels must lie in 0\.\.2"):
        TokenEpisode(r.normal(size=(2, 4)), r.normal(size=(2, 4)), np.array([0, 3]))
    with pytest.raises(ValueError, match="width"):
        TokenEpisode(r.normal(size=(2, 4)), r.normal(size=(2, 5)), np.array([0, 2]))
    with pytest.raises(ValueError, match="at least one step and one option"):
        TokenEpisode(r.normal(size=(2, 4)), np.zeros((0, 4)), np.array([0, 0]))
    with pytest.raises(ValueError, match="at least one episode"):
        pad_batch([])


def test_iterate_batches_is_a_seeded_permutation_per_epoch():
    eps = [episode(2, 2, seed=i) for i in range(10)]

    def order(seed, epoch):
        out = []
        for b in iterate_batches(eps, 4, seed, epoch, (2,), (2,)):
            for row in b["states"][b["step_mask"].any(1)]:
                out.append(next(i for i, e in enumerate(eps) if np.array_equal(e.states, row)))
        return out

    assert sorted(order(0, 0)) == list(range(10))
    assert order(0, 0) == order(0, 0)
    assert order(0, 0) != order(0, 1)
    assert order(None, 0) == list(range(10))
    batches = list(iterate_batches(eps, 4, 0, 0, (2,), (2,)))
    default_epoch = iterate_batches(eps, 4, 0, step_buckets=(2,), option_buckets=(2,))
    assert all(np.array_equal(x["states"], y["states"]) for x, y in zip(default_epoch, batches, strict=True))
    assert [b["states"].shape[0] for b in batches] == [4, 4, 4]  # 10 episodes: the last batch padded to 4
    assert [int(b["step_mask"].any(1).sum()) for b in batches] == [4, 4, 2]


def test_synthetic_episodes_follow_their_recipe():
    eps = synthetic_episodes(200, seed=3, dim=16, options=(2, 5), targets=(1, 4))
    assert {e.num_options for e in eps} == {2, 3, 4, 5}
    assert {e.num_steps for e in eps} == {2, 3, 4, 5}
    for e in eps:
        assert e.labels[-1] == e.num_options
        assert np.all(e.labels[1:-1] != e.labels[:-2])  # no target twice in a row
        # The last state shows the option just driven to: it is the closest option.
        assert np.argmax(e.options @ e.states[-1]) == e.labels[-2]
    assert np.array_equal(synthetic_episodes(5, 1)[0].states, synthetic_episodes(5, 1)[0].states)
