"""MTCNN face detection (Zhang et al. 2016) with the zoo's P-, R- and O-Nets: dense with the
pretrained weights of the shared data folder, or any stage replaced by a codebook-compressed
stage-wise checkpoint (``hwcodesign compress`` / :class:`~hwcodesign.cnn.stagewise.
StagewiseCompressor` on that stage).

The cascade, on an RGB image scaled to [-1, 1) ((v - 127.5) / 128):

1. P-Net on an image pyramid (scale factor ``factor``, smallest face ``min_face`` pixels):
   every 12x12 window (stride 2) with face probability >= ``thresholds[0]`` is a candidate;
   non-maximum suppression (IoU 0.5) per scale, then 0.7 over all scales; box regression;
   squared boxes.
2. R-Net on 24x24 crops: probability >= ``thresholds[1]``, NMS 0.7, regression, squares.
3. O-Net on 48x48 crops: probability >= ``thresholds[2]``, regression, NMS 0.7 by the smaller
   box's area.

Crops outside the image read as zeros.  Boxes are returned as dlib's inclusive (left, top,
right, bottom), largest first.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from ..errors import ConfigError

STAGES = ("pnet", "rnet", "onet")


def _nms(boxes: np.ndarray, scores: np.ndarray, threshold: float, by_min: bool = False
         ) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression, best score first (IoU, or overlap over
    the smaller area with ``by_min``)."""
    if len(boxes) == 0:
        return np.zeros(0, np.intp)
    x1, y1, x2, y2 = boxes.T
    area = (x2 - x1 + 1) * (y2 - y1 + 1)
    order = np.argsort(-scores, kind="stable")
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        w = np.maximum(0.0, np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]) + 1)
        h = np.maximum(0.0, np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]) + 1)
        inter = w * h
        denom = np.minimum(area[i], area[rest]) if by_min else area[i] + area[rest] - inter
        order = rest[inter / denom <= threshold]
    return np.array(keep, np.intp)


def _regress(boxes: np.ndarray, reg: np.ndarray) -> np.ndarray:
    w = boxes[:, 2] - boxes[:, 0] + 1
    h = boxes[:, 3] - boxes[:, 1] + 1
    return boxes + reg * np.stack([w, h, w, h], axis=1)


def _square(boxes: np.ndarray) -> np.ndarray:
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    side = np.maximum(w, h)
    out = boxes.copy()
    out[:, 0] = boxes[:, 0] + w * 0.5 - side * 0.5
    out[:, 1] = boxes[:, 1] + h * 0.5 - side * 0.5
    out[:, 2:4] = out[:, 0:2] + side[:, None]
    return out


class MtcnnDetector:
    """The three-stage detector; ``checkpoints`` maps a stage (pnet, rnet, onet) to a stage-wise
    checkpoint (file or folder) that replaces its dense weights; ``weights_dir`` holds the
    dense ``pnet.pt``, ``rnet.pt``, ``onet.pt`` (default: the shared data folder's ``mtcnn``).
    The nets run with ``threads`` torch threads (restored afterwards)."""

    name = "mtcnn"
    uses_color = True

    def __init__(self, *, weights_dir: str | os.PathLike | None = None,
                 checkpoints: Mapping[str, str | os.PathLike] | None = None,
                 min_face: float = 40.0, factor: float = 0.709,
                 thresholds: tuple[float, float, float] = (0.6, 0.7, 0.7), threads: int = 1):
        import torch  # noqa: F401  (fails here, clearly, when torch is missing)

        from ..cnn.stagewise import load_checkpoint
        from ..cnn.zoo import load_mtcnn

        checkpoints = dict(checkpoints or {})
        unknown = sorted(set(checkpoints) - set(STAGES))
        if unknown:
            raise ConfigError(f"MTCNN checkpoint for an unknown stage {unknown[0]!r} (stages: "
                              f"{', '.join(STAGES)})")
        self.nets = {}
        for stage in STAGES:
            path = None if weights_dir is None else os.path.join(weights_dir, f"{stage}.pt")
            net = load_mtcnn(stage, path)
            if stage in checkpoints:
                net = load_checkpoint(net, checkpoints[stage])
            self.nets[stage] = net.eval()
        self.compressed = sorted(checkpoints)
        self.min_face, self.factor, self.thresholds = float(min_face), factor, thresholds
        # one thread by default: these convolutions are small, and more threads spinning on
        # a busy machine made a detection 7x slower (measured: 65 ms vs 475 ms on 2 cores)
        self.threads = int(threads)

    def describe(self) -> dict:
        """The detector for the session header."""
        return {"name": self.name, "compressed_stages": self.compressed,
                "min_face": self.min_face, "thresholds": list(self.thresholds)}

    def detect(self, gray: np.ndarray, bgr: np.ndarray | None = None) -> np.ndarray:
        """Face boxes (n, 4) int64, inclusive, largest first (empty when none), from the colour
        frame ``bgr`` when given (MTCNN was trained on colour), else from ``gray``."""
        import cv2
        import torch

        image = gray if bgr is None else bgr
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        else:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        data = (image.astype(np.float32) - 127.5) / 128.0
        threads = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                boxes = self._pnet(data)
                if len(boxes):
                    boxes = self._refine(data, boxes, "rnet", 24, self.thresholds[1])
                if len(boxes):
                    boxes = self._refine(data, boxes, "onet", 48, self.thresholds[2])
        finally:
            torch.set_num_threads(threads)
        if not len(boxes):
            return np.zeros((0, 4), np.int64)
        out = np.round(boxes[:, :4]).astype(np.int64)
        area = (out[:, 2] - out[:, 0] + 1) * (out[:, 3] - out[:, 1] + 1)
        return out[np.argsort(-area, kind="stable")]

    def _pnet(self, data: np.ndarray) -> np.ndarray:
        import cv2
        import torch

        h, w = data.shape[:2]
        scale = 12.0 / self.min_face
        found = []
        while min(h, w) * scale >= 12:
            sh, sw = int(np.ceil(h * scale)), int(np.ceil(w * scale))
            resized = cv2.resize(data, (sw, sh), interpolation=cv2.INTER_AREA)
            x = torch.from_numpy(np.ascontiguousarray(resized.transpose(2, 0, 1)))[None]
            reg, prob = self.nets["pnet"](x)
            p = prob[0, 1].numpy()
            rows, cols = np.nonzero(p >= self.thresholds[0])
            if rows.size:
                r = reg[0].numpy()[:, rows, cols].T
                cand = np.stack([np.floor((2 * cols + 1) / scale), np.floor((2 * rows + 1) / scale),
                                 np.floor((2 * cols + 12) / scale),
                                 np.floor((2 * rows + 12) / scale)], axis=1)
                score = p[rows, cols]
                keep = _nms(cand, score, 0.5)
                found.append(np.concatenate([cand[keep], score[keep, None], r[keep]], axis=1))
            scale *= self.factor
        if not found:
            return np.zeros((0, 5))
        allb = np.concatenate(found)
        keep = _nms(allb[:, :4], allb[:, 4], 0.7)
        allb = allb[keep]
        boxes = _square(_regress(allb[:, :4], allb[:, 5:9]))
        return np.concatenate([boxes, allb[:, 4:5]], axis=1)

    def _refine(self, data: np.ndarray, boxes: np.ndarray, stage: str, size: int,
                threshold: float) -> np.ndarray:
        import torch

        crops = np.stack([_crop(data, b, size) for b in boxes[:, :4]])
        x = torch.from_numpy(np.ascontiguousarray(crops.transpose(0, 3, 1, 2)))
        out = self.nets[stage](x)
        reg, prob = out[0].numpy(), out[-1][:, 1].numpy()
        keep = prob >= threshold
        boxes, reg, prob = boxes[keep, :4], reg[keep], prob[keep]
        if stage == "rnet":
            kept = _nms(boxes, prob, 0.7)
            boxes = _square(_regress(boxes[kept], reg[kept]))
            return np.concatenate([boxes, prob[kept, None]], axis=1)
        boxes = _regress(boxes, reg)
        kept = _nms(boxes, prob, 0.7, by_min=True)
        return np.concatenate([boxes[kept], prob[kept, None]], axis=1)


def _crop(data: np.ndarray, box: np.ndarray, size: int) -> np.ndarray:
    """The box's pixels (zeros outside the image) resized to size x size."""
    import cv2

    h, w = data.shape[:2]
    x1, y1, x2, y2 = (int(v) for v in np.round(box))
    x2, y2 = max(x2, x1), max(y2, y1)
    out = np.full((y2 - y1 + 1, x2 - x1 + 1, 3), -127.5 / 128.0, np.float32)  # black
    sx1, sy1, sx2, sy2 = max(x1, 0), max(y1, 0), min(x2, w - 1), min(y2, h - 1)
    if sx1 <= sx2 and sy1 <= sy2:
        out[sy1 - y1:sy2 - y1 + 1, sx1 - x1:sx2 - x1 + 1] = data[sy1:sy2 + 1, sx1:sx2 + 1]
    return cv2.resize(out, (size, size), interpolation=cv2.INTER_AREA)
