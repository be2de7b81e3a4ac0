"""Augmentation of labelled faces: the left/right mirror permutations of dlib's 68- and 5-point
schemes and :func:`augment`, one random variant of an image with its boxes and landmarks (flip,
brightness, rotation and scale; optionally blur, sensor noise and a grey "night" look).

Conventions (the package's): boxes are dlib's inclusive ``(left, top, right, bottom)`` integer
rectangles and landmarks ``(x, y)`` with the origin at the centre of the top-left pixel, so a
horizontal flip maps ``x`` to ``W - 1 - x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Choice, Config, Integer, Pair, Real
from ..errors import ConfigError

__all__ = ["MIRROR_5", "MIRROR_68", "Augmentation", "augment", "mirror_permutation",
           "photometric"]

def _mirror_68() -> tuple[int, ...]:
    jaw = list(range(16, -1, -1))                      # 0..16 reversed
    brows = list(range(26, 21, -1)) + list(range(21, 16, -1))  # 17..21 <-> 26..22
    bridge = [27, 28, 29, 30]
    nostrils = list(range(35, 30, -1))                 # 31..35 reversed
    eyes = [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    outer_mouth = list(range(54, 47, -1)) + list(range(59, 54, -1))  # 48..54, 55..59 reversed
    inner_mouth = list(range(64, 59, -1)) + [67, 66, 65]              # 60..64 reversed, 65<->67
    return tuple(jaw + brows + bridge + nostrils + eyes + outer_mouth + inner_mouth)


#: Left/right mirror permutation of the 68-point iBUG 300-W scheme: point ``i`` of a
#: horizontally flipped face is point ``MIRROR_68[i]`` of the original (mirrored).
MIRROR_68: tuple[int, ...] = _mirror_68()

#: The same for dlib's 5-point model (``shape_predictor_5_face_landmarks.dat``): points 0, 1
#: are one eye's outer and inner corner, 2, 3 the other eye's, 4 the bottom of the nose.
#: Found by flipping dlib's example faces and matching the 5-point model's predictions.
MIRROR_5: tuple[int, ...] = (2, 3, 0, 1, 4)

_MIRRORS = {68: MIRROR_68, 5: MIRROR_5}


def mirror_permutation(n_landmarks: int) -> np.ndarray:
    """The mirror permutation for ``n_landmarks`` points (68 or 5) as an int array.

    Raises ConfigError for other landmark counts (no left/right correspondence is known).
    """
    perm = _MIRRORS.get(int(n_landmarks))
    if perm is None:
        raise ConfigError(
            f"no left/right mirror permutation is known for {n_landmarks} landmarks (only for "
            f"{', '.join(str(k) for k in sorted(_MIRRORS))}); set the flip probability to 0")
    return np.array(perm, dtype=np.intp)


# ----------------------------------------------------------------------------- augmentation

BORDERS = ("replicate", "constant")


@dataclass(frozen=True)
class Augmentation(Config):
    """Random variations applied by :func:`augment`, all drawn independently per variant.

    * ``flip_prob``: probability of a horizontal flip (0..1).
    * ``max_rotation``: rotation angle drawn uniformly in ``[-max_rotation, max_rotation]``
      degrees (0..180), about the image centre.
    * ``scale_range``: ``(low, high)`` scale factor drawn uniformly, ``0 < low <= high <= 10``,
      about the image centre.
    * ``brightness_range``: ``(low, high)`` integer grey-level offset drawn uniformly (both ends
      included), -255..255; the result is clipped to 0..255.
    * ``border``: how pixels that the rotation/scale brings in from outside the image are filled:
      ``"replicate"`` (the nearest edge pixel; the default, it adds no artificial edges) or
      ``"constant"`` (black, 0).
    * ``seed``: non-negative integer seed; :func:`distill` derives every image's random
      stream from it and the image's file name, so the same seed gives the same dataset.
    * ``blur_prob`` (0..1) and ``blur_sigma`` ``(low, high)`` pixels (0.1..10): a Gaussian blur
      of a drawn sigma (defocus, motion), with that probability.
    * ``noise_prob`` (0..1) and ``noise_std`` ``(low, high)`` grey levels (0..64): Gaussian
      sensor noise of a drawn standard deviation, with that probability.
    * ``night_prob`` (0..1): the grey look of a night-time (near-infrared or low-light) cabin
      camera: a gamma of 1.4..2.2 darkens the mid-tones, contrast drops to 45..70 %, and
      noise of 2..5 grey levels is added.

    The last three default to off; while all three are 0, :func:`augment` draws exactly what it
    drew before they existed, so earlier datasets are reproduced byte for byte.
    Invalid values raise ConfigError naming the field.
    """

    flip_prob: float = 0.5
    max_rotation: float = 10.0
    scale_range: tuple[float, float] = (0.9, 1.1)
    brightness_range: tuple[int, int] = (-20, 20)
    border: str = "replicate"
    seed: int = 0
    blur_prob: float = 0.0
    blur_sigma: tuple[float, float] = (0.5, 1.5)
    noise_prob: float = 0.0
    noise_std: tuple[float, float] = (1.0, 6.0)
    night_prob: float = 0.0

    WHAT = "augmentation"
    CONSTRAINTS = {
        "flip_prob": Real(0, 1, as_float=True),
        "max_rotation": Real(0, 180, as_float=True, description="a number of degrees in [0, 180]"),
        "scale_range": Pair(Real(0, 10, closed="right", as_float=True), ordered=True),
        "brightness_range": Pair(Integer(-255, 255), ordered=True),
        "border": Choice(BORDERS),
        "seed": Integer(0, None),
        "blur_prob": Real(0, 1, as_float=True),
        "blur_sigma": Pair(Real(0.1, 10, as_float=True), ordered=True),
        "noise_prob": Real(0, 1, as_float=True),
        "noise_std": Pair(Real(0, 64, as_float=True), ordered=True),
        "night_prob": Real(0, 1, as_float=True),
    }

    def describe(self) -> str:
        """The options in words, as the datasets' comments record them."""
        text = (f"flip {self.flip_prob:g}, rotation +-{self.max_rotation:g} deg, scale "
                f"{self.scale_range[0]:g}..{self.scale_range[1]:g}, brightness "
                f"{self.brightness_range[0]:+d}..{self.brightness_range[1]:+d}, border "
                f"{self.border}, seed {self.seed}")
        if self.photometric:
            text += (f", blur {self.blur_prob:g} (sigma {self.blur_sigma[0]:g}.."
                     f"{self.blur_sigma[1]:g}), noise {self.noise_prob:g} (std "
                     f"{self.noise_std[0]:g}..{self.noise_std[1]:g}), night {self.night_prob:g}")
        return text

    @property
    def photometric(self) -> bool:
        """Whether blur, noise or the night look can happen (they draw more random numbers)."""
        return self.blur_prob > 0 or self.noise_prob > 0 or self.night_prob > 0


def _round(v):
    return np.floor(np.asarray(v, dtype=np.float64) + 0.5)


def augment(gray: np.ndarray, boxes, landmarks, aug: Augmentation,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One random variant of an image and its labelled faces.

    ``gray`` is a uint8 (H, W) image, ``boxes`` (B, 4) inclusive integer boxes, ``landmarks``
    (B, N, 2) image coordinates (NaN rows allowed).  Returns ``(gray2, boxes2, landmarks2)`` of
    the same shapes (int64 boxes, float64 landmarks); the image keeps its size.

    Steps, each drawn from ``rng`` in this fixed order (all four values are always drawn):

    1. with probability ``aug.flip_prob`` a horizontal flip: ``x' = W - 1 - x``; boxes are
       mirrored exactly (``left' = W - 1 - right``), landmarks mirrored and renumbered with
       :func:`mirror_permutation` (so N must be 68 or 5 whenever ``flip_prob > 0``);
    2. a brightness offset added to every pixel, clipped to 0..255;
    3. one affine, rotation by the drawn angle (degrees, positive counter-clockwise as the
       image is displayed: OpenCV's ``getRotationMatrix2D`` convention) and scaling by the
       drawn factor about the image centre ``((W - 1) / 2, (H - 1) / 2)``, applied to the
       image with ``cv2.warpAffine`` (bilinear, border as ``aug.border``) and to the
       landmarks exactly.  A box keeps its centre on the affine and has its width and height
       multiplied by the scale factor and rounded (a detector's box around a slightly rotated
       face is about the same size); it stays an inclusive integer box.  With no rotation and
       scale 1 the boxes are unchanged.

    4. only when ``aug.photometric``: blur, night look and noise as :func:`photometric`
       draws them (they leave boxes and landmarks as they are).

    Faces may end up partly outside the image; :func:`distill` drops those.
    """
    import cv2

    img = np.asarray(gray)
    if img.dtype != np.uint8 or img.ndim != 2:
        raise ConfigError(f"augment needs a uint8 grayscale (H, W) image, got {img.dtype} "
                          f"{img.shape}")
    h, w = img.shape
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 4).copy()
    lm = np.array(landmarks, dtype=np.float64, copy=True)
    if lm.ndim != 3 or lm.shape[2] != 2 or lm.shape[0] != len(b):
        raise ConfigError(f"landmarks must be (faces, points, 2) with one face per box, got "
                          f"shape {lm.shape} for {len(b)} boxes")
    perm = mirror_permutation(lm.shape[1]) if aug.flip_prob > 0 else None

    flip = bool(rng.random() < aug.flip_prob)
    angle = float(rng.uniform(-aug.max_rotation, aug.max_rotation))
    scale = float(rng.uniform(*aug.scale_range))
    offset = int(rng.integers(aug.brightness_range[0], aug.brightness_range[1], endpoint=True))

    out = img
    if flip:
        out = np.ascontiguousarray(out[:, ::-1])
        b = np.stack([w - 1 - b[:, 2], b[:, 1], w - 1 - b[:, 0], b[:, 3]], axis=1)
        lm = lm[:, perm]
        lm[..., 0] = w - 1 - lm[..., 0]
    if offset:
        out = np.clip(out.astype(np.int16) + offset, 0, 255).astype(np.uint8)

    if angle != 0.0 or scale != 1.0:
        centre = ((w - 1) / 2.0, (h - 1) / 2.0)
        m = cv2.getRotationMatrix2D(centre, angle, scale)  # 2x3, float64
        border = cv2.BORDER_REPLICATE if aug.border == "replicate" else cv2.BORDER_CONSTANT
        out = cv2.warpAffine(out, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=border,
                             borderValue=0)
        lm = lm @ m[:, :2].T + m[:, 2]
        if len(b):
            cx = (b[:, 0] + b[:, 2]) / 2.0
            cy = (b[:, 1] + b[:, 3]) / 2.0
            c2 = np.stack([cx, cy], axis=1) @ m[:, :2].T + m[:, 2]
            bw = np.maximum(1, _round((b[:, 2] - b[:, 0] + 1) * scale))
            bh = np.maximum(1, _round((b[:, 3] - b[:, 1] + 1) * scale))
            left = _round(c2[:, 0] - (bw - 1) / 2.0)
            top = _round(c2[:, 1] - (bh - 1) / 2.0)
            b = np.stack([left, top, left + bw - 1, top + bh - 1], axis=1).astype(np.int64)
    if aug.photometric:
        out = photometric(out, aug, rng)
    return np.ascontiguousarray(out, dtype=np.uint8), b.astype(np.int64), lm


def photometric(gray: np.ndarray, aug: Augmentation, rng: np.random.Generator) -> np.ndarray:
    """Blur, night look and sensor noise of a uint8 image, as ``aug`` sets them.

    Draws, in this order and always all of them: the blur's chance and sigma, the night look's
    chance, gamma, contrast and noise level, the noise's chance and level, and then one normal
    deviate per pixel when noise (of either kind) is added.  Blur is ``cv2.GaussianBlur``
    (border replicated); the night look maps ``v`` to ``128 + c * (255 * (v / 255) ** gamma
    - 128)``, darker mid-tones with less contrast about mid-grey; noise is added before the
    single rounding and clipping to 0..255.
    """
    import cv2

    blur = rng.random() < aug.blur_prob
    sigma = float(rng.uniform(*aug.blur_sigma))
    night = rng.random() < aug.night_prob
    gamma, contrast = float(rng.uniform(1.4, 2.2)), float(rng.uniform(0.45, 0.70))
    night_std = float(rng.uniform(2.0, 5.0))
    noisy = rng.random() < aug.noise_prob
    std = float(rng.uniform(*aug.noise_std))
    if not (blur or night or noisy):
        return gray
    out = gray
    if blur:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REPLICATE)
    value = out.astype(np.float64)
    if night:
        value = 128.0 + contrast * (255.0 * (value / 255.0) ** gamma - 128.0)
    total_std = float(np.hypot(night_std if night else 0.0, std if noisy else 0.0))
    if total_std > 0:
        value = value + rng.normal(0.0, total_std, value.shape)
    return np.clip(np.floor(value + 0.5), 0, 255).astype(np.uint8)


