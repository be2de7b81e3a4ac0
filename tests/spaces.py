"""Small ERT search spaces for the exploration tests: a few seconds a trial on dlib's example
faces, every section present (train, quant, hls) so that each stage of a trial runs."""

from __future__ import annotations

from pathlib import Path

import yaml


def tiny_ert_space(faces: Path, *, name: str, trials: int, seed: int, **extra) -> dict:
    """A random-sampler ERT space on ``faces`` (the folder of dlib's example faces) with
    ``trials`` trials; ``extra`` replaces top-level keys."""
    data = {"name": name, "kind": "ert", "target": "zcu104", "trials": trials,
            "sampler": "random", "seed": seed,
            "data": {"train": str(faces / "training_with_face_landmarks.xml"),
                     "validation": str(faces / "testing_with_face_landmarks.xml")},
            "budgets": ["latency_ms <= 1.0", "bram18 <= target"],
            "train": {"cascade_depth": [1, 2], "tree_depth": [1, 2],
                      "num_trees_per_cascade_level": 3, "feature_pool_size": 20,
                      "oversampling_amount": 2, "num_test_splits": 2},
            "quant": {"leaf_bits": [8, 12, 16]},
            "hls": {"trees_in_parallel": [1, 3], "leaf_storage": ["bram", "ddr"]}}
    data.update(extra)
    return data


def write_space(path: Path, data: dict) -> Path:
    """``data`` as a YAML space file at ``path``."""
    path.write_text(yaml.safe_dump(data))
    return path
