"""Leaves re-fitted on new data: keep a model's feature pools and splits (its trees' structure),
set every leaf again by gradient boosting on a dataset, tree after tree as the trainer does.

Used on cuts of a pretrained model (:meth:`~hwcodesign.ert.model.ERTModel.cut`): a cut of
dlib's 68-point model keeps the splits learnt on iBUG 300-W, but its leaves were fitted for the
trees that came after them; re-fitted, the few trees left carry the whole correction of their
cascade (with a larger ``nu``), on the faces the student will see.

For each cascade: read every sample's feature pixels at its current shape (as the trainer and
the predictor do), then for each tree route the samples to its leaves and set each leaf to
``nu`` times the mean residual of its samples (per coordinate, over the samples that have it);
a leaf no sample reaches keeps its old value.  The samples' shapes move by their leaves before
the next tree.  Deterministic for a seed.
"""

from __future__ import annotations

import os

import numpy as np
from threadpoolctl import threadpool_limits

from .model import Cascade, ERTModel
from .trainer import ERTTrainer, _seed_int, _State

__all__ = ["refit_leaves"]


def refit_leaves(model: ERTModel, dataset, *, nu: float = 0.3, oversampling_amount: int = 1,
                 random_seed: int | str = 0, allow_outside: bool = False) -> ERTModel:
    """A copy of ``model`` with every leaf re-fitted on ``dataset`` (an imglab XML path or
    FaceSamples with as many landmarks as the model).  ``oversampling_amount`` starting shapes
    per face (the first the mean shape, the others random averages as the trainer draws
    them, from ``random_seed``); ``nu`` the shrinkage.  Refused (ConfigError) as the trainer
    refuses bad values; DatasetError for a dataset the trainer would refuse."""
    from ..errors import DatasetError

    opts = ERTTrainer(nu=nu, oversampling_amount=oversampling_amount,
                      random_seed=random_seed).options
    batch, points = ERTTrainer._load(dataset, allow_outside)
    if points.shape[1] != model.n_landmarks:
        raise DatasetError(f"the dataset has {points.shape[1]} landmarks per face, the model "
                           f"{model.n_landmarks}")
    with threadpool_limits(limits=1):
        return _refit(model, batch, points, opts)


def _refit(model: ERTModel, faces, points, opts) -> ERTModel:
    rng = np.random.default_rng(_seed_int(opts.random_seed))
    n = model.n_landmarks
    mean = model.mean_shape.astype(np.float32)
    target_faces = faces.to_unit(points)
    present_faces = ~np.isnan(points[:, :, 0])
    target_faces[~present_faces] = 0
    r = opts.oversampling_amount
    face_of = np.repeat(np.arange(len(points)), r)
    samples = faces.select(face_of)
    trainer = ERTTrainer(oversampling_amount=r)
    start = trainer._initial_shapes(rng, mean, target_faces, present_faces, face_of, r)
    state = _State(target_faces[face_of].reshape(-1, 2 * n), start.reshape(-1, 2 * n),
                   np.repeat(present_faces[face_of], 2, axis=1), os.cpu_count() or 1)
    cascades = []
    for cas in model.cascades:
        feat = np.empty((len(face_of), cas.feature_pool_size), dtype=np.uint8)
        for a in range(0, len(face_of), ERTTrainer.CHUNK):
            rows = np.arange(a, min(a + ERTTrainer.CHUNK, len(face_of)))
            feat[rows] = samples.select(rows).features(
                mean, state.current(rows).reshape(-1, n, 2), cas.anchor_idx, cas.deltas)
        leaves = np.empty_like(cas.leaves)
        for t in range(cas.n_trees):
            leaf_of = _route(feat, cas.split_idx[t], cas.split_thresh[t], cas.depth)
            leaves[t] = _fit_leaves(state, leaf_of, cas.leaves[t], opts.nu)
            state.apply_leaves(leaf_of, leaves[t])
        cascades.append(Cascade(cas.anchor_idx.copy(), cas.deltas.copy(), cas.split_idx.copy(),
                                cas.split_thresh.copy(), leaves))
    return ERTModel(mean.copy(), cascades)


def _route(feat: np.ndarray, split_idx: np.ndarray, split_thresh: np.ndarray,
           depth: int) -> np.ndarray:
    """Each sample's leaf (0 .. 2^depth - 1) in one complete tree."""
    rows = np.arange(len(feat))
    node = np.zeros(len(feat), dtype=np.intp)
    for _ in range(depth):
        i1, i2 = split_idx[node, 0], split_idx[node, 1]
        go_left = feat[rows, i1].astype(np.int16) - feat[rows, i2] > split_thresh[node]
        node = 2 * node + 2 - go_left
    return node - (2 ** depth - 1)


def _fit_leaves(state: _State, leaf_of: np.ndarray, old: np.ndarray, nu: float) -> np.ndarray:
    """``nu`` times each leaf's mean residual (float32, (L, D)); unreached leaves keep ``old``."""
    n_leaves = len(old)
    member = np.zeros((n_leaves, len(leaf_of)), dtype=np.float32)
    member[leaf_of, np.arange(len(leaf_of))] = 1
    sums = (member @ state.resid).astype(np.float64)  # one BLAS thread (see refit_leaves)
    counts = np.bincount(leaf_of, minlength=n_leaves)[:, None]
    values = state.leaf_values(leaf_of, sums, counts, nu)
    return np.where(counts > 0, values, old).astype(np.float32)
