"""Tiny random-init Hugging Face models saved to temporary folders (no network)."""

import numpy as np

WORDS = [
    "go",
    "to",
    "the",
    "fridge",
    "hall",
    "if",
    "there",
    "is",
    "a",
    "pink",
    "cone",
    "turn",
    "left",
    "into",
    "position",
    "facing",
    "and",
    "rack",
    "outside",
    "lab",
    ".",
    ",",
]


def bert_tokenizer():
    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers, processors
    from transformers import BertTokenizerFast

    vocab = {w: i for i, w in enumerate(["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", *WORDS])}
    tok = Tokenizer(models.WordPiece(vocab, unk_token="[UNK]"))
    tok.normalizer = normalizers.BertNormalizer(lowercase=True)
    tok.pre_tokenizer = pre_tokenizers.BertPreTokenizer()
    tok.post_processor = processors.TemplateProcessing(
        single="[CLS] $A [SEP]", special_tokens=[("[CLS]", 2), ("[SEP]", 3)]
    )
    return BertTokenizerFast(
        tokenizer_object=tok,
        unk_token="[UNK]",
        pad_token="[PAD]",
        cls_token="[CLS]",
        sep_token="[SEP]",
        mask_token="[MASK]",
    )


TINY_VILT = dict(
    vocab_size=64,
    hidden_size=32,
    num_hidden_layers=2,
    num_attention_heads=4,
    intermediate_size=64,
    image_size=96,
    patch_size=16,
    max_position_embeddings=24,
)


def save_vilt(folder, head=None, safe=True, processor=True, seed=0, **config):
    """A random ViltModel (or a task model: head='vqa' | 'mlm') saved with save_pretrained."""
    import torch
    from transformers import ViltConfig, ViltForMaskedLM, ViltForQuestionAnswering, ViltModel, ViltProcessor
    from transformers.models.vilt.image_processing_pil_vilt import ViltImageProcessorPil

    torch.manual_seed(seed)
    cfg = ViltConfig(**{**TINY_VILT, **config})
    if head == "vqa":
        cfg.num_labels = 5
        model = ViltForQuestionAnswering(cfg)
    elif head == "mlm":
        model = ViltForMaskedLM(cfg)
    else:
        model = ViltModel(cfg)
    randomize(model, seed)
    model.eval()
    model.save_pretrained(folder)
    if not safe:  # transformers 5 always writes safetensors; write the hub's pickled format by hand
        import os

        os.remove(os.path.join(folder, "model.safetensors"))
        torch.save(model.state_dict(), os.path.join(folder, "pytorch_model.bin"))
    if processor:
        image_processor = ViltImageProcessorPil(size={"shortest_edge": cfg.image_size})
        ViltProcessor(image_processor=image_processor, tokenizer=bert_tokenizer()).save_pretrained(folder)
    return model


def randomize(model, seed, scale=0.05):
    """HF initialises LayerNorms to (1, 0) and biases to 0; perturb everything so parity means something."""
    import torch

    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(scale * torch.randn(p.shape, generator=g))
    return model


def default_size_text(batch=2, length=40, padded_from=22, seed=0):
    """Random token ids of the default vocabulary, the second row padded from `padded_from`."""
    rng = np.random.default_rng(seed)
    ids = rng.integers(1000, 30000, size=(batch, length))
    mask = np.ones((batch, length), np.int64)
    mask[1, padded_from:] = 0
    return {"input_ids": ids, "attention_mask": mask, "token_type_ids": np.zeros_like(ids)}


def images(seed=0, sizes=((300, 500), (200, 200))):
    from PIL import Image

    rng = np.random.default_rng(seed)
    return [Image.fromarray(rng.integers(0, 256, (h, w, 3), dtype=np.uint8)) for h, w in sizes]


def tiny_flava_config(**overrides):
    from transformers import FlavaConfig

    tower = dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64)
    fields = dict(
        image_config=dict(tower, image_size=64, patch_size=16),
        text_config=dict(tower, vocab_size=64, max_position_embeddings=24),
        multimodal_config=dict(tower, num_hidden_layers=1),
        image_codebook_config=dict(hidden_size=8, num_groups=1, num_blocks_per_group=1, vocab_size=16),
        hidden_size=32,
        projection_dim=24,
    )
    return FlavaConfig(**{**fields, **overrides})


def save_flava(folder, pretraining=False, safe=True, processor=True, seed=0):
    """A random FlavaModel (or FlavaForPreTraining) saved with save_pretrained."""
    import os

    import torch
    from transformers import FlavaForPreTraining, FlavaModel, FlavaProcessor
    from transformers.models.flava.image_processing_pil_flava import FlavaImageProcessorPil

    torch.manual_seed(seed)
    cfg = tiny_flava_config()
    model = FlavaForPreTraining(cfg) if pretraining else FlavaModel(cfg)
    randomize(model, seed)
    model.eval()
    model.save_pretrained(folder)
    if not safe:
        os.remove(os.path.join(folder, "model.safetensors"))
        torch.save(model.state_dict(), os.path.join(folder, "pytorch_model.bin"))
    if processor:
        size = {"height": 64, "width": 64}
        image_processor = FlavaImageProcessorPil(size=size, crop_size=size)
        FlavaProcessor(image_processor=image_processor, tokenizer=bert_tokenizer()).save_pretrained(folder)
    return model
