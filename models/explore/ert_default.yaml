# The bundled default of `hwcodesign explore`: 68-point ERT variants of dlib's algorithm,
# trained on dlib's example faces (18 training faces, 25 validation faces), for a ZCU104.
# Every key is documented in hwcodesign/explore/space.py; `hwcodesign explore --space FILE`
# takes a copy of this file with other choices.
name: ert-default
kind: ert
description: >
  Tree depth, trees per cascade level, cascade depth, leaf bits and trees in parallel against
  NME, latency and BRAM on a ZCU104 (XCZU7EV) at its default clock.
target: zcu104
data: {train: default, validation: default}
trials: 160
sampler: nsga2
seed: 0
objectives: [nme_fixed, latency_ms, bram18]
budgets: ["latency_ms <= 0.5", "bram18 <= target", "dsps <= target"]
color_by: hls.trees_in_parallel
train:
  cascade_depth: [4, 6, 8, 10]
  tree_depth: [2, 3, 4, 5]
  num_trees_per_cascade_level: [10, 25, 50, 100, 200]
  feature_pool_size: 200
  oversampling_amount: 20
  nu: 0.1
  lambda: 0.1
  num_test_splits: 20
quant:
  leaf_bits: [6, 8, 10, 12, 16]
  coordinate_bits: 32
  threshold_bits: 9
leaf_codebook:
  method: none
hls:
  trees_in_parallel: [1, 2, 4, 8]
  leaf_storage: [bram, ddr]
