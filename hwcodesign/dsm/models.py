"""What ``--model`` names, as one :class:`LandmarkModel`: dlib's trained ``dlib-68``, a dlib
``.dat`` file, an exported ERT HLS project folder (``hwcodesign export hls``), an ERT ONNX file
(``hwcodesign export onnx``), or models in memory (a study's trial, which the CLI resolves
through ``explore``: this stage does not import it).

Each carries a SHA-256 of what it was read from (the ``.dat`` bytes, the ONNX bytes, the
project's ``hwcodesign.yaml``, model data header and DDR leaf table, or the dlib serialization
of an in-memory model), recorded in the session header.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError, ModelFormatError

KINDS = ("dat", "project", "onnx", "memory")


@dataclass
class LandmarkModel:
    """A landmark model in one of its forms (:data:`KINDS`).

    ``ert``: the float model (None for a project or an ONNX file); ``fixed``: a quantized
    form when the source fixes one (a study trial); ``path``: the file or folder read;
    ``project``: a project's parsed ``hwcodesign.yaml``.
    """

    name: str
    kind: str
    sha256: str
    path: Path | None = None
    ert: object = None
    fixed: object = None
    project: dict = field(default_factory=dict)
    onnx_kind: str | None = None
    onnx_landmarks: int = 0

    @property
    def n_landmarks(self) -> int:
        """Landmarks the model predicts."""
        if self.ert is not None:
            return self.ert.n_landmarks
        if self.fixed is not None:
            return self.fixed.n_landmarks
        if self.kind == "project":
            return int(self.project.get("model", {}).get("landmarks", 0))
        return self.onnx_landmarks

    def describe(self) -> dict:
        """The model for the session header."""
        return {"name": self.name, "kind": self.kind, "sha256": self.sha256,
                "path": None if self.path is None else os.fspath(self.path),
                "landmarks": self.n_landmarks}


def _sha256(*chunks: bytes) -> str:
    h = hashlib.sha256()
    for c in chunks:
        h.update(c)
    return h.hexdigest()


def _project(path: Path) -> LandmarkModel:
    from ..verify.csim import read_project

    root, config = read_project(path, "ert_hls", "an ERT HLS project")
    ident = config["identifier"]
    parts = [root / "hwcodesign.yaml", root / "firmware" / f"{ident}_data.h",
             root / "tb_data" / "leaves.bin"]
    digest = _sha256(*[p.read_bytes() for p in parts if p.is_file()])
    return LandmarkModel(str(path), "project", digest, path=root, project=config)


def _onnx(path: Path) -> LandmarkModel:
    try:
        import onnx
    except ImportError:
        raise ConfigError("ONNX models need onnx and onnxruntime: pip install "
                          "'hwcodesign[onnx]'") from None
    data = path.read_bytes()
    try:
        proto = onnx.load_model_from_string(data)
    except Exception as exc:  # protobuf raises its own DecodeError types
        raise ModelFormatError(f"{path}: not a readable ONNX file ({type(exc).__name__})") \
            from None
    meta = {p.key: p.value for p in proto.metadata_props}
    kind = meta.get("hwcodesign.kind")
    if kind not in ("ert-float", "ert-fixed"):
        raise ModelFormatError(f"{path}: not an ERT ONNX graph written by hwcodesign export "
                               f"onnx (its hwcodesign.kind is {kind!r})")
    return LandmarkModel(str(path), "onnx", _sha256(data), path=path, onnx_kind=kind,
                         project={"out_frac": int(meta.get("out_frac", 0))},
                         onnx_landmarks=int(meta.get("landmarks", 0)))


def load_model(spec: str | os.PathLike) -> LandmarkModel:
    """The model ``spec`` names (module notes); ConfigError when it names nothing readable,
    ModelFormatError for a file that is not a model."""
    from ..ert import load_dat
    from ..resources import DLIB_MODELS, resolve_model

    text = os.fspath(spec)
    path = Path(text)
    if text not in DLIB_MODELS and path.is_dir():
        if not (path / "hwcodesign.yaml").is_file():
            raise ConfigError(f"{path} is a folder but not an exported HLS project (no "
                              "hwcodesign.yaml); give a .dat, dlib-68, a project or an .onnx")
        return _project(path)
    if text not in DLIB_MODELS and path.suffix.lower() == ".onnx":
        if not path.is_file():
            raise ConfigError(f"ONNX model {path} not found")
        return _onnx(path)
    file = resolve_model(text)
    data = file.read_bytes()
    return LandmarkModel(text, "dat", _sha256(data), path=file, ert=load_dat(file))


def model_from_memory(name: str, ert, fixed=None) -> LandmarkModel:
    """A model held in memory (a study's trial): its float ERT and optionally the fixed-point
    form that goes with it."""
    from ..ert import encode_dat

    return LandmarkModel(name, "memory", _sha256(encode_dat(ert)), ert=ert, fixed=fixed)
