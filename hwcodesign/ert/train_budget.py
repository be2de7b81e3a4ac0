"""What a training run will cost, estimated from its options before any work, and refused when
it is over the budget.

In-range options could not finish: ``feature_pool_size: 65535`` allocated 64 GiB for the pair
distribution, ``tree_depth 16`` with ``num_test_splits 100000`` needed terabytes for the split
search, 1000 cascades of 100000 trees were accepted (about 40 hours and 870 GB of leaves).  The
estimate counts the big arrays of :class:`~hwcodesign.ert.trainer.ERTTrainer`:

- **pair CDF**: one float64 per ordered pair of pool pixels, P^2 (built a block of rows at a
  time, so nothing else of that size);
- **features**: one byte per sample (faces x oversampling) and pool pixel;
- **samples**: target, residual and presence of every sample's 2N coordinates;
- **split search**: at the deepest level, per node and candidate split, the left sums (float32
  and their float64 copy and the right sums) of 2N coordinates, plus the scores;
- **leaves**: the model itself, 2^depth leaves of 2N float32 per tree, for every tree.

Time is estimated from the split search's multiply-adds (samples x candidates x 2N per level
and tree) at a rate this project's trainer reaches on one core; it is a rough figure, used only
to refuse runs that would take far longer than :data:`MAX_HOURS`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..errors import ConfigError

#: the time budget: runs estimated to take longer are refused
MAX_HOURS = 72.0
_MADDS_PER_SECOND = 2e9  # the split search's float32 product, one core, measured order


@dataclass(frozen=True)
class TrainingCost:
    """Bytes of each big array (see the module notes) and the estimated seconds."""

    parts: dict
    seconds: float

    @property
    def bytes(self) -> int:
        return int(sum(self.parts.values()))


def default_max_memory() -> int:
    """The memory budget when none is given: 80 % of this machine's physical memory."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        total = 16 << 30
    return int(0.8 * total)


def training_cost(options, n_faces: int, n_landmarks: int) -> TrainingCost:
    """The estimate for training ``options`` (a TrainOptions) on ``n_faces`` faces of
    ``n_landmarks`` landmarks."""
    o = options
    p, d2 = o.feature_pool_size, 2 * n_landmarks
    samples = n_faces * o.oversampling_amount
    deepest = 2 ** (o.tree_depth - 1)
    candidates = deepest * (o.num_test_splits + 1)
    trees = o.cascade_depth * o.num_trees_per_cascade_level
    parts = {
        "pair CDF": 8 * p * p,
        "features": samples * p,
        "samples": samples * d2 * 9,
        "split search": candidates * d2 * (4 + 8 + 8) + candidates * 8 * 3,
        "leaves": trees * (2 ** o.tree_depth) * d2 * 4,
    }
    madds = trees * samples * d2 * sum(2 ** lv * (o.num_test_splits + 1)
                                       for lv in range(o.tree_depth))
    return TrainingCost(parts, madds / _MADDS_PER_SECOND)


def check_training_cost(options, n_faces: int, n_landmarks: int,
                        max_memory: int | None = None, max_hours: float = MAX_HOURS) -> None:
    """ConfigError before any work when the estimate is over ``max_memory`` bytes (default
    :func:`default_max_memory`) or ``max_hours``, naming the largest part and the options
    that drive it."""
    cost = training_cost(options, n_faces, n_landmarks)
    budget = default_max_memory() if max_memory is None else int(max_memory)
    if cost.bytes > budget:
        part, size = max(cost.parts.items(), key=lambda kv: kv[1])
        drivers = {"pair CDF": "feature_pool_size", "features": "feature_pool_size and "
                   "oversampling_amount", "samples": "oversampling_amount",
                   "split search": "tree_depth and num_test_splits",
                   "leaves": "cascade_depth, num_trees_per_cascade_level and tree_depth"}
        raise ConfigError(f"training would need about {_gib(cost.bytes)} of memory, more than "
                          f"the budget of {_gib(budget)} (--max-memory); the largest part is "
                          f"the {part} ({_gib(size)}), set by {drivers[part]}")
    hours = cost.seconds / 3600
    if hours > max_hours:
        raise ConfigError(f"training would take about {hours:,.0f} hours, more than the "
                          f"{max_hours:g} allowed; lower cascade_depth, "
                          "num_trees_per_cascade_level, tree_depth or num_test_splits")


def _gib(n: int) -> str:
    return f"{n / (1 << 30):,.1f} GiB" if n >= 1 << 30 else f"{n / (1 << 20):,.0f} MiB"
