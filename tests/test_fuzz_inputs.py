"""Mutation fuzzing of untrusted inputs (issue 17): 10,000 mutated ``.dat`` models and 1,000
mutated YAML configurations, each ending in a result or a clean HwcodesignError, with the time
and the peak memory growth of every case bounded.  The run is a fresh process
(``tests/fuzz_inputs.py``), so its resident memory is that of the cases alone.

Measured on the 2-core development machine: about 13 s of CPU in all (dat 2.3 ms, YAML 27 ms a
case); the slowest YAML case 0.7 s (libyaml's nesting check keeps 40 kB of brackets linear:
PyYAML's own scanner took 16 s on them), the largest growth of one case 8 MB, the process's
peak 46 MB (the probe's 4,300 cases went up to 83 MB).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

FUZZ = Path(__file__).with_name("fuzz_inputs.py")
DAT_CASES, YAML_CASES = 10_000, 1_000


@pytest.fixture(scope="module")
def summary() -> dict:
    proc = subprocess.run([sys.executable, str(FUZZ), str(DAT_CASES), str(YAML_CASES), "17"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("kind,cases,seconds,growth_mb", [
    ("dat", DAT_CASES, 2.0, 64),
    ("yaml", YAML_CASES, 10.0, 128),
])
def test_every_mutation_ends_cleanly_within_bounds(summary, kind, cases, seconds, growth_mb):
    result = summary[kind]
    assert result["failures"] == [], result["failures"][:3]
    assert sum(result["counts"].values()) == cases
    assert len(result["counts"]) == 2  # both outcomes: the mutations reach past the first check
    # bounds per case, with room for a loaded machine (measured: 0.04 s / 0.7 s, 0.1 / 8 MB)
    assert result["max_case_s"] < seconds
    assert result["max_case_bytes"] < growth_mb << 20


def test_the_whole_run_stays_small(summary):
    assert summary["peak_rss_mb"] < 400
