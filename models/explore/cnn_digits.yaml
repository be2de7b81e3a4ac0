# A small CNN space: VQ vs DL weight sharing of the digits classifier (Section 4 of the
# reference deliverable), per-stage ratios, N' and DL's c and alpha.
name: cnn-digits
kind: cnn
trials: 8
sampler: nsga2
seed: 0
objectives: [error, macs]
budgets: ["error <= 0.2"]
color_by: cnn.method
cnn:
  model: digits
  method: [vq, dl]
  subspace_dim: [4, 8]
  ratio:
    "*": [4, 8, 12]
    "fire4.*": [4, 8]
  c: [2.0]
  alpha: [1, 2]
  train_epochs: 8
  finetune_epochs: 1
  seed: 0
