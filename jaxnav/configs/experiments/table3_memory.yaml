# experiments/table3_memory.py: training memory at batch size 1, by XLA's analysis of the compiled step.
default:
  about: ViLT and FLAVA (HF's default sizes) x 6/7/8 layers (about 10 minutes on 2 cores)
  encoders: {ViLT: "random:vilt-base", FLAVA: "random:flava-base"}
  layers: [6, 7, 8]
  d_model: 768
  heads: 12
  dtypes: [float32, bfloat16]
quick:
  about: tiny encoders, a smoke test
  encoders: {ViLT: "random:vilt-tiny", FLAVA: "random:flava-tiny"}
  layers: [1]
  d_model: 32
  heads: 4
  dtypes: [float32, bfloat16]
tiny:
  about: ViLT only, fp32 only (the test suite's size)
  encoders: {ViLT: "random:vilt-tiny"}
  layers: [1]
  d_model: 32
  heads: 4
  dtypes: [float32]
