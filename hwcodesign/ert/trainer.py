"""ERT training: Kazemi & Sullivan's gradient boosting of regression trees, as dlib's
``shape_predictor_trainer`` does it, vectorised over training samples.

The algorithm, with dlib's options and defaults (:class:`TrainOptions`):

1. Normalise every face's landmarks to its box (unit coordinates); the mean over faces is the
   initial shape.  Each face becomes ``oversampling_amount`` samples: the first starts from the
   mean shape, the others from a random weighted average of two (or more, until every landmark
   is covered) training shapes, optionally shifted by ``oversampling_translation_jitter``.
2. For each of ``cascade_depth`` cascades: draw ``feature_pool_size`` pixel positions uniformly
   over the mean shape's bounding box (padded by ``feature_pool_region_padding``; with
   ``landmark_relative_padding_mode`` off, the box is widened to the unit box first), encode
   each relative to its nearest mean landmark, read those pixels for every sample at its current
   shape, then fit ``num_trees_per_cascade_level`` trees to the residuals.
3. A tree is grown breadth first to ``tree_depth``.  At each node, ``num_test_splits`` random
   splits are tried: a pixel pair drawn with probability proportional to exp(-distance/lambda)
   (dlib draws uniform pairs and accepts with that probability: the same distribution) and a
   threshold uniform in [-64, 64); the one maximising |sum_left|^2/n_left + |sum_right|^2/n_right
   of the residuals wins.  A leaf holds ``nu`` times the mean residual of its samples (landmarks
   missing from a sample's annotation count neither in the sums nor in the means), which is
   then added to those samples' current shapes.

The split search adds, per node and candidate, the residuals of the node's samples that go left,
sample by sample in increasing sample order as dlib does.  A whole tree is grown in one call of
the compiled helper ``_train`` (``_train.c``: its own threads take small units of work from a
counter and sleep between passes, so a busy core slows it by its share only); the numpy twin
grows it level by level with the same sums and scores, bit for bit.  No BLAS product is in the
loop: the model depends neither on BLAS's thread scheduling nor on the thread count.  Pixel
values are uint8, never float copies of images.
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .._io import read_yaml
from ..config import AnyOf, Boolean, Config, Integer, Real, String
from ..data import FaceSample, group_by_image, load_gray, load_imglab
from ..errors import DatasetError
from .model import Cascade, ERTModel
from .predictor import FaceBatch
from .train_budget import check_training_cost

try:
    from . import _native
except ImportError:  # pragma: no cover - only without a C compiler at install time
    _native = None
try:
    from . import _train
except ImportError:  # pragma: no cover - only without a C compiler at install time
    _train = None


@dataclass
class TrainOptions(Config):
    """dlib's ``shape_predictor_training_options``, with dlib's defaults.

    ``lambda_`` is dlib's ``lambda`` (spelled ``lambda`` in YAML, in messages and on the
    command line).  ``random_seed`` is an int or a string; ``num_threads`` 0 means all cores.
    Integer options refuse floats (``4.0`` too); number options are stored as floats.
    """

    cascade_depth: int = 10
    tree_depth: int = 4
    num_trees_per_cascade_level: int = 500
    nu: float = 0.1
    oversampling_amount: int = 20
    oversampling_translation_jitter: float = 0.0
    feature_pool_size: int = 400
    lambda_: float = 0.1
    num_test_splits: int = 20
    feature_pool_region_padding: float = 0.0
    landmark_relative_padding_mode: bool = True
    random_seed: int | str = 0
    num_threads: int = 0
    progress: bool = False

    WHAT = "training options"
    ALIASES = {"lambda_": "lambda"}
    CONSTRAINTS = {
        "cascade_depth": Integer(1, 1000),
        "tree_depth": Integer(1, 16),
        "num_trees_per_cascade_level": Integer(1, 100_000),
        "nu": Real(0.0, 1.0, closed="right", as_float=True),
        "oversampling_amount": Integer(1, 100_000),
        "oversampling_translation_jitter": Real(0.0, 1.0, as_float=True),
        "feature_pool_size": Integer(2, 65_535),
        "lambda_": Real(0.0, None, closed="neither", as_float=True),
        "num_test_splits": Integer(1, 100_000),
        "feature_pool_region_padding": Real(-0.5, None, closed="neither", as_float=True),
        "landmark_relative_padding_mode": Boolean(),
        "random_seed": AnyOf(Integer(0, None), String()),  # numpy refuses negative seeds
        "num_threads": Integer(0, 1024),
        "progress": Boolean(),
    }

    @classmethod
    def option_names(cls) -> list[str]:
        """The options' user-facing names (``lambda``, not ``lambda_``)."""
        return cls.field_names()


def _seed_int(seed: int | str) -> int:
    if isinstance(seed, int):
        return seed
    return int.from_bytes(hashlib.sha256(seed.encode()).digest()[:8], "little")


class ERTTrainer:
    """Train an :class:`ERTModel` (scikit-learn style: options in, ``fit`` out).

    >>> model = ERTTrainer(oversampling_amount=300, nu=0.05, tree_depth=2).fit("faces.xml")
    """

    CHUNK = 4096  # samples per block where a pass would otherwise make big temporaries

    def __init__(self, **options):
        self.options = TrainOptions(**options)

    @classmethod
    def from_mapping(cls, values: dict, source: str | None = None) -> ERTTrainer:
        """From user-facing option names (``lambda``, not ``lambda_``), e.g. a YAML mapping."""
        trainer = cls()
        trainer.options = TrainOptions.from_mapping(values, source)
        return trainer

    # ------------------------------------------------------------------------------- data
    @staticmethod
    def _load(dataset, allow_outside: bool = False) -> tuple[FaceBatch, np.ndarray]:
        """(face batch, landmarks (F, N, 2) float64 with NaN for missing parts)."""
        if isinstance(dataset, (str, os.PathLike)):
            dataset = load_imglab(dataset, allow_outside=allow_outside)
        samples = [s for s in dataset if not s.ignore]
        if not samples:
            raise DatasetError("no training faces (every box is ignored or the set is empty)")
        counts = {0 if s.landmarks is None else len(s.landmarks) for s in samples}
        if len(counts) != 1 or 0 in counts:
            raise DatasetError(f"every training face needs the same number of landmarks, "
                               f"got counts {sorted(counts)}")
        images, image_of_face, boxes, points = [], [], [], []
        for path, group in group_by_image(samples):
            images.append(load_gray(path))
            for s in group:
                left, top, right, bottom = s.box
                if right <= left or bottom <= top:
                    raise DatasetError(f"{path.name}: box {list(s.box)} is too small to train "
                                       "on (needs width and height of at least 2 pixels)")
                image_of_face.append(len(images) - 1)
                boxes.append(s.box)
                points.append(s.landmarks)
        return FaceBatch(images, np.array(image_of_face), np.array(boxes)), np.stack(points)

    # ----------------------------------------------------------------------------- fitting
    def fit(self, dataset: str | os.PathLike | Iterable[FaceSample], *,
            allow_outside: bool = False, max_memory: int | None = None) -> ERTModel:
        """Train on an imglab XML path or FaceSamples (ignored boxes are skipped);
        ``allow_outside`` lets the XML name images outside its folder.  A run whose estimated
        memory is over ``max_memory`` bytes (default: 80 % of this machine's) or whose time
        is over days is refused before it starts (:mod:`.train_budget`)."""
        batch, points = self._load(dataset, allow_outside)
        check_training_cost(self.options, points.shape[0], points.shape[1], max_memory)
        with threadpool_limits(limits=1):  # no BLAS threads: the split search has its own
            return self._fit(batch, points)

    @property
    def threads(self) -> int:
        """Threads of the split search (``num_threads``, 0 = every core)."""
        return self.options.num_threads or os.cpu_count() or 1

    def _fit(self, faces: FaceBatch, points: np.ndarray) -> ERTModel:
        o = self.options
        rng = np.random.default_rng(_seed_int(o.random_seed))
        n_faces, n = points.shape[:2]
        n2 = 2 * n

        target_faces = faces.to_unit(points)                      # (F, N, 2) float32
        present_faces = ~np.isnan(points[:, :, 0])                # (F, N)
        target_faces[~present_faces] = 0
        counts = present_faces.sum(axis=0)
        if (counts == 0).any():
            raise DatasetError(f"landmark {int(np.argmin(counts))} is missing from every face")
        mean = (target_faces.astype(np.float64).sum(axis=0) / counts[:, None]).astype(np.float32)

        # oversampled training samples: sample s is face s // R
        r = o.oversampling_amount
        face_of = np.repeat(np.arange(n_faces), r)
        samples = faces.select(face_of)
        state = _State(target_faces[face_of].reshape(-1, n2),
                       self._initial_shapes(rng, mean, target_faces, present_faces, face_of, r)
                       .reshape(-1, n2),
                       np.repeat(present_faces[face_of], 2, axis=1), self.threads)
        pool_region = self._pool_region(mean)
        progress = _Progress(o.progress, o.cascade_depth, o.num_trees_per_cascade_level)
        cascades = []
        for c in range(o.cascade_depth):
            coords = self._sample_pool(rng, pool_region)
            d2 = ((coords[:, None, :] - mean[None, :, :]) ** 2).sum(axis=2)
            anchor = np.argmin(d2, axis=1)
            deltas = (coords - mean[anchor]).astype(np.float32)
            feat = np.empty((len(face_of), len(anchor)), dtype=np.uint8)
            for a in range(0, len(face_of), self.CHUNK):
                rows = np.arange(a, min(a + self.CHUNK, len(face_of)))
                feat[rows] = samples.select(rows).features(
                    mean, state.current(rows).reshape(-1, n, 2), anchor, deltas)
            draws = self._tree_draws(rng, self._pair_cdf(coords), o.num_trees_per_cascade_level)
            trees = [self._fit_tree(feat, state, *next(draws))
                     for _ in progress.cascade(c, lambda: _train_error(state, samples))]
            cascades.append(Cascade(
                anchor_idx=anchor.astype(np.int64), deltas=deltas,
                split_idx=np.stack([t[0] for t in trees]),
                split_thresh=np.stack([t[1] for t in trees]),
                leaves=np.stack([t[2] for t in trees])))
        progress.close(_train_error(state, samples))
        return ERTModel(mean, cascades)

    def _initial_shapes(self, rng, mean, target_faces, present_faces, face_of, r):
        """Sample 0 of each face starts at the mean; the others at a random weighted average
        of training shapes (at least two, and until every landmark is covered), optionally
        shifted by up to ``oversampling_translation_jitter`` box sizes."""
        n_samples = len(face_of)
        shapes = np.tile(mean, (n_samples, 1, 1))
        others = np.flatnonzero(np.arange(n_samples) % r != 0)
        for a in range(0, len(others), self.CHUNK):  # in blocks, to bound the temporaries
            rows = others[a:a + self.CHUNK]
            shapes[rows] = self._random_average(rng, target_faces, present_faces, face_of,
                                                len(rows))
        jitter = self.options.oversampling_translation_jitter
        if jitter:
            shift = jitter * (2 * rng.random((len(others), 1, 2)) - 1)
            shapes[others] += shift.astype(np.float32)
        return shapes

    @staticmethod
    def _random_average(rng, target_faces, present_faces, face_of, count):
        n = target_faces.shape[1]
        acc = np.zeros((count, n, 2), dtype=np.float32)
        hits = np.zeros((count, n), dtype=np.float32)
        todo = np.arange(count)
        for round_ in range(count and 10_000):
            pick = face_of[rng.integers(0, len(face_of), todo.size)]  # a random sample's face
            alpha = (rng.random(todo.size) + 0.1).astype(np.float32)
            acc[todo] += alpha[:, None, None] * target_faces[pick]
            hits[todo] += alpha[:, None] * present_faces[pick]
            if round_ >= 1:
                todo = todo[(hits[todo] == 0).any(axis=1)]
                if not todo.size:
                    break
        acc /= hits[:, :, None]
        return acc

    def _pool_region(self, mean: np.ndarray) -> tuple[float, float, float, float]:
        o = self.options
        lo = mean.min(axis=0).astype(np.float64)
        hi = mean.max(axis=0).astype(np.float64)
        if not o.landmark_relative_padding_mode:  # bounding-box relative: include the box
            lo, hi = np.minimum(lo, 0.0), np.maximum(hi, 1.0)
        pad = o.feature_pool_region_padding
        return lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad

    def _sample_pool(self, rng, region) -> np.ndarray:
        min_x, min_y, max_x, max_y = region
        u = rng.random((self.options.feature_pool_size, 2))
        return np.stack([u[:, 0] * (max_x - min_x) + min_x,
                         u[:, 1] * (max_y - min_y) + min_y], axis=1).astype(np.float32)

    def _pair_cdf(self, coords: np.ndarray) -> np.ndarray:
        """Cumulative weights exp(-distance/lambda) over ordered pixel pairs (i != j), built
        a block of rows at a time: the only P^2 array is the result (the same sums, in the
        same order, as one cumulative sum over the whole weight matrix)."""
        c = coords.astype(np.float64)
        p = len(c)
        cdf = np.empty(p * p, dtype=np.float64)
        rows = max(1, (1 << 20) // max(1, p))
        total, scale = 0.0, -self.options.lambda_
        for a in range(0, p, rows):
            b = min(a + rows, p)
            # exp(-sqrt(dx^2 + dy^2) / lambda), in place (the same roundings as the formula)
            w = c[a:b, None, 0] - c[None, :, 0]
            dy = c[a:b, None, 1] - c[None, :, 1]
            w *= w
            dy *= dy
            w += dy
            np.sqrt(w, out=w)
            w /= scale
            np.exp(w, out=w)
            w[np.arange(b - a), np.arange(a, b)] = 0.0
            flat = w.ravel()
            flat[0] += total               # carry the running sum into the block
            np.cumsum(flat, out=cdf[a * p:b * p])
            total = cdf[b * p - 1]
        if not cdf[-1] > 0:  # every pair infinitely far: fall back to uniform pairs
            w = 1.0 - np.eye(p)
            cdf = np.cumsum(w.ravel())
        return cdf

    def _fit_tree(self, feat, state: _State, i1, i2, th):
        """Grow one tree from its candidates ``i1``, ``i2``, ``th`` (2^depth - 1, k) on the
        residuals and apply its leaves to the samples' shapes; return (split_idx (S, 2),
        split_thresh (S,), leaves (L, 2N)).  The tree is grown breadth first, every node of a
        level searched in one pass over the samples: in one compiled call for the whole tree,
        or level by level in numpy (the same bits)."""
        o = self.options
        depth = o.tree_depth
        n_leaves, dim = 2 ** depth, state.resid.shape[1]
        if _train is not None:
            best = np.empty(n_leaves - 1, dtype=np.int64)
            leaf_of = np.empty(state.resid.shape[0], dtype=np.intp)
            sums = np.empty((n_leaves, dim), dtype=np.float64)
            counts = np.empty(n_leaves, dtype=np.int64)
            leaves = np.empty((n_leaves, dim), dtype=np.float32)
            # with every coordinate present the leaves are fitted and applied in C too
            nu = o.nu if state.all_present else -1.0
            _train.grow_tree(feat, state.resid, i1, i2, th, depth, state.threads, nu, best,
                             leaf_of, sums, counts, leaves)
        else:
            best, leaf_of, sums, counts = _grow_tree_numpy(feat, state, i1, i2, th, depth)
        if _train is None or not state.all_present:
            leaves = state.leaf_values(leaf_of, sums, counts[:, None], o.nu)
            state.apply_leaves(leaf_of, leaves)
        at = np.arange(len(best))
        return (np.stack([i1[at, best], i2[at, best]], axis=1).astype(np.int64),
                th[at, best], leaves)

    #: most candidates drawn at once (a block of trees' worth, about 20 MB of draws)
    DRAW_BLOCK = 1 << 20

    def _tree_draws(self, rng, pair_cdf, trees: int):
        """Each of ``trees`` trees' candidates in turn (see :meth:`_draw_trees`), drawn a
        block of trees at a time."""
        depth, k = self.options.tree_depth, self.options.num_test_splits
        per_block = max(1, self.DRAW_BLOCK // ((2 ** depth - 1) * k))
        for first in range(0, trees, per_block):
            block = self._draw_trees(rng, pair_cdf, depth, k, min(per_block, trees - first))
            yield from zip(*block)

    def _draw_trees(self, rng, pair_cdf, depth: int, k: int, trees: int):
        """Every node's ``k`` candidates of ``trees`` trees (i1, i2 intp and th float32, each
        (trees, 2^depth - 1, k), nodes breadth first).  Tree after tree, the uniforms come per
        level: first the pairs', then the thresholds' (a pair with probability proportional to
        its weight in ``pair_cdf``, a threshold uniform in [-64, 64)); one draw of them all is
        the same stream as a draw per tree."""
        p = self.options.feature_pool_size
        n = (2 ** depth - 1) * k
        u = rng.random((trees, 2 * n))
        ends = np.cumsum([0] + [(2 ** level) * k for level in range(depth)])
        pair_at = np.concatenate([np.arange(2 * a, a + b) for a, b in zip(ends[:-1], ends[1:])])
        thresh_at = np.concatenate([np.arange(a + b, 2 * b) for a, b in zip(ends[:-1], ends[1:])])
        pairs = np.searchsorted(pair_cdf, u[:, pair_at] * pair_cdf[-1], side="right")
        pairs = np.minimum(pairs, p * p - 1)
        thresh = ((u[:, thresh_at] * 256 - 128) / 2).astype(np.float32)
        shape = (trees, 2 ** depth - 1, k)
        return tuple(np.ascontiguousarray(x.reshape(shape)) for x in (
            (pairs // p).astype(np.intp), (pairs % p).astype(np.intp), thresh))


def _grow_tree_numpy(feat, state: _State, i1, i2, th, depth: int):
    """The numpy twin of ``_train.grow_tree``: (best candidate per node, each sample's leaf,
    leaf sums (L, D) float64, leaf counts (L,)).  Square sums are added in coordinate order
    (cumsum), as the C code adds them."""
    n_samples = state.resid.shape[0]
    rows = np.arange(n_samples)
    node_of = np.zeros(n_samples, dtype=np.intp)               # node within its level
    best_all = []
    for level in range(depth):
        nodes, first = 2 ** level, 2 ** level - 1
        c1, c2, ct = i1[first:first + nodes], i2[first:first + nodes], th[first:first + nodes]
        left_sum, left_n, node_sum, node_n = state.scan(feat, node_of, c1, c2, ct)
        left_sum = left_sum.astype(np.float64)
        right_n = node_n[:, None] - left_n
        right_sum = node_sum.astype(np.float64)[:, None, :] - left_sum
        with np.errstate(divide="ignore", invalid="ignore"):
            score = np.where((left_n > 0) & (right_n > 0),
                             np.cumsum(left_sum ** 2, axis=2)[..., -1] / left_n
                             + np.cumsum(right_sum ** 2, axis=2)[..., -1] / right_n, -1.0)
        best = np.argmax(score, axis=1)                        # the first best, as dlib
        best_all.append(best)
        at = np.arange(nodes)
        b1, b2, bt = c1[at, best], c2[at, best], ct[at, best]
        go_left = (feat[rows, b1[node_of]].astype(np.int16) - feat[rows, b2[node_of]]
                   > bt[node_of])
        node_of = 2 * node_of + (~go_left)
    # children of the last level: left = the chosen split's left sum, right = the rest
    sums = np.stack([left_sum[at, best], right_sum[at, best]], axis=1).reshape(2 * nodes, -1)
    counts = np.stack([left_n[at, best], right_n[at, best]], axis=1).reshape(-1)
    return np.concatenate(best_all), node_of, sums, counts


class _State:
    """The samples during training and the two inner loops over them (compiled, with numpy
    twins that give the same bits): candidate-split sums and leaf fitting.

    A sample's shape is kept implicitly as ``target - resid``, so that only two float arrays
    per sample exist.  Where an annotation lacks a coordinate, ``target`` is made to follow the
    shape and ``resid`` stays zero: missing landmarks are never learned.
    """

    def __init__(self, target, current, present, threads: int = 1):
        """``target`` and ``current`` (S, D) float32; ``current`` is taken over as the
        residual buffer.  ``present`` (S, D) bool; ``threads`` of the split search."""
        self.present = np.ascontiguousarray(present, dtype=np.uint8)
        self.target = np.ascontiguousarray(target, dtype=np.float32)
        np.copyto(self.target, current, where=~present)
        self.resid = np.ascontiguousarray(current, dtype=np.float32)
        np.subtract(self.target, self.resid, out=self.resid)
        self.all_present = bool(self.present.all())
        self.threads = int(threads)

    def current(self, rows) -> np.ndarray:
        """The current shapes (len(rows), D) of the given samples."""
        return self.target[rows] - self.resid[rows]

    def scan(self, feat, node_of, i1, i2, th):
        """Per node and candidate: left residual sums (nodes, k, D) float32 and counts; per
        node: residual sums (nodes, D) and sample counts.

        Each sum adds the node's samples in increasing sample order (float32), compiled or in
        numpy: the same bits either way, for any thread count.
        """
        nodes, k = i1.shape
        i1 = np.ascontiguousarray(i1, dtype=np.intp)
        i2 = np.ascontiguousarray(i2, dtype=np.intp)
        th = np.ascontiguousarray(th, dtype=np.float32)
        order = np.argsort(node_of, kind="stable").astype(np.intp)
        starts = np.zeros(nodes + 1, dtype=np.intp)
        np.cumsum(np.bincount(node_of, minlength=nodes), out=starts[1:])
        sums = np.empty((nodes, k + 1, self.resid.shape[1]), dtype=np.float32)
        counts = np.empty((nodes, k + 1), dtype=np.int64)
        if _train is not None:
            _train.split_sums(feat, order, starts, i1, i2, th, self.resid, sums, counts,
                              self.threads)
        else:
            _split_sums_numpy(feat, order, starts, i1, i2, th, self.resid, sums, counts)
        return sums[:, :k], counts[:, :k], sums[:, k], counts[:, k]

    def leaf_values(self, leaf_of, sums, counts, nu) -> np.ndarray:
        """nu * mean residual of each leaf's samples, per coordinate over the samples that have
        it (0 for an empty leaf), float32 (L, D)."""
        if not self.all_present:  # count, per coordinate, the samples that have it
            order = np.argsort(leaf_of, kind="stable")
            ends = np.cumsum(np.bincount(leaf_of, minlength=len(sums)))
            running = np.zeros((len(leaf_of) + 1, self.present.shape[1]), dtype=np.int64)
            np.cumsum(self.present[order], axis=0, out=running[1:])
            counts = running[ends] - running[np.concatenate([[0], ends[:-1]])]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(counts > 0, nu * sums / counts, 0).astype(np.float32)

    def apply_leaves(self, leaf_of, leaves) -> None:
        """Add each sample's leaf to its shape: the residual shrinks where the sample has the
        coordinate; where it lacks it, the target follows."""
        if _native is not None:
            _native.apply_leaves(leaves, leaf_of, self.present, self.target, self.resid)
            return
        step = leaves[leaf_of]
        have = self.present.astype(bool)
        np.subtract(self.resid, step, out=self.resid, where=have)
        np.add(self.target, step, out=self.target, where=~have)


def _split_sums_numpy(feat, order, starts, i1, i2, th, resid, sums, counts) -> None:
    """The numpy twin of ``_train.split_sums`` (see :meth:`_State.scan`): every column's sum
    is a cumulative float32 sum over the node's samples in ``order``, as the C code adds."""
    k = i1.shape[1]
    zero = np.zeros(resid.shape[1], dtype=np.float32)
    for n in range(len(starts) - 1):
        rows = order[starts[n]:starts[n + 1]]
        f = feat[rows]
        go = np.ones((len(rows), k + 1), dtype=bool)
        go[:, :k] = f[:, i1[n]].astype(np.int16) - f[:, i2[n]] > th[n]
        for j in range(k + 1):
            chosen = resid[rows[go[:, j]]]
            # + 0 as the C sum starts from +0.0 (only the sign of a zero can differ)
            sums[n, j] = np.cumsum(chosen, axis=0)[-1] + zero if len(chosen) else zero
            counts[n, j] = len(chosen)


def _train_error(state: _State, samples: FaceBatch, chunk: int = 4096) -> float:
    """Mean landmark error in pixels over the training samples (present landmarks only)."""
    n = state.resid.shape[1] // 2
    total, count = 0.0, 0
    for a in range(0, len(state.resid), chunk):
        d = state.resid[a:a + chunk].reshape(-1, n, 2)
        err = np.hypot(d[..., 0] * samples.scale_x[a:a + chunk],
                       d[..., 1] * samples.scale_y[a:a + chunk])
        mask = state.present[a:a + chunk, ::2] == 1
        total += float(err[mask].sum())
        count += int(mask.sum())
    return total / count


class _Progress:
    """A tqdm bar per cascade showing the training error, or nothing."""

    def __init__(self, enabled: bool, cascades: int, trees: int):
        self.enabled, self.cascades, self.trees = enabled, cascades, trees

    def cascade(self, c: int, error):
        if not self.enabled:
            yield from range(self.trees)
            return
        from tqdm import tqdm

        with tqdm(total=self.trees, desc=f"cascade {c + 1}/{self.cascades}", unit="tree",
                  file=sys.stderr, leave=True) as bar:
            bar.set_postfix_str(f"train err {error():.3f} px")
            for t in range(self.trees):
                yield t
                bar.update(1)
                if (t + 1) % max(1, self.trees // 10) == 0 or t + 1 == self.trees:
                    bar.set_postfix_str(f"train err {error():.3f} px")

    def close(self, error: float) -> None:
        if self.enabled:
            print(f"training error {error:.4f} px", file=sys.stderr)


def load_train_config(path: str | os.PathLike) -> dict:
    """Options from a YAML file (``yaml.safe_load``; a mapping of option: value)."""
    p = Path(path)
    data = read_yaml(p, "training config")
    if data is None:
        return {}
    TrainOptions.from_mapping(data, str(p))  # validates keys and values
    return data
