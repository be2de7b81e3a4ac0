"""The shared numeric core of codebook fitting (hwcodesign.codebook_fit): OMP recovers planted
sparse codes with either solver, seeded k-means is deterministic, the dictionary update keeps
unit columns and replaces dead atoms, and the sparse/dense code helpers agree."""

import numpy as np
import pytest

from hwcodesign.codebook_fit import (
    dense_codes,
    kmeans,
    kmeans_plusplus_rows,
    omp,
    sparse_decode,
    unit_columns,
    update_dictionary,
)
from hwcodesign.errors import ConfigError


def incoherent_dictionary(n=32):
    """(n, 2n): the identity next to a normalised Hadamard basis, mutual coherence 1/sqrt(n),
    below 1/(2 alpha - 1) for alpha <= 3 at n = 32: OMP recovers every alpha-sparse code."""
    h = np.ones((1, 1))
    while len(h) < n:
        h = np.block([[h, h], [h, -h]])
    return np.hstack([np.eye(n), h / np.sqrt(n)])


def planted_codes(rng, n_vec, size, alpha):
    index = np.stack([rng.permutation(size)[:alpha] for _ in range(n_vec)])
    value = rng.choice([-1.0, 1.0], (n_vec, alpha)) * rng.uniform(0.5, 2.0, (n_vec, alpha))
    return index, value


@pytest.mark.parametrize("solver", ["pinv", "gram"])
@pytest.mark.parametrize("alpha", [1, 2, 3])
def test_omp_recovers_a_planted_sparse_code(solver, alpha):
    rng = np.random.default_rng(alpha)
    d = incoherent_dictionary()
    index, value = planted_codes(rng, 200, d.shape[1], alpha)
    x = sparse_decode(d, index, value)                                  # (V, n)
    got_index, got_value = omp(d, x, alpha, solver=solver)
    assert got_index.shape == got_value.shape == (200, alpha)
    assert got_index.dtype == np.int64 and got_value.dtype == np.float64
    order, got_order = np.argsort(index, axis=1), np.argsort(got_index, axis=1)
    assert np.array_equal(np.take_along_axis(got_index, got_order, axis=1),
                          np.take_along_axis(index, order, axis=1))
    assert np.allclose(np.take_along_axis(got_value, got_order, axis=1),
                       np.take_along_axis(value, order, axis=1), atol=1e-10)


@pytest.mark.parametrize("solver", ["pinv", "gram"])
def test_batched_omp_equals_omp_per_batch(solver):
    rng = np.random.default_rng(3)
    d = rng.standard_normal((3, 8, 12))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = rng.standard_normal((3, 30, 8))
    x[:, 0] = 0                                                         # codes to zero
    index, value = omp(d, x, 3, solver=solver)
    assert index.shape == value.shape == (3, 30, 3)
    for b in range(3):
        one = omp(d[b], x[b], 3, solver=solver)
        assert np.array_equal(index[b], one[0])
        assert np.allclose(value[b], one[1], atol=1e-12)
    assert np.all(value[:, 0] == 0)
    # the two solvers agree up to rounding
    other = omp(d, x, 3, solver="gram" if solver == "pinv" else "pinv")
    assert np.allclose(dense_codes(*other, 12), dense_codes(index, value, 12), atol=1e-9)


def test_omp_refuses_an_unknown_solver():
    with pytest.raises(ConfigError, match="OMP solver"):
        omp(np.eye(3), np.ones((1, 3)), 1, solver="lars")


def test_kmeans_with_a_seed_is_deterministic():
    rng = np.random.default_rng(0)
    x = np.vstack([rng.normal(c, 0.3, (40, 3)) for c in (-2.0, 0.0, 3.0, 6.0)])
    first = kmeans(x, 4, seed=7, n_init=2)
    again = kmeans(x, 4, seed=7, n_init=2)
    for a, b in zip(first, again):
        assert np.array_equal(a, b)
    centres, labels = first
    assert centres.shape == (4, 3) and centres.dtype == np.float64
    assert labels.shape == (160,) and labels.dtype == np.int64
    # every row is labelled with its closest centre
    d2 = ((x[:, None, :] - centres[None]) ** 2).sum(axis=2)
    assert np.array_equal(labels, d2.argmin(axis=1))
    seeds = kmeans_plusplus_rows(x, 4, seed=7)
    assert np.array_equal(seeds, kmeans_plusplus_rows(x, 4, seed=7))
    assert all((x == row).all(axis=1).any() for row in seeds)          # rows of x


def test_kmeans_accepts_fewer_distinct_rows_than_clusters():
    x = np.repeat(np.eye(2), 5, axis=0)
    centres, labels = kmeans(x, 4, seed=0)
    assert centres.shape == (4, 2) and set(labels) <= set(range(4))


def test_lstsq_update_keeps_unit_columns_and_the_previous_dead_atom():
    rng = np.random.default_rng(5)
    d = rng.standard_normal((6, 5))
    d /= np.linalg.norm(d, axis=0)
    index, value = planted_codes(rng, 60, 4, 2)                         # atom 4 unused
    x = sparse_decode(d, index, value) + 0.01 * rng.standard_normal((60, 6))
    new = update_dictionary(d, index, value, x, rule="lstsq")
    assert new.shape == d.shape
    assert np.allclose(np.linalg.norm(new, axis=0), 1.0)
    assert np.array_equal(new[:, 4], d[:, 4])
    assert np.allclose(np.abs((new[:, :4] * d[:, :4]).sum(axis=0)), 1.0, atol=1e-2)
    with pytest.raises(ConfigError, match="no weights"):
        update_dictionary(d, index, value, x, rule="lstsq", weights=np.ones(60))


def test_coordinate_update_keeps_unit_columns_and_moves_a_dead_atom():
    rng = np.random.default_rng(6)
    d = rng.standard_normal((2, 5, 6))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    index = np.stack([planted_codes(rng, 10, 5, 2)[0] for _ in range(2)])   # atom 5 unused
    value = rng.uniform(0.5, 1.5, (2, 10, 2))
    counts = rng.integers(1, 4, (2, 10)).astype(np.float64)
    sums = counts[..., None] * rng.standard_normal((2, 10, 5))
    used = np.zeros((2, 6), bool)
    np.put_along_axis(used, index.reshape(2, -1), True, axis=1)
    new = update_dictionary(d, index, value, sums, rule="coordinate", weights=counts)
    assert new.shape == d.shape
    assert np.allclose(np.linalg.norm(new, axis=1), 1.0)
    assert not used[:, 5].any()
    # the dead atom now points along a cluster's residual sum, not where it was
    assert not np.allclose(new[:, :, 5], d[:, :, 5])

    def objective(dct):
        reps = sparse_decode(dct, index, value)
        return (counts[..., None] * (sums / counts[..., None] - reps) ** 2).sum(axis=(1, 2))

    assert np.all(objective(new) <= objective(d) + 1e-12)


def test_update_refuses_an_unknown_rule():
    with pytest.raises(ConfigError, match="dictionary update rule"):
        update_dictionary(np.eye(2), np.zeros((1, 1), np.int64), np.ones((1, 1)),
                          np.ones((1, 2)), rule="ksvd")


def test_unit_columns_replaces_dead_columns_by_the_fallback():
    d = np.array([[3.0, 0.0, 1e-13], [4.0, 0.0, 0.0]])
    out = unit_columns(d, np.full((2, 3), 7.0))
    assert np.allclose(out[:, 0], [0.6, 0.8])
    assert np.array_equal(out[:, 1:], np.full((2, 2), 7.0))


def test_dense_and_sparse_codes_agree():
    rng = np.random.default_rng(9)
    d = rng.standard_normal((4, 7, 5))                                  # (B, n, L)
    index = np.stack([planted_codes(rng, 6, 5, 3)[0] for _ in range(4)])
    value = rng.standard_normal((4, 6, 3))
    lam = dense_codes(index, value, 5)                                  # (B, L, V)
    assert lam.shape == (4, 5, 6) and ((lam != 0).sum(axis=1) <= 3).all()
    assert np.allclose(np.swapaxes(d @ lam, 1, 2), sparse_decode(d, index, value))
    # a repeated index adds up
    assert np.array_equal(dense_codes(np.array([[1, 1]]), np.array([[2.0, 3.0]]), 3),
                          [[0.0], [5.0], [0.0]])
