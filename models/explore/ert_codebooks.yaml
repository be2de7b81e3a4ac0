# Leaf codebooks as design dimensions (hwcodesign explore --space ert_codebooks.yaml): plain,
# VQ and DL leaves of 68-point ERT variants trained on the default data (faces distilled from
# video, validated on held-out sources; dlib's example faces without the videos), for a ZCU104.
# Codebook memories are on chip, so the leaf storage is BRAM or URAM here.  The distilled set
# brings its own augmented copies, so a small oversampling amount is enough.
name: ert-codebooks
kind: ert
description: >
  Plain vs VQ vs DL leaves (codewords, atoms, non-zeros) with tree and cascade sizes, against
  fixed-point NME, latency and on-chip memory on a ZCU104.
target: zcu104
data: {train: default, validation: default}
trials: 80
sampler: nsga2
seed: 0
objectives: [nme_fixed, latency_ms, bram18]
budgets: ["latency_ms <= 0.5", "bram18 <= target", "uram <= target", "dsps <= target"]
color_by: leaf_codebook.method
train:
  cascade_depth: [6, 10]
  tree_depth: [3, 4]
  num_trees_per_cascade_level: [50, 100, 200]
  feature_pool_size: 200
  oversampling_amount: 2
  nu: 0.1
  lambda: 0.1
  num_test_splits: 20
quant:
  leaf_bits: [8, 12, 16]
  coordinate_bits: 32
  threshold_bits: 9
  # DL atoms and codes: 8 bits lose nothing measurable here and halve the dictionary
  atom_bits: 8
  code_bits: 8
leaf_codebook:
  method: [none, vq, dl]
  codewords: [16, 64, 256]
  atoms: [8, 16, 32]
  nonzeros: [1, 2]
  # every codebook is fine-tuned on the training faces toward the float model's own shapes,
  # DL's coefficients with its dictionary (benchmarks/leaf_codebooks_distilled.py)
  finetune_target: trajectory
  finetune_codes: true
  finetune_ridge: 0.01
hls:
  trees_in_parallel: [1, 4]
  leaf_storage: [bram, uram]
