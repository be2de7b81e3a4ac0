# Driver-state monitoring on a ZCU102 (hwcodesign explore --space dsm_zcu102.yaml): cuts of
# dlib's 68-point model with re-fitted leaves, leaf widths, VQ / DL leaf codebooks and the HLS
# design, judged by the blink F1 of the bit-exact fixed-point model on the cached synthetic DSM
# split (hwcodesign/dsm/split.py: development faces only; the held-out faces are for reports)
# and by the estimated kernel latency, with every model memory on chip and the ZCU102's
# resources as budgets (its XCZU9EG has no UltraRAM: the leaves live in BRAM).  The whole model
# (15 x 500, leaves kept) fits on chip only through a DL leaf codebook; with the eye landmarks
# weighted 40x in its fit (leaf_codebook.eye_weight) and fine-tuned toward the teacher it keeps
# float dlib-68's blink F1 (benchmarks/dsm_blink_variants.py, CANDIDATES).
name: dsm-zcu102
kind: ert
description: >
  Cuts of dlib-68 (cascades, trees per cascade, re-fitted leaves), leaf bits, leaf codebooks and
  tree lanes against blink F1 on synthetic driver clips and kernel latency on a ZCU102
  (XCZU9EG), all memories on chip.
target: zcu102
data: {train: default, validation: default}
trials: 30
sampler: nsga2
seed: 0
objectives: [blink_f1, latency_ms]
budgets: ["bram18 <= target", "uram <= target", "dsps <= target", "luts <= target"]
color_by: leaf_codebook.method
pretrained:
  model: dlib-68
  cascades: [6, 10, 15]
  trees_per_cascade: [25, 50, 100, 500]
  refit_leaves: [true, false]
  refit_nu: 0.2
quant:
  leaf_bits: [8, 12, 16]
  coordinate_bits: 32
  threshold_bits: 9
leaf_codebook:
  method: [none, vq, dl]
  codewords: [64, 256]
  atoms: [16, 32, 64, 96]
  nonzeros: [1, 2, 3]
  eye_weight: [1, 40]
  finetune_target: teacher
hls:
  trees_in_parallel: [1, 2, 4, 8]
  leaf_storage: bram
