"""Accelerated layers that compute what weight-sharing hardware computes (Section 4.4).

For every subspace s the input's N' channels are correlated with the codebook only:

* VQ, eq. (9):  ``R_s = X_s^T C_s`` -- a 1x1 convolution with the K_vq codewords;
* DL, eq. (11): ``Y_s = X_s^T D_s`` -- a 1x1 convolution with the L atoms -- then
  ``R_s = Y_s Lambda_s``: each of the K_dl responses is the sum of its alpha atom responses
  times their coefficients (gather + multiply + add: exactly alpha multiplications per
  representative and position, the count of eq. (12); a dense 1x1 convolution with the sparse
  Lambda would also multiply its zeros).

The output is then assembled without further multiplications: for each kernel position (u, v)
the responses are gathered ("plugged") by Gamma into the M output channels, summed over the
subspaces, shifted to (u, v) and summed over the kernel positions (eq. (4)).  Only standard
operators are used -- grouped 1x1 ``conv2d``, ``index_select``, elementwise ``*`` and ``+``,
``sum``, ``F.pad``, slicing, ``cat`` and ``reshape`` -- so the layers trace and export to ONNX.

Weight layouts (canonical ``Wc`` is (N, kh, kw, M), see :mod:`hwcodesign.cnn.codebooks`):
Conv2d (M, N, kh, kw): ``Wc = W.permute(1, 2, 3, 0)``; ConvTranspose2d (N_in, M_out, kh, kw):
``Wc = W.permute(0, 2, 3, 1)`` (its sub-vectors are ``W[:, o, u, v]``, the input-channel
vectors each input position is multiplied with); Linear (M, N): a 1x1 convolution.

``m2`` in the cost model is the number of *input* positions (the responses are computed at
every input position, before padding and striding); for a stride-1 'same' convolution that is
the output's m^2 of the text.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..errors import ConfigError
from .codebooks import Codebook, fit_codebook, select_parameters

__all__ = ["CodebookConv2d", "CodebookConvTranspose2d", "CodebookLinear", "canonical_weight",
           "codebook_class", "replace_module"]


def canonical_weight(layer: nn.Module) -> np.ndarray:
    """The (N, kh, kw, M) float64 canonical weight of a Conv2d, ConvTranspose2d or Linear."""
    w = layer.weight.detach().to("cpu", torch.float64)
    if isinstance(layer, nn.ConvTranspose2d):
        wc = w.permute(0, 2, 3, 1)
    elif isinstance(layer, nn.Conv2d):
        wc = w.permute(1, 2, 3, 0)
    elif isinstance(layer, nn.Linear):
        wc = w.t()[:, None, None, :]
    else:
        raise ConfigError(f"cannot build a codebook layer from {type(layer).__name__}; "
                          "supported: Conv2d, ConvTranspose2d, Linear")
    return np.ascontiguousarray(wc.numpy())


def _pair(value, name):
    if isinstance(value, int):
        return (value, value)
    value = tuple(int(v) for v in value)
    if len(value) != 2:
        raise ConfigError(f"{name} must be an int or a pair, got {value!r}")
    return value


def _check_dense(layer: nn.Module, kind: type) -> None:
    if not isinstance(layer, kind):
        raise ConfigError(f"expected an nn.{kind.__name__}, got {type(layer).__name__}")
    if getattr(layer, "groups", 1) != 1:
        raise ConfigError(f"grouped convolutions are not supported (groups={layer.groups}); "
                          "the codebook needs groups=1")
    if getattr(layer, "padding_mode", "zeros") != "zeros":
        raise ConfigError(f"padding_mode={layer.padding_mode!r} is not supported, only 'zeros'")


def _image_positions(input_shape, kind: str) -> int:
    """Input positions (batch x H x W) of a (B, N, H, W) or (N, H, W) input."""
    if len(input_shape) not in (3, 4):
        raise ConfigError(f"{kind} input shape must be (B, N, H, W) or (N, H, W), "
                          f"got {input_shape}")
    return math.prod(input_shape[:-3] or (1,)) * input_shape[-2] * input_shape[-1]


class _CodebookLayer(nn.Module):
    """Shared state of the codebook layers: the codebook as parameters and index buffers."""

    _dense_type: type = nn.Module

    def __init__(self, codebook: Codebook, bias: torch.Tensor | None = None,
                 dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        p = codebook.params
        self.params = p
        self.codebook = codebook
        self.method = p.method
        self.in_channels, self.out_channels = p.in_channels, p.out_channels
        self.kernel_size = p.kernel_size
        self.subspace_dim, self.n_subspaces = p.subspace_dim, p.n_subspaces
        s, sub, m, k = p.n_subspaces, p.subspace_dim, p.out_channels, p.k
        positions = p.kernel_positions
        assign = torch.as_tensor(np.asarray(codebook.assignments), dtype=torch.long)
        if assign.shape != (s, positions * m):
            raise ConfigError(f"codebook assignments have shape {tuple(assign.shape)}, "
                              f"expected (S, P*M) = {(s, positions * m)}")
        # global representative index of every (kernel position, subspace, output channel)
        glob = assign + torch.arange(s)[:, None] * k
        self.register_buffer("plug_index",
                             glob.view(s, positions, m).permute(1, 0, 2).reshape(positions, s * m)
                             .contiguous())
        if p.method == "vq":
            cw = torch.as_tensor(np.asarray(codebook.codewords), dtype=dtype)
            self.codewords = nn.Parameter(cw.reshape(s * k, sub, 1, 1).contiguous())
        else:
            at = torch.as_tensor(np.asarray(codebook.atoms), dtype=dtype)
            self.atoms = nn.Parameter(at.reshape(s * p.dict_size, sub, 1, 1).contiguous())
            idx = torch.as_tensor(np.asarray(codebook.lam_index), dtype=torch.long)
            idx = idx + torch.arange(s)[:, None, None] * p.dict_size
            self.register_buffer("lam_index", idx.permute(2, 0, 1).reshape(p.alpha, s * k)
                                 .contiguous())
            val = torch.as_tensor(np.asarray(codebook.lam_value), dtype=dtype)
            self.lam_value = nn.Parameter(val.permute(2, 0, 1).reshape(p.alpha, s * k)
                                          .contiguous())
        if bias is None:
            self.register_parameter("bias", None)
        else:
            self.bias = nn.Parameter(torch.as_tensor(bias, dtype=dtype).detach().clone()
                                     .reshape(m))

    # -- construction ------------------------------------------------------------------------

    @classmethod
    def _geometry(cls, layer) -> dict:
        return {}

    @classmethod
    def from_dense(cls, layer: nn.Module, method: str = "dl", *, ratio: float | None = None,
                   k: int | None = None, dict_size: int | None = None, alpha: int | None = None,
                   c: float | None = None, subspace_dim: int = 8, seed: int = 0,
                   n_init: int = 3, max_iter: int = 50, tol: float = 1e-5):
        """Fit a codebook to ``layer``'s weight and build the accelerated layer.

        Sizes: a target ``ratio`` (rho; with ``c`` and ``alpha`` for DL) or explicit ``k``
        (K_vq / K_dl) and, for DL, ``dict_size`` (L_dl) and ``alpha``; see
        :func:`hwcodesign.cnn.codebooks.select_parameters`.  Bias, stride, padding, dilation
        (and output_padding) are taken from ``layer``.
        """
        _check_dense(layer, cls._dense_type)
        wc = canonical_weight(layer)
        n, kh, kw, m = wc.shape
        params = select_parameters(m, n, (kh, kw), method, ratio=ratio, k=k,
                                   dict_size=dict_size, alpha=alpha, c=c,
                                   subspace_dim=subspace_dim)
        book = fit_codebook(wc, params, seed=seed, n_init=n_init, max_iter=max_iter, tol=tol)
        bias = None if layer.bias is None else layer.bias.detach()
        out = cls(book, bias, dtype=layer.weight.dtype, **cls._geometry(layer))
        return out.to(layer.weight.device)

    # -- the codebook in torch ---------------------------------------------------------------

    def representatives(self) -> torch.Tensor:
        """(S*K, N'): the codewords (VQ) or the columns of D_s Lambda_s (DL), all subspaces."""
        if self.method == "vq":
            return self.codewords.flatten(1)
        atoms = self.atoms.flatten(1)
        reps = None
        for a in range(self.lam_index.shape[0]):
            term = self.lam_value[a][:, None] * atoms.index_select(0, self.lam_index[a])
            reps = term if reps is None else reps + term
        return reps

    def _canonical_hat(self) -> torch.Tensor:
        """W_hat in the canonical (N, kh, kw, M) layout."""
        kh, kw = self.kernel_size
        s, sub, m = self.n_subspaces, self.subspace_dim, self.out_channels
        cols = self.representatives()[self.plug_index.reshape(-1)]  # (P*S*M, N')
        return cols.view(kh, kw, s, m, sub).permute(2, 4, 0, 1, 3).reshape(s * sub, kh, kw, m)

    def _responses(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, H, W) -> (B, S*K, H, W): X^T C (VQ) or (X^T D) Lambda (DL), per subspace."""
        if x.shape[1] != self.in_channels:
            raise ConfigError(f"input has {x.shape[1]} channels, the layer expects "
                              f"{self.in_channels}")
        if self.method == "vq":
            return F.conv2d(x, self.codewords, groups=self.n_subspaces)
        y = F.conv2d(x, self.atoms, groups=self.n_subspaces)
        r = None
        for a in range(self.lam_index.shape[0]):
            term = y.index_select(1, self.lam_index[a]) * self.lam_value[a].view(1, -1, 1, 1)
            r = term if r is None else r + term
        return r

    def _plug(self, window: torch.Tensor, position: int) -> torch.Tensor:
        """Gather the responses of kernel position ``position`` by Gamma into the M output
        channels and sum over the subspaces: (B, S*K, h, w) -> (B, M, h, w)."""
        b, _, h, w = window.shape
        picked = window.index_select(1, self.plug_index[position])
        return picked.view(b, self.n_subspaces, self.out_channels, h, w).sum(1)

    def _multiplications_per_position(self) -> int:
        if self.method == "vq":
            return self.codewords.shape[0] * self.codewords.shape[1]
        return self.atoms.shape[0] * self.atoms.shape[1] + self.lam_index.numel()

    def _positions(self, input_shape) -> int:
        raise NotImplementedError

    def _finish_map(self, out: torch.Tensor, unbatched: bool) -> torch.Tensor:
        """Add the bias to an (B, M, H, W) output and drop the batch axis the input lacked."""
        if self.bias is not None:
            out = out + self.bias.view(1, -1, 1, 1)
        return out.squeeze(0) if unbatched else out

    def _filled(self, layer: nn.Module) -> nn.Module:
        """``layer`` (a dense twin) with the reconstructed weight and this layer's bias."""
        with torch.no_grad():
            layer.weight.copy_(self.reconstructed_weight())
            if self.bias is not None:
                layer.bias.copy_(self.bias)
        return layer

    def count_multiplications(self, input_shape) -> int:
        """Multiplications one forward on an input of ``input_shape`` performs: the grouped
        1x1 convolution (positions x rows x N' of its weight) plus, for DL, one per Lambda slot
        and position.  Plugging, shifting and summing are additions.  Bias adds nothing."""
        return self._positions(tuple(int(d) for d in input_shape)) * \
            self._multiplications_per_position()

    def extra_repr(self) -> str:
        return self.params.summary()


class CodebookConv2d(_CodebookLayer):
    """A Conv2d (groups=1, zero padding) computed through a VQ or DL codebook."""

    _dense_type = nn.Conv2d

    def __init__(self, codebook: Codebook, bias: torch.Tensor | None = None, stride=1,
                 padding=0, dilation=1, dtype: torch.dtype = torch.float32) -> None:
        super().__init__(codebook, bias, dtype)
        self.stride = _pair(stride, "stride")
        self.dilation = _pair(dilation, "dilation")
        kh, kw = self.kernel_size
        if isinstance(padding, str):
            if padding == "valid":
                pad = (0, 0, 0, 0)
            elif padding == "same":
                if self.stride != (1, 1):
                    raise ConfigError("padding='same' needs stride 1")
                th, tw = self.dilation[0] * (kh - 1), self.dilation[1] * (kw - 1)
                pad = (th // 2, th - th // 2, tw // 2, tw - tw // 2)
            else:
                raise ConfigError(f"padding must be 'same', 'valid', an int or a pair, "
                                  f"got {padding!r}")
        else:
            ph, pw = _pair(padding, "padding")
            pad = (ph, ph, pw, pw)
        self.padding = padding if isinstance(padding, str) else _pair(padding, "padding")
        self._pad = pad  # top, bottom, left, right

    @classmethod
    def _geometry(cls, layer):
        return dict(stride=layer.stride, padding=layer.padding, dilation=layer.dilation)

    def output_size(self, h: int, w: int) -> tuple[int, int]:
        top, bottom, left, right = self._pad
        (kh, kw), (sh, sw), (dh, dw) = self.kernel_size, self.stride, self.dilation
        ho = (h + top + bottom - dh * (kh - 1) - 1) // sh + 1
        wo = (w + left + right - dw * (kw - 1) - 1) // sw + 1
        return ho, wo

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        unbatched = x.dim() == 3
        if unbatched:
            x = x.unsqueeze(0)
        ho, wo = self.output_size(x.shape[2], x.shape[3])
        if ho < 1 or wo < 1:
            raise ConfigError(f"input {tuple(x.shape)} is smaller than the dilated kernel")
        top, bottom, left, right = self._pad
        r = self._responses(x)
        if any(self._pad):
            r = F.pad(r, (left, right, top, bottom))  # zero input -> zero response
        (kh, kw), (sh, sw), (dh, dw) = self.kernel_size, self.stride, self.dilation
        out = None
        for u in range(kh):
            for v in range(kw):
                window = r[:, :, u * dh: u * dh + sh * (ho - 1) + 1: sh,
                           v * dw: v * dw + sw * (wo - 1) + 1: sw]
                term = self._plug(window, u * kw + v)
                out = term if out is None else out + term
        return self._finish_map(out, unbatched)

    def _positions(self, input_shape):
        return _image_positions(input_shape, "Conv2d")

    def reconstructed_weight(self) -> torch.Tensor:
        """W_hat as a Conv2d weight (M, N, kh, kw)."""
        return self._canonical_hat().permute(3, 0, 1, 2).contiguous()

    def to_dense(self) -> nn.Conv2d:
        """A plain Conv2d with the reconstructed weight (same output)."""
        layer = nn.Conv2d(self.in_channels, self.out_channels, self.kernel_size, self.stride,
                          self.padding, self.dilation, bias=self.bias is not None,
                          dtype=self.representatives().dtype)
        return self._filled(layer)


class CodebookConvTranspose2d(_CodebookLayer):
    """A ConvTranspose2d (groups=1) computed through a VQ or DL codebook.

    Each input position's responses are scattered to the output: the response map is dilated
    by the stride (zeros inserted), zero-padded, and for kernel position (u, v) the window
    starting at ``padding + (k - 1 - u) * dilation`` is plugged and added.
    """

    _dense_type = nn.ConvTranspose2d

    def __init__(self, codebook: Codebook, bias: torch.Tensor | None = None, stride=1,
                 padding=0, output_padding=0, dilation=1,
                 dtype: torch.dtype = torch.float32) -> None:
        super().__init__(codebook, bias, dtype)
        self.stride = _pair(stride, "stride")
        self.padding = _pair(padding, "padding")
        self.output_padding = _pair(output_padding, "output_padding")
        self.dilation = _pair(dilation, "dilation")
        for op, s, d in zip(self.output_padding, self.stride, self.dilation):
            if not 0 <= op < max(s, d):
                raise ConfigError(f"output_padding {self.output_padding} must be smaller than "
                                  f"stride {self.stride} or dilation {self.dilation}")

    @classmethod
    def _geometry(cls, layer):
        if isinstance(layer.padding, str):
            raise ConfigError(f"ConvTranspose2d padding={layer.padding!r} is not supported")
        return dict(stride=layer.stride, padding=layer.padding,
                    output_padding=layer.output_padding, dilation=layer.dilation)

    def output_size(self, h: int, w: int) -> tuple[int, int]:
        (kh, kw), (sh, sw), (dh, dw) = self.kernel_size, self.stride, self.dilation
        (ph, pw), (oh, ow) = self.padding, self.output_padding
        return ((h - 1) * sh - 2 * ph + dh * (kh - 1) + oh + 1,
                (w - 1) * sw - 2 * pw + dw * (kw - 1) + ow + 1)

    @staticmethod
    def _dilate(r: torch.Tensor, sh: int, sw: int) -> torch.Tensor:
        """Insert sh-1 / sw-1 zero rows / columns between the samples (no multiplications)."""
        b, ch, h, w = r.shape
        if sh > 1:
            r = torch.cat([r.unsqueeze(3), r.new_zeros(b, ch, h, sh - 1, w)], 3)
            r = r.reshape(b, ch, h * sh, w)[:, :, : (h - 1) * sh + 1]
        if sw > 1:
            hh = r.shape[2]
            r = torch.cat([r.unsqueeze(4), r.new_zeros(b, ch, hh, w, sw - 1)], 4)
            r = r.reshape(b, ch, hh, w * sw)[:, :, :, : (w - 1) * sw + 1]
        return r

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        unbatched = x.dim() == 3
        if unbatched:
            x = x.unsqueeze(0)
        ho, wo = self.output_size(x.shape[2], x.shape[3])
        if ho < 1 or wo < 1:
            raise ConfigError(f"input {tuple(x.shape)} gives an empty output ({ho}x{wo})")
        (kh, kw), (sh, sw), (dh, dw) = self.kernel_size, self.stride, self.dilation
        (ph, pw), (oh, ow) = self.padding, self.output_padding
        r = self._dilate(self._responses(x), sh, sw)
        eh, ew = dh * (kh - 1), dw * (kw - 1)
        r = F.pad(r, (ew, ew + ow, eh, eh + oh))
        out = None
        for u in range(kh):
            top = ph + (kh - 1 - u) * dh
            for v in range(kw):
                left = pw + (kw - 1 - v) * dw
                term = self._plug(r[:, :, top: top + ho, left: left + wo], u * kw + v)
                out = term if out is None else out + term
        return self._finish_map(out, unbatched)

    def _positions(self, input_shape):
        return _image_positions(input_shape, "ConvTranspose2d")

    def reconstructed_weight(self) -> torch.Tensor:
        """W_hat as a ConvTranspose2d weight (N_in, M_out, kh, kw)."""
        return self._canonical_hat().permute(0, 3, 1, 2).contiguous()

    def to_dense(self) -> nn.ConvTranspose2d:
        layer = nn.ConvTranspose2d(self.in_channels, self.out_channels, self.kernel_size,
                                   self.stride, self.padding, self.output_padding,
                                   bias=self.bias is not None, dilation=self.dilation,
                                   dtype=self.representatives().dtype)
        return self._filled(layer)


class CodebookLinear(_CodebookLayer):
    """A Linear layer computed through a VQ or DL codebook (a 1x1 convolution on one
    position per input row)."""

    _dense_type = nn.Linear

    def __init__(self, codebook: Codebook, bias: torch.Tensor | None = None,
                 dtype: torch.dtype = torch.float32) -> None:
        if codebook.params.kernel_size != (1, 1):
            raise ConfigError(f"a Linear codebook has a 1x1 kernel, got "
                              f"{codebook.params.kernel_size}")
        super().__init__(codebook, bias, dtype)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        r = self._responses(x.reshape(-1, x.shape[-1], 1, 1))
        out = self._plug(r, 0).flatten(1)
        if self.bias is not None:
            out = out + self.bias
        return out.reshape(*lead, self.out_channels)

    def _positions(self, input_shape):
        if len(input_shape) < 1:
            raise ConfigError("Linear input shape needs at least the feature dimension")
        return math.prod(input_shape[:-1])

    def reconstructed_weight(self) -> torch.Tensor:
        """W_hat as a Linear weight (M, N)."""
        return self._canonical_hat()[:, 0, 0, :].t().contiguous()

    def to_dense(self) -> nn.Linear:
        layer = nn.Linear(self.in_channels, self.out_channels, bias=self.bias is not None,
                          dtype=self.representatives().dtype)
        return self._filled(layer)


def codebook_class(layer: nn.Module):
    """The codebook layer class that replaces a dense ``layer`` (Conv2d, ConvTranspose2d,
    Linear), or None for any other module."""
    if isinstance(layer, nn.ConvTranspose2d):
        return CodebookConvTranspose2d
    if isinstance(layer, nn.Conv2d):
        return CodebookConv2d
    if isinstance(layer, nn.Linear):
        return CodebookLinear
    return None


def replace_module(model: nn.Module, name: str, new: nn.Module) -> None:
    """Put ``new`` in place of ``model``'s submodule at the dotted path ``name``."""
    parent_name, _, leaf = name.rpartition(".")
    parent = model.get_submodule(parent_name) if parent_name else model
    setattr(parent, leaf, new)
