"""Batch-1 latency: ``ShapePredictor.predict`` on one face per call vs ``dlib.shape_predictor``,
same run, same faces -- the case of driver-state monitoring, which predicts one face a frame.

The faces are the 43 of the shared dlib face set and 40 boxes on frames of the shared Pexels
clip (dlib HOG boxes); each round times every face once with each predictor, the rounds
alternate, and the best round of each is kept.  Goal: <= 1.0x dlib on the 68-point model.
``--busy`` runs a spinning process on one core meanwhile (DESIGN.md: users' machines are rarely
idle).

    python benchmarks/ert_one_face_vs_dlib.py [--model dlib-68] [--rounds 7] [--busy]
"""

import argparse
import multiprocessing
import time

import numpy as np
from _common import SHARED, require_dlib, shared_faces

from hwcodesign.ert import ShapePredictor, load_dat
from hwcodesign.resources import resolve_model

GOAL = 1.0


def _spin() -> None:
    while True:
        pass


def video_faces(dlib, count: int = 40) -> list:
    """(grey frame, HOG box) from every few frames of the shared Pexels clip."""
    import cv2

    cap = cv2.VideoCapture(str(SHARED / "videos" / "WolfgangLanger_Pexels.mp4"))
    detector, faces, index = dlib.get_frontal_face_detector(), [], 0
    while len(faces) < count:
        ok, frame = cap.read()
        if not ok:
            break
        index += 1
        if index % 10:
            continue
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        found = detector(gray, 0)
        if found:
            r = found[0]
            faces.append((gray, np.array([r.left(), r.top(), r.right(), r.bottom()])))
    return faces


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="dlib-68")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--busy", action="store_true", help="a spinning process on one core")
    args = parser.parse_args()
    dlib = require_dlib()
    path = resolve_model(args.model)
    sp, predictor = dlib.shape_predictor(str(path)), ShapePredictor(load_dat(path))
    busy = multiprocessing.Process(target=_spin, daemon=True) if args.busy else None
    if busy is not None:
        busy.start()
    try:
        for label, faces in (("shared dlib faces", shared_faces()),
                             ("Pexels clip frames", video_faces(dlib))):
            rects = [(g, dlib.rectangle(*[int(v) for v in b])) for g, b in faces]
            boxes = [(g, b[None]) for g, b in faces]
            ours = theirs = float("inf")
            for _ in range(args.rounds):
                t = time.perf_counter()
                for g, r in rects:
                    sp(g, r)
                theirs = min(theirs, (time.perf_counter() - t) / len(rects))
                t = time.perf_counter()
                for g, b in boxes:
                    predictor.predict(g, b)
                ours = min(ours, (time.perf_counter() - t) / len(boxes))
            ratio = ours / theirs
            print(f"{label:20s} {len(faces):3d} faces: dlib {theirs * 1e3:6.3f} ms, ours "
                  f"{ours * 1e3:6.3f} ms per face -> {ratio:.2f}x dlib "
                  f"({'meets' if ratio <= GOAL else 'misses'} the goal <= {GOAL:.1f}x)"
                  + ("  [one core busy]" if busy else ""))
    finally:
        if busy is not None:
            busy.terminate()


if __name__ == "__main__":
    main()
