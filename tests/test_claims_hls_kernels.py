"""Claims of ``hls_kernels/README.md`` that no other test states (issue 18): placeholders are
filled in one pass (a value is never scanned again) and a placeholder without a value is an
error naming it; the ERT leaf kinds and the folders their leaf stages come from."""

from __future__ import annotations

import pytest

from hwcodesign.emit.hls_project import fill, render
from hwcodesign.errors import ExportError
from hwcodesign.resources import bundled


def test_a_value_is_never_scanned_again():
    """User text that looks like a placeholder stays as it is, also in a bundled template."""
    assert render("a {{x}} b {{y}}", {"x": "{{y}}", "y": "Y"}) == "a {{y}} b Y"
    text = fill("ert/aggregate.inc.tmpl", {"name": "{{ name }}"})
    assert "{{ name }}" in text and text.count("{{") == 1


def test_a_placeholder_without_a_value_is_an_error_naming_it():
    with pytest.raises(ExportError, match=r"t\.tmpl: no value for placeholder\(s\) a, b$"):
        render("{{b}} {{a}} {{b}} {{c}}", {"c": 1}, "t.tmpl")
    with pytest.raises(ExportError, match="ert/partition.inc.tmpl: .* name"):
        fill("ert/partition.inc.tmpl", {})


def test_the_leaf_kinds_and_their_folders():
    """``rom`` for leaf_storage bram or uram, ``ddr``, and ``vq`` / ``dl`` for leaf codebooks
    (whatever the storage); each kind has its own folder with its leaf stage and call."""
    from hwcodesign.emit.hls_ert import leaf_kind
    from hwcodesign.ert.model import random_model
    from hwcodesign.quantize import quantize_ert
    from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec, compress_leaves

    model = random_model(1, n_landmarks=4, n_cascades=2, n_trees=6, depth=2, pool_size=10)
    plain = quantize_ert(model)
    assert [leaf_kind(plain, s) for s in ("bram", "uram", "ddr")] == ["rom", "rom", "ddr"]
    for method, extra in (("vq", {"codewords": 6}), ("dl", {"atoms": 5, "nonzeros": 2})):
        book = compress_leaves(model, LeafCodebookSpec(method=method, **extra))
        fixed = quantize_ert(model, leaf_codebook=book)
        assert {leaf_kind(fixed, s) for s in ("bram", "uram")} == {method}
    folder = bundled("hls_kernels") / "ert" / "leaves"
    assert sorted(p.name for p in folder.iterdir() if p.is_dir()) == ["ddr", "dl", "rom", "vq"]
    for kind in ("ddr", "dl", "rom", "vq"):
        assert (folder / kind / "call.tmpl").is_file() and \
            (folder / kind / "leaf_sums.tmpl").is_file(), kind
