import numpy as np
import pytest
from hf_fixtures import images

from jaxnav.encoders import load_encoder
from jaxnav.encoders.random_init import parse_random_spec, train_wordpiece, write_random_encoder
from jaxnav.sim.tasks import builtin_scene_texts

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")


@pytest.fixture(scope="module")
def vilt_folder(tmp_path_factory):
    return write_random_encoder("vilt-tiny", str(tmp_path_factory.mktemp("enc") / "vilt-tiny"), seed=1)


def test_every_word_of_the_builtin_scenes_is_a_whole_token():
    texts = builtin_scene_texts()
    assert len(texts) > 20
    tok = train_wordpiece(texts)
    vocab = tok.get_vocab()
    for text in texts:
        pieces = tok.encode(text).tokens
        assert "[UNK]" not in pieces, text
        for word in tok.pre_tokenizer.pre_tokenize_str(text.lower()):
            assert word[0] in vocab, (word, text)
    assert tok.encode("Go to the zebra-striped xylophone!").tokens.count("[UNK]") == 0  # characters fall back


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["vilt-tiny", "flava-tiny"])
def test_transformers_loads_what_encoder_init_wrote(tmp_path, preset):
    from jaxnav.cli import main

    folder = str(tmp_path / preset)
    assert main(["encoder", "init", "--preset", preset, "--out", folder, "--seed", "3"]) == 0
    enc = load_encoder(folder, require_processor=True)
    pics, texts = images(0, ((224, 224), (224, 224))), ["Go to the fridge.", "Go outside the office, now."]
    ours = np.asarray(enc.embed(pics, texts))
    processor = transformers.AutoProcessor.from_pretrained(folder)
    inputs = processor(images=pics, text=texts, return_tensors="pt", padding=True)
    with torch.no_grad():
        if preset.startswith("vilt"):
            model = transformers.ViltModel.from_pretrained(folder).eval()
            theirs = model(**inputs).pooler_output.numpy()
        else:
            model = transformers.FlavaModel.from_pretrained(folder).eval()
            theirs = model(**inputs).multimodal_embeddings[:, 0].numpy()
    np.testing.assert_allclose(ours, theirs, atol=1e-5, rtol=0)
    assert np.abs(ours).max() > 0.05  # not a degenerate all-zero model


def _prompt_gap(pooled):
    return float(np.linalg.norm(pooled[0] - pooled[1]) / np.linalg.norm(pooled[0]))


def test_the_init_keeps_prompts_apart_where_hf_default_init_does_not(vilt_folder):
    enc = load_encoder(vilt_folder, require_processor=True)
    pic = images(0, ((224, 224),)) * 2
    texts = ["Go to the fridge.", "Go outside the office, but if the door is closed, go back to the start."]
    ours = _prompt_gap(np.asarray(enc.embed(pic, texts)))
    # The same architecture with HF's own init (normal 0.02): nearly the same token for both prompts.
    model = transformers.ViltModel(transformers.ViltConfig.from_pretrained(vilt_folder)).eval()
    inputs = transformers.AutoProcessor.from_pretrained(vilt_folder)(
        images=pic, text=texts, return_tensors="pt", padding=True
    )
    with torch.no_grad():
        hf = _prompt_gap(model(**inputs).pooler_output.numpy())
    assert ours > 10 * hf and ours > 0.01, (ours, hf)


def test_random_specs_and_their_errors():
    assert parse_random_spec("random:vilt-small") == ("vilt-small", 0)
    assert parse_random_spec("random:flava-base:7") == ("flava-base", 7)
    with pytest.raises(ValueError, match="preset"):
        parse_random_spec("random:vilt-huge")
    with pytest.raises(ValueError, match="integer"):
        parse_random_spec("random:vilt-tiny:x")
    with pytest.raises(ValueError, match="unknown encoder preset"):
        write_random_encoder("resnet", "/tmp/never")


def test_load_encoder_builds_a_random_spec_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path))
    a = load_encoder("random:vilt-tiny:2")
    b = load_encoder("random:vilt-tiny:2")
    assert a.folder == b.folder and a.folder.startswith(str(tmp_path))
    assert a.fingerprint() == b.fingerprint() != load_encoder("random:vilt-tiny:3").fingerprint()


def test_the_character_vocabulary_spells_every_word_and_fits_the_longest_prompt():
    from jaxnav.encoders.random_init import Recipe, make_tokenizer

    tok = make_tokenizer(Recipe())
    texts = builtin_scene_texts() + ["Go to the zebra-striped xylophone, then turn LEFT!"]
    for text in texts:
        ids = tok(text)["input_ids"]
        pieces = tok.convert_ids_to_tokens(ids)
        assert "[UNK]" not in pieces, text
        assert len(ids) <= Recipe().max_positions, text
        # Every non-space character is one piece, in order.
        spelled = "".join(p.removeprefix("##") for p in pieces[1:-1])
        assert spelled == "".join(text.lower().split()), text
    left, right = (tok(f"Go to the {w} hall.")["input_ids"] for w in ("left", "right"))
    assert left != right


def test_recipes_are_validated_and_each_gets_its_own_cache_folder(tmp_path, monkeypatch):
    from jaxnav.encoders.random_init import Recipe, random_encoder_folder

    with pytest.raises(ValueError, match="Recipe.tokenizer"):
        Recipe(tokenizer="bytes")
    with pytest.raises(ValueError, match="Recipe.image_gain"):
        Recipe(image_gain=float("nan"))
    with pytest.raises(ValueError, match="Recipe.patch_std"):
        Recipe(patch_std="zero")
    with pytest.raises(ValueError, match="needs the texts"):
        write_random_encoder("vilt-tiny", str(tmp_path / "x"), recipe=Recipe(tokenizer="words"))
    words = Recipe(tokenizer="words")
    assert words.key(["Go to A."]) != words.key(["Go to B."])  # a new corpus never reuses a stale tokenizer
    assert Recipe().key(["Go to A."]) == Recipe().key(None)  # characters need no corpus
    assert Recipe().key(None) != Recipe(image_gain=1.0).key(None)
    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path / "cache"))
    a = random_encoder_folder("random:vilt-tiny")
    b = random_encoder_folder("random:vilt-tiny", Recipe(image_gain=1.0))
    assert a != b and a.startswith(str(tmp_path / "cache"))
    assert random_encoder_folder("random:vilt-tiny") == a  # written once, found again
