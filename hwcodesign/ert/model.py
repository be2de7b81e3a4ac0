"""The ERT model: an ensemble of regression trees (Kazemi & Sullivan 2014), as dlib stores it.

Shapes are kept as a handful of numpy arrays per cascade rather than an object per node, so that
prediction is a few gathers per tree level and the hardware sizes can be read off directly:

- ``mean_shape``: float32 (N, 2), the initial shape in unit-box coordinates (0..1 inside the box).
- per cascade (:class:`Cascade`), with T trees of depth d, S = 2^d - 1 splits and L = 2^d leaves:
  ``anchor_idx`` int (P,) and ``deltas`` float32 (P, 2): the feature pool, each pixel an offset
  from a landmark of the mean shape; ``split_idx`` int (T, S, 2): the two pool pixels a split
  compares; ``split_thresh`` float32 (T, S); ``leaves`` float32 (T, L, 2N): shape increments,
  laid out x0, y0, x1, y1, ...

Trees are complete and breadth-first: the children of node i are 2i+1 (taken when
``pixel[idx1] - pixel[idx2] > thresh``) and 2i+2.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bitwidth import index_byte_count
from ..errors import ModelFormatError


@dataclass
class Cascade:
    """One level of the cascade: its feature pool and its forest of complete trees."""

    anchor_idx: np.ndarray
    deltas: np.ndarray
    split_idx: np.ndarray
    split_thresh: np.ndarray
    leaves: np.ndarray

    @property
    def n_trees(self) -> int:
        return int(self.split_idx.shape[0])

    @property
    def depth(self) -> int:
        return int(self.leaves.shape[1]).bit_length() - 1

    @property
    def feature_pool_size(self) -> int:
        return int(self.anchor_idx.shape[0])


@dataclass
class ERTModel:
    """A cascade of regression-tree forests predicting N landmarks (framework-free, numpy)."""

    mean_shape: np.ndarray
    cascades: list[Cascade] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.validate()

    @property
    def n_landmarks(self) -> int:
        return int(self.mean_shape.shape[0])

    @property
    def n_cascades(self) -> int:
        return len(self.cascades)

    def validate(self) -> None:
        """Check every array's dtype, shape and index range, and that every value is finite;
        raise ModelFormatError if wrong."""
        ms = self.mean_shape
        if ms.dtype != np.float32 or ms.ndim != 2 or ms.shape[1] != 2 or ms.shape[0] < 1:
            raise ModelFormatError(f"mean_shape must be float32 (N, 2), got {ms.dtype} {ms.shape}")
        n = ms.shape[0]
        for c, cas in enumerate(self.cascades):
            where = f"cascade {c}"
            p = cas.anchor_idx.shape[0] if cas.anchor_idx.ndim == 1 else -1
            if p < 1 or cas.deltas.shape != (p, 2) or cas.deltas.dtype != np.float32:
                raise ModelFormatError(f"{where}: feature pool needs anchor_idx (P,) and float32 "
                                       f"deltas (P, 2), got {cas.anchor_idx.shape} and "
                                       f"{cas.deltas.dtype} {cas.deltas.shape}")
            if cas.anchor_idx.size and (cas.anchor_idx.min() < 0 or cas.anchor_idx.max() >= n):
                raise ModelFormatError(f"{where}: anchor index outside 0..{n - 1}")
            t = cas.split_idx.shape[0]
            leaves = cas.leaves.shape[1] if cas.leaves.ndim == 3 else 0
            s = leaves - 1
            if (t < 1 or leaves < 2 or leaves & (leaves - 1)
                    or cas.split_idx.shape != (t, s, 2) or cas.split_thresh.shape != (t, s)
                    or cas.leaves.shape != (t, leaves, 2 * n)):
                raise ModelFormatError(
                    f"{where}: trees must be complete with split_idx (T, S, 2), split_thresh "
                    f"(T, S), leaves (T, S+1, {2 * n}); got {cas.split_idx.shape}, "
                    f"{cas.split_thresh.shape}, {cas.leaves.shape}")
            if cas.split_thresh.dtype != np.float32 or cas.leaves.dtype != np.float32:
                raise ModelFormatError(f"{where}: thresholds and leaves must be float32")
            if cas.split_idx.min() < 0 or cas.split_idx.max() >= p:
                raise ModelFormatError(f"{where}: split pixel index outside the pool 0..{p - 1}")
        _refuse_non_finite(self)

    def cut(self, cascades: int | None = None, trees: int | None = None) -> ERTModel:
        """A smaller model taken from this one: its first ``cascades`` cascades, each with its
        first ``trees`` trees (None keeps all).  A cascade's trees are boosted in order, so the
        first ones carry the largest corrections; the feature pools, splits and leaves are
        copied unchanged, so the cut is a valid dlib model.  ConfigError when a count is not
        in 1..the model's own."""
        from ..config import Integer, check_value

        n_c = self.n_cascades if cascades is None else check_value(
            "model cut", "cascades", cascades, Integer(1, self.n_cascades))
        fewest = min(c.n_trees for c in self.cascades)
        n_t = None if trees is None else check_value("model cut", "trees", trees,
                                                     Integer(1, fewest))
        out = []
        for c in self.cascades[:n_c]:
            t = c.n_trees if n_t is None else n_t
            out.append(Cascade(c.anchor_idx.copy(), c.deltas.copy(), c.split_idx[:t].copy(),
                               c.split_thresh[:t].copy(), c.leaves[:t].copy()))
        return ERTModel(self.mean_shape.copy(), out)

    def summary(self) -> dict:
        """Sizes a hardware engineer needs: counts and bytes by part (see :meth:`memory_bytes`)."""
        trees = [c.n_trees for c in self.cascades]
        depths = sorted({c.depth for c in self.cascades})
        pools = sorted({c.feature_pool_size for c in self.cascades})
        return {
            "landmarks": self.n_landmarks,
            "cascades": self.n_cascades,
            "trees_per_cascade": trees[0] if len(set(trees)) == 1 else trees,
            "tree_depth": depths[0] if len(depths) == 1 else depths,
            "feature_pool_size": pools[0] if len(pools) == 1 else pools,
            "splits": int(sum(c.split_thresh.size for c in self.cascades)),
            "leaves": int(sum(c.leaves.shape[0] * c.leaves.shape[1] for c in self.cascades)),
            "bytes": self.memory_bytes(),
        }

    def memory_bytes(self) -> dict:
        """Bytes of each memory at float32 values and the narrowest whole-byte indices.

        splits: two pool indices + one float32 threshold per split; leaves: 2N float32 per leaf;
        pool: one landmark index + two float32 deltas per pool pixel; mean_shape: 2N float32.
        """
        n = self.n_landmarks
        splits = leaves = pool = 0
        for c in self.cascades:
            idx_bytes = index_byte_count(c.feature_pool_size)
            splits += c.split_thresh.size * (2 * idx_bytes + 4)
            leaves += c.leaves.size * 4
            pool += c.feature_pool_size * (index_byte_count(n) + 8)
        mean = 2 * n * 4
        return {"splits": splits, "leaves": leaves, "pool": pool, "mean_shape": mean,
                "total": splits + leaves + pool + mean}


def _refuse_non_finite(model: ERTModel) -> None:
    """ModelFormatError naming the first NaN or infinite value of ``model`` (its cascade, tree
    and leaf or split): dlib stores such values, but every later stage needs finite ones."""
    def first(values: np.ndarray) -> tuple | None:
        bad = ~np.isfinite(values)
        return None if not bad.any() else np.unravel_index(int(np.argmax(bad)), values.shape)

    def refuse(where: str, value) -> None:
        raise ModelFormatError(f"{where} is {value}; a model must hold finite numbers only "
                               "(NaN or infinity: a corrupt or diverged model)")

    at = first(model.mean_shape)
    if at is not None:
        refuse(f"mean_shape landmark {at[0]}", model.mean_shape[at])
    for c, cas in enumerate(model.cascades):
        for name, values, parts in (("deltas", cas.deltas, ("feature pool pixel",)),
                                    ("split_thresh", cas.split_thresh, ("tree", "split")),
                                    ("leaves", cas.leaves, ("tree", "leaf"))):
            at = first(values)
            if at is not None:
                place = ", ".join(f"{part} {int(i)}" for part, i in zip(parts, at))
                refuse(f"cascade {c}, {place}: {name}", values[at])


def random_model(seed: int = 0, *, n_landmarks: int = 5, n_cascades: int = 3, n_trees: int = 10,
                 depth: int = 3, pool_size: int = 20, depths: list[int] | None = None) -> ERTModel:
    """A random but well-formed model, for differential tests and benchmarks.

    The mean shape and deltas lie around the unit box like a trained model's; thresholds are
    whole and half integers in the range of pixel differences so that both branches are taken.
    ``depths`` (one per cascade) overrides ``depth``.
    """
    rng = np.random.default_rng(seed)
    mean = rng.uniform(0.15, 0.85, (n_landmarks, 2)).astype(np.float32)
    cascades = []
    for c in range(n_cascades):
        d = depths[c] if depths else depth
        s, n_leaves = 2 ** d - 1, 2 ** d
        cascades.append(Cascade(
            anchor_idx=rng.integers(0, n_landmarks, pool_size),
            deltas=rng.normal(0, 0.1, (pool_size, 2)).astype(np.float32),
            split_idx=rng.integers(0, pool_size, (n_trees, s, 2)),
            split_thresh=(rng.integers(-60, 60, (n_trees, s)) / 2).astype(np.float32),
            leaves=rng.normal(0, 0.02 / (c + 1), (n_trees, n_leaves, 2 * n_landmarks))
            .astype(np.float32),
        ))
    return ERTModel(mean, cascades)
