"""Read and write dlib's imglab XML datasets.

The layout is ``<dataset><images><image file=...><box top= left= width= height= [ignore='1']>
<part name= x= y=/>...</box></image></images></dataset>``.

Part names are mapped to landmark indices the way dlib's ``load_image_dataset`` does it: all
part names used anywhere in the file are collected and sorted as strings, and a part's index is
its position in that sorted list.  With names '00'..'67' this is the numeric order; a box
without some part gets a NaN row for it.  Images listed without boxes produce no samples.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Iterable
from pathlib import Path, PurePosixPath
from xml.parsers import expat
from xml.sax.saxutils import escape

import numpy as np

from hwcodesign._io import atomic_write_text
from hwcodesign.data.samples import FaceSample, box_from_xywh, box_to_xywh, group_by_image
from hwcodesign.errors import DatasetError

__all__ = ["load_imglab", "save_imglab"]

_INT_RE = re.compile(r"\s*[+-]?\d{1,10}\s*\Z")  # 20 or 5000 digits: refused, not parsed
#: largest coordinate or size a box or part may have (pixels)
MAX_COORD = 1 << 20


class _Node:
    __slots__ = ("tag", "attrs", "line", "children")

    def __init__(self, tag: str, attrs: dict[str, str], line: int):
        self.tag = tag
        self.attrs = attrs
        self.line = line
        self.children: list[_Node] = []

    def iter(self, tag: str) -> Iterable[_Node]:
        return (c for c in self.children if c.tag == tag)


class _Refused(Exception):
    pass


def _parse_xml(xml_path: Path) -> _Node:
    """Parse ``xml_path`` into a small tree that remembers each element's line."""
    try:
        data = xml_path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"dataset file not found: {xml_path}") from None
    except OSError as e:
        raise DatasetError(f"cannot read dataset file {xml_path}: {e.strerror or e}") from None

    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    stack: list[_Node] = []
    roots: list[_Node] = []

    def start(tag, attrs):
        node = _Node(tag, attrs, parser.CurrentLineNumber)
        (stack[-1].children if stack else roots).append(node)
        stack.append(node)

    def end(tag):
        stack.pop()

    def refuse_doctype(*args):
        raise _Refused("DOCTYPE declarations are not allowed in a dataset file")

    def refuse_entity(*args):
        raise _Refused("ENTITY declarations are not allowed in a dataset file")

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = refuse_doctype
    parser.EntityDeclHandler = refuse_entity
    try:
        parser.Parse(data, True)
    except _Refused as e:
        raise DatasetError(f"{xml_path}:{parser.CurrentLineNumber}: {e}") from None
    except expat.ExpatError as e:
        msg = expat.ErrorString(e.code)
        raise DatasetError(
            f"{xml_path}:{e.lineno}: malformed XML ({msg}, column {e.offset + 1})"
        ) from None
    if not roots:  # pragma: no cover - expat rejects documents without an element
        raise DatasetError(f"{xml_path}: no XML element found")
    return roots[0]


def _int_attr(node: _Node, name: str, where: str) -> int:
    value = node.attrs.get(name)
    if value is None:
        raise DatasetError(f"{where}: missing attribute '{name}'")
    if not _INT_RE.match(value):
        shown = value if len(value) <= 40 else value[:40] + "..."
        raise DatasetError(f"{where}: attribute {name}={shown!r} is not an integer of at most "
                           "10 digits")
    number = int(value)
    if abs(number) > MAX_COORD:
        raise DatasetError(f"{where}: attribute {name}={number} is outside +-{MAX_COORD:,} "
                           "pixels")
    return number


def _resolve_image(xml_dir: Path, file_attr: str, where: str, allow_outside: bool) -> Path:
    if file_attr.strip() == "":
        raise DatasetError(f"{where}: empty 'file' attribute")
    rel = Path(file_attr)
    norm = os.path.normpath(file_attr)
    escapes = rel.is_absolute() or norm == ".." or norm.startswith(".." + os.sep) or (
        os.altsep is not None and norm.startswith(".." + os.altsep)
    )
    if escapes and not allow_outside:
        raise DatasetError(
            f"{where}: image path {file_attr!r} leaves the dataset folder {xml_dir} "
            "(pass allow_outside=True to accept it)"
        )
    path = Path(os.path.normpath(xml_dir / rel))
    if not path.is_file():
        raise DatasetError(f"{where}: image file not found: {path}")
    real, real_dir = os.path.realpath(path), os.path.realpath(xml_dir)
    if not allow_outside and os.path.commonpath([real, real_dir]) != real_dir:
        raise DatasetError(f"{where}: image path {file_attr!r} is a link that leaves the "
                           f"dataset folder {xml_dir} (to {real}; pass allow_outside=True to "
                           "accept it)")
    return path


def load_imglab(
    xml_path: str | os.PathLike,
    *,
    allow_outside: bool = False,
    expected_parts: int | None = None,
) -> list[FaceSample]:
    """Load an imglab XML dataset as a list of :class:`FaceSample`, in file order.

    Image paths are resolved against the XML's folder and must exist.  A path that leaves that
    folder (absolute, or through ``..``) is refused unless ``allow_outside`` is true.  Boxes
    with ``ignore='1'`` are returned with ``ignore=True``.  ``landmarks`` is ``None`` for every
    sample when the file has no parts at all; otherwise every sample has an ``(N, 2)`` array,
    N being the number of distinct part names in the file.

    With ``expected_parts`` given, the file must use exactly that many part names and every
    box that is not ignored must carry all of them.

    Raises DatasetError (naming the file, line and box) for malformed XML, DOCTYPE/ENTITY
    declarations, missing or non-integer attributes, duplicate parts, path escapes, missing
    images and part-count mismatches.
    """
    xml_path = Path(xml_path)
    root = _parse_xml(xml_path)
    if root.tag != "dataset":
        raise DatasetError(
            f"{xml_path}:{root.line}: root element is <{root.tag}>, expected <dataset>"
        )
    xml_dir = Path(os.path.abspath(xml_path.parent))

    raw: list[tuple[Path, tuple, dict[str, tuple[int, int]], bool, str]] = []
    names: set[str] = set()
    for images in root.iter("images"):
        for img in images.iter("image"):
            where_img = f"{xml_path}:{img.line}: image"
            file_attr = img.attrs.get("file")
            if file_attr is None:
                raise DatasetError(f"{where_img}: missing attribute 'file'")
            where_img = f"{xml_path}:{img.line}: image {file_attr!r}"
            boxes = list(img.iter("box"))
            if not boxes:
                continue
            path = _resolve_image(xml_dir, file_attr, where_img, allow_outside)
            for k, box in enumerate(boxes):
                where = f"{xml_path}:{box.line}: box {k} of image {file_attr!r}"
                top, left, width, height = (
                    _int_attr(box, a, where) for a in ("top", "left", "width", "height")
                )
                if width < 0 or height < 0:
                    raise DatasetError(f"{where}: negative width or height ({width}x{height})")
                if min(width, height) < 2 and box.attrs.get("ignore", "0").strip() != "1":
                    warnings.warn(f"{where}: degenerate box of {width}x{height} pixels (its "
                                  "landmarks and errors are meaningless)", stacklevel=2)
                ignore_attr = box.attrs.get("ignore", "0").strip()
                if ignore_attr not in ("0", "1"):
                    raise DatasetError(f"{where}: attribute ignore={ignore_attr!r} must be 0 or 1")
                parts: dict[str, tuple[int, int]] = {}
                for part in box.iter("part"):
                    pwhere = f"{xml_path}:{part.line}: part of box {k} of image {file_attr!r}"
                    name = part.attrs.get("name")
                    if name is None:
                        raise DatasetError(f"{pwhere}: missing attribute 'name'")
                    pwhere = (
                        f"{xml_path}:{part.line}: part {name!r} of box {k} of image {file_attr!r}"
                    )
                    if name in parts:
                        raise DatasetError(f"{pwhere}: duplicate part name")
                    parts[name] = (_int_attr(part, "x", pwhere), _int_attr(part, "y", pwhere))
                names.update(parts)
                box_ltrb = box_from_xywh(left, top, width, height)
                raw.append((path, box_ltrb, parts, ignore_attr == "1", where))

    order = sorted(names)
    if expected_parts is not None:
        if len(order) != expected_parts:
            raise DatasetError(
                f"{xml_path}: the file uses {len(order)} distinct part names, "
                f"expected {expected_parts}"
            )
        for _, _, parts, ignore, where in raw:
            if not ignore and len(parts) != expected_parts:
                raise DatasetError(f"{where}: has {len(parts)} parts, expected {expected_parts}")
    index = {name: i for i, name in enumerate(order)}
    samples = []
    for path, box, parts, ignore, _ in raw:
        landmarks = None
        if order:
            landmarks = np.full((len(order), 2), np.nan)
            for name, xy in parts.items():
                landmarks[index[name]] = xy
        samples.append(FaceSample(path, box, landmarks, ignore))
    return samples


def _attr(value: str) -> str:
    return "'" + escape(value, {"'": "&apos;", '"': "&quot;"}) + "'"


def _image_ref(image_path: Path, xml_dir: Path) -> str:
    """The path as written in the XML: relative to the XML's folder when inside it."""
    abs_image = Path(os.path.abspath(image_path))
    try:
        rel = abs_image.relative_to(xml_dir)
    except ValueError:
        return str(abs_image)
    return str(PurePosixPath(*rel.parts))


def save_imglab(
    samples: Iterable[FaceSample],
    xml_path: str | os.PathLike,
    *,
    name: str | None = None,
    comment: str | None = None,
) -> Path:
    """Write ``samples`` as an imglab XML dataset, atomically, and return its path.

    Samples of the same image are written under one ``<image>`` in first-seen order.  Image
    paths inside the XML's folder are written relative to it, others as absolute paths (load
    those back with ``allow_outside=True``).  Parts are named with zero-padded indices ('00'..
    for fewer than 100 parts, wider beyond) so their string order is their numeric order.
    Coordinates are rounded to integers as dlib does (``floor(v + 0.5)``); NaN parts are left
    out.  Note that, as in dlib, a part index absent from every box cannot survive a round trip:
    the loader numbers only the names it sees.
    """
    xml_path = Path(xml_path)
    xml_dir = Path(os.path.abspath(xml_path.parent))
    samples = list(samples)
    n_parts = max((s.num_parts for s in samples), default=0)
    width = max(2, len(str(n_parts - 1))) if n_parts else 2

    lines = [
        "<?xml version='1.0' encoding='UTF-8'?>",
        "<?xml-stylesheet type='text/xsl' href='image_metadata_stylesheet.xsl'?>",
        "<dataset>",
        f"<name>{escape(name if name is not None else xml_path.stem)}</name>",
        f"<comment>{escape(comment)}</comment>" if comment else "<comment></comment>",
        "<images>",
    ]
    for image_path, group in group_by_image(samples):
        lines.append(f"  <image file={_attr(_image_ref(image_path, xml_dir))}>")
        for s in group:
            left, top, w, h = box_to_xywh(s.box)
            ignore = " ignore='1'" if s.ignore else ""
            head = f"    <box top='{top}' left='{left}' width='{w}' height='{h}'{ignore}"
            if s.landmarks is None or not s.present.any():
                lines.append(head + "/>")
                continue
            lines.append(head + ">")
            rounded = np.floor(s.landmarks + 0.5)
            for i in np.flatnonzero(s.present):
                x, y = int(rounded[i, 0]), int(rounded[i, 1])
                lines.append(f"      <part name='{i:0{width}d}' x='{x}' y='{y}'/>")
            lines.append("    </box>")
        lines.append("  </image>")
    lines += ["</images>", "</dataset>", ""]
    atomic_write_text(xml_path, "\n".join(lines), encoding="utf-8")
    return xml_path
