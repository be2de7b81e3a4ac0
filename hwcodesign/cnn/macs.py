"""Multiply-accumulate (MAC) counts per layer, and what accelerating some layers buys in total.

:func:`layer_table` runs one forward pass (batch of one) with forward hooks on every
``Conv1d/2d/3d``, ``ConvTranspose1d/2d/3d`` and ``Linear`` module (subclasses included) and
records, per call, a :class:`LayerCost`:

* conv:   ``MACs = Cout * Hout * Wout * (Cin / groups) * kh * kw``
* deconv: ``MACs = Cin * Hin * Win * (Cout / groups) * kh * kw`` -- every input pixel is
  multiplied by the whole kernel once (``deconv="input"``, the default). ``deconv="output"``
  counts it as a dense conv over the zero-inserted input instead, ``Cout * Hout * Wout *
  (Cin / groups) * kh * kw`` (stride_h * stride_w times more for kernel = stride): that is
  thop's rule, and the one under which the deliverable's PointPillars and PV-RCNN figures
  (Sec. 4.8) reproduce.
* linear: ``MACs = in_features * out_features`` per row of the input.

Not counted (excluded on purpose, as in the deliverable's MAC = MUL accounting): batch norm
(foldable into the preceding conv), activations (ReLU, PReLU, softmax), pooling, padding,
concatenation, reshapes, elementwise additions (residual shortcuts) and bias additions; nor
any op that is not one of the modules above (a ``torch.nn.functional.conv2d`` call, a matmul
in ``forward``). MACs of a layer called twice are recorded twice (``name#2``); its
parameters once.

Acceleration (:func:`accelerated_total`): the targeted layers' MACs are divided by their
acceleration ratio rho (the deliverable's rho = original / accelerated MACs of a layer,
eq. (13)); the total acceleration is original / accelerated MACs of the whole model (or of a
``scope``, e.g. the backbone the deliverable reports).

Acceleration spec (``hwcodesign macs MODEL --accelerate SPEC``): comma-separated
``KEY=RHO`` entries, e.g. ``"fire*.expand3x3=10,conv1=2"`` or ``"targeted=10"``:

* ``KEY`` is a layer name as the table prints it (``fire2.expand3x3``), an fnmatch pattern
  over those names (``*`` also crosses dots: ``fire*`` matches ``fire2.squeeze1x1``; ``?``,
  ``[seq]``), or ``targeted``: the layers the deliverable accelerates for that zoo model.
* ``RHO`` is a number >= 1 (``10``, ``12.5``).
* Entries apply left to right; for a layer that several keys match, the last one wins.
  A key that matches no layer, a malformed entry or a key given twice is a ConfigError.
"""

from __future__ import annotations

import fnmatch
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError

if TYPE_CHECKING:  # torch is imported lazily: the CLI imports this module to build its parser
    import torch

__all__ = [
    "LayerCost", "MacSummary", "Acceleration", "MODEL_NAMES", "LAYER_TYPES",
    "layer_table", "summarize", "select", "share", "parse_accelerate_spec", "resolve_ratios",
    "accelerated_total", "acceleration_sweep", "format_table", "report_macs",
]

#: the zoo's model names (kept here, torch-free, for the CLI's help; equal to ``tuple(ZOO)``)
MODEL_NAMES = ("squeezedet", "resnet50-convdet", "pointpillars", "pv-rcnn-bev",
               "mtcnn-pnet", "mtcnn-rnet", "mtcnn-onet")
#: layer types in the table, in the order summaries list them
LAYER_TYPES = ("conv", "deconv", "linear")
DECONV_CONVENTIONS = ("input", "output")


@dataclass(frozen=True)
class LayerCost:
    """One call of a counted layer in a forward pass.

    ``in_shape`` / ``out_shape`` leave out the leading (batch) dimension; ``kernel`` and
    ``stride`` are () for linear layers; ``params`` are the layer's own weight and bias
    elements (0 for a repeated call, ``call`` > 1).
    """

    name: str
    type: str
    module: str
    in_shape: tuple[int, ...]
    out_shape: tuple[int, ...]
    kernel: tuple[int, ...]
    stride: tuple[int, ...]
    groups: int
    macs: int
    params: int
    call: int = 1


@dataclass(frozen=True)
class MacSummary:
    """Totals of a layer table and their split by layer type."""

    total_macs: int
    params: int
    layers: int
    by_type: dict[str, int]
    share: dict[str, float]
    count: dict[str, int]


@dataclass(frozen=True)
class Acceleration:
    """MACs before and after dividing the targeted layers' MACs by their ratios.

    ``original_macs`` / ``accelerated_macs`` cover the scope (the whole model by default);
    ``acceleration = original / accelerated``, ``reduction = 1 - accelerated / original``;
    ``targeted_share`` is the targeted layers' part of the scope's original MACs.
    """

    original_macs: int
    accelerated_macs: float
    acceleration: float
    reduction: float
    targeted_macs: int
    targeted_share: float
    ratios: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------------------- counting
def _layer_type(module) -> str | None:
    from torch import nn

    if isinstance(module, nn.modules.conv._ConvTransposeNd):
        return "deconv"
    if isinstance(module, nn.modules.conv._ConvNd):
        return "conv"
    if isinstance(module, nn.Linear):
        return "linear"
    return None


def layer_table(model: torch.nn.Module, input_shape: Sequence[int] | torch.Tensor, *,
                deconv: str = "input") -> list[LayerCost]:
    """Per-layer MAC counts of one forward pass of ``model`` (see the module docstring).

    ``input_shape`` is one sample's shape without the batch dimension (e.g. ``(3, 384,
    1248)``); a batch of one zeros is fed on the device of the model's parameters, so a model
    built under ``torch.device("meta")`` is counted without computing anything. A tensor may
    be given instead and is fed as is (MACs are then those of that whole call). The model is
    run in eval mode under ``torch.no_grad()`` and its mode is restored afterwards.
    """
    import torch

    if deconv not in DECONV_CONVENTIONS:
        raise ConfigError(f"deconv convention must be one of {DECONV_CONVENTIONS}, "
                          f"got {deconv!r}")
    if isinstance(input_shape, torch.Tensor):
        x = input_shape
    else:
        shape = _check_shape(input_shape)
        param = next(iter(model.parameters()), None)
        device = param.device if param is not None else torch.device("cpu")
        dtype = param.dtype if param is not None and param.is_floating_point() else None
        x = torch.zeros((1, *shape), device=device, dtype=dtype)

    rows: list[LayerCost] = []
    calls: dict[int, int] = {}

    def hook_for(name: str, kind: str):
        def hook(module, inputs, output):
            inp = inputs[0]
            n = calls[id(module)] = calls.get(id(module), 0) + 1
            if kind == "linear":
                macs = module.in_features * output.numel()
                kernel = stride = ()
                groups = 1
            else:
                kernel = tuple(int(k) for k in module.kernel_size)
                stride = tuple(int(s) for s in module.stride)
                groups = int(module.groups)
                if kind == "conv" or deconv == "output":
                    macs = output.numel() * (module.in_channels // groups) * math.prod(kernel)
                else:
                    macs = inp.numel() * (module.out_channels // groups) * math.prod(kernel)
            params = sum(p.numel() for p in module.parameters(recurse=False)) if n == 1 else 0
            rows.append(LayerCost(
                name=(name or "<root>") + (f"#{n}" if n > 1 else ""), type=kind,
                module=type(module).__name__, in_shape=tuple(inp.shape[1:]),
                out_shape=tuple(output.shape[1:]), kernel=kernel, stride=stride,
                groups=groups, macs=int(macs), params=int(params), call=n))
        return hook

    handles = []
    for name, module in model.named_modules():
        kind = _layer_type(module)
        if kind is not None:
            handles.append(module.register_forward_hook(hook_for(name, kind)))
    was_training = model.training
    try:
        model.eval()
        with torch.no_grad():
            model(x)
    finally:
        for handle in handles:
            handle.remove()
        model.train(was_training)
    return rows


def _check_shape(shape: Sequence[int]) -> tuple[int, ...]:
    try:
        dims = tuple(int(d) for d in shape)
        ok = len(dims) >= 1 and all(d >= 1 and d == s for d, s in zip(dims, shape))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(f"input shape must be positive whole numbers (one sample, no batch "
                          f"dimension, e.g. 3,384,1248), got {shape!r}")
    return dims


def summarize(table: Sequence[LayerCost]) -> MacSummary:
    """Total MACs and layer parameters of ``table``, and MACs, share and count per type."""
    total = sum(r.macs for r in table)
    by_type = {t: sum(r.macs for r in table if r.type == t) for t in LAYER_TYPES}
    count = {t: sum(1 for r in table if r.type == t) for t in LAYER_TYPES}
    share = {t: (m / total if total else 0.0) for t, m in by_type.items()}
    return MacSummary(total_macs=total, params=sum(r.params for r in table), layers=len(table),
                      by_type=by_type, share=share, count=count)


def _base(name: str) -> str:
    return name.split("#", 1)[0]


def select(table: Sequence[LayerCost], patterns: Iterable[str]) -> list[LayerCost]:
    """The rows whose layer name (without a ``#n`` call suffix) matches any fnmatch pattern."""
    patterns = tuple(patterns)
    return [r for r in table if any(fnmatch.fnmatchcase(_base(r.name), p) for p in patterns)]


def share(table: Sequence[LayerCost], patterns: Iterable[str],
          of: Iterable[str] | None = None) -> float:
    """MACs of the layers matching ``patterns`` over those matching ``of`` (all by default)."""
    part = sum(r.macs for r in select(table, patterns))
    whole = sum(r.macs for r in (table if of is None else select(table, of)))
    return part / whole if whole else 0.0


# ------------------------------------------------------------------------- acceleration
def parse_accelerate_spec(spec: str) -> dict[str, float]:
    """``"conv*=10,fire*.expand3x3=8"`` -> ``{"conv*": 10.0, "fire*.expand3x3": 8.0}``.

    See the module docstring for the syntax; any malformed entry raises ConfigError.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError("empty acceleration spec: give KEY=RHO[,KEY=RHO...], e.g. "
                          "'targeted=10' or 'conv*=10,fire*=8'")
    ratios: dict[str, float] = {}
    for raw in spec.split(","):
        entry = raw.strip()
        if not entry:
            raise ConfigError(f"acceleration spec {spec!r} has an empty entry (stray comma?)")
        key, sep, value = entry.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise ConfigError(f"acceleration spec entry {entry!r} is not KEY=RHO "
                              f"(in {spec!r})")
        if "=" in value:
            raise ConfigError(f"acceleration spec entry {entry!r} has more than one '='")
        try:
            rho = float(value)
        except ValueError:
            raise ConfigError(f"acceleration ratio {value!r} of {key!r} is not a number") \
                from None
        _check_rho(key, rho)
        if key in ratios:
            raise ConfigError(f"acceleration spec gives {key!r} twice (in {spec!r})")
        ratios[key] = rho
    return ratios


def _check_rho(key: str, rho: Any) -> float:
    try:
        value = float(rho)
    except (TypeError, ValueError):
        raise ConfigError(f"acceleration ratio of {key!r} is not a number: {rho!r}") from None
    if not math.isfinite(value) or value < 1:
        raise ConfigError(f"acceleration ratio of {key!r} must be a finite number >= 1 "
                          f"(original / accelerated MACs), got {rho!r}")
    return value


def resolve_ratios(table: Sequence[LayerCost], ratios: Mapping[str, float], *,
                   targeted: Sequence[str] = ()) -> dict[str, float]:
    """Layer name -> rho for every layer a key of ``ratios`` matches (later keys win).

    The key ``targeted`` stands for the ``targeted`` patterns. A key matching no layer, or
    ``targeted`` without targeted patterns, raises ConfigError.
    """
    if not ratios:
        raise ConfigError("no acceleration ratios given")
    by_layer: dict[str, float] = {}
    for key, rho in ratios.items():
        rho = _check_rho(key, rho)
        if key == "targeted":
            if not targeted:
                raise ConfigError("'targeted' names no layers here: this model has no "
                                  "targeted layers defined; name the layers or patterns")
            patterns = tuple(targeted)
        else:
            patterns = (key,)
        rows = select(table, patterns)
        if not rows:
            names = ", ".join(dict.fromkeys(_base(r.name) for r in table[:6]))
            raise ConfigError(f"acceleration key {key!r} matches no layer (layer names look "
                              f"like: {names}{', ...' if len(table) > 6 else ''})")
        for r in rows:
            by_layer[r.name] = rho
    return by_layer


def accelerated_total(table: Sequence[LayerCost], ratios: Mapping[str, float], *,
                      targeted: Sequence[str] = (),
                      scope: Sequence[str] | None = None) -> Acceleration:
    """MACs after dividing the MACs of the layers ``ratios`` selects by their rho.

    ``ratios`` maps layer names, fnmatch patterns or ``"targeted"`` (= the ``targeted``
    patterns) to rho >= 1 (see :func:`resolve_ratios`). ``scope`` (patterns) restricts the
    totals to part of the model, e.g. a backbone; layers outside it are ignored.
    """
    by_layer = resolve_ratios(table, ratios, targeted=targeted)
    rows = list(table) if scope is None else select(table, scope)
    original = sum(r.macs for r in rows)
    accelerated = sum(r.macs / by_layer.get(r.name, 1.0) for r in rows)
    hit = sum(r.macs for r in rows if r.name in by_layer)
    if original == 0:
        raise ConfigError("the selected scope has no MACs to accelerate")
    return Acceleration(
        original_macs=original, accelerated_macs=accelerated,
        acceleration=original / accelerated, reduction=1.0 - accelerated / original,
        targeted_macs=hit, targeted_share=hit / original,
        ratios={r.name: by_layer[r.name] for r in rows if r.name in by_layer})


def acceleration_sweep(table: Sequence[LayerCost], patterns: Sequence[str],
                       rhos: Iterable[float], *,
                       scope: Sequence[str] | None = None) -> dict[float, Acceleration]:
    """:func:`accelerated_total` of the layers ``patterns`` selects, for each rho."""
    return {rho: accelerated_total(table, {"targeted": rho}, targeted=patterns, scope=scope)
            for rho in rhos}


# ---------------------------------------------------------------------------- printing
def _dims(shape: Sequence[int]) -> str:
    return "x".join(str(d) for d in shape) if shape else "-"


def _kernel(r: LayerCost) -> str:
    if not r.kernel:
        return "-"
    text = "x".join(str(k) for k in r.kernel)
    if any(s != 1 for s in r.stride):
        text += "/" + "x".join(str(s) for s in r.stride) if len(set(r.stride)) > 1 \
            else f"/{r.stride[0]}"
    if r.groups != 1:
        text += f" g{r.groups}"
    return text


def _g(macs: float) -> str:
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(macs) >= scale:
            return f"{macs / scale:.3f} {unit}"
    return f"{macs:.0f}"


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def format_table(table: Sequence[LayerCost], ratios: Mapping[str, float] | None = None) -> str:
    """A text table: one row per layer call, then the total.

    ``ratios`` (layer name -> rho, as :func:`resolve_ratios` returns) adds the rho and the
    accelerated MACs of each layer.
    """
    total = sum(r.macs for r in table) or 1
    head = ["#", "layer", "type", "in", "out", "kernel", "MACs", "share", "params"]
    if ratios is not None:
        head += ["rho", "MACs after"]
    rows = []
    for i, r in enumerate(table, 1):
        row = [str(i), r.name, r.type, _dims(r.in_shape), _dims(r.out_shape), _kernel(r),
               f"{r.macs:,}", f"{100 * r.macs / total:.2f}%", f"{r.params:,}"]
        if ratios is not None:
            rho = ratios.get(r.name)
            row += ["-" if rho is None else f"{rho:g}",
                    f"{round(r.macs / (rho or 1.0)):,}"]
        rows.append(row)
    foot = ["", "total", "", "", "", "", f"{sum(r.macs for r in table):,}", "100.00%",
            f"{sum(r.params for r in table):,}"]
    if ratios is not None:
        after = sum(r.macs / ratios.get(r.name, 1.0) for r in table)
        foot += ["", f"{round(after):,}"]
    right = {0, 6, 7, 8, 9, 10}
    widths = [max(len(row[c]) for row in [head, *rows, foot]) for c in range(len(head))]

    def line(row):
        return "  ".join(v.rjust(w) if c in right else v.ljust(w)
                         for c, (v, w) in enumerate(zip(row, widths))).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(head), rule, *map(line, rows), rule, line(foot)])


def _parse_input_shape(text: str | Sequence[int] | None):
    if text is None or not isinstance(text, str):
        return None if text is None else _check_shape(text)
    parts = [p.strip() for p in text.replace("x", ",").split(",")]
    try:
        dims = [int(p) for p in parts]
    except ValueError:
        raise ConfigError(f"--input-shape must be whole numbers like 3,384,1248, got {text!r}") \
            from None
    return _check_shape(dims)


def _macs_report(model_name: str, accelerate_spec: str | None, input_shape, deconv: str):
    """Everything ``hwcodesign macs`` prints, as (text lines, JSON-able dict)."""
    import torch

    from .zoo import get_entry

    entry = get_entry(model_name)
    ratios = None if accelerate_spec is None else parse_accelerate_spec(accelerate_spec)
    shape = _parse_input_shape(input_shape) or entry.input_shape
    with torch.device("meta"):
        model = entry.build()
    try:
        table = layer_table(model, shape, deconv=deconv)
    except RuntimeError as exc:  # a shape the network cannot take
        raise ConfigError(f"{entry.name} cannot run on input {_dims(shape)}: "
                          f"{str(exc).splitlines()[0]}") from None
    model_params = sum(p.numel() for p in model.parameters())
    out, data = _table_lines(entry, table, shape, deconv, ratios, model_params)
    if ratios is not None:
        lines, data["acceleration"] = _acceleration_lines(entry, table, ratios, accelerate_spec)
        out += lines
    if entry.reported is not None:
        out += _deliverable_lines(entry, table, deconv, model_params)
    return out, data


def _table_lines(entry, table, shape, deconv: str, ratios, model_params: int):
    """The per-layer table and the shares by layer type, part and targeted layers."""
    summary = summarize(table)
    by_layer = None if ratios is None else resolve_ratios(table, ratios,
                                                          targeted=entry.targeted)
    out = [f"{entry.name}: {entry.description}",
           f"input {_dims(shape)} (one sample); transposed convs counted by their "
           f"{deconv} pixels" + (" (thop's rule)" if deconv == "output" else ""),
           "", format_table(table, by_layer), ""]
    out.append(f"total: {summary.total_macs:,} MACs ({_g(summary.total_macs)}); "
               f"params {model_params:,} ({summary.params:,} in conv/linear layers)")
    shares = ", ".join(f"{t} {100 * summary.share[t]:.1f}% ({summary.count[t]} layers)"
                       for t in LAYER_TYPES if summary.count[t])
    out.append(f"share by type: {shares}")
    for part, patterns in entry.parts.items():
        rows = select(table, patterns)
        out.append(f"part {part!r} ({', '.join(patterns)}): {_n(len(rows), 'layer')}, "
                   f"{_g(sum(r.macs for r in rows))}, "
                   f"{100 * share(table, patterns):.1f}% of the total")
    targeted_rows = select(table, entry.targeted)
    out.append(f"targeted ({entry.targeted_note}): {_n(len(targeted_rows), 'layer')}, "
               f"{_g(sum(r.macs for r in targeted_rows))}, "
               f"{100 * share(table, entry.targeted):.1f}% of the total")
    data: dict[str, Any] = {
        "model": entry.name, "input_shape": list(shape), "deconv": deconv,
        "total_macs": summary.total_macs, "params": model_params,
        "layer_params": summary.params,
        "by_type": {t: {"macs": summary.by_type[t], "share": summary.share[t],
                        "layers": summary.count[t]} for t in LAYER_TYPES},
        "targeted": {"patterns": list(entry.targeted),
                     "macs": sum(r.macs for r in targeted_rows),
                     "share": share(table, entry.targeted)},
        "layers": [asdict(r) for r in table],
    }
    return out, data


def _acceleration_lines(entry, table, ratios, accelerate_spec: str):
    """The total acceleration of ``ratios`` and of each part it touches: (lines, JSON)."""
    acc = accelerated_total(table, ratios, targeted=entry.targeted)
    out = [f"accelerated ({accelerate_spec}): {_n(len(acc.ratios), 'layer')} holding "
           f"{100 * acc.targeted_share:.1f}% of the MACs; {_g(acc.original_macs)} -> "
           f"{_g(acc.accelerated_macs)}: total acceleration {acc.acceleration:.2f}x "
           f"({100 * acc.reduction:.1f}% fewer MACs)"]
    data = {"spec": accelerate_spec, "ratios": acc.ratios,
            "accelerated_macs": acc.accelerated_macs,
            "acceleration": acc.acceleration, "reduction": acc.reduction,
            "targeted_share": acc.targeted_share, "parts": {}}
    for part, patterns in entry.parts.items():
        if not any(r.name in acc.ratios for r in select(table, patterns)):
            continue
        p = accelerated_total(table, ratios, targeted=entry.targeted, scope=patterns)
        out.append(f"  part {part!r}: {_g(p.original_macs)} -> {_g(p.accelerated_macs)}: "
                   f"{p.acceleration:.2f}x ({100 * p.reduction:.1f}% fewer)")
        data["parts"][part] = {"acceleration": p.acceleration, "reduction": p.reduction}
    return out, data


def _deliverable_lines(entry, table, deconv: str, model_params: int) -> list[str]:
    """The deliverable's reported figures for ``entry``, ours in brackets."""
    rep = entry.reported
    summary = summarize(table)
    out = ["", f"the deliverable ({rep.source}), ours in brackets:"]
    if rep.total_macs is not None:
        scope = "" if rep.total_macs_scope == "model" else f" ({rep.total_macs_scope})"
        out.append(f"  total {rep.total_macs / 1e9:.3f} G MACs{scope} "
                   f"[{summary.total_macs / 1e9:.3f} G]")
    if rep.params is not None:
        out.append(f"  params {rep.params / 1e6:.3f} M [{model_params / 1e6:.3f} M]")
    for s in rep.shares:
        ours = share(table, entry.patterns(s.part),
                     None if s.of is None else entry.patterns(s.of))
        out.append(f"  {s.what}: {100 * s.value:.1f}% [{100 * ours:.1f}%]")
    for curve in rep.curves:
        scope = None if curve.part is None else entry.patterns(curve.part)
        where = "total" if curve.part is None else f"part {curve.part!r}"
        cells = []
        for rho, value in curve.values.items():
            a = accelerated_total(table, {"targeted": rho}, targeted=entry.targeted,
                                  scope=scope)
            if curve.kind == "acceleration":
                cells.append(f"rho={rho:g}: {value:.1f}x [{a.acceleration:.2f}x]")
            else:
                cells.append(f"rho={rho:g}: {100 * value:.0f}% [{100 * a.reduction:.1f}%]")
        out.append(f"  {where} {curve.kind} of the targeted layers: " + ", ".join(cells))
    if rep.deconv and rep.deconv != deconv:
        out.append(f"  (the deliverable's figures reproduce with --deconv {rep.deconv})")
    if rep.note:
        out.append(f"  note: {rep.note}")
    return out


def report_macs(model_name: str, accelerate_spec: str | None = None, *,
                input_shape: str | Sequence[int] | None = None, deconv: str = "input",
                as_json: bool = False) -> str:
    """What ``hwcodesign macs MODEL [--accelerate SPEC]`` prints.

    The per-layer table of the zoo model (built on the meta device: no memory, no compute)
    at its default input shape or ``input_shape`` ("C,H,W"), the share of each layer type,
    of the model's parts and of its targeted layers, the total acceleration under
    ``accelerate_spec`` (module docstring) and the deliverable's figures beside ours.
    """
    if deconv not in DECONV_CONVENTIONS:
        raise ConfigError(f"--deconv must be one of {', '.join(DECONV_CONVENTIONS)}, "
                          f"got {deconv!r}")
    lines, data = _macs_report(model_name, accelerate_spec, input_shape, deconv)
    if as_json:
        return json.dumps(data, indent=2)
    return "\n".join(lines)
