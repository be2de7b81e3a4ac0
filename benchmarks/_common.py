"""Shared set-up for the benchmarks: dlib's models and the shared face set."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("HWCODESIGN_SHARED_DATA", ROOT.parent / "shared" / "data"))
FACES = SHARED / "dlib_faces"


XMLS = ("training_with_face_landmarks.xml", "testing_with_face_landmarks.xml")


def shared_images(xmls=XMLS):
    """The shared faces as ([(grey image, boxes (B, 4) int64) per image], landmarks (F, N, 2)
    in the same face order)."""
    import numpy as np

    from hwcodesign.data import group_by_image, load_gray, load_imglab

    items, truth = [], []
    for xml in xmls:
        for path, group in group_by_image(load_imglab(FACES / xml)):
            items.append((load_gray(path), np.array([s.box for s in group], np.int64)))
            truth += [s.landmarks for s in group]
    return items, np.stack(truth)


def shared_faces(xmls=XMLS):
    """The shared faces one by one: [(grey image, box)]."""
    return [(image, box) for image, boxes in shared_images(xmls)[0] for box in boxes]


def require_dlib():
    try:
        import dlib
    except ImportError:
        sys.exit("this benchmark compares with dlib: pip install -e '.[test]'")
    return dlib


def best_of(fn, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls of ``fn`` (seconds)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best
