"""Leaf codebooks for the ERT: the leaves of each cascade shared through a VQ codebook or a
sparse dictionary, so that the model's leaf memory (about 65 MB for dlib's 68-point model at
float32) shrinks to what fits on chip.  This is Section 4 of the reference deliverable (weight
sharing by VQ and dictionary learning) applied to ERT leaves; the scope of a codebook is one
cascade (its leaves shrink from one cascade to the next).

With T trees of 2^d leaves per cascade, N landmarks and leaf vectors of 2N values:

- **VQ** (``method="vq"``, ``codewords=K``): k-means of the cascade's T * 2^d leaf vectors into
  K codewords (scikit-learn's ``KMeans``); every leaf stores the index of its codeword, and a
  tree adds its leaf's codeword to the shape.  Memory: K * 2N values + T * 2^d indices.
- **DL** (``method="dl"``, ``atoms=L``, ``nonzeros=alpha``): every leaf ~ D lambda with a
  dictionary D of L unit-norm atoms (2N values each) and a code lambda with at most alpha
  non-zeros (orthogonal matching pursuit).  By linearity a cascade's increment is
  sum_t D lambda_t = D (sum_t lambda_t): a tree adds its alpha coefficients into an L-vector,
  and the cascade does one D multiply at its end.  Memory: L * 2N atom values + T * 2^d * alpha
  (index, coefficient) pairs.  The atoms are seeded by k-means++ (scikit-learn's
  ``kmeans_plusplus``) on the leaf directions and refined by alternating OMP coding with the
  least-squares dictionary update (MOD, Engan et al. 1999).

Eye weight (``eye_weight=w``, 68-point models): both fits minimise a weighted squared error in
which the 24 coordinates of the 12 eye landmarks (36-47) count w times (the leaves are scaled
by the weights, fitted, and the codewords / atoms scaled back).  Eye closure is a few-pixel
motion of those 12 points; an unweighted fit spends its codewords on the other 56 and averages
the lids' motion away, so that the compressed model's eye aspect ratio barely drops when the
eyes close (``benchmarks/dsm_blink_variants.py`` measures it).

Fine-tuning (``samples`` given): cascade after cascade, the training faces (optionally with
jittered boxes) are run through the coded model so far; each face's leaves in this cascade are
then known, so the cascade's increment is linear in the shared codebook (VQ: a count of each
codeword, DL: the summed code lambda) and, for DL, in every leaf's coefficients.  The codebook
(VQ codewords, DL dictionary) is refitted by ridge-regularised least squares, the ridge pulling
it towards the fitted codebook, to one of three goals (``finetune_target``):

- ``"residual"``: the training residual, target shape minus current shape (needs landmarks);
- ``"teacher"``: what the source cascade adds for the same faces and leaves (distillation; no
  landmarks needed);
- ``"trajectory"``: the source model's own shape after this cascade, run on the same faces,
  minus the coded model's current shape (distillation that also takes back the error the
  earlier coded cascades left, while each cascade keeps the share of the work the source gave
  it; the residual goal instead asks every cascade for the whole remaining error, which the
  source's shrunken cascades never made, and overshoots).

With ``finetune_codes`` (DL) every leaf's coefficients are refitted first, by the same ridge
least squares with the atoms and their choice per leaf fixed: a face's increment is
sum over its leaves' slots of coefficient * atom, so the normal matrix of the slots is the
faces' co-occurrence count of two slots times the inner product of their atoms.  Up to
``_MAX_SLOTS_PER_SOLVE`` slots are solved at once, larger cascades in consecutive groups of
trees, each against what the others leave (one Gauss-Seidel pass).  The leaf-to-codeword
assignments and the DL atom choices stay fixed.

The integer form of both (widths, rounding, overflow) is :func:`hwcodesign.quantize.quantize_ert`
with ``leaf_codebook=``; see :mod:`hwcodesign.quantize.fixed_ert`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..codebook_fit import (
    dense_codes,
    kmeans,
    kmeans_plusplus_rows,
    omp,
    unit_columns,
    update_dictionary,
)
from ..config import Boolean, Choice, Config, Integer, Real
from ..errors import ConfigError, DatasetError
from ..ert.model import Cascade, ERTModel
from .scaling import most_frac, per_leaf_scales, to_fixed

METHODS = ("vq", "dl")

#: allowed range (inclusive) of the integer fields
_RANGES = {
    "codewords": (2, 65536),
    "atoms": (1, 4096),
    "nonzeros": (1, 32),
    "dl_iterations": (0, 200),
    "finetune_jitter": (0, 1000),
    "seed": (0, 2 ** 32 - 1),
}
FINETUNE_TARGETS = ("residual", "teacher", "trajectory")
#: the eye landmarks of the 68-point markup (iBUG 300-W: 36-41 one eye, 42-47 the other)
EYE_LANDMARKS_68 = range(36, 48)


@dataclass(frozen=True)
class LeafCodebookSpec(Config):
    """How to compress the leaves of every cascade.

    - ``method``: ``"vq"`` or ``"dl"``.
    - ``codewords``: VQ, codewords K per cascade (2..65536, at most the cascade's leaves).
    - ``atoms``: DL, atoms L per cascade (1..4096).
    - ``nonzeros``: DL, non-zero coefficients alpha per leaf (1..32, at most ``atoms``).
    - ``dl_iterations``: DL, passes of least-squares dictionary update + OMP coding after the
      k-means++ seeding (0..200).
    - ``finetune_target``: what fine-tuning fits a cascade's increment to: ``"residual"`` (the
      training residual, target shape minus current shape), ``"teacher"`` (the source model's
      increment for the same faces and leaves) or ``"trajectory"`` (the source model's shape
      after the cascade minus the current one); the last two are distillation, needing no
      labels beyond the boxes' faces (see the module notes).
    - ``finetune_codes``: DL, also refit every leaf's coefficients (atoms and their choice
      fixed) before the dictionary; with ``"residual"`` only the faces with every landmark
      count for it.
    - ``finetune_jitter``: extra copies of each fine-tuning face with a jittered box (0..1000).
    - ``finetune_ridge``: fine-tuning's ridge weight, relative to the mean diagonal of the
      least-squares normal matrix (> 0; larger stays closer to the fitted codebook).
    - ``eye_weight``: weight of the eye landmarks' coordinates in the fit's squared error
      (68-point models only; 1: every coordinate alike; see the module notes).
    - ``seed``: random state of k-means and the dictionary initialisation.
    """

    method: str = "vq"
    codewords: int = 256
    atoms: int = 64
    nonzeros: int = 2
    dl_iterations: int = 20
    finetune_target: str = "residual"
    finetune_codes: bool = False
    finetune_ridge: float = 1.0
    finetune_jitter: int = 0
    eye_weight: float = 1.0
    seed: int = 0

    WHAT = "leaf codebook"
    CONSTRAINTS = {"method": Choice(METHODS),
                   **{name: Integer(lo, hi) for name, (lo, hi) in _RANGES.items()},
                   "finetune_target": Choice(FINETUNE_TARGETS),
                   "finetune_codes": Boolean(),
                   "finetune_ridge": Real(0, None, closed="neither"),
                   "eye_weight": Real(0, 1000, closed="right")}

    def check_rules(self) -> None:
        """A DL code cannot have more non-zeros than its dictionary has atoms; only DL leaves
        have coefficients to refit."""
        self.require(self.method != "dl" or self.nonzeros <= self.atoms,
                     f"nonzeros must be an integer in [1, atoms = {self.atoms}], got "
                     f"{self.nonzeros!r}")
        self.require(self.method == "dl" or not self.finetune_codes,
                     "finetune_codes = true needs method 'dl' (VQ leaves store an index, no "
                     "coefficient to refit)")

    def label(self) -> str:
        """Short text, e.g. ``vq K=256``, ``dl L=64 alpha=2`` or ``dl L=96 alpha=2 eyes x40``."""
        text = (f"vq K={self.codewords}" if self.method == "vq"
                else f"dl L={self.atoms} alpha={self.nonzeros}")
        return text if self.eye_weight == 1 else f"{text} eyes x{self.eye_weight:g}"


# ------------------------------------------------------------------------------------------
# the coded leaves of one cascade


@dataclass
class VQLeaves:
    """One cascade's leaves as codewords: ``codebook`` float32 (K, 2N), ``index`` (T, 2^d)."""

    codebook: np.ndarray
    index: np.ndarray

    method = "vq"

    @property
    def size(self) -> int:
        """K, the codewords."""
        return int(self.codebook.shape[0])

    def decode(self) -> np.ndarray:
        """The leaves (T, 2^d, 2N) float32 the codes stand for."""
        return self.codebook[self.index]

    def design(self, leaf_of: np.ndarray) -> np.ndarray:
        """(F, K) float64: how often each face's trees reach each codeword, for the leaves
        ``leaf_of`` (F, T) -- the cascade's increment is ``design @ codebook``."""
        faces, trees = leaf_of.shape
        chosen = self.index[np.arange(trees), leaf_of]                       # (F, T)
        flat = (np.arange(faces)[:, None] * self.size + chosen).reshape(-1)
        return np.bincount(flat, minlength=faces * self.size).reshape(faces, self.size) \
            .astype(np.float64)

    def with_basis(self, basis: np.ndarray) -> VQLeaves:
        """A copy with the codebook replaced by ``basis`` (K, 2N)."""
        return VQLeaves(basis.astype(np.float32), self.index)

    @property
    def basis(self) -> np.ndarray:
        """(K, 2N): the rows a face's increment combines."""
        return self.codebook


@dataclass
class DLLeaves:
    """One cascade's leaves as sparse codes over a dictionary: ``atoms`` float32 (2N, L) (unit
    columns in the fit's weighted norm after fitting, in the plain norm after fine-tuning),
    ``atom_idx`` (T, 2^d, alpha) and
    ``coefs`` float32 (T, 2^d, alpha); unused slots hold index 0 and coefficient 0."""

    atoms: np.ndarray
    atom_idx: np.ndarray
    coefs: np.ndarray

    method = "dl"

    @property
    def size(self) -> int:
        """L, the atoms."""
        return int(self.atoms.shape[1])

    @property
    def nonzeros(self) -> int:
        return int(self.atom_idx.shape[2])

    def decode(self) -> np.ndarray:
        """The leaves (T, 2^d, 2N) float32: sum over the slots of coefficient * atom, computed
        in float64."""
        a = self.atoms.astype(np.float64).T[self.atom_idx]                   # (T, Lf, a, 2N)
        return (self.coefs.astype(np.float64)[..., None] * a).sum(axis=2).astype(np.float32)

    def design(self, leaf_of: np.ndarray) -> np.ndarray:
        """(F, L) float64: each face's summed code sum_t lambda_t over its leaves ``leaf_of``
        (F, T) -- the cascade's increment is ``design @ atoms.T``."""
        faces, trees = leaf_of.shape
        t = np.arange(trees)
        idx = self.atom_idx[t, leaf_of]                                      # (F, T, a)
        val = self.coefs[t, leaf_of].astype(np.float64)
        flat = (np.arange(faces)[:, None, None] * self.size + idx).reshape(-1)
        return np.bincount(flat, weights=val.reshape(-1),
                           minlength=faces * self.size).reshape(faces, self.size)

    def with_basis(self, basis: np.ndarray) -> DLLeaves:
        """A copy with the dictionary replaced by ``basis.T`` (basis: (L, 2N))."""
        return DLLeaves(np.ascontiguousarray(basis.T, dtype=np.float32), self.atom_idx,
                        self.coefs)

    @property
    def basis(self) -> np.ndarray:
        """(L, 2N): the rows a face's increment combines."""
        return self.atoms.T

    def unit_atoms(self) -> DLLeaves:
        """The same leaves with every non-zero atom scaled to unit norm and its coefficients
        by the inverse (a refitted dictionary drifts in scale; fixed point wants its atoms
        alike, so that one fraction serves them all)."""
        norm = np.linalg.norm(self.atoms.astype(np.float64), axis=0)
        norm = np.where(norm > 1e-30, norm, 1.0)
        coefs = self.coefs.astype(np.float64) * norm[self.atom_idx]
        return DLLeaves((self.atoms / norm).astype(np.float32), self.atom_idx,
                        coefs.astype(np.float32))


@dataclass
class CompressedLeaves:
    """An ERT model's leaves, coded per cascade (see the module notes).

    ``model`` is the source model (its feature pools and splits are used unchanged),
    ``cascades`` one :class:`VQLeaves` or :class:`DLLeaves` per cascade.
    """

    spec: LeafCodebookSpec
    model: ERTModel
    cascades: list = field(default_factory=list)
    fit_seconds: float = 0.0
    finetune_seconds: float | None = None   # None: not fine-tuned

    @property
    def method(self) -> str:
        return self.spec.method

    @property
    def finetuned(self) -> bool:
        return self.finetune_seconds is not None

    def decoded_leaves(self, cascade: int) -> np.ndarray:
        """Cascade ``cascade``'s leaves (T, 2^d, 2N) float32 as the codes give them."""
        return self.cascades[cascade].decode()

    def float_model(self) -> ERTModel:
        """The source model with every cascade's leaves replaced by the decoded ones (the float
        reference of the compressed model: predict with ``ShapePredictor`` as usual)."""
        cascades = [replace(c, leaves=self.decoded_leaves(i))
                    for i, c in enumerate(self.model.cascades)]
        return ERTModel(self.model.mean_shape, cascades)

    def relative_errors(self) -> list[float]:
        """Per cascade, ||decoded - source||^2 / ||source||^2 over all its leaf values."""
        out = []
        for i, c in enumerate(self.model.cascades):
            src = c.leaves.astype(np.float64)
            err = ((self.decoded_leaves(i).astype(np.float64) - src) ** 2).sum()
            out.append(float(err / max((src ** 2).sum(), 1e-300)))
        return out

    def finetune(self, samples, spec: LeafCodebookSpec | dict | None = None, *,
                 allow_outside: bool = False) -> CompressedLeaves:
        """A copy fine-tuned on ``samples`` (an imglab XML path or FaceSamples) with the
        ``finetune_*`` settings of ``spec`` (default: this one's spec); the fit itself (the
        assignments and codes) is kept.  See the module notes."""
        spec = self.spec if spec is None else LeafCodebookSpec.from_mapping(spec)
        start = time.perf_counter()
        cascades = _finetune(self.model, self.cascades, samples, spec, allow_outside)
        return CompressedLeaves(spec, self.model, cascades, self.fit_seconds,
                                time.perf_counter() - start)

    def summary(self) -> dict:
        """Sizes and fit figures (counts of stored values, not bytes: widths are the
        QuantSpec's)."""
        values = sum(c.basis.size for c in self.cascades)
        return {
            "method": self.method, "spec": self.spec.to_dict(),
            "cascades": len(self.cascades),
            "codebook_values": int(values),
            "leaf_slots": int(sum(c.atom_idx.size if c.method == "dl" else c.index.size
                                  for c in self.cascades)),
            "relative_error": self.relative_errors(),
            "fit_seconds": self.fit_seconds, "finetune_seconds": self.finetune_seconds,
        }


# ------------------------------------------------------------------------------------------
# fitting


def coordinate_weights(spec: LeafCodebookSpec, n_landmarks: int) -> np.ndarray | None:
    """(2N,) float64 weights of the leaf coordinates in the fit's squared error (module
    notes), or None when every coordinate counts alike; ConfigError for an eye weight on a
    model whose markup has no known eyes."""
    if spec.eye_weight == 1:
        return None
    if n_landmarks != 68:
        raise ConfigError(f"leaf codebook: eye_weight = {spec.eye_weight!r} needs a 68-point "
                          f"model (eyes at landmarks 36-47), got {n_landmarks} landmarks; use 1")
    weights = np.ones((n_landmarks, 2))
    weights[EYE_LANDMARKS_68] = spec.eye_weight
    return weights.reshape(-1)


def _fit_vq(leaves: np.ndarray, spec: LeafCodebookSpec, where: str,
            weights: np.ndarray | None = None) -> VQLeaves:
    t, n_leaves, n2 = leaves.shape
    x = leaves.reshape(-1, n2).astype(np.float64)
    if weights is not None:
        x = x * weights
    if spec.codewords > len(x):
        raise ConfigError(f"leaf codebook: codewords = {spec.codewords} is outside its allowed "
                          f"range [2, {len(x)}] for {where} ({t} trees x {n_leaves} leaves)")
    # fewer distinct leaves than K: duplicate codewords (every warning of the fit is silenced)
    codebook, labels = kmeans(x, spec.codewords, seed=spec.seed, silence_all=True)
    if weights is not None:
        codebook = codebook / weights
    return VQLeaves(codebook.astype(np.float32), labels.reshape(t, n_leaves))


def _omp(atoms: np.ndarray, x: np.ndarray, alpha: int) -> tuple[np.ndarray, np.ndarray]:
    """Orthogonal matching pursuit of every row of ``x`` (V, 2N) over the unit columns of
    ``atoms`` (2N, L), ``alpha`` steps: (index, value) each (V, alpha).  This is
    :func:`hwcodesign.codebook_fit.omp` with the ``"gram"`` solver (vectorised over the rows
    through the Gram matrix; equal to ``sklearn.linear_model.orthogonal_mp``)."""
    return omp(atoms, x, alpha, solver="gram")


def _dense(index: np.ndarray, value: np.ndarray, size: int) -> np.ndarray:
    """(L, V) dense codes of (index, value) (V, alpha): :func:`codebook_fit.dense_codes`."""
    return dense_codes(index, value, size)


def _fit_dl(leaves: np.ndarray, spec: LeafCodebookSpec, where: str,
            weights: np.ndarray | None = None) -> DLLeaves:
    t, n_leaves, n2 = leaves.shape
    x = leaves.reshape(-1, n2).astype(np.float64)
    if weights is not None:
        x = x * weights
    if spec.atoms > len(x):
        raise ConfigError(f"leaf codebook: atoms = {spec.atoms} is outside its allowed range "
                          f"[1, {len(x)}] for {where} ({t} trees x {n_leaves} leaves)")
    scale = float(np.sqrt((x ** 2).sum(axis=1).mean()))
    scale = scale if scale > 0 else 1.0
    xs = x / scale                                             # unit mean leaf norm
    # initial atoms: k-means++ seeding on the leaf directions (spread-out leaves)
    norm = np.linalg.norm(xs, axis=1, keepdims=True)
    directions = xs / np.where(norm > 1e-12, norm, 1.0)
    seeds = kmeans_plusplus_rows(directions, spec.atoms, seed=spec.seed)
    atoms = unit_columns(seeds.T.copy(), np.eye(n2, spec.atoms))
    index, value = _omp(atoms, xs, spec.nonzeros)
    for _ in range(spec.dl_iterations):   # MOD: least-squares dictionary, then recode
        atoms = update_dictionary(atoms, index, value, xs, rule="lstsq")
        index, value = _omp(atoms, xs, spec.nonzeros)
    index = np.where(value != 0, index, 0)                     # an unused slot: atom 0, 0
    if weights is not None:
        atoms = atoms / weights[:, None]
    return DLLeaves(atoms.astype(np.float32),
                    index.reshape(t, n_leaves, spec.nonzeros),
                    (value * scale).reshape(t, n_leaves, spec.nonzeros).astype(np.float32))


def compress_leaves(model: ERTModel, spec: LeafCodebookSpec | dict | None = None, *,
                    samples=None, allow_outside: bool = False) -> CompressedLeaves:
    """Code every cascade's leaves of ``model`` by ``spec`` (a LeafCodebookSpec or a mapping);
    with ``samples`` (an imglab XML path or FaceSamples with landmarks, as
    :meth:`ERTTrainer.fit` takes) fine-tune the codebooks on them (see the module notes).
    Raise ConfigError for sizes the model cannot take, DatasetError for unusable samples."""
    if not isinstance(model, ERTModel):
        raise ConfigError(f"compress_leaves needs an ERTModel, got {type(model).__name__}")
    spec = LeafCodebookSpec.from_mapping(spec)
    weights = coordinate_weights(spec, model.n_landmarks)
    start = time.perf_counter()
    coded = []
    fit = _fit_vq if spec.method == "vq" else _fit_dl
    for c, cas in enumerate(model.cascades):
        coded.append(fit(cas.leaves, spec, f"cascade {c}", weights))
    out = CompressedLeaves(spec, model, coded, time.perf_counter() - start)
    if samples is not None:
        out = out.finetune(samples, allow_outside=allow_outside)
    return out


# ------------------------------------------------------------------------------------------
# fine-tuning on training residuals or the source model's increments


def leaf_assignments(feat: np.ndarray, cas: Cascade) -> np.ndarray:
    """(F, T) the leaf (0..2^d-1) each face reaches in each tree of ``cas``, from its feature
    pixels ``feat`` (F, P) uint8 (the walk of the float predictor)."""
    f = feat.astype(np.int16)
    t, n_split = cas.split_thresh.shape
    rows = np.arange(len(f))[:, None]
    node = np.zeros((len(f), t), dtype=np.intp)
    base = np.arange(t) * n_split
    i1, i2 = cas.split_idx[:, :, 0].reshape(-1), cas.split_idx[:, :, 1].reshape(-1)
    th = cas.split_thresh.reshape(-1)
    for _ in range(cas.depth):
        at = base + node
        node = 2 * node + 2 - (f[rows, i1[at]] - f[rows, i2[at]] > th[at])
    return node - n_split


def _training_faces(samples, jitter: int, seed: int, allow_outside: bool,
                    need_landmarks: bool = True):
    """(FaceBatch, landmarks (F, N, 2) image pixels, NaN where missing, or None) of the
    fine-tuning faces: each face once with its own box and ``jitter`` more times with the box
    shifted by up to 5 % of its size and scaled by 0.95..1.05 (seeded).  Without
    ``need_landmarks`` faces without landmarks are kept and no landmarks are returned."""
    from ..data import group_by_image, load_gray, load_imglab
    from ..ert.predictor import FaceBatch

    if isinstance(samples, (str, os.PathLike)):
        samples = load_imglab(samples, allow_outside=allow_outside)
    try:
        faces = [s for s in samples
                 if not s.ignore and (s.landmarks is not None or not need_landmarks)]
    except (TypeError, AttributeError):
        raise DatasetError("fine-tuning samples must be an imglab XML path or FaceSamples") \
            from None
    if not faces:
        raise DatasetError("no fine-tuning faces (every box is ignored or has no landmarks)")
    rng = np.random.default_rng(seed)
    images, image_of_face, boxes, points = [], [], [], []
    for path, group in group_by_image(faces):
        images.append(load_gray(path))
        for s in group:
            left, top, right, bottom = s.box
            w, h = right - left, bottom - top
            if w < 1 or h < 1:
                raise DatasetError(f"{path.name}: box {list(s.box)} is too small to fine-tune on")
            boxes.append(s.box)
            for _ in range(jitter):
                scale = rng.uniform(0.95, 1.05)
                dx, dy = rng.uniform(-0.05, 0.05, 2) * (w, h)
                cx, cy = (left + right) / 2 + dx, (top + bottom) / 2 + dy
                hw, hh = w * scale / 2, h * scale / 2
                boxes.append((round(cx - hw), round(cy - hh), round(cx + hw), round(cy + hh)))
            image_of_face += [len(images) - 1] * (1 + jitter)
            if need_landmarks:
                points += [np.asarray(s.landmarks, np.float64)] * (1 + jitter)
    batch = FaceBatch(images, np.array(image_of_face), np.array(boxes))
    if not need_landmarks:
        return batch, None
    counts = {len(p) for p in points}
    if len(counts) != 1:
        raise DatasetError(f"every fine-tuning face needs the same number of landmarks, got "
                           f"counts {sorted(counts)}")
    return batch, np.stack(points)


def _finetune(model: ERTModel, coded: list, samples, spec: LeafCodebookSpec,
              allow_outside: bool) -> list:
    goal_kind = spec.finetune_target
    batch, points = _training_faces(samples, spec.finetune_jitter, spec.seed, allow_outside,
                                    need_landmarks=goal_kind == "residual")
    n, faces = model.n_landmarks, batch.n_faces
    if goal_kind == "residual":
        if points.shape[1] != n:
            raise DatasetError(f"fine-tuning samples have {points.shape[1]} landmarks, the "
                               f"model {n}")
        target = batch.to_unit(points).reshape(faces, 2 * n).astype(np.float64)
        present = np.isfinite(target)
        target[~present] = 0
    else:   # the source model is the label: every coordinate of every face counts
        present = np.ones((faces, 2 * n), bool)
    mean = model.mean_shape
    cur = np.broadcast_to(mean, (faces, n, 2)).astype(np.float32).copy()
    source = cur.copy()   # the source model's own shape ("trajectory")
    out = []
    for cas, code in zip(model.cascades, coded):
        feat = batch.features(mean, cur, cas.anchor_idx, cas.deltas)
        leaf_of = leaf_assignments(feat, cas)
        if goal_kind == "teacher":   # what the source cascade adds at these shapes
            goal = _source_increment(cas, leaf_of)
        elif goal_kind == "trajectory":   # where the source model itself is after this cascade
            src_feat = batch.features(mean, source, cas.anchor_idx, cas.deltas)
            step = _source_increment(cas, leaf_assignments(src_feat, cas)).astype(np.float32)
            source = (source.reshape(faces, 2 * n) + step).reshape(source.shape)
            goal = (source - cur).reshape(faces, 2 * n).astype(np.float64)
        else:
            goal = target - cur.reshape(faces, 2 * n)
        if spec.finetune_codes:
            whole = present.all(axis=1)
            if whole.any():
                code = _refit_codes(code, leaf_of[whole], goal[whole], spec.finetune_ridge)
        code = _refit_basis(code, code.design(leaf_of), goal, present, spec.finetune_ridge)
        if code.method == "dl":
            code = code.unit_atoms()
        out.append(code)
        step = (code.design(leaf_of) @ code.basis.astype(np.float64)).astype(np.float32)
        cur = (cur.reshape(faces, 2 * n) + step).reshape(cur.shape)
    return out


def _source_increment(cas: Cascade, leaf_of: np.ndarray) -> np.ndarray:
    """(F, 2N) float64: what the source cascade's leaves ``leaf_of`` (F, T) add."""
    return cas.leaves.astype(np.float64)[np.arange(cas.n_trees), leaf_of].sum(axis=1)


def _refit_basis(code, h: np.ndarray, goal: np.ndarray, present: np.ndarray, ridge: float):
    """``code`` with its codebook (VQ codewords, DL dictionary) refitted to ``goal`` (F, 2N)
    through the design ``h`` (F, K), coordinate group by coordinate group of ``present``."""
    basis = code.basis.astype(np.float64)                         # (K, 2N)
    new = np.empty_like(basis)
    for cols in _column_groups(present):
        rows = present[:, cols[0]]
        hr = h[rows]
        gram = hr.T @ hr
        mu = ridge * max(float(np.trace(gram)) / len(gram), 1e-300)
        rhs = hr.T @ goal[rows][:, cols] + mu * basis[:, cols]
        new[:, cols] = np.linalg.solve(gram + mu * np.eye(len(gram)), rhs)
    return code.with_basis(new)


#: most coefficient slots one least-squares solve of :func:`_refit_codes` takes (its normal
#: matrix is this squared in float64: 32 MB)
_MAX_SLOTS_PER_SOLVE = 2048


def _refit_codes(code: DLLeaves, leaf_of: np.ndarray, goal: np.ndarray,
                 ridge: float) -> DLLeaves:
    """``code`` with every leaf's coefficients refitted to ``goal`` (F, 2N) for the faces'
    leaves ``leaf_of`` (F, T), atoms and atom choices fixed (module notes): consecutive groups
    of trees of at most ``_MAX_SLOTS_PER_SOLVE`` slots, each solved against what the others
    leave; a slot no face reaches keeps its coefficient (the ridge)."""
    from scipy import sparse

    trees, n_leaves, alpha = code.atom_idx.shape
    faces = len(leaf_of)
    atoms = code.atoms.astype(np.float64).T                              # (L, 2N)
    coefs = code.coefs.astype(np.float64)
    left = goal - code.design(leaf_of) @ atoms                           # what is still missed
    per_solve = max(1, _MAX_SLOTS_PER_SOLVE // (n_leaves * alpha))
    for first in range(0, trees, per_solve):
        t = np.arange(first, min(first + per_solve, trees))
        slots = len(t) * n_leaves * alpha
        col = ((np.arange(len(t)) * n_leaves)[None, :, None] + leaf_of[:, t, None]) * alpha \
            + np.arange(alpha)                                           # (F, t, alpha)
        h = sparse.csr_matrix((np.ones(col.size), col.reshape(-1),
                               np.arange(0, col.size + 1, len(t) * alpha)), shape=(faces, slots))
        a = atoms[code.atom_idx[t].reshape(-1)]                          # (slots, 2N)
        old = coefs[t].reshape(-1)
        goal_here = left + h @ (old[:, None] * a)
        gram = (h.T @ h).toarray() * (a @ a.T)
        diag = np.diag(gram)
        mu = ridge * max(float(diag[diag > 0].mean()) if (diag > 0).any() else 0.0, 1e-300)
        rhs = ((h.T @ goal_here) * a).sum(axis=1) + mu * old
        new = np.linalg.solve(gram + mu * np.eye(slots), rhs)
        left = goal_here - h @ (new[:, None] * a)
        coefs[t] = new.reshape(len(t), n_leaves, alpha)
    return DLLeaves(code.atoms, code.atom_idx, coefs.astype(np.float32))


def _column_groups(present: np.ndarray) -> list[np.ndarray]:
    """Coordinates that the same faces annotate, grouped (one group when all are present)."""
    groups: dict[bytes, list[int]] = {}
    for j in range(present.shape[1]):
        groups.setdefault(present[:, j].tobytes(), []).append(j)
    return [np.array(g) for g in groups.values()]


# ------------------------------------------------------------------------------------------
# the integer form (used by quantize_ert(..., leaf_codebook=); arithmetic in fixed_ert's notes)


@dataclass
class FixedVQLeaves:
    """One cascade's VQ leaves in integers: ``codebook_q`` (K, 2N) int64 mantissas in
    ``codeword_bits``, with per-codeword left shifts ``codeword_exp`` (K,) (``per_leaf``
    scales; None otherwise) to Q ``frac``; ``index`` (T, 2^d) int64 codeword of each leaf."""

    codebook_q: np.ndarray
    codeword_exp: np.ndarray | None
    index: np.ndarray
    frac: int

    method = "vq"

    @property
    def size(self) -> int:
        return int(self.codebook_q.shape[0])

    def leaves_q(self) -> np.ndarray:
        """(T, 2^d, 2N) the mantissa each leaf adds (what a plain leaf table would hold)."""
        return self.codebook_q[self.index]

    def leaf_exp(self) -> np.ndarray | None:
        """(T, 2^d) each leaf's shift, or None."""
        return None if self.codeword_exp is None else self.codeword_exp[self.index]


@dataclass
class FixedDLLeaves:
    """One cascade's DL leaves in integers: ``atoms_q`` (2N, L) int64 Q ``atom_frac`` in
    ``atom_bits``; per leaf ``atom_idx`` (T, 2^d, alpha) and ``codes_q`` (T, 2^d, alpha) int64
    Q ``code_frac`` in ``code_bits``; ``decode_shift`` = atom_frac + code_frac - shape_frac
    (negative: the product is shifted left, exactly)."""

    atoms_q: np.ndarray
    atom_idx: np.ndarray
    codes_q: np.ndarray
    atom_frac: int
    code_frac: int
    decode_shift: int

    method = "dl"

    @property
    def size(self) -> int:
        return int(self.atoms_q.shape[1])

    @property
    def nonzeros(self) -> int:
        return int(self.atom_idx.shape[2])

    @property
    def code_bound(self) -> int:
        """sum over trees of the largest sum_k |code| of one leaf: no entry of a cascade's
        L-vector (the sum of its reached leaves' codes) can lie further from 0."""
        return _code_bound(self.codes_q)

    @property
    def code_sum_bits(self) -> int:
        """Bits of the signed integer that holds every entry of the L-vector, exactly."""
        return self.code_bound.bit_length() + 1


def _code_bound(codes_q: np.ndarray) -> int:
    return int(np.abs(codes_q).sum(axis=2).max(axis=1).sum()) if codes_q.size else 0


def _quantize_vq(cb: CompressedLeaves, spec) -> list[FixedVQLeaves]:
    """Codewords scaled as fixed_ert scales plain leaves, at ``codeword_bits``: per codeword
    shifts (block floating point) for ``per_leaf``, else the most fractional bits that hold the
    cascade's (or, ``per_model``, the model's) largest codeword, at most ``shape_frac``."""
    as_leaves = replace(spec, leaf_bits=spec.codeword_bits)
    if spec.leaf_scale == "per_leaf":
        out = []
        for c in cb.cascades:
            mantissa, exp, frac = per_leaf_scales(c.codebook[None], as_leaves)
            out.append(FixedVQLeaves(mantissa[0], exp[0], c.index.astype(np.int64), frac))
        return out
    fracs = [most_frac(c.codebook, spec.codeword_bits, spec.shape_frac, -spec.shape_frac)
             for c in cb.cascades]
    if spec.leaf_scale == "per_model":
        fracs = [min(fracs)] * len(fracs)
    return [FixedVQLeaves(to_fixed(c.codebook, f), None, c.index.astype(np.int64), f)
            for c, f in zip(cb.cascades, fracs)]


#: largest fractional bits of atoms and codes (keeps decode_shift and the products small)
_MAX_ATOM_FRAC, _MAX_CODE_FRAC = 30, 48


def _quantize_dl(code: DLLeaves, spec) -> FixedDLLeaves:
    """Atoms at the most fractional bits that hold the largest in ``atom_bits``; codes at the
    most that hold the largest in ``code_bits`` and keep the L-vector within ``code_acc_bits``;
    ``decode_shift`` = atom_frac + code_frac - shape_frac, negative (a left shift, exact) where
    narrow atoms and codes are together coarser than the shape."""
    s = spec.shape_frac
    atom_frac = most_frac(code.atoms, spec.atom_bits, _MAX_ATOM_FRAC, -s)
    atoms_q = to_fixed(code.atoms, atom_frac)
    code_frac = most_frac(code.coefs, spec.code_bits, min(_MAX_CODE_FRAC, 62 + s - atom_frac),
                           -s)
    codes_q = to_fixed(code.coefs, code_frac)
    while _code_bound(codes_q).bit_length() + 1 > spec.code_acc_bits:
        code_frac -= 1
        codes_q = to_fixed(code.coefs, code_frac)
    return FixedDLLeaves(atoms_q, code.atom_idx.astype(np.int64), codes_q, atom_frac, code_frac,
                         atom_frac + code_frac - s)


def dl_preshift(codes: list) -> int:
    """The left shift every DL dictionary product takes before its cascade's rounding shift
    ``decode_shift + dl_preshift`` (>= 0): the most negative decode_shift of ``codes``
    (FixedDLLeaves), negated, or 0 (see :mod:`hwcodesign.quantize.fixed_ert`)."""
    return max([0] + [-c.decode_shift for c in codes])


def quantize_leaf_codes(cb: CompressedLeaves, spec) -> list:
    """The integer form of every cascade's codes under the QuantSpec ``spec``: a
    :class:`FixedVQLeaves` or :class:`FixedDLLeaves` per cascade.  Raise ConfigError naming
    the field whose width cannot hold them."""
    if not isinstance(cb, CompressedLeaves):
        raise ConfigError(f"leaf_codebook must be CompressedLeaves (compress_leaves), got "
                          f"{type(cb).__name__}")
    if cb.method == "vq":
        return _quantize_vq(cb, spec)
    log_l = max(0, (max(c.size for c in cb.cascades) - 1).bit_length())
    if spec.atom_bits + spec.code_acc_bits + log_l > 64:
        raise ConfigError(f"quant spec: atom_bits + code_acc_bits + log2(atoms) = "
                          f"{spec.atom_bits} + {spec.code_acc_bits} + {log_l} must be at most "
                          "64, so that a cascade's dictionary product fits 64 bits")
    codes = [_quantize_dl(c, spec) for c in cb.cascades]
    pre = dl_preshift(codes)
    if spec.atom_bits + spec.code_acc_bits + log_l + pre > 64:
        worst = int(np.argmin([c.decode_shift for c in codes]))
        raise ConfigError(f"quant spec: cascade {worst}: atom_bits = {spec.atom_bits} and "
                          f"code_bits = {spec.code_bits} leave the atoms "
                          f"Q{codes[worst].atom_frac} and codes Q{codes[worst].code_frac}, "
                          f"{pre} bits below shape_frac = {spec.shape_frac}; with "
                          f"code_acc_bits = {spec.code_acc_bits} and log2(atoms) = {log_l} the "
                          "shifted dictionary product passes 64 bits: narrow code_acc_bits or "
                          "shape_frac, or widen the atoms or codes")
    return codes
