"""Weight-sharing codebooks for convolutional layers: product vector quantization (VQ) and the
dictionary-learning (DL) codebook of Section 4 of the reference (equations (1)-(21), Table 8).

Notation (the reference's):

* a layer has ``M`` output channels, ``N`` input channels and a ``kh x kw`` kernel
  (``p x p`` in the text; ``P = kh * kw`` kernel positions);
* the N input channels are split into ``S`` subspaces of dimension ``N' = N / S`` (eq. 3);
  in subspace ``s`` every output channel ``k`` and kernel position ``(u, v)`` owns the
  sub-vector ``w^s_{k,u,v}`` in R^{N'} -- ``M * P`` sub-vectors per subspace (eq. 4);
* VQ (eq. 5): ``W_s ~ C_s Gamma_s`` with ``K_vq`` centroids;
* DL (eq. 6): ``W_s ~ D_s Lambda_s Gamma_s`` with ``L`` unit-norm atoms, ``K_dl`` representatives
  and at most ``alpha`` non-zeros per column of ``Lambda_s``.

Layout.  Everything here works on the *canonical weight* ``Wc`` of shape ``(N, kh, kw, M)``:
``Wc[:, u, v, k]`` is the N-dimensional filter vector ``w_{k,u,v}`` of eq. (2).  Within a
subspace the ``M * P`` sub-vectors are numbered ``j = (u * kw + v) * M + k`` (kernel position
major, output channel minor), which is the order the accelerated layers gather in.  How a
Conv2d / ConvTranspose2d / Linear weight maps to ``Wc`` is in :mod:`hwcodesign.cnn.layers`.

Cost model (Section 4.4), with ``m2`` the number of input positions at which the codeword (or
atom) responses are computed -- ``m^2`` in the text::

    T_0  = m2 * P * M * N                       original layer
    T_vq = m2 * N * K_vq                        (10)
    T_dl = m2 * (N * L + alpha * S * K_dl)      (12)
    rho_vq = P * M / K_vq,  rho_dl = P * M / (L + alpha * K_dl / N')     (13)

Equal cost, ``T_dl = T_vq`` with ``K_dl = c K_vq``, gives ``N L = N K_vq - alpha S c K_vq``, i.e.
``L = K_vq (1 - alpha c / N')`` -- the subspace dimension N', not N as printed in (14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from ..codebook_fit import TINY as _TINY
from ..codebook_fit import dense_codes, kmeans, omp, sparse_decode, update_dictionary
from ..errors import ConfigError

METHODS = ("vq", "dl")


# --------------------------------------------------------------------------------------------
# cost model (Section 4.4)


def macs_original(m2, out_channels, in_channels, kernel_positions):
    """T_0 = m^2 p^2 M N: multiplications of the dense layer at ``m2`` output positions."""
    return m2 * kernel_positions * out_channels * in_channels


def macs_vq(m2, in_channels, k):
    """T_vq = m^2 N K_vq, eq. (10)."""
    return m2 * in_channels * k


def macs_dl(m2, in_channels, subspace_dim, dict_size, alpha, k):
    """T_dl = m^2 (N L_dl + alpha S K_dl), eq. (12), with S = N / N'."""
    n_subspaces = in_channels // subspace_dim
    return m2 * (in_channels * dict_size + alpha * n_subspaces * k)


def rho_vq(kernel_positions, out_channels, k):
    """rho_vq = p^2 M / K_vq, eq. (13)."""
    return kernel_positions * out_channels / k


def rho_dl(kernel_positions, out_channels, dict_size, alpha, k, subspace_dim):
    """rho_dl = p^2 M / (L_dl + alpha K_dl / N'), eq. (13)."""
    return kernel_positions * out_channels / (dict_size + alpha * k / subspace_dim)


def equal_cost_dict_size(k_vq, k_dl, alpha, subspace_dim) -> Fraction:
    """The dictionary size L at which T_dl = T_vq, exactly: ``K_vq - alpha K_dl / N'``.

    With ``K_dl = c K_vq`` this is ``K_vq (1 - alpha c / N')``, eq. (14) with equality.
    """
    return Fraction(k_vq) - Fraction(alpha) * Fraction(k_dl) / Fraction(subspace_dim)


# --------------------------------------------------------------------------------------------
# parameters (Section 4.6)


@dataclass(frozen=True)
class CodebookParams:
    """The sizes of a codebook for one layer, validated, with its acceleration ratios.

    ``k`` is the number of representatives (K_vq or K_dl), ``dict_size`` L_dl and ``alpha`` the
    sparsity (DL only).  ``k_vq`` is the VQ codebook size of the same target (the reference the
    DL sizes were derived from; None for explicit DL sizes) and ``c = k / k_vq``.
    ``target_ratio`` is the requested rho, if any; :attr:`rho` is the one achieved after the
    integer rounding, by eq. (13).
    """

    method: str
    out_channels: int
    in_channels: int
    kernel_size: tuple[int, int]
    subspace_dim: int
    k: int
    dict_size: int | None = None
    alpha: int | None = None
    k_vq: int | None = None
    target_ratio: float | None = None

    @property
    def n_subspaces(self) -> int:
        return self.in_channels // self.subspace_dim

    @property
    def kernel_positions(self) -> int:
        return self.kernel_size[0] * self.kernel_size[1]

    @property
    def n_subvectors(self) -> int:
        """Sub-vectors per subspace, M p^2."""
        return self.out_channels * self.kernel_positions

    @property
    def c(self) -> float | None:
        if self.method != "dl" or self.k_vq is None:
            return None
        return self.k / self.k_vq

    @property
    def rho_vq(self) -> float | None:
        """eq. (13) for VQ with ``k_vq`` codewords (for a VQ codebook: ``k``)."""
        k = self.k if self.method == "vq" else self.k_vq
        return None if k is None else rho_vq(self.kernel_positions, self.out_channels, k)

    @property
    def rho_dl(self) -> float | None:
        """eq. (13) for DL with the rounded K_dl, L_dl, alpha (None for VQ)."""
        if self.method != "dl":
            return None
        return rho_dl(self.kernel_positions, self.out_channels, self.dict_size, self.alpha,
                      self.k, self.subspace_dim)

    @property
    def rho(self) -> float:
        """The acceleration ratio achieved by this codebook, T_0 / T_method."""
        return self.rho_vq if self.method == "vq" else self.rho_dl

    def macs(self, m2: int) -> int:
        """Multiplications of the accelerated layer at ``m2`` input positions, (10) or (12)."""
        if self.method == "vq":
            return macs_vq(m2, self.in_channels, self.k)
        return macs_dl(m2, self.in_channels, self.subspace_dim, self.dict_size, self.alpha,
                       self.k)

    def summary(self) -> str:
        kh, kw = self.kernel_size
        head = (f"{self.method.upper()} M={self.out_channels} N={self.in_channels} {kh}x{kw} "
                f"N'={self.subspace_dim} S={self.n_subspaces}")
        if self.method == "vq":
            return f"{head} K_vq={self.k} rho_vq={self.rho:.3f}"
        ref = f" (K_vq={self.k_vq}, c={self.c:g}, rho_vq={self.rho_vq:.3f})" if self.k_vq else ""
        return (f"{head} K_dl={self.k} L_dl={self.dict_size} alpha={self.alpha} "
                f"rho_dl={self.rho:.3f}{ref}")


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def select_parameters(out_channels: int, in_channels: int, kernel_size=(1, 1), method="dl", *,
                      ratio: float | None = None, k: int | None = None,
                      dict_size: int | None = None, alpha: int | None = None,
                      c: float | None = None, subspace_dim: int = 8) -> CodebookParams:
    """Codebook sizes for a layer, from a target acceleration ``ratio`` or given explicitly.

    From ``ratio`` (Section 4.6): ``K_vq = round(p^2 M / rho)`` (at least 1); for DL
    ``K_dl = round(c K_vq)`` and ``L_dl = floor(K_vq - alpha K_dl / N')``, the largest integer
    with T_dl <= T_vq (eq. (14) with equality before rounding).  Defaults ``c = 2``,
    ``alpha = 2``.  Explicit: ``k`` (K_vq or K_dl) and, for DL, ``dict_size`` and ``alpha``.
    Raises :class:`ConfigError` for every invalid combination, naming the numbers.
    """
    if method not in METHODS:
        raise ConfigError(f"codebook method must be one of {', '.join(METHODS)}, got {method!r}")
    m = _positive_int("out_channels M", out_channels)
    n = _positive_int("in_channels N", in_channels)
    if isinstance(kernel_size, (int, np.integer)):
        kernel_size = (kernel_size, kernel_size)
    kh, kw = (_positive_int("kernel size", int(x)) for x in kernel_size)
    sub = _positive_int("subspace_dim N'", subspace_dim)
    if n % sub:
        raise ConfigError(f"subspace_dim N'={sub} does not divide in_channels N={n}: "
                          f"the number of subspaces S = N/N' = {n}/{sub} must be an integer")
    n_vectors = m * kh * kw
    if (ratio is None) == (k is None):
        raise ConfigError("give either a target acceleration ratio or an explicit codebook size "
                          f"k (got ratio={ratio!r}, k={k!r})")
    k_vq = None
    if ratio is not None:
        if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not ratio > 0 \
                or not math.isfinite(ratio):
            raise ConfigError(f"acceleration ratio must be a positive number, got {ratio!r}")
        if dict_size is not None:
            raise ConfigError(f"dict_size={dict_size} is derived from the ratio (eq. 14); "
                              "give it only with an explicit k")
        k_vq = max(1, math.floor(n_vectors / ratio + 0.5))
        if k_vq > n_vectors:
            raise ConfigError(f"ratio {ratio:g} asks for K_vq = p^2 M / rho = {n_vectors}/{ratio:g}"
                              f" = {k_vq} codewords, more than the {n_vectors} sub-vectors "
                              f"(M*kh*kw = {m}*{kh}*{kw}) per subspace; use a ratio >= 1")
    if method == "vq":
        if alpha is not None or c is not None or dict_size is not None:
            raise ConfigError("alpha, c and dict_size apply to the 'dl' method only")
        k_final = k_vq if ratio is not None else _positive_int("k (K_vq)", k)
        if k_final > n_vectors:
            raise ConfigError(f"K_vq={k_final} codewords exceed the {n_vectors} sub-vectors "
                              f"(M*kh*kw = {m}*{kh}*{kw}) per subspace")
        return CodebookParams("vq", m, n, (kh, kw), sub, k_final, target_ratio=ratio)

    alpha = 2 if alpha is None else _positive_int("sparsity alpha", alpha)
    if alpha > sub:
        raise ConfigError(f"sparsity alpha={alpha} exceeds the subspace dimension N'={sub}")
    if ratio is not None:
        c = 2 if c is None else c
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not c >= 1 \
                or not math.isfinite(c):
            raise ConfigError(f"c = K_dl / K_vq must be a number >= 1, got {c!r}")
        k_dl = max(1, math.floor(c * k_vq + 0.5))
        exact = equal_cost_dict_size(k_vq, k_dl, alpha, sub)
        dict_size = math.floor(exact)
        if dict_size <= 0:
            raise ConfigError(
                f"dictionary size L_dl = K_vq - alpha*K_dl/N' = {k_vq} - {alpha}*{k_dl}/{sub} = "
                f"{float(exact):.4g} <= 0 (i.e. K_vq (1 - alpha c / N') with alpha*c = "
                f"{alpha * c:g} >= N' = {sub}); lower alpha or c, or raise N'")
    else:
        if c is not None:
            raise ConfigError(f"c={c!r} applies to a target ratio only; with an explicit k give "
                              "k (K_dl), dict_size (L_dl) and alpha")
        k_dl = _positive_int("k (K_dl)", k)
        if dict_size is None:
            raise ConfigError("an explicit DL codebook needs dict_size (L_dl) as well as k (K_dl)")
        dict_size = _positive_int("dict_size L_dl", dict_size)
    if k_dl > n_vectors:
        raise ConfigError(f"K_dl={k_dl} representatives exceed the {n_vectors} sub-vectors "
                          f"(M*kh*kw = {m}*{kh}*{kw}) per subspace")
    if alpha > dict_size:
        raise ConfigError(f"sparsity alpha={alpha} exceeds the dictionary size L_dl={dict_size}")
    return CodebookParams("dl", m, n, (kh, kw), sub, k_dl, dict_size, alpha, k_vq, ratio)


# --------------------------------------------------------------------------------------------
# layout


def to_subspaces(wc: np.ndarray, subspace_dim: int) -> np.ndarray:
    """Canonical weight (N, kh, kw, M) -> sub-vectors (S, M*kh*kw, N'), one row per sub-vector,
    row ``j = (u*kw + v)*M + k`` (eq. 3)."""
    n, kh, kw, m = wc.shape
    s = n // subspace_dim
    return np.ascontiguousarray(
        wc.reshape(s, subspace_dim, kh * kw * m).transpose(0, 2, 1), dtype=np.float64)


def from_subspaces(ws: np.ndarray, kernel_size: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`to_subspaces`: (S, M*kh*kw, N') -> (N, kh, kw, M)."""
    s, n_vec, sub = ws.shape
    kh, kw = kernel_size
    m = n_vec // (kh * kw)
    return ws.transpose(0, 2, 1).reshape(s * sub, kh, kw, m)


# --------------------------------------------------------------------------------------------
# the fitted codebook


@dataclass
class Codebook:
    """A fitted codebook for all S subspaces of one layer (arrays stacked over subspaces).

    * ``assignments`` (S, M*P) int64: the representative of every sub-vector (Gamma_s);
    * VQ: ``codewords`` (S, K_vq, N'): the rows are the centroids (columns of C_s);
    * DL: ``atoms`` (S, L, N') unit-norm rows (columns of D_s); ``lam_index`` / ``lam_value``
      (S, K_dl, alpha): column k of Lambda_s has ``lam_value[s, k, a]`` at row
      ``lam_index[s, k, a]`` -- exactly alpha slots (a slot may hold 0.0), distinct rows.
    * ``history``: objective (15) summed over subspaces, after the initial solution and after
      every iteration (DL); ``[objective]`` for VQ.  ``reverted`` counts, per step, the
      subspace updates rejected because they would have increased the objective.
    """

    params: CodebookParams
    assignments: np.ndarray
    codewords: np.ndarray | None = None
    atoms: np.ndarray | None = None
    lam_index: np.ndarray | None = None
    lam_value: np.ndarray | None = None
    history: list[float] = field(default_factory=list)
    subspace_history: np.ndarray | None = None
    reverted: dict[str, int] = field(default_factory=dict)
    n_iter: int = 0

    def representatives(self) -> np.ndarray:
        """(S, K, N'): the rows of C_s (VQ) or of (D_s Lambda_s)^T (DL)."""
        if self.params.method == "vq":
            return self.codewords
        return _representatives(self.atoms, self.lam_index, self.lam_value)

    def lambda_dense(self) -> np.ndarray:
        """Lambda_s as dense (S, L, K_dl) matrices (DL only)."""
        return dense_codes(self.lam_index, self.lam_value, self.params.dict_size)

    def reconstruct(self) -> np.ndarray:
        """The approximated canonical weight (N, kh, kw, M)."""
        reps = self.representatives()
        ws = np.take_along_axis(reps, self.assignments[:, :, None], axis=1)
        return from_subspaces(ws, self.params.kernel_size)

    def objective(self, wc: np.ndarray) -> float:
        """||W - W_hat||_F^2 summed over subspaces, objective (15)."""
        return float(((wc - self.reconstruct()) ** 2).sum())


def _representatives(atoms, lam_index, lam_value):
    """(S, K, N'): representative k of subspace s is sum_a lam_value[s, k, a] *
    atoms[s, lam_index[s, k, a]] (the atoms are rows here, columns of D_s)."""
    return sparse_decode(np.swapaxes(atoms, 1, 2), lam_index, lam_value)


def _subspace_seeds(seed: int, n: int) -> np.ndarray:
    return np.random.SeedSequence(int(seed)).generate_state(n) & 0x7FFFFFFF


def _check_weight(wc: np.ndarray, params: CodebookParams) -> np.ndarray:
    wc = np.asarray(wc, dtype=np.float64)
    expected = (params.in_channels, *params.kernel_size, params.out_channels)
    if wc.shape != expected:
        raise ConfigError(f"canonical weight has shape {wc.shape}, the parameters describe "
                          f"(N, kh, kw, M) = {expected}")
    if not np.isfinite(wc).all():
        raise ConfigError("the weight to approximate contains NaN or infinite values")
    return wc


def fit_codebook(wc: np.ndarray, params: CodebookParams, *, seed: int = 0, n_init: int = 3,
                 max_iter: int = 50, tol: float = 1e-5, init_iter: int = 5) -> Codebook:
    """Fit a VQ or DL codebook (by ``params.method``) to the canonical weight ``wc``.

    VQ: per subspace scikit-learn k-means (k-means++, ``n_init`` restarts, seeded).  DL: Table 8
    (see :func:`fit_dl`).  Deterministic for a given ``seed``.
    """
    wc = _check_weight(wc, params)
    ws = to_subspaces(wc, params.subspace_dim)
    if params.method == "vq":
        return fit_vq(ws, params, seed=seed, n_init=n_init)
    return fit_dl(ws, params, seed=seed, n_init=n_init, max_iter=max_iter, tol=tol,
                  init_iter=init_iter)


def fit_vq(ws: np.ndarray, params: CodebookParams, *, seed: int = 0, n_init: int = 3) -> Codebook:
    """Eq. (5) per subspace by k-means; ``ws`` is (S, M*P, N') from :func:`to_subspaces`."""
    s, n_vec, sub = ws.shape
    seeds = _subspace_seeds(seed, s)
    codewords = np.empty((s, params.k, sub))
    labels = np.empty((s, n_vec), np.int64)
    for i in range(s):
        codewords[i], labels[i] = kmeans(ws[i], params.k, seed=seeds[i], n_init=n_init)
    book = Codebook(params, labels, codewords=codewords)
    obj = _objective(ws, codewords, labels)
    book.history = [float(obj.sum())]
    book.subspace_history = obj[:, None]
    return book


# --------------------------------------------------------------------------------------------
# dictionary learning (Table 8), vectorised over the S subspaces


def batched_omp(atoms: np.ndarray, targets: np.ndarray, alpha: int):
    """Orthogonal matching pursuit with exactly ``alpha`` steps, batched.

    ``atoms`` (S, L, N') unit-norm rows, ``targets`` (S, K, N') -> ``(index, value)`` each
    (S, K, alpha): step j adds the unused atom of largest |correlation| with the residual
    (first one on ties) and re-fits all selected coefficients by least squares (Table 8,
    lines 6-11).  A zero residual leaves the remaining slots with coefficient 0.  This is
    :func:`hwcodesign.codebook_fit.omp` with the ``"pinv"`` solver.
    """
    return omp(np.swapaxes(atoms, 1, 2), targets, alpha, solver="pinv")


def _objective(ws, reps, assign):
    """Objective (15) per subspace: sum_j ||w_j - reps[assign_j]||^2."""
    fit = np.take_along_axis(reps, assign[:, :, None], axis=1)
    return ((ws - fit) ** 2).sum(axis=(1, 2))


def _cluster_stats(ws, assign, k):
    s, n_vec, sub = ws.shape
    flat = (assign + np.arange(s)[:, None] * k).ravel()
    counts = np.bincount(flat, minlength=s * k).reshape(s, k).astype(np.float64)
    x = ws.reshape(-1, sub)
    sums = np.stack([np.bincount(flat, weights=x[:, d], minlength=s * k) for d in range(sub)],
                    axis=1).reshape(s, k, sub)
    return counts, sums


def _sparse_coding(ws, atoms, lam_index, lam_value, assign, alpha):
    """Step (a): OMP on each cluster's mean (problem (17) reduces to it, since
    ||W_I - D z 1^T||^2 = ||W_I - mean 1^T||^2 + |I| ||mean - D z||^2)."""
    s, _, _ = ws.shape
    k = lam_index.shape[1]
    counts, sums = _cluster_stats(ws, assign, k)
    targets = sums / np.maximum(counts, 1.0)[:, :, None]
    old_reps = _representatives(atoms, lam_index, lam_value)
    empty = counts == 0
    if empty.any():
        # an empty cluster costs nothing; aim it at the worst-represented sub-vectors so that
        # the assignment step can use it (the objective is unchanged by this)
        fit = np.take_along_axis(old_reps, assign[:, :, None], axis=1)
        err = ((ws - fit) ** 2).sum(axis=2)
        for i in np.flatnonzero(empty.any(axis=1)):
            cols = np.flatnonzero(empty[i])
            worst = np.argsort(-err[i], kind="stable")[: cols.size]
            targets[i, cols[: worst.size]] = ws[i, worst]
    new_index, new_value = batched_omp(atoms, targets, alpha)
    new_reps = _representatives(atoms, new_index, new_value)
    err_new = ((targets - new_reps) ** 2).sum(axis=2)
    err_old = ((targets - old_reps) ** 2).sum(axis=2)
    # OMP is greedy: for a cluster where it finds a worse code than the current one, keep the
    # current code, so that this step never increases objective (15)
    keep = ~empty & (err_new > err_old)
    new_index[keep] = lam_index[keep]
    new_value[keep] = lam_value[keep]
    return new_index, new_value


def _dictionary_update(ws, atoms, lam_index, lam_value, assign):
    """Step (b): coordinate descent over the atoms (Table 8, lines 13-18).

    With G = Lambda Gamma, atom i minimises ||F - d g_i||^2 over unit d, F = E + d_i g_i, by
    d = F g_i^T / ||F g_i^T||.  Both F g_i^T and the error update only need, per cluster k,
    the residual sum E Gamma^T and the size n_k: F g_i^T = (E Gamma^T) lambda_i^T + d_i
    sum_k lambda_ik^2 n_k -- the ``"coordinate"`` rule of
    :func:`hwcodesign.codebook_fit.update_dictionary`, on the cluster sums with the cluster
    sizes as weights.  An atom no sub-vector uses (g_i = 0) does not affect the objective;
    it is moved to the direction of the worst-represented cluster's residual.
    """
    counts, sums = _cluster_stats(ws, assign, lam_index.shape[1])
    new = update_dictionary(np.swapaxes(atoms, 1, 2), lam_index, lam_value, sums,
                            rule="coordinate", weights=counts)
    return np.swapaxes(new, 1, 2)


def _assignment_update(ws, reps, assign, chunk_elems=4_000_000):
    """Step (c): every sub-vector to its closest representative (Table 8, lines 19-21).  A
    sub-vector moves only when the exact distance to the new representative is smaller."""
    s, n_vec, _ = ws.shape
    k = reps.shape[1]
    step = max(1, chunk_elems // max(1, n_vec * k))
    new = assign.copy()
    for lo in range(0, s, step):
        w, r = ws[lo: lo + step], reps[lo: lo + step]
        d2 = (r ** 2).sum(axis=2)[:, None, :] - 2.0 * (w @ np.swapaxes(r, 1, 2))
        cand = d2.argmin(axis=2)
        cur = assign[lo: lo + step]
        d_cand = ((w - np.take_along_axis(r, cand[:, :, None], axis=1)) ** 2).sum(axis=2)
        d_cur = ((w - np.take_along_axis(r, cur[:, :, None], axis=1)) ** 2).sum(axis=2)
        new[lo: lo + step] = np.where(d_cand < d_cur, cand, cur)
    return new


def _initial_dl(ws, params, seeds, n_init, init_iter):
    """Section 4.6: k-means into K_dl clusters; sparse-code the centroids (C ~ D0 Lambda0) with
    a dictionary of size L started from the normalised, count-weighted k-means of the centroids
    into L clusters (a single k-means++ run: it only seeds the atoms), refined by ``init_iter``
    rounds of steps (a)+(b) with the k-means assignment fixed; then assign every sub-vector to
    its closest representative."""
    s, n_vec, sub = ws.shape
    k, dict_size, alpha = params.k, params.dict_size, params.alpha
    labels = np.empty((s, n_vec), np.int64)
    atoms = np.empty((s, dict_size, sub))
    for i in range(s):
        centers, labels[i] = kmeans(ws[i], k, seed=seeds[i], n_init=n_init)
        weight = np.bincount(labels[i], minlength=k).astype(np.float64)
        distinct = np.unique(centers, axis=0).shape[0]
        if dict_size <= distinct:
            d0, _ = kmeans(centers, dict_size, seed=seeds[i] ^ 0x5A5A5A5A,
                           sample_weight=np.maximum(weight, 1e-9))
        else:
            # too few distinct centroids to seed L atoms: the distinct ones, then zeros (which
            # become random directions below)
            d0 = np.zeros((dict_size, sub))
            d0[:distinct] = np.unique(centers, axis=0)
        norm = np.linalg.norm(d0, axis=1)
        bad = norm <= _TINY
        if bad.any():  # zero centroids: seeded random unit directions instead
            rng = np.random.default_rng(int(seeds[i]))
            d0[bad] = rng.standard_normal((int(bad.sum()), sub))
            norm = np.linalg.norm(d0, axis=1)
        atoms[i] = d0 / norm[:, None]
    counts, sums = _cluster_stats(ws, labels, k)
    centers = sums / np.maximum(counts, 1.0)[:, :, None]
    lam_index, lam_value = batched_omp(atoms, centers, alpha)
    for _ in range(init_iter):
        lam_index, lam_value = _sparse_coding(ws, atoms, lam_index, lam_value, labels, alpha)
        atoms = _dictionary_update(ws, atoms, lam_index, lam_value, labels)
    assign = _assignment_update(ws, _representatives(atoms, lam_index, lam_value), labels)
    return atoms, lam_index, lam_value, assign


def fit_dl(ws: np.ndarray, params: CodebookParams, *, seed: int = 0, n_init: int = 3,
           max_iter: int = 50, tol: float = 1e-5, init_iter: int = 5) -> Codebook:
    """Solve (15) per subspace by Table 8: from the initial solution of Section 4.6, alternate
    (a) sparse coding, (b) dictionary update, (c) assignment update, until the objective's
    relative decrease over an iteration is at most ``tol`` or ``max_iter`` iterations.

    Every step is monotone by construction; as a guard against rounding, each step's result is
    accepted per subspace only if objective (15) did not increase, else that subspace keeps its
    previous state for that step (counted in ``Codebook.reverted``).  ``history`` therefore
    never increases.
    """
    if params.method != "dl":
        raise ConfigError(f"fit_dl needs DL parameters, got method {params.method!r}")
    s, n_vec, sub = ws.shape
    if (s, n_vec, sub) != (params.n_subspaces, params.n_subvectors, params.subspace_dim):
        raise ConfigError(f"sub-vectors have shape {ws.shape}, the parameters describe "
                          f"(S, M*P, N') = {(params.n_subspaces, params.n_subvectors, sub)}")
    seeds = _subspace_seeds(seed, s)
    atoms, lam_index, lam_value, assign = _initial_dl(ws, params, seeds, n_init, init_iter)
    obj = _objective(ws, _representatives(atoms, lam_index, lam_value), assign)
    history = [float(obj.sum())]
    per_subspace = [obj]
    reverted = {"sparse_coding": 0, "dictionary": 0, "assignment": 0}

    def accept(step, new_obj, old_obj):
        bad = new_obj > old_obj
        reverted[step] += int(bad.sum())
        return bad

    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 -- the count is reported
        # (a) sparse coding
        idx, val = _sparse_coding(ws, atoms, lam_index, lam_value, assign, params.alpha)
        new = _objective(ws, _representatives(atoms, idx, val), assign)
        bad = accept("sparse_coding", new, obj)
        idx[bad], val[bad] = lam_index[bad], lam_value[bad]  # keep the previous Lambda
        lam_index, lam_value, obj = idx, val, np.where(bad, obj, new)
        # (b) dictionary update
        dct = _dictionary_update(ws, atoms, lam_index, lam_value, assign)
        new = _objective(ws, _representatives(dct, lam_index, lam_value), assign)
        bad = accept("dictionary", new, obj)
        dct[bad] = atoms[bad]  # keep the previous D
        atoms, obj = dct, np.where(bad, obj, new)
        # (c) assignment update
        reps = _representatives(atoms, lam_index, lam_value)
        asg = _assignment_update(ws, reps, assign)
        new = _objective(ws, reps, asg)
        bad = accept("assignment", new, obj)
        asg[bad] = assign[bad]  # keep the previous Gamma
        assign, obj = asg, np.where(bad, obj, new)

        per_subspace.append(obj)
        history.append(float(obj.sum()))
        if history[-2] - history[-1] <= tol * history[-2]:
            break
    return Codebook(params, assign, atoms=atoms, lam_index=lam_index, lam_value=lam_value,
                    history=history, subspace_history=np.stack(per_subspace, axis=1),
                    reverted=reverted, n_iter=n_iter)
