"""Detection every K frames and, in between, a box that follows the previous shape (as DEST's
tracker does), with a sanity check that asks for a new detection when the shape is implausible.
Without a track (at the start, after the face was lost) the detector runs on every frame until
it finds a face.

The tracked box is the box in which the model's mean shape best covers the previous shape:
with centroid c and RMS radius r of the shape, and c0, r0 those of the mean shape in unit-box
coordinates, the box is square with side s = r / r0 and its top-left corner at c - s * c0.
This is the box convention the model was trained with, whatever the detector (a Haar or MTCNN
box sits differently on the face than dlib's HOG box the 68-point model learned from), so after a
detection the landmarks are predicted once more in the box their first shape gives (not for
HOG, whose boxes are that convention).

Periodic detections look around the track first (a region ``roi_margin`` of the box's side
larger on every side, scaled so that the face is ``roi_face_px`` wide): much cheaper than the
whole frame, which is searched only without a track or when the region has no face.

A shape is implausible (options in :class:`~hwcodesign.dsm.options.DSMOptions`) when its box is
smaller than ``min_face_px``, less than ``min_inside`` of it lies in the frame, or, against the
previous frame's box, its centre moved more than ``max_jump`` box sides or its side changed by
more than ``max_scale_change``.  A detection that finds no face leaves the track running until
``lost_after_misses`` detections in a row found none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .options import DSMOptions


@dataclass
class TrackResult:
    """One frame's face: its box and landmarks (None without a face), the faces the detector
    found (None where it did not run), and why a detection ran."""

    box: np.ndarray | None
    landmarks: np.ndarray | None
    faces: int | None
    detected: bool
    reason: str | None = None
    detect_ms: float = 0.0
    landmarks_ms: float = 0.0
    track_ms: float = 0.0


def _inside_fraction(box: np.ndarray, width: int, height: int) -> float:
    left, top, right, bottom = (float(v) for v in box)
    area = (right - left + 1) * (bottom - top + 1)
    w = max(0.0, min(right, width - 1) - max(left, 0) + 1)
    h = max(0.0, min(bottom, height - 1) - max(top, 0) + 1)
    return w * h / area if area > 0 else 0.0


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    w = max(0, min(a[2], b[2]) - max(a[0], b[0]) + 1)
    h = max(0, min(a[3], b[3]) - max(a[1], b[1]) + 1)
    inter = w * h
    area = lambda r: (r[2] - r[0] + 1) * (r[3] - r[1] + 1)  # noqa: E731
    return float(inter / (area(a) + area(b) - inter))


class ShapeBox:
    """The box convention of a model: the square box in which its mean shape (unit-box
    coordinates, (N, 2)) best covers a given shape (module notes)."""

    def __init__(self, mean_shape: np.ndarray):
        m = np.asarray(mean_shape, dtype=np.float64)
        self.c0 = m.mean(axis=0)
        self.r0 = float(np.sqrt(((m - self.c0) ** 2).sum(axis=1).mean()))

    def __call__(self, shape: np.ndarray) -> np.ndarray:
        """The int64 inclusive box (4,) for ``shape`` (N, 2) image points."""
        c = shape.mean(axis=0)
        r = float(np.sqrt(((shape - c) ** 2).sum(axis=1).mean()))
        side = r / self.r0 if self.r0 > 0 else 1.0
        left, top = c - side * self.c0
        return np.array([round(left), round(top), round(left + side), round(top + side)],
                        dtype=np.int64)


class FaceTracker:
    """Detection + tracking for one driver (see the module notes).

    ``detector`` has ``detect(gray, bgr) -> boxes``; ``backend`` has ``predict(gray, box) ->
    (N, 2)``; ``mean_shape`` (unit box, (N, 2)) gives the box convention.
    """

    def __init__(self, detector, backend, mean_shape: np.ndarray,
                 options: DSMOptions | None = None, clock=None):
        import time

        self.detector, self.backend = detector, backend
        self.options = options or DSMOptions()
        self.shape_box = ShapeBox(mean_shape)
        self._clock = clock or time.perf_counter
        # HOG boxes are the 68-point model's own convention; other detectors' are re-fitted
        self.refine = getattr(detector, "name", "") != "hog"
        self.box: np.ndarray | None = None
        self._since_detection = 0
        self._misses = 0
        self.detections = 0
        self.redetections = 0

    def fresh(self, options: DSMOptions | None = None) -> FaceTracker:
        """A new tracker (no track, counters at 0) with the same detector, backend and box
        convention, and ``options`` (default: these)."""
        out = object.__new__(FaceTracker)
        out.__dict__.update(self.__dict__)
        out.options = options or self.options
        out.box, out._since_detection, out._misses = None, 0, 0
        out.detections = out.redetections = 0
        return out

    # -- detection -------------------------------------------------------------------
    def _detect(self, gray: np.ndarray, bgr: np.ndarray | None) -> np.ndarray:
        """Boxes in full-frame coordinates.  With a track (and ``roi_detect``), the detector
        first looks around it only, the region scaled so that the face is ``roi_face_px``
        wide; where that finds none, or without a track, it looks at the whole frame shrunk to
        at most ``detect_width`` pixels wide."""
        if self.box is not None and self.options.roi_detect:
            boxes = self._detect_in(gray, bgr, self._roi(gray.shape))
            if len(boxes):
                return boxes
        return self._detect_in(gray, bgr, None)

    def _roi(self, shape: tuple) -> tuple[int, int, int, int]:
        """The region around the track: the box grown by ``roi_margin`` of its side on every
        side, within the frame (inclusive left, top, right, bottom)."""
        height, width = shape
        left, top, right, bottom = (int(v) for v in self.box)
        margin = int(round(self.options.roi_margin * (right - left + 1)))
        return (max(0, left - margin), max(0, top - margin), min(width - 1, right + margin),
                min(height - 1, bottom + margin))

    def _detect_in(self, gray: np.ndarray, bgr: np.ndarray | None, roi) -> np.ndarray:
        import cv2

        o = self.options
        if roi is None:
            x0 = y0 = 0
            scale = min(1.0, o.detect_width / gray.shape[1])
        else:
            x0, y0, x1, y1 = roi
            gray = gray[y0:y1 + 1, x0:x1 + 1]
            bgr = None if bgr is None else bgr[y0:y1 + 1, x0:x1 + 1]
            side = max(1, int(self.box[2] - self.box[0] + 1))
            scale = min(1.0, o.roi_face_px / side)
        if not getattr(self.detector, "uses_color", False):
            bgr = None  # only resize what the detector reads
        if scale < 1.0:
            size = (max(1, round(gray.shape[1] * scale)), max(1, round(gray.shape[0] * scale)))
            gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
            bgr = None if bgr is None else cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
        else:
            gray = np.ascontiguousarray(gray)
            bgr = None if bgr is None else np.ascontiguousarray(bgr)
        boxes = np.asarray(self.detector.detect(gray, bgr), dtype=np.float64).reshape(-1, 4)
        self.detections += 1
        if len(boxes):
            boxes = boxes / scale + (x0, y0, x0, y0)
        return np.round(boxes).astype(np.int64)

    def _choose(self, boxes: np.ndarray) -> np.ndarray:
        """The driver among several faces: the one overlapping the track most, else the
        largest."""
        if self.box is not None and len(boxes) > 1:
            overlaps = [_iou(self.box, b) for b in boxes]
            best = int(np.argmax(overlaps))
            if overlaps[best] > 0.3:
                return boxes[best]
        return boxes[0]

    # -- one frame -------------------------------------------------------------------
    def plausible(self, box: np.ndarray, previous: np.ndarray | None, width: int,
                  height: int) -> str | None:
        """None for a plausible tracked box, else why not (module notes)."""
        o = self.options
        side = float(box[2] - box[0])
        if side < o.min_face_px:
            return "shape collapsed"
        if _inside_fraction(box, width, height) < o.min_inside:
            return "face left the frame"
        if previous is not None:
            prev_side = max(1.0, float(previous[2] - previous[0]))
            jump = np.hypot((box[0] + box[2] - previous[0] - previous[2]) / 2,
                            (box[1] + box[3] - previous[1] - previous[3]) / 2)
            if jump > o.max_jump * prev_side:
                return "jump too large"
            if abs(side / prev_side - 1.0) > o.max_scale_change:
                return "size changed too fast"
        return None

    def step(self, gray: np.ndarray, bgr: np.ndarray | None = None) -> TrackResult:
        """The driver's face in this frame (module notes)."""
        o, clock = self.options, self._clock
        height, width = gray.shape
        due = self.box is None or self._since_detection >= o.detect_every - 1
        detect_ms = landmarks_ms = track_ms = 0.0
        reason = ("no track" if self.box is None else "every K frames") if due else None
        points, faces = None, None
        if not due:  # follow the previous shape
            t0 = clock()
            points = self.backend.predict(gray, self.box)
            t1 = clock()
            new_box = self.shape_box(points)
            why = self.plausible(new_box, self.box, width, height)
            track_ms += (clock() - t1) * 1e3
            landmarks_ms += (t1 - t0) * 1e3
            if why is None:
                self.box = new_box
                self._since_detection += 1
                return TrackResult(self.box, points, None, False, None, 0.0, landmarks_ms,
                                   track_ms)
            reason, due = why, True
            self.redetections += 1
        t0 = clock()
        boxes = self._detect(gray, bgr)
        detect_ms = (clock() - t0) * 1e3
        self._since_detection = 0
        faces = len(boxes)
        if faces == 0:
            self._misses += 1
            if self.box is not None and self._misses < o.lost_after_misses and points is None:
                t0 = clock()  # the detector missed: keep following the shape for now
                points = self.backend.predict(gray, self.box)
                landmarks_ms += (clock() - t0) * 1e3
                new_box = self.shape_box(points)
                if self.plausible(new_box, self.box, width, height) is None:
                    self.box = new_box
                    return TrackResult(self.box, points, 0, True, reason, detect_ms,
                                       landmarks_ms, track_ms)
            self.box = None
            return TrackResult(None, None, 0, True, reason, detect_ms, landmarks_ms, track_ms)
        self._misses = 0
        box = self._choose(boxes)
        t0 = clock()
        points = self.backend.predict(gray, box)
        if self.refine:  # predict again in the model's own box convention (module notes)
            refined = self.shape_box(points)
            if self.plausible(refined, box, width, height) is None:
                box, points = refined, self.backend.predict(gray, refined)
        landmarks_ms += (clock() - t0) * 1e3
        self.box = self.shape_box(points)
        return TrackResult(box, points, faces, True, reason, detect_ms, landmarks_ms, track_ms)
