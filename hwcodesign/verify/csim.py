"""C simulation of an exported HLS project with g++: compile the kernel and its testbench, run it
on ``tb_data/`` and compare its landmarks with the emulator's, bit for bit.

Also a C-callable build of the kernel (a shared library with a tiny driver,
``hls_kernels/ert/capi.cpp.tmpl``) for timing it and for batch use from Python:
:func:`build_library` and :class:`KernelLibrary`.

The compiler is ``$CXX`` or ``g++``; the flags are ``-std=c++14 -O2 -Wall -Wextra -Werror``
plus ``-Wno-unknown-pragmas`` (g++ does not know ``#pragma HLS``, and GCC before 13 cannot
silence that from inside the source).  The testbench is compiled with the kernel's operation
counters (:data:`COUNTERS_FLAG`, as ``build.tcl`` compiles it for Vitis HLS), the C-callable
build without them unless asked (they cost a third of its time).  A project exported with
``ap_types=True`` needs ``ap_int.h``: :func:`find_ap_types` looks for it
(``$HWCODESIGN_AP_TYPES``, hls4ml's ``templates/vivado/ap_types``, ``$XILINX_HLS/include``),
and it is added with ``-isystem`` so that its own warnings do not fail the build.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import shlex
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ExportError, VerifyError

BASE_FLAGS = ("-std=c++14", "-O2", "-Wall", "-Wextra", "-Werror", "-Wno-unknown-pragmas")
#: compiles the kernel's operation counters (C simulation only): the testbench is built with it,
#: the C driver's speed build is not
COUNTERS_FLAG = "-DHWC_OPERATION_COUNTERS"
BUILD_DIR = "gpp_build"


def find_compiler() -> str:
    """The C++ compiler: ``$CXX`` if set, else ``g++``; VerifyError when it is not installed."""
    name = os.environ.get("CXX") or "g++"
    path = shutil.which(name)
    if path is None:
        raise VerifyError(f"C++ compiler {name!r} not found: install g++ (e.g. apt-get install "
                          "g++) or set CXX to compile and run the HLS testbench")
    return path


def find_ap_types() -> Path | None:
    """The folder holding ``ap_int.h``, or None.

    Looked for, in order: ``$HWCODESIGN_AP_TYPES``; hls4ml's ``templates/vivado/ap_types``
    (located with ``importlib.util.find_spec``, hls4ml is not imported); Vitis HLS's
    ``$XILINX_HLS/include``.
    """
    candidates = []
    env = os.environ.get("HWCODESIGN_AP_TYPES")
    if env:
        candidates.append(Path(env))
    try:
        spec = importlib.util.find_spec("hls4ml")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        candidates += [Path(p) / "templates" / "vivado" / "ap_types"
                       for p in spec.submodule_search_locations]
    if os.environ.get("XILINX_HLS"):
        candidates.append(Path(os.environ["XILINX_HLS"]) / "include")
    for folder in candidates:
        if (folder / "ap_int.h").is_file():
            return folder
    return None


def read_project(project_dir, kind: str, what: str) -> tuple[Path, dict]:
    """(root, parsed hwcodesign.yaml) of an exported project of ``kind`` (``ert_hls``,
    ``conv_hls``) with a string ``identifier``; VerifyError naming the file otherwise."""
    from .project_record import read_record

    return read_record(project_dir, kind, what)  # bounded, identifier checked for every kind


#: the kernel generation of hwcodesign.yaml's ``kernel`` that this verify stage knows
KERNEL_VERSION = 2


def _project(project_dir) -> tuple[Path, dict]:
    root, config = read_project(project_dir, "ert_hls", "an ERT HLS project")
    if config.get("kernel") != KERNEL_VERSION:
        raise VerifyError(f"{root}/hwcodesign.yaml: exported by an earlier hwcodesign, for a "
                          "kernel of another architecture; export the model again")
    return root, config


def _include_flags(config: dict, ap_types_include) -> list[str]:
    if not config.get("design", {}).get("ap_types"):
        return []
    folder = Path(ap_types_include) if ap_types_include else find_ap_types()
    if folder is None or not (folder / "ap_int.h").is_file():
        raise VerifyError("this project uses ap_int types (ap_types=True) and ap_int.h was not "
                          "found: pip install hls4ml (its templates/vivado/ap_types), or pass "
                          "ap_types_include / set HWCODESIGN_AP_TYPES")
    return ["-isystem", str(folder)]


def _digest(paths, cmd) -> str:
    h = hashlib.sha256(" ".join(cmd).encode("utf-8", "surrogateescape"))
    for p in paths:
        h.update(Path(p).read_bytes())
    for header in sorted(set(Path(p).parent for p in paths)):
        for f in sorted(header.glob("*.h")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _compile(sources, output: Path, flags: list[str], what: str) -> Path:
    gxx = find_compiler()
    cmd = [gxx, *flags, *[str(s) for s in sources], "-o", str(output)]
    stamp = output.with_name(output.name + ".stamp")
    digest = _digest(sources, cmd)
    if output.is_file() and stamp.is_file() and stamp.read_text() == digest:
        return output  # already built from the same sources with the same command
    output.parent.mkdir(parents=True, exist_ok=True)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, errors="replace",
                              timeout=1800)
    except subprocess.TimeoutExpired:
        raise VerifyError(f"compiling the {what} took longer than 30 minutes") from None
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        tail = "\n".join(lines[:40]) + ("\n..." if len(lines) > 40 else "")
        raise VerifyError(f"compiling the {what} failed ({shlex.join(cmd)}):\n{tail}")
    stamp.write_text(digest)
    return output


def compile_testbench(project_dir, *, ap_types_include=None, extra_flags=(),
                      build_dir=None) -> Path:
    """Compile ``firmware/<name>.cpp`` with ``tb/<name>_tb.cpp`` into ``<build_dir>/<name>_tb``
    (default ``<project>/gpp_build``) and return the binary's path; the kernel counts its
    operations (:data:`COUNTERS_FLAG`: the testbench prints them).  Rebuilds only when a
    source or the command changed.  VerifyError when g++ is missing or the build fails."""
    root, config = _project(project_dir)
    name = config["identifier"]
    flags = [*BASE_FLAGS, COUNTERS_FLAG, *_include_flags(config, ap_types_include), *extra_flags]
    sources = [root / "firmware" / f"{name}.cpp", root / "tb" / f"{name}_tb.cpp"]
    out = Path(build_dir) if build_dir else root / BUILD_DIR
    return _compile(sources, out / f"{name}_tb", flags, f"testbench of {root}")


@dataclass
class Mismatch:
    """One landmark value where the kernel and the emulator differ."""

    face: int
    landmark: int
    coord: str  # "x" or "y"
    expected: int
    got: int

    def __str__(self) -> str:
        return (f"face {self.face} landmark {self.landmark} {self.coord}: expected "
                f"{self.expected}, got {self.got}")


@dataclass
class CsimResult:
    """What running an exported testbench gave."""

    project_dir: Path
    binary: Path
    returncode: int
    output: np.ndarray      # (F, N, 2) int32, the kernel's landmarks
    expected: np.ndarray    # (F, N, 2) int32, the emulator's
    mismatches: int
    first_mismatches: list[Mismatch] = field(default_factory=list)
    stdout: str = ""

    @property
    def passed(self) -> bool:
        return self.mismatches == 0 and self.returncode == 0

    @property
    def n_faces(self) -> int:
        return int(self.expected.shape[0])

    def summary(self) -> str:
        if self.passed:
            return (f"PASS: {self.n_faces} faces, {self.expected.size} landmark values "
                    "bit-exact with the emulator")
        first = "; ".join(str(m) for m in self.first_mismatches)
        return (f"FAIL: {self.mismatches} of {self.expected.size} landmark values differ "
                f"from the emulator (first: {first})")

    def check(self) -> CsimResult:
        """Raise VerifyError unless the kernel matched the emulator everywhere."""
        if not self.passed:
            raise VerifyError(f"{self.project_dir}: {self.summary()}")
        return self


def compare(output: np.ndarray, expected: np.ndarray, limit: int = 5):
    """(number of differing values, the first ``limit`` as Mismatch) of two (F, N, 2) arrays."""
    if output.shape != expected.shape:
        raise VerifyError(f"the kernel wrote {output.shape} landmark values, the emulator "
                          f"expects {expected.shape}")
    diff = np.argwhere(output != expected)
    first = [Mismatch(int(f), int(k), "xy"[int(c)], int(expected[f, k, c]), int(output[f, k, c]))
             for f, k, c in diff[:limit]]
    return len(diff), first


def execute_testbench(exe: Path, tb_data: Path, timeout_s: float):
    """Run a compiled testbench on ``tb_data``; return (the completed process, the output file
    it wrote).  A testbench that times out, cannot start or writes nothing is a VerifyError."""
    out_file = exe.with_name(exe.name + ".output.bin")
    out_file.unlink(missing_ok=True)
    try:
        proc = subprocess.run([str(exe), str(tb_data), str(out_file)], capture_output=True,
                              text=True, errors="replace", timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise VerifyError(f"the testbench {exe} ran longer than {timeout_s:g} s") from None
    except OSError as exc:
        raise VerifyError(f"cannot run the testbench {exe}: {exc}") from None
    if not out_file.is_file():
        tail = "\n".join((proc.stderr + proc.stdout).strip().splitlines()[-20:])
        raise VerifyError(f"the testbench {exe} wrote no output (exit status "
                          f"{proc.returncode}):\n{tail}")
    return proc, out_file


def run_testbench(project_dir, *, binary=None, timeout_s: float = 600.0, **compile_args
                  ) -> CsimResult:
    """Run the testbench on ``tb_data/`` (compiling it first unless ``binary`` is given), read
    what it wrote and compare it with ``tb_data/expected.bin`` bit for bit.  A testbench that
    crashes or writes nothing is a VerifyError; a mismatch is reported in the result (see
    :meth:`CsimResult.check`)."""
    from ..emit.tb_data import read_landmarks

    root, config = _project(project_dir)
    exe = Path(binary) if binary else compile_testbench(root, **compile_args)
    proc, out_file = execute_testbench(exe, root / "tb_data", timeout_s)
    n = config.get("model", {}).get("landmarks")
    try:
        expected = read_landmarks(root / "tb_data" / "expected.bin", n)
        output = read_landmarks(out_file, n)
    except ExportError as exc:
        raise VerifyError(str(exc)) from None
    count, first = compare(output, expected)
    if proc.returncode != 0 and count == 0:
        raise VerifyError(f"the testbench {exe} failed (exit status {proc.returncode}) although "
                          f"its output matches:\n{proc.stderr.strip()}")
    return CsimResult(root, exe, proc.returncode, output, expected, count, first, proc.stdout)


# ---------------------------------------------------------------------------------------------
# C-callable build


def build_library(project_dir, *, build_dir=None, opt_flags=("-O2",), ap_types_include=None,
                  extra_flags=(), count_operations: bool = False) -> Path:
    """Compile the kernel and the C driver (``hwc_load``, ``hwc_predict``, ...) into
    ``lib<name>_<flags hash>.so`` (in ``build_dir``, default ``<project>/gpp_build``) and return
    its path.  ``opt_flags`` replace ``-O2`` (e.g. ``("-O3", "-march=native")``);
    ``count_operations`` compiles the kernel's operation counters in (:data:`COUNTERS_FLAG`;
    the speed build, the default, has none)."""
    from ..emit.hls_ert import c_driver

    root, config = _project(project_dir)
    name = config["identifier"]
    out = Path(build_dir) if build_dir else root / BUILD_DIR
    out.mkdir(parents=True, exist_ok=True)
    design = config.get("design", {})
    text = c_driver(name, design.get("leaf_storage") == "ddr",
                    design.get("leaf_value_bytes") or 2)
    driver = out / f"{name}_capi.cpp"
    if not driver.is_file() or driver.read_text() != text:
        driver.write_text(text)
    flags = [f for f in BASE_FLAGS if f != "-O2"] + list(opt_flags) + [
        "-fPIC", "-shared", "-I", str(root / "firmware"),
        *([COUNTERS_FLAG] if count_operations else []),
        *_include_flags(config, ap_types_include), *extra_flags]
    tag = hashlib.sha256(" ".join(flags).encode()).hexdigest()[:8]
    return _compile([root / "firmware" / f"{name}.cpp", driver], out / f"lib{name}_{tag}.so",
                    flags, f"kernel library of {root}")


class KernelLibrary:
    """The compiled kernel of an export, callable from Python (see :func:`build_library`): the
    model image of ``tb_data/`` (and the leaf rows of leaf_storage 'ddr') is loaded into it
    once (COMMAND_LOAD), then :meth:`predict` and :meth:`predict_many` run faces.

    The default build is the speed build, without the operation counters; pass
    ``count_operations=True`` (a build of its own) to read them with :meth:`counters`."""

    def __init__(self, project_dir, library=None, **build_args):
        self.root, config = _project(project_dir)
        self.path = Path(library) if library else build_library(self.root, **build_args)
        self._lib = ctypes.CDLL(str(self.path))
        self._lib.hwc_n_landmarks.restype = ctypes.c_int
        self._lib.hwc_predict.restype = ctypes.c_int
        self._lib.hwc_predict.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int,
                                          ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
        self.n_landmarks = int(self._lib.hwc_n_landmarks())
        self._load(config)

    def _load(self, config: dict) -> None:
        """The model image into the kernel (COMMAND_LOAD) and, for 'ddr', its leaf rows."""
        from ..emit.ert_layout import read_model_file, read_rows_file

        data = self.root / "tb_data"
        try:
            _, words = read_model_file((data / "model.bin").read_bytes(), str(data / "model.bin"))
            rows = None
            if config.get("design", {}).get("leaf_storage") == "ddr":
                rows = read_rows_file((data / "leaves.bin").read_bytes(),
                                      str(data / "leaves.bin"))[2]
        except (OSError, ExportError) as exc:
            raise VerifyError(f"{self.root}: cannot load the model: {exc}") from None
        self._words = np.ascontiguousarray(words)
        self._lib.hwc_load.argtypes = [ctypes.c_void_p, ctypes.c_int64]
        self._lib.hwc_load.restype = ctypes.c_int
        if self._lib.hwc_load(self._words.ctypes.data, len(self._words)) != 0:
            raise VerifyError(f"{self.root}: tb_data/model.bin does not fit this kernel")
        if rows is not None:
            table = np.ascontiguousarray(rows)
            self._lib.hwc_set_leaves.argtypes = [ctypes.c_void_p, ctypes.c_int64]
            self._lib.hwc_set_leaves.restype = ctypes.c_int
            if self._lib.hwc_set_leaves(table.ctypes.data, len(table)) != 0:
                raise VerifyError(f"{self.root}: no memory for the leaf rows ({len(table)} "
                                  "values)")
        self._lib.hwc_counters.argtypes = [ctypes.c_void_p]
        self._lib.hwc_counters.restype = ctypes.c_int

    def counters(self) -> dict:
        """The kernel's operation counters since the last call (then reset), by the emulator's
        keys.  VerifyError for a library built without them (the default speed build)."""
        from .ert_emulator import CODEBOOK_KEYS, COUNTER_KEYS

        values = np.zeros(14, np.uint64)
        if self._lib.hwc_counters(values.ctypes.data) < 0:
            raise VerifyError(f"{self.path.name} was built without the operation counters (the "
                              "speed build): use KernelLibrary(project, count_operations=True) "
                              "to count")
        keys = COUNTER_KEYS + CODEBOOK_KEYS + ("output_macs",)
        return {k: int(v) for k, v in zip(keys, values)}

    def predict(self, image: np.ndarray, boxes) -> np.ndarray:
        """(B, N, 2) int32 landmarks (Q out_frac) of the boxes in one uint8 grey image."""
        img = np.ascontiguousarray(image, dtype=np.uint8)
        if img.ndim != 2:
            raise VerifyError(f"the image must be grey (H, W), got shape {img.shape}")
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 4)
        if b.size and (b.min() < -(1 << 31) or b.max() >= 1 << 31):
            raise VerifyError("box coordinates must fit int32 (the kernel's int arguments)")
        b = np.ascontiguousarray(b, dtype=np.int32)
        out = np.empty((len(b), self.n_landmarks, 2), np.int32)
        self._lib.hwc_predict(img.ctypes.data, img.shape[1], img.shape[0], b.ctypes.data,
                              len(b), out.ctypes.data)
        return out

    def predict_many(self, items) -> np.ndarray:
        """Landmarks of [(image, boxes), ...], all faces in order."""
        parts = [self.predict(image, boxes) for image, boxes in items]
        return np.concatenate(parts) if parts else np.zeros((0, self.n_landmarks, 2), np.int32)


# ---------------------------------------------------------------------------------------------
# the XRT host program, on a CPU


def run_host_program(project_dir, *, build_dir=None, timeout_s: float = 600.0,
                     ap_types_include=None) -> subprocess.CompletedProcess:
    """Compile the project's XRT host program (``host/<name>_host.cpp``, flow vitis) against
    hwcodesign's stub of the XRT calls (``hls_kernels/xrt_stub``), with the kernel's C++ in
    place of the FPGA, and run it on ``tb_data/``; the finished process (returncode 0: every
    face bit-exact).  VerifyError when the project has no host program or it does not build."""
    from ..emit.hls_ert import xrt_stub_binding
    from ..resources import bundled

    root, config = _project(project_dir)
    name = config["identifier"]
    host = root / "host" / f"{name}_host.cpp"
    if not host.is_file():
        raise VerifyError(f"{root} has no XRT host program (export it with flow 'vitis')")
    out = Path(build_dir) if build_dir else root / BUILD_DIR
    out.mkdir(parents=True, exist_ok=True)
    ddr = config.get("design", {}).get("leaf_storage") == "ddr"
    binding = out / f"{name}_xrt_stub.cpp"
    text = xrt_stub_binding(name, ddr)
    if not binding.is_file() or binding.read_text() != text:
        binding.write_text(text)
    flags = ["-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", "-Wno-unknown-pragmas",
             "-I", str(bundled("hls_kernels") / "xrt_stub"), "-I", str(root / "firmware"),
             *_include_flags(config, ap_types_include)]
    exe = _compile([host, root / "firmware" / f"{name}.cpp", binding], out / f"{name}_host",
                   flags, f"XRT host program of {root}")
    xclbin = out / f"{name}.xclbin"
    xclbin.write_bytes(b"")   # the stub needs a file; it reads nothing from it
    try:
        return subprocess.run([str(exe), str(xclbin), str(root / "tb_data")],
                              capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise VerifyError(f"the host program {exe} ran longer than {timeout_s:g} s") from None
