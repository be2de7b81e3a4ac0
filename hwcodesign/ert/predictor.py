"""The float reference predictor: dlib's ``shape_predictor`` algorithm, vectorised over faces.

For each cascade, exactly as dlib computes it (same float32/float64 steps, same order):

1. fit the similarity transform A (2x2, no translation) taking the mean shape to the current
   shape (least squares, Umeyama; in float64, then rounded to float32 as dlib does);
2. place each feature-pool pixel at ``A @ delta + current[anchor]`` (float32), map it from the
   unit box to the image (float64) and round to the nearest pixel (``floor(v + 0.5)``); pixels
   outside the image read as 0;
3. walk every tree: at node i go to 2i+1 if ``pixel[idx1] - pixel[idx2] > thresh`` else 2i+2;
4. add the reached leaves to the current shape, one tree after another (float32, in tree order,
   so the rounding is dlib's).

The box is dlib's inclusive rectangle (left, top, right, bottom): unit coordinate (0, 0) is the
top-left pixel, (1, 1) the bottom-right one.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import ConfigError
from .model import ERTModel

try:
    from ._native import cascade_one as _c_cascade_one
    from ._native import forest_sum as _c_forest_sum
except ImportError:  # pragma: no cover - only without a C compiler at install time
    _c_forest_sum = _c_cascade_one = None


def similarity_to(reference: np.ndarray, current: np.ndarray) -> np.ndarray:
    """2x2 similarity matrices (B, 2, 2) float32 best mapping ``reference`` (N, 2) onto each
    ``current[b]`` (B, N, 2) in the least-squares sense, rotation and scale only.

    The closed form [[p, -q], [q, p]] with p = sum(f.t) / sum(|f|^2), q = sum(f x t) / sum(|f|^2)
    over the centred points equals the SVD-based Umeyama solution dlib uses (for a 2x2
    cross-covariance the optimal proper rotation and scale reduce to it).
    """
    if reference.shape[0] == 1:  # dlib uses the identity for a single landmark
        return np.broadcast_to(np.eye(2, dtype=np.float32), (current.shape[0], 2, 2)).copy()
    p, q = _similarity_pq(*_centred(reference), current)
    out = np.empty((current.shape[0], 2, 2), dtype=np.float32)
    out[:, 0, 0] = p
    out[:, 0, 1] = -q
    out[:, 1, 0] = q
    out[:, 1, 1] = p
    return out


def _centred(reference: np.ndarray) -> tuple[np.ndarray, float]:
    """The reference shape minus its centroid (float64) and its squared norm."""
    f = reference.astype(np.float64)
    f = f - f.mean(axis=0)
    return f, float((f * f).sum())


def _similarity_pq(f: np.ndarray, norm: float, current: np.ndarray):
    """p, q (B,) float64 of :func:`similarity_to` for the centred reference ``f`` of squared
    norm ``norm`` (N > 1).  One definition for the batched and the single-face paths, so that
    both round alike (the correlations are numpy matrix products, whose summation order is
    the BLAS library's)."""
    t = current.astype(np.float64)
    t -= np.add.reduce(t, axis=1, keepdims=True) / t.shape[1]  # t.mean(axis=1), leaner
    if norm == 0:
        return np.ones(current.shape[0]), np.zeros(current.shape[0])
    p = (t[:, :, 0] @ f[:, 0] + t[:, :, 1] @ f[:, 1]) / norm
    q = (t[:, :, 1] @ f[:, 0] - t[:, :, 0] @ f[:, 1]) / norm
    return p, q


def as_boxes(boxes) -> np.ndarray:
    """Validate boxes as an int64 (B, 4) array of inclusive (left, top, right, bottom)."""
    b = np.asarray(boxes)
    if b.ndim == 1 and b.size == 4:
        b = b[None]
    if b.ndim != 2 or b.shape[1] != 4:
        raise ConfigError(f"boxes must be (n, 4) as (left, top, right, bottom), got shape "
                          f"{b.shape}")
    if b.size and not np.issubdtype(b.dtype, np.integer):
        if not np.all(np.isfinite(b)) or np.any(b != np.round(b)):
            raise ConfigError("box coordinates must be whole pixels")
    return b.astype(np.int64)


class ShapePredictor:
    """Predict landmarks with an :class:`ERTModel`, the way ``dlib.shape_predictor`` does.

    >>> pred = ShapePredictor(load_dat("shape_predictor_68_face_landmarks.dat"))
    >>> pts = pred.predict(gray, [(l, t, r, b)])      # (1, 68, 2) float64 image coordinates
    """

    def __init__(self, model: ERTModel, backend: str = "auto"):
        if backend not in ("auto", "c", "numpy"):
            raise ConfigError(f"backend must be 'auto', 'c' or 'numpy', got {backend!r}")
        if backend == "c" and _c_forest_sum is None:
            raise ConfigError("backend 'c' needs the compiled helper, which is not built")
        self.backend = "c" if backend == "auto" and _c_forest_sum is not None else backend
        self.model = model
        n2 = 2 * model.n_landmarks
        self._mean = model.mean_shape.astype(np.float32)
        self._ref, self._ref_norm = _centred(self._mean)  # similarity_to's, for one face
        self._pools = [(np.ascontiguousarray(c.anchor_idx, dtype=np.intp),
                        np.ascontiguousarray(c.deltas, dtype=np.float32))
                       for c in model.cascades]
        # flattened per cascade for single-gather access: (T*S,) indices and (T*L, 2N) leaves
        self._flat = []
        for c in model.cascades:
            t, s = c.split_thresh.shape
            self._flat.append((
                np.ascontiguousarray(c.split_idx[:, :, 0].reshape(-1), dtype=np.intp),
                np.ascontiguousarray(c.split_idx[:, :, 1].reshape(-1), dtype=np.intp),
                np.ascontiguousarray(c.split_thresh.reshape(-1)),
                np.ascontiguousarray(c.leaves.reshape(-1, n2)),
                np.arange(t, dtype=np.intp) * s,
                np.arange(t, dtype=np.intp) * (s + 1),
            ))

    def predict(self, image: np.ndarray, boxes) -> np.ndarray:
        """Landmarks (B, N, 2) float64 in image pixels for the faces ``boxes`` of one image.

        ``image`` is uint8 grayscale (H, W); ``boxes`` (B, 4) inclusive (left, top, right,
        bottom).  Round with :func:`hwcodesign.ert.metrics.round_like_dlib` to get dlib's
        integer points.
        """
        if self.backend == "c":
            img, b = np.asarray(image), as_boxes(boxes)
            if len(b) == 1 and img.dtype == np.uint8 and img.ndim == 2:
                return self._predict_one(np.ascontiguousarray(img), b[0])
        return self.predict_many([(image, boxes)])

    def _predict_one(self, image: np.ndarray, box: np.ndarray) -> np.ndarray:
        """One face, every cascade in one C call (``cascade_one``): the batched path's very
        arithmetic without its per-cascade numpy overhead, which dominates for one face."""
        n = self.model.n_landmarks
        left, top = float(box[0]), float(box[1])
        geometry = np.array([left, top, float(box[2]) - left, float(box[3]) - top])
        current = self._mean.reshape(-1).copy()
        height, width = image.shape
        shape = current.reshape(1, n, 2)
        p, q = 1.0, 0.0  # the identity for a single landmark, as similarity_to
        for cas, (anchor, deltas), (idx1, idx2, thresh, leaves, _, _) in zip(
                self.model.cascades, self._pools, self._flat):
            if n > 1:
                pq = _similarity_pq(self._ref, self._ref_norm, shape)
                p, q = float(pq[0][0]), float(pq[1][0])
            _c_cascade_one(image, width, height, geometry, p, q, anchor, deltas, idx1, idx2,
                           thresh, leaves, cas.n_trees, cas.depth, current)
        out = np.empty((1, n, 2))
        unit = current.reshape(n, 2).astype(np.float64)
        out[0, :, 0] = geometry[2] * unit[:, 0] + left
        out[0, :, 1] = geometry[3] * unit[:, 1] + top
        return out

    def predict_many(self, items: Iterable[tuple[np.ndarray, Sequence]]) -> np.ndarray:
        """Predict a batch that spans several images: ``items`` is [(gray image, boxes), ...];
        returns the landmarks of all faces, in order, as (B, N, 2) float64."""
        return self.predict_batch(FaceBatch.from_items(items))

    def predict_batch(self, batch: FaceBatch) -> np.ndarray:
        """Landmarks (B, N, 2) float64 in image pixels for the faces of a :class:`FaceBatch`."""
        n = self.model.n_landmarks
        if batch.n_faces == 0:
            return np.zeros((0, n, 2))
        if batch.n_faces == 1 and self.backend == "c":
            base, w, h = int(batch.base[0, 0]), int(batch.width[0, 0]), int(batch.height[0, 0])
            return self._predict_one(batch.pixels[base:base + w * h].reshape(h, w),
                                     batch.boxes[0])
        current = np.broadcast_to(self._mean, (batch.n_faces, n, 2)).copy()
        for cas, (idx1, idx2, thresh, leaves, split_base, leaf_base) in zip(self.model.cascades,
                                                                             self._flat):
            feat = batch.features(self._mean, current, cas.anchor_idx, cas.deltas)
            acc = current.reshape(batch.n_faces, 2 * n)
            if self.backend == "c":
                _c_forest_sum(feat, idx1, idx2, thresh, leaves, cas.n_trees, cas.depth, acc)
            else:
                self._forest_sum_numpy(feat, idx1, idx2, thresh, leaves, split_base, leaf_base,
                                       cas.depth, acc)
            current = acc.reshape(batch.n_faces, n, 2)
        return batch.to_image(current)

    @staticmethod
    def _forest_sum_numpy(feat, idx1, idx2, thresh, leaves, split_base, leaf_base, depth, acc):
        """Numpy twin of the C forest walk: all trees a level at a time, then the leaves added
        tree after tree (the order dlib adds them, so the float32 rounding is the same)."""
        feat = feat.astype(np.int16)  # pixel differences need a sign
        rows = np.arange(feat.shape[0])[:, None]
        node = np.zeros((feat.shape[0], len(split_base)), dtype=np.intp)  # (B, T)
        for _ in range(depth):
            s = split_base + node
            go_left = (feat[rows, idx1[s]] - feat[rows, idx2[s]]) > thresh[s]
            node = 2 * node + 2 - go_left
        leaf_rows = (node - (2 ** depth - 1) + leaf_base).T.copy()  # (T, B) rows of ``leaves``
        for t in range(leaf_rows.shape[0]):
            acc += leaves[leaf_rows[t]]


class FaceBatch:
    """Faces to read pixels from: their images in one flat buffer and their boxes.

    Holds, per face, where its image starts in the buffer, the image's size and the box's
    unit-box <-> image mapping (x = left + (right - left) * u, likewise y), which is dlib's
    ``unnormalizing_tform``.  The trainer and the predictor read feature pixels through it.
    """

    def __init__(self, images: list[np.ndarray], image_of_face: np.ndarray, boxes: np.ndarray):
        sizes = np.array([im.size for im in images], dtype=np.int64)
        self.pixels = np.concatenate([im.reshape(-1) for im in images] + [np.zeros(1, np.uint8)])
        self.outside = len(self.pixels) - 1  # index of the extra zero pixel
        self.image_of_face = np.asarray(image_of_face, dtype=np.intp)
        self.base = (np.cumsum(sizes) - sizes)[self.image_of_face][:, None]
        self.width = np.array([im.shape[1] for im in images])[self.image_of_face][:, None]
        self.height = np.array([im.shape[0] for im in images])[self.image_of_face][:, None]
        self.boxes = as_boxes(boxes)
        box = self.boxes.astype(np.float64)
        self.left, self.top = box[:, 0:1], box[:, 1:2]
        self.scale_x, self.scale_y = box[:, 2:3] - self.left, box[:, 3:4] - self.top

    @classmethod
    def from_items(cls, items: Iterable[tuple[np.ndarray, Sequence]]) -> FaceBatch:
        """From [(uint8 gray image, boxes), ...]; an image given several times is stored once."""
        images, image_of_face, all_boxes, seen = [], [], [], {}
        for image, boxes in items:
            img = np.asarray(image)
            if img.dtype != np.uint8 or img.ndim != 2:
                raise ConfigError(f"images must be uint8 grayscale (H, W), got {img.dtype} "
                                  f"{img.shape}; convert with hwcodesign.data.to_gray")
            b = as_boxes(boxes)
            if id(img) not in seen:
                seen[id(img)] = len(images)
                images.append(img)
            image_of_face.append(np.full(len(b), seen[id(img)], dtype=np.intp))
            all_boxes.append(b)
        if not all_boxes:
            return cls([], np.zeros(0, np.intp), np.zeros((0, 4), np.int64))
        return cls(images, np.concatenate(image_of_face), np.concatenate(all_boxes))

    @property
    def n_faces(self) -> int:
        return len(self.boxes)

    def select(self, faces: np.ndarray) -> FaceBatch:
        """A batch of the given face indices (repeats allowed), sharing this pixel buffer."""
        out = object.__new__(FaceBatch)
        out.pixels, out.outside = self.pixels, self.outside
        for name in ("image_of_face", "base", "width", "height", "boxes", "left", "top",
                     "scale_x", "scale_y"):
            setattr(out, name, getattr(self, name)[faces])
        return out

    def features(self, mean: np.ndarray, current: np.ndarray, anchor_idx: np.ndarray,
                 deltas: np.ndarray, chunk: int = 256) -> np.ndarray:
        """Feature-pool pixel values (B, P) uint8 for shapes ``current`` (B, N, 2), dlib's
        ``extract_feature_pixel_values``: ``A @ delta + current[anchor]`` in float32 with A the
        similarity from ``mean`` to each shape, rounded to the nearest pixel, 0 outside.
        Computed ``chunk`` faces at a time to bound the temporaries."""
        out = np.empty((len(current), len(anchor_idx)), dtype=np.uint8)
        for a in range(0, len(current), chunk):
            b = min(a + chunk, len(current))
            tform, anchor = similarity_to(mean, current[a:b]), current[a:b, anchor_idx, :]
            d = deltas
            ux = tform[:, 0:1, 0] * d[:, 0] + tform[:, 0:1, 1] * d[:, 1] + anchor[:, :, 0]
            uy = tform[:, 1:2, 0] * d[:, 0] + tform[:, 1:2, 1] * d[:, 1] + anchor[:, :, 1]
            px = np.floor(self.scale_x[a:b] * ux.astype(np.float64) + self.left[a:b] + 0.5)
            py = np.floor(self.scale_y[a:b] * uy.astype(np.float64) + self.top[a:b] + 0.5)
            inside = (px >= 0) & (py >= 0) & (px < self.width[a:b]) & (py < self.height[a:b])
            flat = np.where(inside, self.base[a:b] + py * self.width[a:b] + px, self.outside)
            out[a:b] = self.pixels[flat.astype(np.intp)]
        return out

    def to_image(self, unit: np.ndarray) -> np.ndarray:
        """Unit-box shapes (B, N, 2) float32 -> image coordinates (B, N, 2) float64."""
        out = np.empty(unit.shape)
        out[:, :, 0] = self.scale_x * unit[:, :, 0].astype(np.float64) + self.left
        out[:, :, 1] = self.scale_y * unit[:, :, 1].astype(np.float64) + self.top
        return out

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        """Image points (B, N, 2) -> unit-box coordinates (B, N, 2) float32, dlib's
        ``normalizing_tform`` (computed in float64, stored as float, as dlib stores it)."""
        out = np.empty(points.shape, dtype=np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[:, :, 0] = (points[:, :, 0] - self.left) / self.scale_x
            out[:, :, 1] = (points[:, :, 1] - self.top) / self.scale_y
        return out
