# The bundled default of `hwcodesign explore`: 68-point ERT variants for a ZCU104, trained from
# scratch on faces distilled from video (thousands, labelled by dlib's 68-point model) or cut
# from dlib's 68-point model itself (its first cascades and trees, leaves optionally re-fitted on
# the same faces), validated against the teacher on held-out sources (hwcodesign/explore/
# default_data.py; without the shared videos: dlib's example faces, 18 training, 25 validation).
# Every key is documented in hwcodesign/explore/space.py; `hwcodesign explore --space FILE`
# takes a copy of this file with other choices.
name: ert-default
kind: ert
description: >
  Trained variants (cascade depth, tree depth, trees per cascade level) and cuts of dlib-68
  (cascades, trees per cascade, re-fitted leaves), leaf bits and trees in parallel against NME,
  latency and BRAM on a ZCU104 (XCZU7EV) at its default clock.
target: zcu104
data: {train: default, validation: default}
trials: 40
sampler: nsga2
seed: 0
objectives: [nme_fixed, latency_ms, bram18]
budgets: ["latency_ms <= 0.5", "bram18 <= target", "dsps <= target"]
color_by: pretrained.model
pretrained:
  model: [none, dlib-68]
  cascades: [4, 6, 10]
  trees_per_cascade: [10, 25, 50]
  refit_leaves: [false, true]
  refit_nu: 0.2
train:
  cascade_depth: [4, 6, 8]
  tree_depth: [3, 4]
  num_trees_per_cascade_level: [25, 50]
  feature_pool_size: 200
  oversampling_amount: 2
  nu: 0.1
  lambda: 0.1
  num_test_splits: 20
quant:
  leaf_bits: [6, 8, 12, 16]
  coordinate_bits: 32
  threshold_bits: 9
leaf_codebook:
  method: none
hls:
  trees_in_parallel: [1, 2, 4, 8]
  leaf_storage: [bram, ddr]
