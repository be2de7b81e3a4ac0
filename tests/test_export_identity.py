"""Generated artifacts are byte-identical to the golden corpus: a guard against unintended
changes of the generated files (HLS projects, ONNX files).  ``export_corpus.py`` names the
corpus, how the golden hashes are made and the commit that last changed them on purpose
(``d41cdfd``, the shared-datapath ERT kernel of issue 13)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from export_corpus import corpus_hashes

GOLDEN = Path(__file__).parent / "data" / "export_hashes.json"


@pytest.fixture(scope="module")
def hashes():
    return corpus_hashes()


def test_every_generated_file_is_unchanged(hashes):
    golden = json.loads(GOLDEN.read_text())
    assert sorted(hashes) == sorted(golden)
    for case, files in golden.items():
        assert sorted(hashes[case]) == sorted(files), case
        changed = [f for f in files if hashes[case][f] != files[f]]
        assert not changed, f"{case}: {changed} differ from the golden export"
