"""Atomic file writes and bounded YAML reads.

Writes go to a temporary file beside the target, then rename over it: a crash or an error
mid-write never leaves a half-written model, kernel or report behind.  Only regular files are
replaced: a folder, device, FIFO or socket at the path is refused (so ``--out /dev/null`` never
replaces ``/dev/null``).  A symbolic link is written through: the file it points to is
replaced and the link kept.  New files get the mode the umask gives (0666 & ~umask); a
replaced file keeps its mode.

YAML is read with ``yaml.safe_load`` semantics (no Python objects) and a bounded cost: at most
:data:`MAX_YAML_BYTES` of text, and once its aliases are expanded at most
:data:`MAX_YAML_NODES` values holding at most :data:`MAX_YAML_BYTES` characters of scalars,
so that a small file of nested aliases cannot become gigabytes (or a 39 MB study) downstream.
Lists and mappings may nest :data:`MAX_YAML_DEPTH` deep, checked first by libyaml's event
parser in linear time (PyYAML's own scanner is quadratic in the nesting: 40 kB of brackets
cost 16 s before).
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

#: largest YAML text read (a configuration, spec, space or target file is a few kB)
MAX_YAML_BYTES = 4 << 20
#: most values one YAML document may hold once its aliases (``*name``) are expanded
MAX_YAML_NODES = 100_000
#: deepest nesting of lists and mappings in one YAML document
MAX_YAML_DEPTH = 100


def umask() -> int:
    """The process's umask (read without changing it for good)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_target(path: str | os.PathLike) -> Path:
    """The regular file a write to ``path`` replaces (links followed); ExportError for a
    folder, a device, a FIFO, a socket or a link to one of them."""
    from .errors import ExportError

    target = Path(path)
    if target.name in ("", ".", ".."):
        raise ExportError(f"{path}: not a file name")
    if target.is_symlink():
        target = Path(os.path.realpath(target))
    try:
        info = target.stat()
    except FileNotFoundError:
        return target
    except OSError as exc:
        raise ExportError(f"{target}: cannot write here ({exc.strerror or exc})") from None
    if stat.S_ISDIR(info.st_mode):
        raise ExportError(f"{target} is a folder; give a file name")
    if not stat.S_ISREG(info.st_mode):
        raise ExportError(f"{target} is not a regular file (a device, FIFO or socket); "
                          "refusing to replace it")
    return target


def check_writable(path: str | os.PathLike) -> Path:
    """The regular file an atomic write to ``path`` will replace, checked now (ExportError for
    a folder, device, FIFO or socket), so that a long computation does not end in that
    error."""
    return _write_target(path)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb", **kwargs) -> Iterator[IO]:
    """Open a temporary file for writing that replaces ``path`` only if the block succeeds
    (see the module notes for links, modes and what is refused)."""
    from .errors import ExportError

    if "r" in mode or "a" in mode or "+" in mode:
        raise ValueError(f"atomic_open is for writing only, got mode {mode!r}")
    target = _write_target(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                   suffix=".tmp")
    except OSError as exc:
        raise ExportError(f"cannot write {target}: {exc.strerror or exc}") from None
    try:
        old = target.stat().st_mode if target.exists() else None
        os.fchmod(fd, stat.S_IMODE(old) if old is not None else 0o666 & ~umask())
        with os.fdopen(fd, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w", encoding=encoding) as f:
        f.write(text)


def parse_yaml(text: str, source: str):
    """The YAML ``text`` as plain Python values (``yaml.safe_load``), within the bounds of the
    module notes; ConfigError naming ``source`` otherwise."""
    import yaml

    from .errors import ConfigError

    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(f"{source}: {len(text):,} characters of YAML, more than the "
                          f"{MAX_YAML_BYTES:,} a configuration may have")
    if _nesting_depth(text) > MAX_YAML_DEPTH:
        raise ConfigError(f"{source}: its lists or mappings are nested more than "
                          f"{MAX_YAML_DEPTH} deep")
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        nodes, chars = _expanded_size(node)
        if nodes > MAX_YAML_NODES:
            raise ConfigError(f"{source}: its aliases (*name) expand to more than "
                              f"{MAX_YAML_NODES:,} values; write the values out")
        if chars > MAX_YAML_BYTES:
            raise ConfigError(f"{source}: its aliases (*name) expand to more than "
                              f"{MAX_YAML_BYTES:,} characters of text; write the values out")
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{source}: not valid YAML ({first})") from None
    except RecursionError:  # PyYAML composes nested collections recursively
        raise ConfigError(f"{source}: its lists or mappings are nested too deeply") from None
    finally:
        loader.dispose()


def _nesting_depth(text: str) -> int:
    """How deep the lists and mappings of ``text`` nest, by libyaml's event parser (linear
    time, no recursion); past :data:`MAX_YAML_DEPTH` it stops counting.  0 without libyaml or
    for text it cannot parse (the full parser then gives the message), and past libyaml's own
    nesting limit a depth over the bound."""
    import yaml

    loader_class = getattr(yaml, "CSafeLoader", None)
    if loader_class is None:  # pragma: no cover - PyYAML's wheels bring libyaml
        return 0
    depth = deepest = 0
    try:
        for event in yaml.parse(text, Loader=loader_class):
            if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                deepest = max(deepest, depth)
                if deepest > MAX_YAML_DEPTH:
                    break
            elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                depth -= 1
    except yaml.YAMLError as exc:
        return MAX_YAML_DEPTH + 1 if "nesting depth" in str(exc) else 0
    return deepest


def _expanded_size(root) -> tuple[int, int]:
    """(nodes, scalar characters) of the YAML graph ``root`` once every alias is expanded (a
    node reached twice counts twice), each capped just past its bound; a recursive alias
    counts as too many nodes."""
    import yaml

    cap_nodes, cap_chars = MAX_YAML_NODES + 1, MAX_YAML_BYTES + 1
    sizes: dict[int, tuple[int, int]] = {}
    on_path: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            children = [sizes[id(c)] for c in _children(node)]
            own = len(node.value) if isinstance(node, yaml.ScalarNode) else 0
            sizes[key] = (min(cap_nodes, 1 + sum(n for n, _ in children)),
                          min(cap_chars, own + sum(c for _, c in children)))
            continue
        if key in sizes:
            continue
        if key in on_path:
            return cap_nodes, 0
        on_path.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in sizes)
    return sizes[id(root)]


def _children(node) -> list:
    import yaml

    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return []


def read_yaml(path: str | os.PathLike, what: str):
    """Parse a YAML file with :func:`parse_yaml`; any problem reading or parsing it is a
    ConfigError naming the file and ``what`` it was meant to be."""
    from .errors import ConfigError

    p = Path(path)
    try:
        if not p.is_file():
            raise ConfigError(f"{p}: {what} is not a file" if p.exists() else
                              f"{p}: no such {what} file")
        with open(p, "rb") as f:
            raw = f.read(MAX_YAML_BYTES + 1)
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: {what} is not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    return parse_yaml(text, str(p))
