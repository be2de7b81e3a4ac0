"""Mutation fuzzing of the two kinds of untrusted files hwcodesign reads: dlib ``.dat`` models
and YAML configurations (search spaces, quantization specs, targets, training options).

    python tests/fuzz_inputs.py DAT_CASES YAML_CASES SEED      # prints one JSON summary line

Every case must end in a model / a validated configuration or in a :class:`HwcodesignError`;
anything else (a traceback) is a failure and is reported with its case.  For each case the
time and the growth of the process's peak resident memory are measured (Linux: the peak is
reset before each case through ``/proc/self/clear_refs``, so C allocations count too; where
that is not allowed, ``tracemalloc``'s peak, about five times slower); the summary gives
their maxima and the process's peak RSS, which bound every case.

``.dat`` mutations start from a small well-formed model and change its bytes (flips,
truncations, insertions, deletions, repeated spans) or its integer tokens (a count, index or
exponent set to 0, -1, a neighbour, 2^31, 2^62 or a float special), so that both the C
tokenizer and every structural check are reached.  YAML mutations start from the bundled
search space and a spec, a target and training options, and change characters, replace values
by other types (lists, mappings, huge or non-finite numbers, dates, long text), add anchors and
nested aliases, and nest brackets deeply.
"""

from __future__ import annotations

import json
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hwcodesign.errors import HwcodesignError

_SPECIAL = [0, 1, -1, 2, 3, 255, 256, 2**31, 2**31 - 1, 2**62, -(2**62), 32000, 32001, 32002,
            40000, -40000]


# ----------------------------------------------------------------------------- .dat
def dat_mutations(count: int, seed: int):
    """``count`` mutated model files (bytes), reproducible for ``seed``."""
    from hwcodesign.ert import encode_dat, random_model
    from hwcodesign.ert.dat_format import _py_tokenize, encode_ints

    rng = np.random.default_rng(seed)
    bases = [encode_dat(random_model(s, n_landmarks=n, n_cascades=c, n_trees=t, depth=d,
                                     pool_size=p))
             for s, (n, c, t, d, p) in enumerate([(3, 2, 3, 2, 6), (5, 3, 4, 3, 12),
                                                  (2, 1, 2, 1, 4)])]
    tokens = [_py_tokenize(b)[0] for b in bases]
    for i in range(count):
        k = int(rng.integers(len(bases)))
        data, toks = bases[k], tokens[k]
        how = i % 6
        if how == 0:                                   # byte flips
            b = bytearray(data)
            for pos in rng.integers(0, len(b), int(rng.integers(1, 5))):
                b[pos] = int(rng.integers(0, 256))
            yield bytes(b)
        elif how == 1:                                 # a token set to an interesting value
            t = toks.copy()
            for pos in rng.integers(0, len(t), int(rng.integers(1, 3))):
                choice = _SPECIAL + [int(t[pos]) + 1, int(t[pos]) - 1, -int(t[pos])]
                t[pos] = choice[int(rng.integers(len(choice)))]
            yield encode_ints(t)
        elif how == 2:                                 # truncated
            yield data[:int(rng.integers(0, len(data)))]
        elif how == 3:                                 # bytes inserted
            at = int(rng.integers(0, len(data)))
            yield data[:at] + rng.integers(0, 256, int(rng.integers(1, 9)),
                                           dtype=np.uint8).tobytes() + data[at:]
        elif how == 4:                                 # a span deleted or repeated
            a = int(rng.integers(0, len(data)))
            b = min(len(data), a + int(rng.integers(1, 64)))
            yield data[:a] + data[b:] if rng.random() < 0.5 else data[:b] + data[a:]
        else:                                          # tokens dropped or duplicated
            t = list(toks)
            at = int(rng.integers(0, len(t)))
            if rng.random() < 0.5:
                del t[at:at + int(rng.integers(1, 4))]
            else:
                t[at:at] = t[at:at + int(rng.integers(1, 4))]
            yield encode_ints(np.array(t, dtype=np.int64))


def check_dat(data: bytes) -> str:
    from hwcodesign.ert import decode_dat, encode_dat

    try:
        model = decode_dat(data, "fuzz.dat")
    except HwcodesignError:
        return "refused"
    model.validate()
    encode_dat(model)  # whatever loads can be written back
    return "model"


# ----------------------------------------------------------------------------- YAML
def _seed_texts() -> list[tuple[str, str]]:
    root = Path(__file__).resolve().parents[1]
    space = (root / "models" / "explore" / "ert_default.yaml").read_text()
    target = (root / "targets" / "zcu104.yaml").read_text()
    spec = "leaf_bits: 12\nshape_frac: 20\nacc_overflow: wrap\nthreshold_bits: 9\n"
    train = "cascade_depth: 4\ntree_depth: 3\nnu: 0.1\noversampling_amount: 5\n"
    return [("space", space), ("target", target), ("quant", spec), ("train", train)]


_VALUES = ["[1, 2, 3]", "{a: 1}", "1e400", "-1e400", ".nan", ".inf", "2024-01-01",
           "99999999999999999999999", "-1", "0", "null", "yes", "'x'", "''", "!!binary aGk=",
           "[&a [x, x, x, x, x, x, x, x], [*a, *a, *a, *a, *a, *a, *a, *a]]",
           '"' + "y" * 5000 + '"', "~", "[[[[[[[[[[]]]]]]]]]]", "&r [*r]"]


_CHARS = "[]{}:&*!|>-,#'\"\n x0."


def yaml_mutations(count: int, seed: int):
    """``count`` (kind, text) mutated configurations, reproducible for ``seed``."""
    rng = np.random.default_rng(seed)
    texts = _seed_texts()
    for i in range(count):
        kind, text = texts[int(rng.integers(len(texts)))]
        lines = text.splitlines()
        how = i % 5
        if how == 0:                                   # characters changed
            chars = list(text)
            for pos in rng.integers(0, len(chars), int(rng.integers(1, 6))):
                chars[pos] = _CHARS[int(rng.integers(len(_CHARS)))]
            out = "".join(chars)
        elif how == 1 or how == 2:                     # a value replaced by another type
            keyed = [j for j, line in enumerate(lines) if ":" in line
                     and not line.lstrip().startswith("#")]
            j = keyed[int(rng.integers(len(keyed)))]
            key = lines[j].split(":", 1)[0]
            lines[j] = f"{key}: {_VALUES[int(rng.integers(len(_VALUES)))]}"
            out = "\n".join(lines) + "\n"
        elif how == 3:                                 # an alias bomb added to a key
            depth, width = int(rng.integers(2, 9)), int(rng.integers(2, 10))
            bomb = ["bomb:", "  - &b0 [" + ", ".join(["z" * 50] * width) + "]"]
            bomb += [f"  - &b{d} [" + ", ".join([f"*b{d - 1}"] * width) + "]"
                     for d in range(1, depth)]
            target = ["description", "notes", "name", "bomb"][int(rng.integers(4))]
            out = text + "\n" + "\n".join(bomb).replace("bomb:", f"{target}:", 1) + "\n"
        else:                                          # deep nesting
            n = int(rng.integers(50, 20000))
            out = text + f"\nextra: {'[' * n}{']' * n}\n"
        yield kind, out


def check_yaml(kind: str, text: str) -> str:
    from hwcodesign._io import parse_yaml

    try:
        data = parse_yaml(text, "fuzz.yaml")
        if kind == "space":
            from hwcodesign.explore.space import space_from_mapping

            space = space_from_mapping(data, "fuzz.yaml")
            stored = json.dumps(space.to_dict())       # what the study keeps
            assert len(stored) < (1 << 20), f"stored space of {len(stored):,} characters"
        elif kind == "target":
            from hwcodesign.cost.targets import target_from_mapping

            target_from_mapping(data, name="fuzz", where="fuzz.yaml")
        elif kind == "quant":
            from hwcodesign.quantize import QuantSpec

            QuantSpec.from_mapping(data, "fuzz.yaml")
        else:
            from hwcodesign.ert.trainer import TrainOptions

            TrainOptions.from_mapping(data, "fuzz.yaml")
    except HwcodesignError:
        return "refused"
    return "accepted"


# ----------------------------------------------------------------------------- the run
def _status_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field):
                return int(line.split()[1])
    raise OSError(f"no {field} in /proc/self/status")


#: the run's own peak RSS in kB, the largest VmHWM seen (VmHWM is reset per case; ru_maxrss would
#: also count the parent's memory, which Linux carries into a child spawned by vfork + exec)
_PEAK_KB = [0]


def _rss_meter():
    """(start, peak growth in bytes since start) callables: the kernel's peak RSS reset per
    case where Linux allows it, else tracemalloc's peak."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        _status_kb("VmHWM")
    except OSError:
        tracemalloc.start()

        def start_tm() -> int:
            tracemalloc.reset_peak()
            return tracemalloc.get_traced_memory()[0]

        return start_tm, lambda base: tracemalloc.get_traced_memory()[1] - base

    def start() -> int:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")           # VmHWM := VmRSS
        return _status_kb("VmRSS")

    def grown(base: int) -> int:
        hwm = _status_kb("VmHWM")
        _PEAK_KB[0] = max(_PEAK_KB[0], hwm)
        return (hwm - base) * 1024

    return start, grown


def run(cases, check) -> dict:
    """Run ``check`` on every case; counts, the slowest case, the largest memory growth of
    one case, failures."""
    counts: dict[str, int] = {}
    worst_s, worst_bytes, failures = 0.0, 0, []
    start_meter, growth = _rss_meter()
    for n, case in enumerate(cases):
        base = start_meter()
        start = time.perf_counter()
        try:
            outcome = check(*case) if isinstance(case, tuple) else check(case)
        except Exception as exc:  # a traceback a user would have seen
            outcome = "failure"
            failures.append({"case": n, "error": f"{type(exc).__name__}: {exc}"[:300],
                             "input": repr(case)[:300]})
        worst_s = max(worst_s, time.perf_counter() - start)
        worst_bytes = max(worst_bytes, growth(base))
        counts[outcome] = counts.get(outcome, 0) + 1
    if tracemalloc.is_tracing():
        tracemalloc.stop()
    return {"counts": counts, "max_case_s": worst_s, "max_case_bytes": worst_bytes,
            "failures": failures[:20]}


def main(argv: list[str]) -> None:
    import resource

    dat_cases, yaml_cases, seed = (int(a) for a in argv)
    start = time.perf_counter()
    summary = {"dat": run(dat_mutations(dat_cases, seed), check_dat),
               "yaml": run(yaml_mutations(yaml_cases, seed), check_yaml)}
    summary["seconds"] = time.perf_counter() - start
    peak_kb = _PEAK_KB[0] or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    summary["peak_rss_mb"] = peak_kb / 1024
    print(json.dumps(summary))


if __name__ == "__main__":
    main(sys.argv[1:])
