# experiments/latency.py: decision latency (encoder + policy) against GPT layers and history length.
default:
  about: ViLT at HF's default size, d = 768, 6/7/8 layers (about 5 minutes on 2 cores)
  encoder: "random:vilt-base"
  layers: [6, 7, 8]
  d_model: 768
  heads: 12
  histories: [1, 10, 50, 100]  # decisions in the history of a compressed (cached) decision
  full_histories: [1, 2, 5, 10]  # (image, prompt) pairs re-encoded by a full multimodal decision
  repeats: 5
quick:
  about: tiny sizes, a smoke test
  encoder: "random:vilt-tiny"
  layers: [1, 2]
  d_model: 32
  heads: 4
  histories: [1, 4]
  full_histories: [1, 2]
  repeats: 2
