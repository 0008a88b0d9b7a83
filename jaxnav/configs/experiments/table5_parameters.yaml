# experiments/table5_parameters.py: the paper's 12 d^2 estimate beside exact parameter counts.
# towers: transformer layers of each encoder tower (none: HF's default ViltConfig and FlavaConfig).
default:
  about: HF's default ViLT/FLAVA configs, d = 768 (about a minute)
  d_model: 768
  heads: 12
  layers: [6, 7, 8]
  towers: {}
quick:
  about: tiny sizes, a smoke test
  d_model: 64
  heads: 4
  layers: [1, 2]
  towers: {vilt: 2, flava_text: 2, flava_image: 2, flava_multimodal: 1}
