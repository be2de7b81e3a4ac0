"""cost = structure: the structure of an exported ERT kernel read back from its own generated
declarations and pragmas (:func:`read_structure`), and compared with the cost model's
(:func:`structure_differences`, against :func:`hwcodesign.cost.ert_structure.kernel_structure`).

The reader knows the shape of the code hwcodesign generates and nothing more: ``typedef`` and
``constexpr`` lines, ``struct`` elements, array declarations followed by their
``BIND_STORAGE`` / ``ARRAY_PARTITION`` pragmas, ``INTERFACE`` pragmas and the top function's
signature, labelled loops with their ``PIPELINE`` / ``UNROLL`` / ``LOOP_TRIPCOUNT`` pragmas, and
the call sites of the stage functions.  It is not a C++ parser.
"""

from __future__ import annotations

import ast
import re

from ..errors import VerifyError

_TYPEDEF = re.compile(r"^typedef\s+(.+?)\s+(\w+);", re.M)
_CONSTEXPR = re.compile(r"^constexpr\s+(?:int|int64_t|uint32_t|bool)\s+(\w+)\s*=\s*([^;]+);",
                        re.M)
_STRUCT = re.compile(r"^struct\s+(\w+)\s*\{[^\n]*\n(.*?)^\};", re.M | re.S)
_DECL = re.compile(r"^\s*(?:static\s+)?(\w+)\s+(\w+)((?:\[\w+\])+);", re.M)
_PRAGMA = re.compile(r"^#pragma HLS (\w+)\s+(.*)$", re.M)
_LABEL = re.compile(r"^\s*([A-Z][A-Z0-9_]*):\s*\n\s*for \(int \w+ = 0; \w+ < ([^;]+);[^\n]*\n"
                    r"((?:#pragma HLS [^\n]*\n)*)", re.M)
_STAGES = ("load_model", "predict", "similarity", "features", "walk", "leaf_sums", "update",
           "fetch_rows", "add_rows")


def _type_bits(text: str, known: dict) -> int | None:
    text = text.replace("const ", "").strip()
    m = re.fullmatch(r"ap_u?int<(\d+)>", text)
    if m:
        return int(m.group(1))
    m = re.fullmatch(r"u?int(\d+)_t", text)
    if m:
        return int(m.group(1))
    return known.get(text)


def _evaluate(expr: str, names: dict):
    """An integer expression of the generated code (literals, names, + - * << >> / %)."""
    expr = re.sub(r"INT64_C\((\d+)\)", r"\1", expr.strip())
    expr = re.sub(r"(\d+)u\b", r"\1", expr).replace("true", "1").replace("false", "0")
    expr = re.sub(r"static_cast<int>\((\w+)\)", r"\1", expr)
    node = ast.parse(expr, mode="eval").body

    def ev(n):
        if isinstance(n, ast.Constant) and isinstance(n.value, int):
            return n.value
        if isinstance(n, ast.Name):
            return names[n.id]
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, ast.USub):
            return -ev(n.operand)
        if isinstance(n, ast.BinOp):
            a, b = ev(n.left), ev(n.right)
            ops = {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b}
            if isinstance(n.op, ast.LShift):
                return a << b
            if isinstance(n.op, ast.RShift):
                return a >> b
            if type(n.op) in ops:
                return ops[type(n.op)]
        raise KeyError(expr)
    return ev(node)


def _constants(text: str) -> dict:
    names: dict = {}
    for name, expr in _CONSTEXPR.findall(text):
        try:
            names[name] = _evaluate(expr, names)
        except (KeyError, SyntaxError):
            continue
    return names


def _structs(text: str, bits: dict, names: dict) -> dict:
    """struct name -> bits of one element (its fields at their declared widths)."""
    out = {}
    for name, body in _STRUCT.findall(text):
        total = 0
        for line in body.splitlines():
            line = line.split("//")[0].strip().rstrip(";")
            if not line:
                continue
            ctype, rest = line.split(None, 1)
            for declarator in rest.split(","):
                m = re.fullmatch(r"\s*(\w+)(?:\[(\w+)\])?\s*(?:=.*)?", declarator)
                count = 1 if m.group(2) is None else _evaluate(m.group(2), names)
                total += _type_bits(ctype, bits) * count
        out[name] = total
    return out


def _pragmas(text: str) -> dict:
    """variable -> {pragma kind: {option: value}} of BIND_STORAGE, ARRAY_PARTITION, INTERFACE."""
    out: dict = {}
    for kind, options in _PRAGMA.findall(text):
        opts = dict(o.split("=", 1) if "=" in o else (o, True) for o in options.split())
        key = opts.get("variable") or opts.get("port")
        if key and kind in ("BIND_STORAGE", "ARRAY_PARTITION", "INTERFACE", "AGGREGATE"):
            out.setdefault(key, {})[kind] = opts
    return out


def _memories(kernel: str, bits: dict, names: dict, pragmas: dict) -> list[dict]:
    mems = []
    for ctype, name, dims in _DECL.findall(kernel):
        p = pragmas.get(name, {})
        part = p.get("ARRAY_PARTITION", {})
        if "BIND_STORAGE" not in p and part.get("dim") != "0":
            continue
        sizes = [_evaluate(d, names) for d in re.findall(r"\[(\w+)\]", dims)]
        registers = part.get("dim") == "0"
        depth = 1
        for s in sizes[1:] if part.get("dim") == "1" else sizes:
            depth *= s
        mems.append({"name": name, "bits": bits[ctype], "depth": depth,
                     "banks": sizes[0] if part.get("dim") == "1" else 1,
                     "storage": "registers" if registers else p["BIND_STORAGE"]["impl"],
                     "port": "none" if registers else p["BIND_STORAGE"]["type"]})
    return mems


def _ports(kernel: str, top: str, bits: dict, pragmas: dict) -> list[dict]:
    sig = re.search(rf"^void {top}\(([^)]*)\)", kernel, re.M)
    if sig is None:
        raise VerifyError(f"the kernel has no top function {top}()")
    types = {}
    for param in sig.group(1).split(","):
        m = re.fullmatch(r"\s*(?:const\s+)?([\w:]+)\s*(\*?)\s*(\w+)\s*", param)
        types[m.group(3)] = bits.get(m.group(1).split("::")[-1], 32)
    ports = []
    for name, p in pragmas.items():
        opts = p.get("INTERFACE")
        if not opts:
            continue
        interface = next(k for k in opts if k in ("m_axi", "s_axilite"))
        ports.append({"name": name, "interface": interface, "bits": types.get(name, 32),
                      "bundle": opts.get("bundle", "control"),
                      "burst": int(opts["max_read_burst_length"])
                      if "max_read_burst_length" in opts else None,
                      "outstanding": int(opts["num_read_outstanding"])
                      if "num_read_outstanding" in opts else None,
                      "latency": int(opts["latency"]) if "latency" in opts else None})
    return ports


def _loops(kernel: str, names: dict) -> list[dict]:
    loops = []
    for label, bound, pragma_text in _LABEL.findall(kernel):
        opts = {}
        for kind, options in _PRAGMA.findall(pragma_text):
            opts[kind] = dict(o.split("=", 1) if "=" in o else (o, True)
                              for o in options.split())
        trips = opts.get("LOOP_TRIPCOUNT", {}).get("max")
        trips = int(trips) if trips is not None else _evaluate(bound, names)
        pipe = opts.get("PIPELINE")
        if pipe is not None and "off" not in pipe:
            loops.append({"label": label, "trips": trips, "schedule": "pipeline",
                          "ii": int(pipe["II"])})
        elif "UNROLL" in opts:
            loops.append({"label": label, "trips": trips, "schedule": "unroll", "ii": None})
        else:
            loops.append({"label": label, "trips": trips, "schedule": "off", "ii": None})
    return loops


def _source_text(path) -> str:
    """A kernel source as text: bytes that are not UTF-8 are replaced (they are parsed, not
    compiled, here), a missing file is a VerifyError."""
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise VerifyError(f"{path}: cannot read the kernel source ({exc.strerror})") from None


def read_structure(project_dir) -> dict:
    """The kernel structure an exported project declares: ``types`` and ``datapath`` (declared
    bits of every typedef), ``capacity`` (its constexpr sizes), ``memories``, ``ports``,
    ``loops`` and ``instances`` (call sites of each stage function), as plain dicts."""
    from .project_record import read_record

    root, config = read_record(project_dir, "ert_hls", "an ERT HLS project")  # bounded, checked
    top = config["identifier"]
    header = _source_text(root / "firmware" / f"{top}.h")
    kernel = _source_text(root / "firmware" / f"{top}.cpp")
    names = _constants(header)
    typedefs = {name: _type_bits(text, {}) for text, name in _TYPEDEF.findall(header)}
    bits = dict(typedefs, uint8_t=8, uint64_t=64, int32_t=32)
    bits.update(_structs(header, bits, names))
    pragmas = _pragmas(kernel)
    calls = {f: len(re.findall(rf"(?<![\w:]){f}\(", kernel))
             - len(re.findall(rf"^static void {f}\(", kernel, re.M)) for f in _STAGES}
    return {"typedefs": typedefs, "capacity": names, "memories": _memories(kernel, bits, names,
                                                                            pragmas),
            "ports": _ports(kernel, top, bits, pragmas), "loops": _loops(kernel, names),
            "instances": {f: n for f, n in calls.items() if n}}


def structure_differences(estimated, read: dict) -> list[str]:
    """Where the cost model's :class:`~hwcodesign.cost.ert_structure.KernelStructure` and a
    structure :func:`read_structure` read differ, one line each (empty: cost = structure)."""
    est = estimated.to_dict()
    out = []
    for key, value in est["capacity"].items():
        if read["capacity"].get(key) != value:
            out.append(f"capacity {key}: estimated {value}, emitted {read['capacity'].get(key)}")
    for group in ("types", "datapath"):
        for key, value in est[group].items():
            got = 8 if key == "uint8_t" else read["typedefs"].get(key)
            if got != value:
                out.append(f"type {key}: estimated {value} bits, emitted {got}")
    for group, key in (("memories", "name"), ("ports", "name"), ("loops", "label")):
        mine = {item[key]: item for item in est[group]}
        theirs = {item[key]: item for item in read[group]}
        for name in sorted(set(mine) | set(theirs)):
            a, b = mine.get(name), theirs.get(name)
            if a is not None:
                a = {k: v for k, v in a.items() if k != "model"}
            if a != b:
                out.append(f"{group[:-1] if group != 'memories' else 'memory'} {name}: "
                           f"estimated {a}, emitted {b}")
    if est["instances"] != read["instances"]:
        out.append(f"instances: estimated {est['instances']}, emitted {read['instances']}")
    return out
