"""Generated artifacts are byte-identical to those of the exporters before the issue-12
restructuring (commit 4c0c886): see ``export_corpus.py`` for the corpus and how the golden
hashes were made."""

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
