"""Landmark backends, one interface: ``predict(gray, box) -> (N, 2) float64`` image pixels for one
face box (dlib's inclusive left, top, right, bottom) of a uint8 grey frame.

- ``float``: our float predictor (:class:`~hwcodesign.ert.ShapePredictor`, dlib's arithmetic);
- ``fixed``: the bit-exact emulator of the fixed-point kernel for a QuantSpec
  (:func:`~hwcodesign.verify.ert_emulator.emulate`);
- ``kernel``: the compiled HLS kernel of an exported project, through its C driver
  (:class:`~hwcodesign.verify.csim.KernelLibrary`); a model that is not a project is exported
  first (default design, ZCU104 target) into the backend's work folder;
- ``onnx`` / ``onnx-fixed``: onnxruntime on the float or the fixed-point ERT graph (an ``.onnx``
  model as it is, else the model exported into the work folder);
- ``dlib``: ``dlib.shape_predictor``, the reference (needs dlib).

Landmarks are sub-pixel: the fixed-point forms return integers in Q ``out_frac``, divided here
by 2^out_frac.  The one exception is ``dlib``, whose Python API returns only the rounded
points; it is the deliverable's pipeline as it is.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .models import LandmarkModel

BACKENDS = ("float", "fixed", "kernel", "onnx", "onnx-fixed", "dlib")


class LandmarkBackend:
    """One way of computing landmarks; see the module notes."""

    name = ""
    integer = False  # True where the landmarks are rounded to whole pixels (dlib)

    def __init__(self, model: LandmarkModel, spec=None):
        self.model, self.spec = model, spec

    def predict(self, gray: np.ndarray, box) -> np.ndarray:
        """(N, 2) float64 landmarks of the face ``box`` in ``gray``."""
        raise NotImplementedError

    def describe(self) -> dict:
        """The backend for the session header: name, model and quantization."""
        return {"backend": self.name, "model": self.model.describe(),
                "quant_spec": None if self.spec is None else self.spec.to_dict(),
                "integer_landmarks": self.integer}


def _box(box) -> np.ndarray:
    return np.asarray(box, dtype=np.int64).reshape(1, 4)


def _need_ert(model: LandmarkModel, backend: str):
    if model.ert is None:
        form = "an exported HLS project" if model.kind == "project" else "an ONNX file"
        use = "kernel" if model.kind == "project" else (
            "onnx-fixed" if model.onnx_kind == "ert-fixed" else "onnx")
        raise ConfigError(f"backend {backend!r} needs the float model (a .dat, dlib-68 or a "
                          f"study trial); {model.name} is {form}: use --backend {use}")
    return model.ert


def _fixed(model: LandmarkModel, spec):
    from ..quantize import QuantSpec, quantize_ert

    if spec is None and model.fixed is not None:
        return model.fixed
    return quantize_ert(_need_ert(model, "fixed"), spec or QuantSpec())


class FloatBackend(LandmarkBackend):
    """Our float predictor: dlib's arithmetic, float landmarks (rounded, dlib's integers)."""

    name = "float"

    def __init__(self, model: LandmarkModel, spec=None):
        from ..ert import ShapePredictor

        super().__init__(model, None)
        self._predictor = ShapePredictor(_need_ert(model, self.name))

    def predict(self, gray, box):
        return self._predictor.predict(gray, _box(box))[0]


class FixedBackend(LandmarkBackend):
    """The bit-exact emulator of the fixed-point kernel: the model quantized to ``spec`` (or
    the fixed form the model carries), landmarks Q out_frac / 2^out_frac."""

    name = "fixed"

    def __init__(self, model: LandmarkModel, spec=None):
        fixed = _fixed(model, spec)
        super().__init__(model, fixed.spec)
        self._fixed, self._scale = fixed, 1.0 / (1 << fixed.spec.out_frac)

    def predict(self, gray, box):
        from ..verify.ert_emulator import emulate

        return emulate(self._fixed, gray, _box(box))[0].astype(np.float64) * self._scale


class KernelBackend(LandmarkBackend):
    """The compiled HLS kernel of a project through its C driver (a non-project model is
    exported into ``work_dir`` first); the same integers as the emulator."""

    name = "kernel"

    def __init__(self, model: LandmarkModel, spec=None, work_dir=None):
        from ..quantize import QuantSpec
        from ..verify.csim import KernelLibrary

        if model.kind == "project":
            if spec is not None:
                raise ConfigError("--quant does not apply to an exported project (its spec is "
                                  "fixed in its hwcodesign.yaml)")
            root = model.path
            spec = QuantSpec.from_mapping(model.project.get("quant_spec"),
                                          f"{root}/hwcodesign.yaml quant_spec")
        else:
            fixed = _fixed(model, spec)
            spec = fixed.spec
            root = export_kernel_project(fixed, _work_dir(work_dir, self.name) / "project")
        super().__init__(model, spec)
        self.project_dir = Path(root)
        self._lib = KernelLibrary(self.project_dir)
        self._scale = 1.0 / (1 << spec.out_frac)

    def predict(self, gray, box):
        return self._lib.predict(gray, _box(box))[0].astype(np.float64) * self._scale

    def describe(self) -> dict:
        return {**super().describe(), "project": os.fspath(self.project_dir)}


def export_kernel_project(fixed, out_dir) -> Path:
    """Export ``fixed`` as an HLS project (default design; ZCU104, where the 68-point model's
    leaves go to DDR) into ``out_dir`` for the kernel backend; returns its path."""
    from ..cost import HLSDesign, load_target
    from ..pipeline import export_verified

    path, _ = export_verified(fixed, out_dir, target=load_target("zcu104"), design=HLSDesign(),
                              name="dsm_kernel")
    return Path(path)


class OnnxBackend(LandmarkBackend):
    """onnxruntime (CPU, one thread) on the float ERT graph: an ``.onnx`` of that kind, or the
    model exported into ``work_dir``."""

    name = "onnx"
    fixed_graph = False

    def __init__(self, model: LandmarkModel, spec=None, work_dir=None):
        try:
            import onnxruntime as ort
        except ImportError:
            raise ConfigError("the onnx backends need onnxruntime: pip install "
                              "'hwcodesign[onnx]'") from None
        want = "ert-fixed" if self.fixed_graph else "ert-float"
        if model.kind == "onnx":
            if model.onnx_kind != want:
                other = "onnx" if model.onnx_kind == "ert-float" else "onnx-fixed"
                raise ConfigError(f"{model.name} is an {model.onnx_kind} graph: use --backend "
                                  f"{other}")
            if spec is not None:
                raise ConfigError("--quant does not apply to an ONNX file (its spec is fixed "
                                  "in the graph)")
            path, out_frac = model.path, int(model.project.get("out_frac", 0))
        else:
            from ..emit.onnx_ert import export_ert_onnx

            source = _fixed(model, spec) if self.fixed_graph else _need_ert(model, self.name)
            spec = source.spec if self.fixed_graph else None
            out_frac = spec.out_frac if spec is not None else 0
            path = export_ert_onnx(source, _work_dir(work_dir, self.name) / f"{self.name}.onnx")
        super().__init__(model, spec)
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        self.path = Path(path)
        self._session = ort.InferenceSession(os.fspath(path), options,
                                             providers=["CPUExecutionProvider"])
        self._scale = 1.0 / (1 << out_frac) if self.fixed_graph else 1.0

    def predict(self, gray, box):
        out = self._session.run(None, {"image": np.ascontiguousarray(gray, dtype=np.uint8),
                                       "boxes": _box(box)})[0]
        return out[0].astype(np.float64) * self._scale

    def describe(self) -> dict:
        return {**super().describe(), "onnx": os.fspath(self.path)}


class OnnxFixedBackend(OnnxBackend):
    """onnxruntime on the fixed-point ERT graph (the emulator's integers)."""

    name = "onnx-fixed"
    fixed_graph = True


class DlibBackend(LandmarkBackend):
    """``dlib.shape_predictor`` itself, the reference: whole-pixel landmarks (its Python API
    rounds them)."""

    name = "dlib"
    integer = True

    def __init__(self, model: LandmarkModel, spec=None, work_dir=None):
        try:
            import dlib
        except ImportError:
            raise ConfigError("the dlib backend needs dlib: pip install dlib-bin") from None
        if spec is not None:
            raise ConfigError("--quant applies to the fixed-point backends (fixed, kernel, "
                              "onnx-fixed), not to dlib")
        if model.kind == "dat":
            path = model.path
        else:
            from ..ert import save_dat

            path = _work_dir(work_dir, self.name) / "model.dat"
            save_dat(_need_ert(model, self.name), path)
        super().__init__(model, None)
        self._dlib = dlib
        self._sp = dlib.shape_predictor(os.fspath(path))

    def predict(self, gray, box):
        left, top, right, bottom = (int(v) for v in np.asarray(box).reshape(4))
        det = self._sp(gray, self._dlib.rectangle(left, top, right, bottom))
        return np.array([(p.x, p.y) for p in det.parts()], dtype=np.float64)


def _work_dir(work_dir, backend: str) -> Path:
    if work_dir is None:
        raise ConfigError(f"backend {backend!r} needs a work folder for the files it exports")
    path = Path(work_dir) / backend
    path.mkdir(parents=True, exist_ok=True)
    return path


_CLASSES = {"float": FloatBackend, "fixed": FixedBackend, "kernel": KernelBackend,
            "onnx": OnnxBackend, "onnx-fixed": OnnxFixedBackend, "dlib": DlibBackend}


def default_backend(model: LandmarkModel) -> str:
    """The backend a model runs on when none is named: ``kernel`` for a project, the graph's
    own for an ONNX file, else ``float``."""
    if model.kind == "project":
        return "kernel"
    if model.kind == "onnx":
        return "onnx-fixed" if model.onnx_kind == "ert-fixed" else "onnx"
    return "float"


def make_backend(name: str | None, model: LandmarkModel, *, spec=None,
                 work_dir: str | os.PathLike | None = None) -> LandmarkBackend:
    """The backend ``name`` (one of :data:`BACKENDS`; None: :func:`default_backend`) for
    ``model``; ``spec`` a QuantSpec for the fixed-point forms; ``work_dir`` where exported
    projects, ONNX files or ``.dat`` copies go."""
    name = name or default_backend(model)
    if name not in _CLASSES:
        raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {name!r}")
    if spec is not None and name in ("float",):
        raise ConfigError("--quant applies to the fixed-point backends (fixed, kernel, "
                          "onnx-fixed), not to float")
    cls = _CLASSES[name]
    if name in ("float", "fixed"):
        return cls(model, spec)
    return cls(model, spec, work_dir=work_dir)
