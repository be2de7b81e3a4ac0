"""hls_kernels/README.md lists every template and header with the placeholders it takes."""

from __future__ import annotations

import re

import pytest

from hwcodesign.emit.hls_project import fill
from hwcodesign.errors import ExportError
from hwcodesign.resources import bundled

ROOT = bundled("hls_kernels")
PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")


def _readme_rows() -> dict[str, set[str]]:
    """File -> placeholders, from the README's tables (``| `file` | ... | placeholders | ...``)."""
    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = set(re.findall(r"`(\w+)`", cells[2]))
    return rows


def test_the_readme_lists_every_template_with_its_placeholders():
    files = {str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
             if p.is_file() and p.name not in ("__init__.py", "README.md")
             and "__pycache__" not in p.parts}
    rows = _readme_rows()
    assert sorted(rows) == sorted(files)
    for name, listed in rows.items():
        assert set(PLACEHOLDER.findall((ROOT / name).read_text())) == listed, name


def test_fragments_lose_their_final_newline_and_files_keep_it():
    assert fill("ert/leaves_port/tb_arg.inc.tmpl") == ", leaves.data()"
    assert fill("ert/partition.inc.tmpl", {"name": "X"}) == (
        "\n#pragma HLS ARRAY_PARTITION variable=X type=complete dim=1")
    assert fill("conv/atom_responses_dl.tmpl").endswith(";\n")
    assert fill("ert/update.tmpl").endswith("}\n")
    with pytest.raises(ExportError, match="name"):
        fill("ert/aggregate.inc.tmpl", {})
