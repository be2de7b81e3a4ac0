"""What every generated HLS project of hwcodesign shares (the ERT kernel of :mod:`.hls_ert`
and the codebook convolution of :mod:`.hls_conv`): filling the templates of ``hls_kernels/``,
C text of integer arrays and types, the checks of the arguments every export takes, the
user's ``extra_config`` merged into ``hwcodesign.yaml``, and the atomic write of the project
folder (a temporary folder renamed into place, an earlier export replaced, nothing else)."""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import yaml

from ..bitwidth import CONTAINER_BITS, container_bits
from ..config import KERNEL_CLOCK_MHZ, check_value
from ..errors import ConfigError, ExportError
from ..resources import bundled
from .manifest import MARKER, check_replaceable, replace_export  # MARKER: marks an export

_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")
_PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")


def render(text: str, values: dict, source: str = "template") -> str:
    """Replace every ``{{key}}`` of ``text`` by ``values[key]`` in one pass (a value is never
    scanned again, so user text cannot inject placeholders); a key without a value is an
    ExportError."""
    missing = []

    def sub(match: re.Match) -> str:
        key = match.group(1)
        if key not in values:
            missing.append(key)
            return match.group(0)
        return str(values[key])

    out = _PLACEHOLDER.sub(sub, text)
    if missing:
        raise ExportError(f"{source}: no value for placeholder(s) "
                          + ", ".join(sorted(set(missing))))
    return out


def template(relative: str) -> str:
    """The text of a bundled template, e.g. ``"ert/kernel.cpp.tmpl"``."""
    path = bundled("hls_kernels") / relative
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ExportError(f"HLS template {path} cannot be read ({exc.strerror}); is the "
                          "package installed with its hls_kernels data?") from None


def fill(relative: str, values: dict | None = None) -> str:
    """The bundled template ``relative`` with its placeholders filled by :func:`render`.

    A fragment (a name ending ``.inc.tmpl``) comes back without the newline that ends its file:
    it fills a placeholder inside a line of a larger template (one that adds optional lines
    begins with an empty line, so that it continues the line of its placeholder).  Any other
    template, a whole file or a block of whole lines, comes back as the file holds it."""
    text = render(template(relative), values or {}, relative)
    return text.removesuffix("\n") if relative.endswith(".inc.tmpl") else text


def typedefs(types: list[tuple[str, str, str]], column: int) -> str:
    """The typedef lines (``hls_kernels/typedef.inc.tmpl``) of (name, C type, comment)
    ``types``, one a line, each comment after at least one space and at ``column``
    characters past ``typedef `` where the type and name leave room."""
    return "\n".join(
        fill("typedef.inc.tmpl", {"ctype": ctype, "name": name, "doc": doc,
                                  "align": " " * max(1, column - len(ctype) - len(name))})
        for name, ctype, doc in types)


def int_type(bits: int, signed: bool) -> str:
    """The narrowest ``<cstdint>`` type of ``bits`` bits (ExportError above 64)."""
    if bits > CONTAINER_BITS[-1]:
        raise ExportError(f"no standard integer type holds {bits} bits")
    return f"{'' if signed else 'u'}int{container_bits(bits)}_t"


def ap_int_type(bits: int, signed: bool) -> str:
    """Xilinx's arbitrary-precision integer type of ``bits`` bits: ``ap_int<bits>`` or
    ``ap_uint<bits>``."""
    return f"ap_{'' if signed else 'u'}int<{bits}>"


def c_init(a: np.ndarray, per_line: int | None = None, level: int = 1) -> str:
    """A brace initializer of an integer array of any rank (nested braces, wrapped lines)."""
    if per_line is None:
        widest = max((len(str(v)) for v in (a.min(), a.max())), default=1) if a.size else 1
        per_line = max(4, min(16, 90 // (widest + 2)))
    pad = "    " * level
    if a.ndim == 1:
        values = [str(v) for v in a.tolist()]
        if len(values) <= per_line:
            return "{" + ", ".join(values) + "}"
        lines = [", ".join(values[i:i + per_line]) for i in range(0, len(values), per_line)]
        return "{\n" + pad + (",\n" + pad).join(lines) + "\n" + "    " * (level - 1) + "}"
    inner = [c_init(sub, per_line, level + 1) for sub in a]
    return ("{\n" + pad + (",\n" + pad).join(inner) + "\n" + "    " * (level - 1) + "}")


def check_project_args(part, clock_mhz, extra_config) -> None:
    """ConfigError unless ``part`` is a plain FPGA part name, ``clock_mhz`` a frequency in
    :data:`~hwcodesign.config.KERNEL_CLOCK_MHZ` ((0, 1000] MHz, the range the estimator's
    HLSDesign takes) and ``extra_config`` a mapping or None (the arguments every HLS export
    takes)."""
    if not isinstance(part, str) or not _PART.match(part):
        raise ConfigError(f"part must be an FPGA part name of letters, digits, '_', '.', '-' "
                          f"(e.g. xczu9eg-ffvb1156-2-e), got {part!r}")
    check_value("HLS project", "clock_mhz", clock_mhz, KERNEL_CLOCK_MHZ)
    if extra_config is not None and not isinstance(extra_config, dict):
        raise ConfigError(f"extra_config must be a mapping, got {type(extra_config).__name__}")


def clock_period_ns(clock_mhz: float) -> float:
    """The clock period in ns of a ``clock_mhz`` kernel clock."""
    return 1000.0 / clock_mhz


def clock_period_text(clock_mhz: float) -> str:
    """The period as build.tcl's ``create_clock -period`` and the README write it: ns to four
    decimals, trailing zeros dropped (300 MHz -> ``3.3333``, 250 MHz -> ``4``)."""
    return f"{clock_period_ns(clock_mhz):.4f}".rstrip("0").rstrip(".")


def yaml_safe(value, where: str):
    """extra_config as plain YAML types (numpy scalars and arrays, tuples converted)."""
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ExportError(f"extra_config{where}: keys must be strings, got {k!r}")
            out[k] = yaml_safe(v, f"{where}.{k}")
        return out
    if isinstance(value, (list, tuple)):
        return [yaml_safe(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return yaml_safe(value.tolist(), where)
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ExportError(f"extra_config{where}: {type(value).__name__} cannot be written to YAML")


def merge(base: dict, extra: dict, where: str = "") -> dict:
    """``extra`` merged into ``base``: new keys are added, mappings merged recursively; a value
    that would replace one the exporter wrote is an error (the export's facts are not
    overridden silently)."""
    out = dict(base)
    for key, value in extra.items():
        if key not in out:
            out[key] = value
        elif isinstance(out[key], dict) and isinstance(value, dict):
            out[key] = merge(out[key], value, f"{where}{key}.")
        elif out[key] != value:
            raise ExportError(f"extra_config: {where}{key} = {value!r} would replace the "
                              f"exported value {out[key]!r}")
    return out


class YamlDumper(yaml.SafeDumper):
    """The writer of ``hwcodesign.yaml``: block mappings, lists on one line."""


YamlDumper.add_representer(
    list, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data,
                                                         flow_style=True))


def check_target(out: Path) -> None:
    """ExportError unless ``out`` may become an export: absent, an empty folder or an earlier
    export (it holds the MARKER file); never a link or a file."""
    if out.is_symlink():
        raise ExportError(f"{out} is a symbolic link; give the export folder itself")
    if out.exists():
        if not out.is_dir():
            raise ExportError(f"{out} exists and is not a folder; refusing to replace it")
        if not (out / MARKER).is_file() and any(out.iterdir()):
            raise ExportError(f"{out} exists and is not a hwcodesign export (no {MARKER}); "
                              "refusing to overwrite it: remove it or choose another folder")
        check_replaceable(out)  # only what the earlier export's manifest lists is replaced


def publish(out: Path, files: dict) -> None:
    """Write ``files`` into a temporary folder beside ``out`` and rename it into place; of an
    existing export at ``out`` only the files its manifest lists are replaced
    (:mod:`.manifest`), an empty folder is replaced, nothing is left behind on error."""
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    except OSError as exc:
        raise ExportError(f"cannot create the export folder beside {out}: {exc}") from None
    try:
        for rel, content in files.items():
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, str):
                path.write_text(content, encoding="utf-8", newline="\n")
            else:
                path.write_bytes(content)
        check_target(out)  # again: it may have changed while we were writing
        replace_export(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ExportError(f"cannot write the HLS project {out}: {exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
