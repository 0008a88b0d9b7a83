"""In-domain pretraining: each objective against a hand computation, the masks and negatives against
their definitions, the heads against transformers' own classes, the saved folder, resume after a
crash, and the clear errors."""

import json
import re

import numpy as np
import pytest

from jaxnav.encoders.pretrain import (
    PretrainConfig,
    PretrainError,
    PretrainPair,
    anchor_loss,
    matching_loss,
    token_loss,
)
from jaxnav.encoders.text_objectives import IGNORE, hard_negatives, swapped_clauses, whole_word_mask


def _words(text):
    return re.findall(r"[a-z0-9']+", text.lower())


@pytest.mark.slow
def test_token_loss_is_the_mean_cross_entropy_over_labelled_pieces():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(2, 3, 5)).astype(np.float32)
    labels = np.array([[1, IGNORE, 4], [IGNORE, IGNORE, 0]])
    loss, acc = token_loss(logits, labels)
    picked = [(0, 0, 1), (0, 2, 4), (1, 2, 0)]
    hand = [np.log(np.exp(logits[b, t]).sum()) - logits[b, t, k] for b, t, k in picked]
    assert float(loss) == pytest.approx(np.mean(hand), rel=1e-5)
    assert float(acc) == pytest.approx(np.mean([logits[b, t].argmax() == k for b, t, k in picked]))


def test_matching_loss_is_the_weighted_binary_cross_entropy():
    logits = np.array([2.0, -1.0, 0.5, 3.0], np.float32)
    labels = np.array([1.0, 0.0, 0.0, 0.0], np.float32)
    weights = np.array([1.0, 1.0, 1.0, 0.0], np.float32)  # the last row takes no part
    loss, acc = matching_loss(logits, labels, weights)
    p = 1 / (1 + np.exp(-logits[:3]))
    hand = -np.mean(labels[:3] * np.log(p) + (1 - labels[:3]) * np.log(1 - p))
    assert float(loss) == pytest.approx(hand, rel=1e-5)
    assert float(acc) == pytest.approx(2 / 3)


def test_anchor_loss_is_the_distance_to_the_starting_tokens_over_their_spread():
    rng = np.random.default_rng(0)
    anchors = rng.normal(size=(5, 8)).astype(np.float32)
    anchors[3] = anchors[1]  # a pair drawn twice in one batch: a tie, which counts as recovered
    tokens = anchors + rng.normal(scale=0.1, size=anchors.shape).astype(np.float32)
    tokens[4] = anchors[0]  # row 4 now sits on row 0's anchor
    loss, acc = anchor_loss(tokens, anchors, weight=2.5)
    spread = sum(float(np.sum((a - anchors.mean(0)) ** 2)) for a in anchors)
    hand = 2.5 * sum(float(np.sum((t - a) ** 2)) for t, a in zip(tokens, anchors, strict=True)) / spread
    assert float(loss) == pytest.approx(hand, rel=1e-5)
    # brute force: row i is recovered when no anchor lies nearer its token than its own does
    own = [np.sum((t - anchors[i]) ** 2) for i, t in enumerate(tokens)]
    recovered = [all(own[i] <= np.sum((t - a) ** 2) for a in anchors) for i, t in enumerate(tokens)]
    assert float(acc) == pytest.approx(np.mean(recovered)) and float(acc) == pytest.approx(4 / 5)
    same, _ = anchor_loss(anchors, anchors, weight=1.0)
    assert float(same) == 0.0


def test_held_out_metrics_weigh_each_batch_by_what_each_objective_scores():
    from jaxnav.encoders.pretrain_run import evaluate_held_out

    def batch(mlm_pieces: int, text_pieces: int, itm_rows: int, value: float) -> dict:
        mlm, text = np.full((2, 8), IGNORE), np.full((2, 8), IGNORE)
        mlm.flat[:mlm_pieces], text.flat[:text_pieces] = 7, 7
        weights = np.r_[np.ones(itm_rows), np.zeros(4 - itm_rows)]
        names = [f"{o}_{m}" for o in ("mlm", "pooled_text", "itm") for m in ("loss", "accuracy")]
        metrics = {k: (0.0 if k.startswith("itm") and not itm_rows else value) for k in names}
        return {"mlm_labels": mlm, "pooled_text_labels": text, "itm_weights": weights, "metrics": metrics}

    prompts, matching = batch(3, 10, 0, 0.2), batch(1, 6, 4, 0.6)  # the prompts' batch has no matching row
    out = evaluate_held_out(lambda params, b: b["metrics"], None, [prompts, matching], ("mlm", "itm"))
    assert out["itm_accuracy"] == pytest.approx(0.6) and out["itm_loss"] == pytest.approx(0.6)
    assert out["mlm_accuracy"] == pytest.approx((3 * 0.2 + 1 * 0.6) / 4)
    assert out["pooled_text_loss"] == pytest.approx((10 * 0.2 + 6 * 0.6) / 16)
    assert out["loss"] == pytest.approx(out["mlm_loss"] + out["itm_loss"])  # the trained objectives only


def test_whole_word_masks_cover_whole_words_and_never_special_pieces():
    # vocabulary: 0 [PAD], 1 [CLS], 2 [SEP], 3 [MASK], then pieces; ids 10.. continue a word ("##x").
    vocab = 20
    is_continuation = np.arange(vocab) >= 10
    special = np.arange(vocab) < 4
    ids = np.array([[1, 4, 11, 12, 5, 6, 13, 2, 0, 0], [1, 7, 14, 8, 9, 2, 0, 0, 0, 0]])
    mask = (ids != 0).astype(int)
    words = [[-1, 0, 0, 0, 1, 2, 2, -1, -1, -1], [-1, 0, 0, 1, 2, -1, -1, -1, -1, -1]]
    for seed in range(30):
        masked, labels = whole_word_mask(ids, mask, is_continuation, special, 3, np.random.default_rng(seed), 0.3)
        for b in range(2):
            chosen = labels[b] != IGNORE
            assert chosen.any()  # at least one word a text
            assert not chosen[special[ids[b]]].any()
            np.testing.assert_array_equal(labels[b][chosen], ids[b][chosen])
            for w in set(words[b]) - {-1}:  # a word is labelled whole or not at all
                pieces = chosen[np.array(words[b]) == w]
                assert pieces.all() or not pieces.any()
            np.testing.assert_array_equal(masked[b][~chosen], ids[b][~chosen])
    a = whole_word_mask(ids, mask, is_continuation, special, 3, np.random.default_rng(5))
    b = whole_word_mask(ids, mask, is_continuation, special, 3, np.random.default_rng(5))
    np.testing.assert_array_equal(a[0], b[0])


@pytest.mark.parametrize(
    "text",
    [
        "Go to the left hall.",
        "Go to the fridge, then go to the left hall.",
        "Go to the hall outside the lab, then go to the right hall.",
        "position in the right hall",
    ],
)
def test_hard_negatives_differ_by_one_word_or_by_order(text):
    known = ["Go to the fridge.", "Go to the right hall.", "Go to the left hall, then go to the fridge."]
    negatives = hard_negatives(text, known)
    assert negatives and text not in negatives
    for n in negatives:
        a, b = _words(text), _words(n)
        one_word = len(a) == len(b) and sum(x != y for x, y in zip(a, b, strict=True)) == 1
        assert one_word or (a != b and sorted(a) == sorted(b)), (text, n)
    assert swapped_clauses("Go to A, then go to B.") == "Go to B, then go to A."
    assert swapped_clauses("Go to A.") is None


def test_settings_are_validated_naming_the_flag():
    for fields, flag in [
        ({"steps": 0}, "--steps"),
        ({"lr": float("nan")}, "--lr"),
        ({"lr": 0.0}, "--lr"),
        ({"batch_size": 1}, "--batch-size"),
        ({"objectives": ("mlm", "contrastive")}, "--objectives"),
        ({"warmup": 50, "steps": 10}, "--warmup"),
        ({"mask_prob": 1.5}, "--mask-prob"),
    ]:
        with pytest.raises(PretrainError, match=flag):
            PretrainConfig(**fields)


# ---- on a tiny real encoder ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def corpus(virtual_dataset_folder):
    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.pretrain_corpus import pretrain_pairs

    return pretrain_pairs([read_dataset(virtual_dataset_folder)])


TINY = dict(encoder="random:vilt-tiny", steps=12, batch_size=4, warmup=2, eval_every=4, lr=1e-3, progress=False)


@pytest.fixture(scope="module")
def pretrained(corpus, tmp_path_factory):
    pytest.importorskip("transformers")
    from jaxnav.encoders.pretrain_run import pretrain_encoder

    out = str(tmp_path_factory.mktemp("pretrain") / "enc")
    return pretrain_encoder(corpus, PretrainConfig(out=out, **TINY))


def test_the_corpus_holds_every_state_and_each_waypoint_sentence_once(corpus, virtual_dataset_folder):
    from jaxnav.data.episodes import read_dataset

    ds = read_dataset(virtual_dataset_folder)
    states = [p for p in corpus if p.kind == "state"]
    assert len(states) == sum(len(e.state_paths) for e in ds.episodes)
    assert sorted(p.text for p in corpus if p.kind == "option") == sorted({o.description for o in ds.options})
    assert all(p.group == "" for p in corpus if p.kind == "option")
    captions = [p for p in corpus if p.kind == "caption"]  # the simulator's, grouped with their episode
    assert len(captions) == sum(bool(c) for e in ds.episodes for c in e.captions) > 0
    assert {p.group for p in captions} <= {p.group for p in states}
    # Each state carries the caption of its own moment, for view_caption.
    assert [p.caption for p in states] == [c for e in ds.episodes for c in e.captions]


@pytest.mark.slow
def test_heads_equal_transformers_own_classes(pretrained, corpus, caplog):
    import logging

    import torch
    import transformers

    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.encoder import KINDS
    from jaxnav.encoders.pretrain_heads import ViltPretrainModel
    from jaxnav.encoders.pretrain_run import init_params

    with caplog.at_level(logging.INFO, logger="jaxnav.encoders"):
        enc = load_encoder(pretrained, require_processor=True)
    # Our own heads in our own folder are expected: one info line naming them, no warning.
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert "pretraining heads' " in caplog.text and "mlm_score, pooled_text, rank_output" in caplog.text
    texts = ["Go to the [MASK] hall.", corpus[0].text, "position in the right hall"]
    inputs = enc.preprocess([p.image for p in corpus[:3]], texts)
    model = ViltPretrainModel(enc.config)
    params = init_params(enc, model, inputs, seed=123)  # the heads come from the folder, not the seed
    ours = model.apply({"params": params}, **KINDS["vilt"].prepare(enc.config, inputs, None))
    torch_inputs = {k: torch.from_numpy(np.asarray(v)) for k, v in inputs.items()}
    with torch.no_grad():
        mlm = transformers.ViltForMaskedLM.from_pretrained(pretrained).eval()(**torch_inputs).logits.numpy()
        rank = transformers.ViltForImageAndTextRetrieval.from_pretrained(pretrained).eval()(**torch_inputs).logits
    np.testing.assert_allclose(np.asarray(ours["mlm_logits"]), mlm, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(ours["itm_logits"]), rank.numpy()[:, 0], atol=1e-5, rtol=1e-5)
    # The encoder alone, as load_encoder gives it to the policy, is the pretrained one.
    np.testing.assert_allclose(
        np.asarray(enc.forward(**inputs).pooler_output), np.asarray(ours["pooler_output"]), atol=1e-6
    )


@pytest.mark.slow
def test_without_mlm_a_step_runs_only_the_unmasked_rows_and_scores_them_the_same(corpus):
    """Leaving mlm out drops the masked half of each batch; the other objectives see exactly the rows and
    targets they saw in the full batch, so their losses on the same weights are the same."""
    import dataclasses

    import optax

    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.encoder import KINDS
    from jaxnav.encoders.pretrain import make_batch, make_step
    from jaxnav.encoders.pretrain_heads import ViltPretrainModel
    from jaxnav.encoders.pretrain_run import init_params

    enc = load_encoder("random:vilt-tiny", require_processor=True)
    matching = [p for p in corpus if p.kind == "option"][:2]
    rows = [(p, p.text, 0.0, 0.0) for p in corpus[:2]] + [(p, p.text, 1.0, 1.0) for p in matching]
    full_cfg = PretrainConfig(**TINY)
    cfg = dataclasses.replace(full_cfg, objectives=("itm", "pooled_text"))
    full, half = make_batch(enc, rows, full_cfg, np.random.default_rng(0)), make_batch(enc, rows, cfg, None)
    assert "mlm_labels" not in half and len(half["input_ids"]) == len(rows) == len(full["input_ids"]) // 2
    for key in ("input_ids", "attention_mask", "pixel_values", "pooled_text_labels", "itm_labels"):
        np.testing.assert_array_equal(half[key], full[key][-len(rows) :], err_msg=key)
    model = ViltPretrainModel(enc.config)
    params = init_params(enc, model, {k: half[k] for k in half if k in KINDS["vilt"].input_keys}, seed=0)
    _, evaluate_half = make_step(model, KINDS["vilt"], enc.config, optax.sgd(0.0), cfg.objectives)
    _, evaluate_full = make_step(model, KINDS["vilt"], enc.config, optax.sgd(0.0), full_cfg.objectives)
    a, b = evaluate_half(params, half), evaluate_full(params, full)
    assert "mlm_loss" not in a and float(a["loss"]) == pytest.approx(float(a["itm_loss"] + a["pooled_text_loss"]))
    for key in ("itm_loss", "itm_accuracy", "pooled_text_loss", "pooled_text_accuracy"):
        assert float(a[key]) == pytest.approx(float(b[key]), rel=1e-5), key


@pytest.mark.slow
@pytest.mark.parametrize("encoder", ["random:vilt-tiny", "random:flava-tiny"])
def test_the_anchor_targets_are_the_starting_encoders_tokens_and_its_loss_starts_at_zero(encoder, corpus):
    """A batch's anchor targets are the tokens the policy would get from the starting encoder for its
    unmasked rows (Encoder.embed, the encode path); on the starting weights the anchor loss is zero up
    to float error and every row is nearest its own, whatever the other objectives' losses are."""
    import optax

    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.encoder import KINDS
    from jaxnav.encoders.pretrain import make_batch, make_step
    from jaxnav.encoders.pretrain_run import init_params

    enc = load_encoder(encoder, require_processor=True)
    spec = KINDS[enc.kind]
    matching = [p for p in corpus if p.kind == "option"][:2]
    rows = [(p, p.text, 0.0, 0.0) for p in corpus[:2]] + [(matching[0], matching[1].text, 0.0, 1.0)]
    cfg = PretrainConfig(**{**TINY, "encoder": encoder, "objectives": ("mlm", "pooled_text", "anchor")})
    batch = make_batch(enc, rows, cfg, np.random.default_rng(0))
    expected = enc.embed([r[0].image for r in rows], [r[1] for r in rows])  # the negative's text for row 2
    np.testing.assert_allclose(batch["anchor_tokens"], np.asarray(expected), rtol=1e-5, atol=1e-6)
    model = spec.pretrain_model(enc.config)
    params = init_params(enc, model, {k: batch[k] for k in batch if k in spec.input_keys}, seed=0)
    _, evaluate = make_step(model, spec, enc.config, optax.sgd(0.0), cfg.objectives, enc.embedding, 3.0)
    metrics = evaluate(params, batch)
    assert float(metrics["anchor_loss"]) < 1e-9 and float(metrics["anchor_accuracy"]) == 1.0
    assert float(metrics["loss"]) == pytest.approx(
        float(metrics["mlm_loss"] + metrics["pooled_text_loss"] + metrics["anchor_loss"]), rel=1e-6
    )


@pytest.mark.slow
def test_the_anchor_keeps_the_pretrained_tokens_near_the_starting_ones(corpus, tmp_path):
    """The same tiny run with and without the anchor: with it, the saved encoder's tokens of the corpus's
    pairs stay nearer the starting encoder's, and its loss is logged per split."""
    import os

    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.pretrain_run import pretrain_encoder

    start = load_encoder("random:vilt-tiny", require_processor=True)
    pairs = corpus[:: max(1, len(corpus) // 24)][:24]
    images, texts = [p.image for p in pairs], [p.text for p in pairs]
    before = np.asarray(start.embed(images, texts))
    drift = {}
    for objectives in (("pooled_text",), ("pooled_text", "anchor")):
        fields = {**TINY, "objectives": objectives, "lr": 3e-3, "anchor_weight": 10.0}
        folder = pretrain_encoder(corpus, PretrainConfig(out=str(tmp_path / "-".join(objectives)), **fields))
        after = np.asarray(load_encoder(folder).embed(images, texts))
        drift[objectives] = float(np.sum((after - before) ** 2) / np.sum((before - before.mean(0)) ** 2))
    rows = [json.loads(line) for line in open(os.path.join(folder, "pretrain", "metrics.jsonl"))]
    assert all(np.isfinite(r[split]["anchor_loss"]) for r in rows for split in ("train", "val"))
    assert drift[("pooled_text", "anchor")] < 0.5 * drift[("pooled_text",)], drift


def test_view_caption_labels_are_each_states_caption_pieces_and_nothing_else(corpus):
    """A state row's labels are its caption's pieces as the tokenizer writes them ([CLS] and padding
    left out); an option row, or a state without a caption, has none; the width is a text bucket."""
    pytest.importorskip("transformers")
    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.encoder import TEXT_BUCKETS
    from jaxnav.encoders.pretrain import caption_labels

    enc = load_encoder("random:vilt-tiny", require_processor=True)
    state = next(p for p in corpus if p.kind == "state" and p.caption)
    bare = PretrainPair(state.image, state.text, "state", state.group)  # no caption, as from a bag
    option = next(p for p in corpus if p.kind == "option")
    labels = caption_labels(enc, [state, option, bare])
    assert labels.shape[0] == 3 and labels.shape[1] in TEXT_BUCKETS
    pieces = enc.processor.tokenizer(state.caption)["input_ids"]  # [CLS] ... [SEP]
    np.testing.assert_array_equal(labels[0, 1 : len(pieces)], pieces[1:])
    assert labels[0, 0] == IGNORE and (labels[0, len(pieces) :] == IGNORE).all()
    assert (labels[1:] == IGNORE).all()


def test_a_runs_batches_share_one_shape_whatever_their_texts(corpus):
    """corpus_buckets pads every batch of a run to the bucket of the corpus's longest text and caption
    (found by brute force over all of them here), so the step compiles once; the real pieces are the
    ones a batch padded to its own bucket holds."""
    pytest.importorskip("transformers")
    import dataclasses

    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.encoder import text_bucket
    from jaxnav.encoders.pretrain import Corpus, corpus_buckets, draw_rows, make_batch

    enc = load_encoder("random:vilt-tiny", require_processor=True)
    long_text = "go to the fridge, then to the left hall, then back to the desk and wait there for me"
    state = next(p for p in corpus if p.kind == "state" and p.caption)
    pairs = list(corpus) + [dataclasses.replace(state, text=long_text, caption=state.caption + " " + long_text)]
    split = Corpus.split(pairs, 0.2, seed=0)
    buckets = corpus_buckets(enc, split)
    tok, positions = enc.processor.tokenizer, enc.config.max_position_embeddings
    texts = [p.text for p in pairs] + [n for ns in split.negatives.values() for n in ns]
    longest = max(len(tok(t)["input_ids"]) for t in texts)
    longest_caption = max(len(tok(p.caption)["input_ids"]) for p in pairs if p.kind == "state")
    assert buckets == {"text_buckets": (text_bucket(longest, positions),),
                       "caption_buckets": (text_bucket(longest_caption, positions),)}  # fmt: skip
    cfg = PretrainConfig(**{**TINY, "objectives": ("mlm", "itm", "pooled_text", "view_caption")})
    shapes, own_widths = set(), set()
    for step in range(6):
        rows = draw_rows(split, cfg.batch_size, np.random.default_rng([0, step]))
        batch = make_batch(enc, rows, cfg, np.random.default_rng([1, step]), **buckets)
        own = make_batch(enc, rows, cfg, np.random.default_rng([1, step]))  # padded to the batch's own bucket
        shapes.add(tuple(batch[k].shape for k in sorted(batch)))
        own_widths.add(own["input_ids"].shape[1])
        t, c = own["input_ids"].shape[1], own["view_caption_labels"].shape[1]
        for key in ("input_ids", "attention_mask", "mlm_labels", "pooled_text_labels"):
            np.testing.assert_array_equal(batch[key][:, :t], own[key], err_msg=key)
        np.testing.assert_array_equal(batch["view_caption_labels"][:, :c], own["view_caption_labels"])
        assert (batch["attention_mask"][:, t:] == 0).all() and (batch["view_caption_labels"][:, c:] == IGNORE).all()
    assert len(shapes) == 1 and len(own_widths) > 1  # the batches' own buckets differ; the run's do not


@pytest.mark.slow
@pytest.mark.parametrize("encoder", ["random:vilt-tiny", "random:flava-tiny"])
def test_view_caption_trains_and_is_saved_beside_the_other_heads(encoder, corpus, tmp_path, caplog):
    """The token of (state image, prompt) rebuilds the moment's caption: its loss is logged per split and
    falls, the head is saved in the folder, and load_encoder takes the folder as one of our own."""
    import logging
    import os

    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.checkpoint import read_state_dict
    from jaxnav.encoders.pretrain_run import pretrain_encoder

    fields = {**TINY, "encoder": encoder, "objectives": ("mlm", "view_caption")}
    cfg = PretrainConfig(out=str(tmp_path / "enc"), **fields)
    folder = pretrain_encoder(corpus, cfg)
    rows = [json.loads(line) for line in open(os.path.join(folder, "pretrain", "metrics.jsonl"))]
    assert all(np.isfinite(r[split]["view_caption_loss"]) for r in rows for split in ("train", "val"))
    assert "pooled_text_loss" in rows[0]["train"]  # monitored, not trained
    assert rows[-1]["train"]["loss"] == pytest.approx(
        rows[-1]["train"]["mlm_loss"] + rows[-1]["train"]["view_caption_loss"], rel=1e-5
    )
    assert rows[-1]["val"]["view_caption_loss"] < rows[0]["val"]["view_caption_loss"]
    assert any(k.startswith("view_caption.") for k in read_state_dict(folder))
    with caplog.at_level(logging.INFO, logger="jaxnav.encoders"):
        load_encoder(folder, require_processor=True)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING] and "view_caption" in caplog.text


@pytest.fixture(scope="module")
def pretrained_flava(corpus, tmp_path_factory):
    pytest.importorskip("transformers")
    from jaxnav.encoders.pretrain_run import pretrain_encoder

    out = str(tmp_path_factory.mktemp("pretrain") / "flava")
    fields = {**TINY, "encoder": "random:flava-tiny", "steps": 6, "eval_every": 3}
    return pretrain_encoder(corpus, PretrainConfig(out=out, **fields))


@pytest.mark.slow
def test_flava_heads_equal_flava_for_pre_training(pretrained_flava, corpus):
    """FLAVA's MLM is HF's masked multimodal text head (`mmm_text_logits`), its ITM HF's two-class head
    (ours: class 1's logit minus class 0's), both as FlavaForPreTraining computes them from our folder."""
    import torch
    import transformers

    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.encoder import KINDS
    from jaxnav.encoders.pretrain_heads import FlavaPretrainModel
    from jaxnav.encoders.pretrain_run import init_params

    enc = load_encoder(pretrained_flava, require_processor=True)
    assert enc.kind == "flava"
    texts = ["Go to the [MASK] hall.", corpus[0].text, "position in the right hall"]
    inputs = enc.preprocess([p.image for p in corpus[:3]], texts)
    model = FlavaPretrainModel(enc.config)
    params = init_params(enc, model, inputs, seed=123)  # the heads come from the folder, not the seed
    ours = model.apply({"params": params}, **KINDS["flava"].prepare(enc.config, inputs, None))
    hf = transformers.FlavaForPreTraining.from_pretrained(pretrained_flava).eval()
    ids = torch.from_numpy(np.asarray(inputs["input_ids"]))
    with torch.no_grad():
        out = hf(
            input_ids=ids, input_ids_masked=ids, pixel_values=torch.from_numpy(np.asarray(inputs["pixel_values"])),
            attention_mask=torch.from_numpy(np.asarray(inputs["attention_mask"])),
            token_type_ids=torch.from_numpy(np.asarray(inputs["token_type_ids"])), return_loss=False,
        )  # fmt: skip
    np.testing.assert_allclose(np.asarray(ours["mlm_logits"]), out.mmm_text_logits.numpy(), atol=1e-5, rtol=1e-5)
    pair = out.itm_logits.numpy()
    np.testing.assert_allclose(np.asarray(ours["itm_logits"]), pair[:, 1] - pair[:, 0], atol=1e-5, rtol=1e-5)
    trained = [r["train"]["loss"] for r in map(json.loads, open(f"{pretrained_flava}/pretrain/metrics.jsonl"))]
    assert len(trained) == 2 and all(np.isfinite(trained))
    token = np.asarray(enc.embed([corpus[1].image], [texts[1]]))  # the policy's token, pretrained
    np.testing.assert_allclose(token[0], np.asarray(ours["multimodal_embeddings"])[1, 0], atol=1e-5)


@pytest.mark.slow
def test_the_folder_records_metrics_per_objective_and_trains(pretrained):
    import os

    run = os.path.join(pretrained, "pretrain")
    rows = [json.loads(line) for line in open(os.path.join(run, "metrics.jsonl"))]
    assert [r["step"] for r in rows] == [4, 8, 12]
    for key in ("mlm_accuracy", "itm_accuracy", "pooled_text_accuracy", "mlm_loss", "pooled_text_loss"):
        assert all(np.isfinite(r["val"][key]) for r in rows)
    assert rows[-1]["train"]["loss"] < rows[0]["train"]["loss"]
    assert os.path.getsize(os.path.join(run, "curves.png")) > 0


@pytest.mark.slow
def test_a_finished_run_of_the_same_settings_and_corpus_is_reused_and_any_other_replaced(
    corpus, pretrained, tmp_path, monkeypatch
):
    import os
    import shutil

    from jaxnav.encoders import pretrain_run

    def finished_copy() -> str:  # the fixture's run, as if it had been written to tmp_path/enc
        out = str(tmp_path / "enc")
        shutil.rmtree(out, ignore_errors=True)
        shutil.copytree(pretrained, out)
        stored = json.load(open(f"{out}/pretrain/config.json"))
        json.dump({**stored, "out": out}, open(f"{out}/pretrain/config.json", "w"))
        return out

    calls = []  # (steps, whether the old folder was still there) of each real pretraining asked for
    monkeypatch.setattr(
        pretrain_run, "pretrain_encoder", lambda pairs, cfg: calls.append((cfg.steps, os.path.exists(cfg.out)))
    )
    out = finished_copy()
    assert pretrain_run.pretrain_or_reuse(corpus, PretrainConfig(out=out, **TINY)) == out
    assert calls == [] and os.path.isfile(f"{out}/model.safetensors")
    pretrain_run.pretrain_or_reuse(corpus[:-1], PretrainConfig(out=finished_copy(), **TINY))  # another corpus
    pretrain_run.pretrain_or_reuse(corpus, PretrainConfig(out=finished_copy(), **{**TINY, "steps": 13}))
    os.remove(f"{finished_copy()}/model.safetensors")  # killed before the end
    pretrain_run.pretrain_or_reuse(corpus, PretrainConfig(out=out, **TINY))
    assert calls == [(12, False), (13, False), (12, False)]


@pytest.mark.slow
def test_resume_after_a_crash_equals_an_uninterrupted_run(corpus, pretrained, tmp_path, monkeypatch):
    from jaxnav.encoders import pretrain_run
    from jaxnav.encoders.checkpoint import read_state_dict

    calls = {"n": 0}
    real = pretrain_run.draw_rows

    def crash_after_step_9(*args):
        calls["n"] += 1
        if calls["n"] == 1 + 10:  # the init batch, then steps 1..9
            raise KeyboardInterrupt
        return real(*args)

    out = str(tmp_path / "enc")
    monkeypatch.setattr(pretrain_run, "draw_rows", crash_after_step_9)
    with pytest.raises(KeyboardInterrupt):  # with TensorBoard on, which a resume may also turn off or on
        pretrain_run.pretrain_encoder(corpus, PretrainConfig(out=out, logger="tensorboard", **TINY))
    monkeypatch.setattr(pretrain_run, "draw_rows", real)
    with pytest.raises(PretrainError, match="--resume"):
        pretrain_run.pretrain_encoder(corpus, PretrainConfig(out=out, **TINY))  # a rerun without --resume
    with pytest.raises(PretrainError, match="lr"):
        pretrain_run.pretrain_encoder(corpus, PretrainConfig(out=out, resume=True, **{**TINY, "lr": 2e-3}))
    resumed = PretrainConfig(out=out, resume=True, logger="tensorboard", **TINY)
    pretrain_run.pretrain_encoder(corpus, resumed)  # resumes from step 8
    a, b = read_state_dict(out), read_state_dict(pretrained)
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    rows = lambda f: [  # noqa: E731 (timings differ between the runs)
        {k: v for k, v in json.loads(line).items() if k != "system"} for line in open(f"{f}/pretrain/metrics.jsonl")
    ]
    assert rows(out) == rows(pretrained)
    # TensorBoard holds each metrics.jsonl row once: step 8 was logged before the crash and not again.
    from tracking_readers import tensorboard_scalars

    from jaxnav.tracking import row_scalars

    logged = [json.loads(line) for line in open(f"{out}/pretrain/metrics.jsonl")]
    expected = {(tag, r["step"]): v for r in logged for tag, v in row_scalars(r).items()}
    assert tensorboard_scalars(f"{out}/pretrain/tensorboard/pretrain") == pytest.approx(expected)
    assert {"lr", "train/mlm_loss", "val/itm_accuracy", "system/step_time_s"} <= {t for t, _ in expected}


@pytest.mark.slow
def test_bad_corpora_and_encoders_are_clear_errors(corpus, tmp_path):
    pytest.importorskip("transformers")
    from jaxnav.encoders.pretrain_run import pretrain_encoder

    with pytest.raises(PretrainError, match="fewer than --batch-size 64"):
        pretrain_encoder(corpus[:10], PretrainConfig(out=str(tmp_path / "a"), **{**TINY, "batch_size": 64}))
    states = [p for p in corpus if p.kind == "state"]
    with pytest.raises(PretrainError, match="objective itm"):
        pretrain_encoder(states, PretrainConfig(out=str(tmp_path / "b"), **TINY))
    import dataclasses

    from jaxnav.encoders.families import KINDS

    headless = dataclasses.replace(KINDS["flava"], pretrain_model=None)  # a family registered without heads
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(KINDS, "flava", headless)
        with pytest.raises(PretrainError, match="a flava encoder has no pretraining heads here yet"):
            flava = PretrainConfig(out=str(tmp_path / "c"), **{**TINY, "encoder": "random:flava-tiny"})
            pretrain_encoder(corpus, flava)
    no_text = [PretrainPair(p.image, "  ", p.kind, p.group) for p in corpus]
    with pytest.raises(PretrainError, match="pairs with text"):
        pretrain_encoder(no_text, PretrainConfig(out=str(tmp_path / "d"), **TINY))
    like_a_bag = [dataclasses.replace(p, caption="") for p in corpus if p.kind != "caption"]  # no captions
    viewing = PretrainConfig(out=str(tmp_path / "e"), **{**TINY, "objectives": ("mlm", "view_caption")})
    with pytest.raises(PretrainError, match="objective view_caption needs state images with captions"):
        pretrain_encoder(like_a_bag, viewing)
