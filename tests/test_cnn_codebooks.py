"""Weight-sharing codebooks (VQ and DL, Section 4 of the reference) and the accelerated layers:
the layers against the functional ops with the reconstructed weights, multiplications counted
in the forward against eqs. (10)/(12), the DL objective (15), DL vs VQ, parameter selection
(4.6, eq. (14)), invalid combinations and determinism."""

from fractions import Fraction
from itertools import product

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode

from hwcodesign.cnn import codebooks as cb
from hwcodesign.cnn.codebooks import (
    batched_omp,
    equal_cost_dict_size,
    fit_codebook,
    macs_dl,
    macs_original,
    macs_vq,
    select_parameters,
)
from hwcodesign.cnn.layers import (
    CodebookConv2d,
    CodebookConvTranspose2d,
    CodebookLinear,
    canonical_weight,
)
from hwcodesign.errors import ConfigError

aten = torch.ops.aten


def structured_weight(m, n, k, rank, noise, seed):
    """Canonical (N, k, k, M) weight: a rank-``rank`` (M k^2) x N unfolding at unit RMS plus
    Gaussian noise of RMS ``noise`` (the benchmark's tensor)."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((k * k * m, rank)) @ rng.standard_normal((rank, n))
    w *= np.sqrt(w.size) / np.linalg.norm(w)
    w += noise * rng.standard_normal(w.shape)
    return w.reshape(k, k, m, n).transpose(3, 0, 1, 2).copy()


def rel(a, b):
    return float((a - b).detach().norm() / b.detach().norm())


class MultiplicationCounter(TorchDispatchMode):
    """Counts the scalar multiplications of every aten op a forward runs, from the shapes of
    the tensors each op actually received and produced.  An op that is neither known to be
    multiplication-free nor counted fails the test, so nothing can slip through."""

    FREE = {aten.add, aten.sum, aten.index_select, aten.constant_pad_nd, aten.slice,
            aten.select, aten.view, aten._unsafe_view, aten.reshape, aten.unsqueeze,
            aten.squeeze, aten.cat, aten.new_zeros, aten.zeros, aten.permute, aten.t,
            aten.expand, aten.clone, aten.detach, aten.alias, aten.copy_, aten._to_copy,
            aten.empty, aten.flatten}

    def __init__(self):
        super().__init__()
        self.muls = 0
        self.seen = set()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        op = func.overloadpacket
        self.seen.add(op.__name__)
        if op is aten.convolution:
            weight = args[1]
            # each output element: in_channels/groups * kh * kw products
            self.muls += out.numel() * weight.shape[1] * weight.shape[2] * weight.shape[3]
        elif op is aten.mul:
            self.muls += out.numel()
        elif op in (aten.mm, aten.addmm):
            a = args[-2]
            self.muls += out.numel() * a.shape[-1]
        elif op not in self.FREE:
            raise AssertionError(f"unclassified op in the forward: {func}")
        return out


def count(module, x):
    with torch.no_grad(), MultiplicationCounter() as counter:
        module(x)
    return counter.muls, counter.seen


# --------------------------------------------------------------------------------------------
# layers == functional ops with the reconstructed weight

CONV_CASES = [
    dict(kernel_size=3, padding=1),
    dict(kernel_size=1),
    dict(kernel_size=5, padding=2, bias=False),
    dict(kernel_size=(1, 3), padding=(0, 1)),
    dict(kernel_size=3, stride=2, padding=1),
    dict(kernel_size=3, dilation=2, padding=2),
    dict(kernel_size=(3, 2), stride=(2, 1), padding=(2, 0), dilation=(1, 2)),
    dict(kernel_size=2, padding="same"),
]


@pytest.mark.filterwarnings("ignore:Using padding='same'")
@pytest.mark.parametrize("method", ["vq", "dl"])
@pytest.mark.parametrize("case", CONV_CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in
                                                                      c.items()))
def test_conv2d_matches_conv2d_with_reconstructed_weight(case, method):
    torch.manual_seed(0)
    dense = nn.Conv2d(16, 12, **case)
    layer = CodebookConv2d.from_dense(dense, method, ratio=3, subspace_dim=4,
                                      alpha=1 if method == "dl" else None)
    w_hat = layer.reconstructed_weight()
    assert w_hat.shape == dense.weight.shape
    x = torch.randn(2, 16, 11, 9)
    ref = F.conv2d(x, w_hat, layer.bias, dense.stride, dense.padding, dense.dilation)
    out = layer(x)
    assert out.shape == dense(x).shape
    assert rel(out, ref) <= 1e-5
    assert rel(layer(x[0]), ref[0]) <= 1e-5  # unbatched input
    # W_hat is the codebook's approximation of W in the layer's own layout (not a permutation)
    book = layer.codebook
    err = float(((dense.weight.detach().double() - w_hat.detach().double()) ** 2).sum())
    assert err == pytest.approx(book.objective(canonical_weight(dense)), rel=1e-5)
    assert err == pytest.approx(book.history[-1], rel=1e-5)
    if dense.bias is not None:
        assert torch.equal(layer.bias.detach(), dense.bias.detach())
    assert rel(layer.to_dense()(x), ref) <= 1e-5


TRANSPOSE_CASES = [
    dict(kernel_size=3, padding=1),
    dict(kernel_size=3, stride=2, padding=1, output_padding=1),
    dict(kernel_size=(2, 3), stride=(2, 1), padding=(0, 2), dilation=(1, 2), bias=False),
    dict(kernel_size=1, stride=3),
    dict(kernel_size=4, stride=2, padding=3, dilation=1),
]


@pytest.mark.parametrize("method", ["vq", "dl"])
@pytest.mark.parametrize("case", TRANSPOSE_CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in
                                                                           c.items()))
def test_conv_transpose2d_matches_with_reconstructed_weight(case, method):
    torch.manual_seed(1)
    dense = nn.ConvTranspose2d(8, 6, **case)
    layer = CodebookConvTranspose2d.from_dense(dense, method, ratio=2, subspace_dim=4,
                                               alpha=1 if method == "dl" else None)
    w_hat = layer.reconstructed_weight()
    assert w_hat.shape == dense.weight.shape
    x = torch.randn(2, 8, 5, 7)
    ref = F.conv_transpose2d(x, w_hat, layer.bias, dense.stride, dense.padding,
                             dense.output_padding, 1, dense.dilation)
    out = layer(x)
    assert out.shape == dense(x).shape
    assert rel(out, ref) <= 1e-5
    err = float(((dense.weight.detach().double() - w_hat.detach().double()) ** 2).sum())
    assert err == pytest.approx(layer.codebook.objective(canonical_weight(dense)), rel=1e-5)
    assert rel(layer.to_dense()(x), ref) <= 1e-5


@pytest.mark.parametrize("method", ["vq", "dl"])
@pytest.mark.parametrize("bias", [True, False])
def test_linear_matches_linear_with_reconstructed_weight(method, bias):
    torch.manual_seed(2)
    dense = nn.Linear(32, 20, bias=bias)
    layer = CodebookLinear.from_dense(dense, method, ratio=2, subspace_dim=8,
                                      alpha=2 if method == "dl" else None)
    w_hat = layer.reconstructed_weight()
    assert w_hat.shape == dense.weight.shape
    for x in (torch.randn(3, 4, 32), torch.randn(5, 32), torch.randn(32)):
        ref = F.linear(x, w_hat, layer.bias)
        assert layer(x).shape == dense(x).shape
        assert rel(layer(x), ref) <= 1e-5
    err = float(((dense.weight.detach().double() - w_hat.detach().double()) ** 2).sum())
    assert err == pytest.approx(layer.codebook.objective(canonical_weight(dense)), rel=1e-5)


def test_float64_layer_and_export():
    torch.manual_seed(3)
    dense = nn.Conv2d(8, 4, 3, padding=1).double()
    layer = CodebookConv2d.from_dense(dense, "dl", ratio=2, subspace_dim=4, alpha=1)
    assert layer.atoms.dtype == torch.float64 and layer.lam_index.dtype == torch.long
    x = torch.randn(1, 8, 6, 6, dtype=torch.float64)
    ref = F.conv2d(x, layer.reconstructed_weight(), layer.bias, padding=1)
    assert rel(layer(x), ref) <= 1e-12
    # standard operators only: the layer exports as a graph (the route to ONNX)
    exported = torch.export.export(layer, (x,))
    assert torch.allclose(exported.module()(x), layer(x))


# --------------------------------------------------------------------------------------------
# multiplications performed == eq. (10) / eq. (12)


def test_counter_counts_a_dense_convolution_as_t0():
    dense = nn.Conv2d(16, 12, 3, padding=1, bias=False)
    muls, _ = count(dense, torch.randn(2, 16, 7, 5))
    assert muls == macs_original(2 * 7 * 5, 12, 16, 9)


@pytest.mark.parametrize("method", ["vq", "dl"])
@pytest.mark.parametrize("kind", ["conv", "conv_stride", "transpose", "linear"])
def test_multiplications_equal_eq10_eq12(kind, method):
    torch.manual_seed(4)
    if kind == "conv":
        dense, shape, cls = nn.Conv2d(16, 12, 3, padding=1), (2, 16, 7, 5), CodebookConv2d
    elif kind == "conv_stride":
        dense = nn.Conv2d(16, 12, (1, 3), stride=2, padding=(0, 1), dilation=2)
        shape, cls = (3, 16, 9, 8), CodebookConv2d
    elif kind == "transpose":
        dense = nn.ConvTranspose2d(16, 12, 3, stride=2, padding=1, output_padding=1)
        shape, cls = (2, 16, 4, 6), CodebookConvTranspose2d
    else:
        dense, shape, cls = nn.Linear(16, 12), (5, 3, 16), CodebookLinear
    layer = cls.from_dense(dense, method, ratio=3, subspace_dim=4,
                           alpha=1 if method == "dl" else None)
    muls, seen = count(layer, torch.randn(shape))
    p = layer.params
    m2 = int(np.prod(shape[:-3])) * shape[-2] * shape[-1] if kind != "linear" \
        else int(np.prod(shape[:-1]))
    if method == "vq":
        formula = macs_vq(m2, p.in_channels, p.k)  # (10): m^2 N K_vq
    else:
        formula = macs_dl(m2, p.in_channels, p.subspace_dim, p.dict_size, p.alpha, p.k)  # (12)
        assert "mul" in seen  # the Lambda stage multiplies
    assert muls == formula == layer.count_multiplications(shape) == p.macs(m2)


def test_dl_and_vq_cost_the_same_at_equal_rho():
    # M=16, 3x3, rho=9: K_vq=16; c=2, alpha=2, N'=8: L = 16 (1 - 4/8) = 8 exactly, so
    # T_dl = m^2 (16*8 + 2*2*32) = 256 m^2 = T_vq = m^2 * 16 * 16
    torch.manual_seed(5)
    dense = nn.Conv2d(16, 16, 3, padding=1)
    vq = CodebookConv2d.from_dense(dense, "vq", ratio=9, subspace_dim=8)
    dl = CodebookConv2d.from_dense(dense, "dl", ratio=9, c=2, alpha=2, subspace_dim=8)
    assert (vq.params.k, dl.params.k, dl.params.dict_size) == (16, 32, 8)
    x = torch.randn(1, 16, 6, 6)
    assert count(vq, x)[0] == count(dl, x)[0] == 256 * 36
    assert count(dense, x)[0] == 9 * count(vq, x)[0]  # rho = 9
    assert vq.params.rho == dl.params.rho == 9.0


# --------------------------------------------------------------------------------------------
# DL fitting


def test_dl_objective_never_increases_and_codebook_structure():
    wc = structured_weight(24, 16, 3, 16, 0.0, seed=6)
    p = select_parameters(24, 16, 3, "dl", ratio=4, c=3, alpha=2, subspace_dim=8)
    book = fit_codebook(wc, p, seed=0, max_iter=40, tol=0.0)
    hist = np.array(book.history)
    assert len(hist) == book.n_iter + 1 == 41
    assert np.all(np.diff(hist) <= 0)
    assert np.all(np.diff(book.subspace_history, axis=1) <= 0)
    assert hist[-1] < hist[0]
    assert book.objective(wc) == pytest.approx(hist[-1], rel=1e-9)
    s, k, alpha = book.lam_index.shape
    assert (s, k, alpha) == (p.n_subspaces, p.k, p.alpha)
    assert np.allclose(np.linalg.norm(book.atoms, axis=2), 1.0)
    lam = book.lambda_dense()
    assert lam.shape == (s, p.dict_size, k) and ((lam != 0).sum(axis=1) <= alpha).all()
    sorted_idx = np.sort(book.lam_index, axis=2)
    assert (np.diff(sorted_idx, axis=2) > 0).all()  # distinct atoms per column
    assert book.assignments.min() >= 0 and book.assignments.max() < k
    # W_s ~ D_s Lambda_s Gamma_s, literally
    for i in range(s):
        gamma = np.zeros((k, p.n_subvectors))
        gamma[book.assignments[i], np.arange(p.n_subvectors)] = 1.0
        approx = book.atoms[i].T @ lam[i] @ gamma
        assert np.allclose(approx.T, book.representatives()[i][book.assignments[i]])


def test_a_step_that_would_increase_the_objective_is_rejected(monkeypatch):
    wc = structured_weight(16, 16, 3, 16, 0.0, seed=7)
    p = select_parameters(16, 16, 3, "dl", ratio=4, alpha=2, subspace_dim=8)
    rng = np.random.default_rng(0)

    def bad_dictionary(ws, atoms, *args):
        d = rng.standard_normal(atoms.shape)
        return d / np.linalg.norm(d, axis=2, keepdims=True)

    monkeypatch.setattr(cb, "_dictionary_update", bad_dictionary)
    book = fit_codebook(wc, p, seed=0, max_iter=5, tol=0.0, init_iter=0)
    assert book.reverted["dictionary"] > 0
    assert np.all(np.diff(book.history) <= 0)


def test_batched_omp_matches_scikit_learn():
    from sklearn.linear_model import orthogonal_mp

    rng = np.random.default_rng(8)
    atoms = rng.standard_normal((3, 20, 8))
    atoms /= np.linalg.norm(atoms, axis=2, keepdims=True)
    targets = rng.standard_normal((3, 50, 8))
    index, value = batched_omp(atoms, targets, 3)
    for s in range(3):
        ref = orthogonal_mp(atoms[s].T, targets[s].T, n_nonzero_coefs=3)  # (L, K)
        mine = np.zeros_like(ref)
        np.put_along_axis(mine.T, index[s], value[s], axis=1)
        assert np.allclose(mine, ref, atol=1e-10)


def test_dl_beats_vq_at_equal_rho_on_a_structured_weight():
    # rank-4 unfolding + 10 % noise; rho = 4, N' = 8: K_vq = 72 vs K_dl = 144, L = 36, alpha = 2
    wc = structured_weight(32, 32, 3, 4, 0.1, seed=0)
    norm = np.linalg.norm(wc)
    vq = select_parameters(32, 32, 3, "vq", ratio=4, subspace_dim=8)
    dl = select_parameters(32, 32, 3, "dl", ratio=4, c=2, alpha=2, subspace_dim=8)
    assert dl.rho == vq.rho == 4.0
    e_vq = np.sqrt(fit_codebook(wc, vq, seed=0).objective(wc)) / norm
    e_dl = np.sqrt(fit_codebook(wc, dl, seed=0).objective(wc)) / norm
    # measured: e_vq = 0.273, e_dl = 0.172 (ratio 0.63)
    assert e_dl <= 0.75 * e_vq
    # unstructured Gaussian weight: measured ratio 0.80
    wc = structured_weight(32, 32, 3, 32, 0.0, seed=0)
    norm = np.linalg.norm(wc)
    e_vq = np.sqrt(fit_codebook(wc, vq, seed=0).objective(wc)) / norm
    e_dl = np.sqrt(fit_codebook(wc, dl, seed=0).objective(wc)) / norm
    assert e_dl <= 0.9 * e_vq


# --------------------------------------------------------------------------------------------
# parameter selection (4.6) and eq. (14)


def test_parameter_selection_arithmetic():
    p = select_parameters(256, 256, 3, "dl", ratio=10, c=2, alpha=2, subspace_dim=8)
    # K_vq = round(2304 / 10) = 230, K_dl = 460, L = 230 (1 - 2*2/8) = 115
    assert (p.k_vq, p.k, p.dict_size, p.alpha, p.n_subspaces) == (230, 460, 115, 2, 32)
    assert p.c == 2
    assert p.rho_vq == pytest.approx(2304 / 230)
    assert p.rho_dl == pytest.approx(2304 / (115 + 2 * 460 / 8)) == p.rho
    p3 = select_parameters(256, 256, 3, "dl", ratio=10, c=2, alpha=3, subspace_dim=8)
    assert p3.dict_size == 57  # floor(230 - 172.5): rounding down keeps T_dl <= T_vq
    assert p3.rho == pytest.approx(2304 / (57 + 3 * 460 / 8)) and p3.rho > p3.rho_vq
    v = select_parameters(256, 256, 3, "vq", ratio=10, subspace_dim=8)
    assert (v.k, v.rho, v.rho_dl) == (230, 2304 / 230, None)
    assert select_parameters(4, 8, (1, 3), "vq", ratio=1e6, subspace_dim=8).k == 1  # >= 1
    assert select_parameters(10, 8, 1, "vq", ratio=4, subspace_dim=4).k == 3  # 2.5 -> 3
    r = select_parameters(16, 16, (1, 3), "dl", ratio=4, c=2.5, alpha=1, subspace_dim=4)
    assert (r.k_vq, r.k, r.dict_size) == (12, 30, 4)  # L = floor(12 - 30/4)
    e = select_parameters(8, 16, 3, "dl", k=20, dict_size=6, alpha=2, subspace_dim=4)
    assert (e.k, e.dict_size, e.k_vq, e.c, e.rho_vq) == (20, 6, None, None, None)
    assert e.rho == pytest.approx(72 / (6 + 2 * 20 / 4))
    for q in (p, p3, r, e):  # (13) is T_0 / T for the count formulas
        m2 = 49
        t0 = macs_original(m2, q.out_channels, q.in_channels, q.kernel_positions)
        assert t0 / q.macs(m2) == pytest.approx(q.rho)


def test_eq14_equal_cost_dictionary_size_from_the_mac_formulas():
    """T_vq (10) = T_dl (12) with K_dl = c K_vq  <=>  L = K_vq (1 - alpha c / N'), N' the
    subspace dimension; the printed N (all input channels) is right only for S = 1."""
    for k_vq, c, alpha, sub, s in product((8, 30, 230), (2, 3, Fraction(5, 2)), (1, 2, 3),
                                          (4, 8, 16), (1, 2, 5)):
        n, k_dl, m2 = sub * s, c * k_vq, 7
        t_vq = macs_vq(m2, n, k_vq)
        l_derived = k_vq * (1 - Fraction(alpha) * c / sub)
        assert l_derived == equal_cost_dict_size(k_vq, k_dl, alpha, sub)
        assert macs_dl(m2, n, sub, l_derived, alpha, k_dl) == t_vq
        l_printed = k_vq * (1 - Fraction(alpha) * c / n)
        assert (macs_dl(m2, n, sub, l_printed, alpha, k_dl) == t_vq) == (s == 1)
    # the selected (integer) L is the largest with T_dl <= T_vq
    for ratio, alpha, c in product((4, 7.5, 10), (1, 2, 3), (2, 3)):
        try:
            p = select_parameters(64, 32, 3, "dl", ratio=ratio, c=c, alpha=alpha, subspace_dim=8)
        except ConfigError:
            assert alpha * c >= 8
            continue
        t_vq = macs_vq(100, 32, p.k_vq)
        assert macs_dl(100, 32, 8, p.dict_size, alpha, p.k) <= t_vq
        assert macs_dl(100, 32, 8, p.dict_size + 1, alpha, p.k) > t_vq


def test_invalid_combinations_raise_config_error():
    def bad(match, *args, **kw):
        with pytest.raises(ConfigError, match=match):
            select_parameters(*args, **kw)

    bad(r"subspace_dim N'=8 does not divide in_channels N=12", 16, 12, 3, "vq", ratio=4)
    bad(r"L_dl = K_vq - alpha\*K_dl/N' = 230 - 4\*460/8 = 0 <= 0", 256, 256, 3, "dl",
        ratio=10, c=2, alpha=4, subspace_dim=8)
    bad(r"230 - 2\*460/4 = 0 <= 0", 256, 256, 3, "dl", ratio=10, c=2, alpha=2, subspace_dim=4)
    bad(r"K_vq=100 codewords exceed the 72 sub-vectors \(M\*kh\*kw = 8\*3\*3\)", 8, 16, 3, "vq",
        k=100, subspace_dim=4)
    bad(r"K_dl=80 representatives exceed the 72 sub-vectors", 8, 16, 3, "dl", k=80,
        dict_size=10, alpha=2, subspace_dim=4)
    bad(r"K_dl=144 representatives exceed the 72 sub-vectors", 8, 16, 3, "dl", ratio=1,
        c=2, alpha=1, subspace_dim=4)
    bad(r"ratio 0.5 asks for K_vq = .* = 144 codewords, more than the 72 sub-vectors", 8, 16,
        3, "vq", ratio=0.5, subspace_dim=4)
    bad(r"sparsity alpha=5 exceeds the subspace dimension N'=4", 8, 16, 3, "dl", k=20,
        dict_size=10, alpha=5, subspace_dim=4)
    bad(r"sparsity alpha=3 exceeds the dictionary size L_dl=2", 8, 16, 3, "dl", k=20,
        dict_size=2, alpha=3, subspace_dim=4)
    bad(r"either a target acceleration ratio or an explicit", 8, 16, 3, "vq", subspace_dim=4)
    bad(r"either a target acceleration ratio or an explicit", 8, 16, 3, "vq", ratio=2, k=3,
        subspace_dim=4)
    bad(r"method must be one of vq, dl, got 'pq'", 8, 16, 3, "pq", ratio=2, subspace_dim=4)
    bad(r"ratio must be a positive number, got -1", 8, 16, 3, "vq", ratio=-1, subspace_dim=4)
    bad(r"c = K_dl / K_vq must be a number >= 1, got 0.5", 8, 16, 3, "dl", ratio=2, c=0.5,
        subspace_dim=4)
    bad(r"needs dict_size", 8, 16, 3, "dl", k=20, alpha=1, subspace_dim=4)
    with pytest.raises(ConfigError, match="groups=2"):
        CodebookConv2d.from_dense(nn.Conv2d(8, 8, 3, groups=2), "vq", ratio=2, subspace_dim=4)
    with pytest.raises(ConfigError, match="padding_mode='reflect'"):
        CodebookConv2d.from_dense(nn.Conv2d(8, 8, 3, padding_mode="reflect"), "vq", ratio=2,
                                  subspace_dim=4)
    with pytest.raises(ConfigError, match="expected an nn.Conv2d, got ConvTranspose2d"):
        CodebookConv2d.from_dense(nn.ConvTranspose2d(8, 8, 3), "vq", ratio=2, subspace_dim=4)
    with pytest.raises(ConfigError, match="subspace_dim N'=3 does not divide in_channels N=8"):
        CodebookLinear.from_dense(nn.Linear(8, 4), "vq", ratio=2, subspace_dim=3)
    layer = CodebookConv2d.from_dense(nn.Conv2d(8, 4, 3), "vq", ratio=2, subspace_dim=4)
    with pytest.raises(ConfigError, match="input has 6 channels, the layer expects 8"):
        layer(torch.randn(1, 6, 5, 5))


def test_determinism_with_a_seed():
    wc = structured_weight(16, 16, 3, 4, 0.1, seed=9)
    for p in (select_parameters(16, 16, 3, "vq", ratio=3, subspace_dim=8),
              select_parameters(16, 16, 3, "dl", ratio=3, alpha=2, subspace_dim=8)):
        a, b = fit_codebook(wc, p, seed=11), fit_codebook(wc, p, seed=11)
        other = fit_codebook(wc, p, seed=12)
        assert np.array_equal(a.assignments, b.assignments)
        assert np.array_equal(a.representatives(), b.representatives())
        assert a.history == b.history
        assert not np.array_equal(a.representatives(), other.representatives())
    torch.manual_seed(0)
    dense = nn.Conv2d(16, 8, 3)
    one = CodebookConv2d.from_dense(dense, "dl", ratio=3, alpha=2, seed=3).state_dict()
    two = CodebookConv2d.from_dense(dense, "dl", ratio=3, alpha=2, seed=3).state_dict()
    assert one.keys() == two.keys() and all(torch.equal(one[k], two[k]) for k in one)
