"""What a model argument names, read from the thing itself rather than from its file suffix:
an ERT model (dlib's ``.dat`` serialization, or ``dlib-68`` / ``dlib-5``), a stage-wise
checkpoint of a compressed CNN (a ``torch.save`` zip archive, or the folder holding
``checkpoint.pt``), or a CNN of the zoo (``squeezedet``, ``mtcnn-pnet``, ..., ``digits``)."""

from __future__ import annotations

import os
from pathlib import Path

from ..cnn.macs import MODEL_NAMES
from ..errors import ConfigError
from ..resources import DLIB_MODELS

__all__ = ["SOURCE_KINDS", "model_source"]

#: what :func:`model_source` returns
SOURCE_KINDS = ("ert", "checkpoint", "zoo")
_ZIP_MAGIC = b"PK\x03\x04"  # torch.save writes a zip archive


def _zoo_key(name: str) -> str:
    return str(name).strip().lower().replace("_", "-")


def model_source(spec: str | os.PathLike) -> str:
    """``"ert"``, ``"checkpoint"`` or ``"zoo"`` for a model argument (see the module notes).
    A name that is neither a zoo model, a dlib model nor an existing path is a ConfigError."""
    text = os.fspath(spec)
    if text in DLIB_MODELS:
        return "ert"
    path = Path(text)
    if path.is_dir():
        if (path / "checkpoint.pt").is_file():
            return "checkpoint"
        raise ConfigError(f"{path} is a folder without a checkpoint.pt (give a model file, a "
                          "stage-wise checkpoint or its folder)")
    if path.is_file():
        try:
            with open(path, "rb") as f:
                head = f.read(len(_ZIP_MAGIC))
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read the model ({exc.strerror or exc})") \
                from None
        return "checkpoint" if head == _ZIP_MAGIC else "ert"
    if _zoo_key(text) in MODEL_NAMES or text == "digits":
        return "zoo"
    raise ConfigError(f"model {text!r} not found: give a .dat file, {', '.join(DLIB_MODELS)}, "
                      f"a stage-wise checkpoint, or a zoo CNN ({', '.join(MODEL_NAMES)}, "
                      "digits)")
