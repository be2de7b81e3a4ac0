"""The numeric core of codebook fitting, shared by the CNN weight-sharing codebooks
(:mod:`hwcodesign.cnn.codebooks`) and the ERT leaf codebooks
(:mod:`hwcodesign.quantize.leaf_codebooks`): seeded k-means, orthogonal matching pursuit (OMP),
the dictionary update, and the conversions between sparse and dense codes.

One layout for every function; ``...`` is an optional leading batch axis (B,), e.g. the S
subspaces of a CNN layer, present in every array of a call or in none (the code helpers take
any number of batch axes):

* ``targets`` (..., V, n): V vectors of dimension n, one per row;
* ``dictionary`` (..., n, L): the dictionary D, one unit-norm atom d_l per column;
* sparse codes ``index``, ``value`` (..., V, alpha): vector v is coded as
  ``sum_a value[v, a] * D[:, index[v, a]]``;
* dense codes (..., L, V): the matrix Lambda whose column v is the code of vector v, so that
  ``targets^T ~ D Lambda``.

The callers keep their own storage (the CNN codebook stores atoms as rows, ``D^T``) and pass
transposed views; every function computes on those views exactly what the code it replaces
computed, so that fitted codebooks stay bit-identical.
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import ConfigError

#: OMP solvers (see :func:`omp`) and dictionary-update rules (see :func:`update_dictionary`)
OMP_SOLVERS = ("pinv", "gram")
UPDATE_RULES = ("lstsq", "coordinate")

#: atoms, residuals or correlations below this norm count as zero
TINY = 1e-12


# --------------------------------------------------------------------------------------------
# k-means


def kmeans(x: np.ndarray, k: int, *, seed: int, n_init: int = 1, sample_weight=None,
           silence_all: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd k-means of the rows of ``x`` (V, n) into ``k`` clusters, by scikit-learn's
    ``KMeans`` (k-means++ initialisation, ``n_init`` restarts, ``random_state=seed``).

    Minimises ``sum_v w_v ||x_v - c_{a_v}||^2`` over the centres c (k, n) and the labels a (V,)
    (``w = sample_weight``, default 1).  Returns ``(centres float64 (k, n), labels int64 (V,))``;
    deterministic for a given seed.  Fewer distinct rows than ``k`` is legitimate (duplicate
    centres): its ConvergenceWarning is silenced, and every warning of the fit with
    ``silence_all``.
    """
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning

    km = KMeans(n_clusters=k, init="k-means++", n_init=n_init, random_state=int(seed),
                algorithm="lloyd")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Warning if silence_all else ConvergenceWarning)
        km.fit(x, sample_weight=sample_weight)
    return km.cluster_centers_.astype(np.float64), km.labels_.astype(np.int64)


def kmeans_plusplus_rows(x: np.ndarray, k: int, *, seed: int) -> np.ndarray:
    """``k`` rows of ``x`` (V, n) picked by k-means++ seeding (scikit-learn's
    ``kmeans_plusplus``, ``random_state=seed``): each next row is drawn with probability
    proportional to its squared distance to the rows picked so far.  Returns (k, n), x's dtype.
    """
    from sklearn.cluster import kmeans_plusplus

    centres, _ = kmeans_plusplus(x, k, random_state=seed)
    return centres


# --------------------------------------------------------------------------------------------
# sparse codes


def dense_codes(index: np.ndarray, value: np.ndarray, size: int) -> np.ndarray:
    """The dense codes Lambda (..., size, V) float64 of the sparse codes ``index``, ``value``
    (..., V, alpha): ``Lambda[l, v] = sum_a value[v, a] [index[v, a] == l]`` (repeated
    indices add up, slot by slot)."""
    *batch, n_vec, alpha = index.shape
    codes = np.zeros((*batch, size, n_vec))
    *lead, vec = np.indices((*batch, n_vec), sparse=True)
    for a in range(alpha):
        codes[(*lead, index[..., a], vec)] += value[..., a]
    return codes


def sparse_decode(dictionary: np.ndarray, index: np.ndarray, value: np.ndarray) -> np.ndarray:
    """The coded vectors (..., V, n): row v is ``sum_a value[v, a] D[:, index[v, a]]`` for the
    dictionary D (..., n, L) and the sparse codes (..., V, alpha)."""
    rows = np.swapaxes(dictionary, -1, -2)                            # (..., L, n)
    grid = tuple(g[..., None, None] for g in np.indices(index.shape[:-2], sparse=True))
    picked = rows[(*grid, index)]                                     # (..., V, alpha, n)
    return np.einsum("...va,...van->...vn", value, picked)


# --------------------------------------------------------------------------------------------
# orthogonal matching pursuit


def omp(dictionary: np.ndarray, targets: np.ndarray, alpha: int, *,
        solver: str = "pinv") -> tuple[np.ndarray, np.ndarray]:
    """Orthogonal matching pursuit with exactly ``alpha`` steps, batched over the vectors.

    ``dictionary`` D (..., n, L) with unit-norm columns, ``targets`` x (..., V, n) ->
    ``(index int64, value float64)`` each (..., V, alpha): for every vector, step j adds the
    unused atom of largest |d_l^T r| with the residual r (the first one on ties) to the support
    S and refits all selected coefficients by least squares,
    ``lambda_S = argmin ||x - D_S lambda_S||^2``.  A zero residual picks the first unused atoms
    with coefficient 0.  Both solvers give these codes up to rounding, not bit for bit:

    * ``"pinv"`` (CNN codebooks): ``lambda_S = pinv(D_S) x`` and r = x - D_S lambda_S,
      correlations D^T r;
    * ``"gram"`` (ERT leaf codebooks): through the Gram matrix G = D^T D, the correlations
      D^T x - G_{:,S} lambda_S and ``lambda_S = (G_SS + 1e-12 I)^{-1} D_S^T x``; this equals
      ``sklearn.linear_model.orthogonal_mp``, which loops over the vectors in Python.
    """
    if solver not in OMP_SOLVERS:
        raise ConfigError(f"OMP solver must be one of {', '.join(OMP_SOLVERS)}, got {solver!r}")
    if solver == "pinv":
        if dictionary.ndim == 2:
            index, value = _omp_pinv(dictionary[None], targets[None], alpha)
            return index[0], value[0]
        return _omp_pinv(dictionary, targets, alpha)
    if dictionary.ndim == 2:
        return _omp_gram(dictionary, targets, alpha)
    parts = [_omp_gram(d, x, alpha) for d, x in zip(dictionary, targets)]
    return np.stack([p[0] for p in parts]), np.stack([p[1] for p in parts])


def _omp_pinv(dictionary: np.ndarray, targets: np.ndarray, alpha: int):
    """The ``"pinv"`` solver of :func:`omp` for D (B, n, L) and x (B, V, n)."""
    atoms = np.swapaxes(dictionary, 1, 2)                             # (B, L, n)
    b, v, _ = targets.shape
    bb = np.arange(b)[:, None, None]
    index = np.zeros((b, v, alpha), np.int64)
    chosen = np.zeros((b, v, atoms.shape[1]), bool)
    resid = targets
    value = np.zeros((b, v, 0))
    for j in range(alpha):
        corr = np.abs(resid @ dictionary)
        corr[chosen] = -1.0
        best = corr.argmax(axis=2)
        index[:, :, j] = best
        np.put_along_axis(chosen, best[:, :, None], True, axis=2)
        sub = np.swapaxes(atoms[bb, index[:, :, : j + 1]], 2, 3)      # (B, V, n, j+1)
        value = (np.linalg.pinv(sub) @ targets[..., None])[..., 0]
        resid = targets - (sub @ value[..., None])[..., 0]
    return index, value


def _omp_gram(dictionary: np.ndarray, targets: np.ndarray, alpha: int):
    """The ``"gram"`` solver of :func:`omp` for D (n, L) and x (V, n)."""
    gram = dictionary.T @ dictionary
    c0 = targets @ dictionary                                         # (V, L)
    v = len(c0)
    rows = np.arange(v)[:, None]
    index = np.zeros((v, alpha), np.int64)
    value = np.zeros((v, alpha))
    corr = c0
    for j in range(alpha):
        score = np.abs(corr)
        score[rows, index[:, :j]] = -1.0
        index[:, j] = score.argmax(axis=1)
        sel = index[:, :j + 1]
        sub = gram[sel[:, :, None], sel[:, None, :]] + 1e-12 * np.eye(j + 1)
        coef = np.linalg.solve(sub, np.take_along_axis(c0, sel, axis=1)[..., None])[..., 0]
        value[:, :j + 1] = coef
        corr = c0 - np.einsum("vk,vkl->vl", coef, gram[sel])
    return index, value


# --------------------------------------------------------------------------------------------
# dictionary update


def unit_columns(dictionary: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``dictionary`` (..., n, L) with every column scaled to unit norm; a column of norm below
    1e-12 (a dead atom) is replaced by the same column of ``fallback`` (..., n, L)."""
    norm = np.linalg.norm(dictionary, axis=-2, keepdims=True)
    dead = norm < 1e-12
    out = dictionary / np.where(dead, 1.0, norm)
    np.copyto(out, fallback, where=dead)
    return out


def update_dictionary(dictionary: np.ndarray, index: np.ndarray, value: np.ndarray,
                      targets: np.ndarray, *, rule: str = "lstsq",
                      weights: np.ndarray | None = None) -> np.ndarray:
    """A new dictionary D (..., n, L) for fixed sparse codes (..., V, alpha) of ``targets``.

    * ``"lstsq"`` (ERT leaf codebooks; MOD, Engan et al. 1999): the least-squares atoms
      ``D = argmin ||targets^T - D Lambda||_F^2``, i.e. ``lstsq(Lambda^T, targets)^T``, then
      :func:`unit_columns` with the previous atoms as the fallback of dead ones.  No weights.
    * ``"coordinate"`` (CNN codebooks, Table 8 lines 13-18): vector v stands for ``weights[v]``
      (..., V) vectors (default 1) and ``targets[v]`` is their *sum* (a k-means cluster's
      sum and size); the atoms are visited in order, each set to the unit d minimising
      ``sum_v w_v ||t_v / w_v - D lambda_v||^2`` with the others fixed,
      ``d_i = F g_i^T / ||F g_i^T||``, where ``F g_i^T = E lambda_i^T + d_i sum_v w_v lambda_iv^2``
      and E the residual sums.  An atom no vector uses moves to the direction of the residual
      sum of the worst-represented vector (largest ||e_v||^2 / max(w_v, 1), each vector used
      once); a zero direction keeps the atom.
    """
    if rule not in UPDATE_RULES:
        raise ConfigError(f"dictionary update rule must be one of {', '.join(UPDATE_RULES)}, "
                          f"got {rule!r}")
    if rule == "lstsq":
        if weights is not None:
            raise ConfigError("the 'lstsq' dictionary update takes no weights")
        if dictionary.ndim == 2:
            return _update_lstsq(dictionary, index, value, targets)
        return np.stack([_update_lstsq(*args)
                         for args in zip(dictionary, index, value, targets)])
    if weights is None:
        weights = np.ones(targets.shape[:-1])
    if dictionary.ndim == 2:
        return _update_coordinate(dictionary[None], index[None], value[None], targets[None],
                                  weights[None])[0]
    return _update_coordinate(dictionary, index, value, targets, weights)


def _update_lstsq(dictionary, index, value, targets):
    """The ``"lstsq"`` rule of :func:`update_dictionary` for D (n, L)."""
    codes = dense_codes(index, value, dictionary.shape[1])             # (L, V)
    new = np.linalg.lstsq(codes.T, targets, rcond=None)[0].T           # (n, L)
    return unit_columns(new, dictionary)


def _update_coordinate(dictionary, index, value, sums, counts):
    """The ``"coordinate"`` rule of :func:`update_dictionary` for D (B, n, L)."""
    b, dict_size = dictionary.shape[0], dictionary.shape[2]
    k = index.shape[1]
    reps = sparse_decode(dictionary, index, value)
    esum = sums - counts[:, :, None] * reps  # (B, V, n): sum of the residuals per vector
    lam = dense_codes(index, value, dict_size)
    atoms = np.swapaxes(dictionary, 1, 2).copy()                       # (B, L, n)
    rows = np.arange(b)
    taken = np.zeros((b, k), bool)
    for i in range(dict_size):
        li = lam[:, i, :]
        wi = li * counts
        g2 = (li * wi).sum(axis=1)
        fg = np.einsum("skn,sk->sn", esum, li) + atoms[:, i, :] * g2[:, None]
        norm = np.linalg.norm(fg, axis=1)
        used = (g2 > 0) & (norm > TINY)
        new = np.where(used[:, None], fg / np.where(norm > TINY, norm, 1.0)[:, None],
                       atoms[:, i, :])
        idle = g2 == 0
        if idle.any():
            score = (esum ** 2).sum(axis=2) / np.maximum(counts, 1.0)
            score[taken] = -1.0
            worst = score.argmax(axis=1)
            vec = esum[rows, worst]
            vnorm = np.linalg.norm(vec, axis=1)
            move = idle & (vnorm > TINY)
            new[move] = vec[move] / vnorm[move, None]
            taken[rows[move], worst[move]] = True
        esum -= (new - atoms[:, i, :])[:, None, :] * wi[:, :, None]
        atoms[:, i, :] = new
    return np.swapaxes(atoms, 1, 2)
