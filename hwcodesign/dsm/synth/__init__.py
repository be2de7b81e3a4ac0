"""Synthetic driver clips with exact ground truth, rendered from real annotated faces: eyelids
closed by thin-plate spline warps (:mod:`.warp`, :mod:`.render`), blink and yawn timing as a
renewal process in seconds (:mod:`.blinks`), head drift, camera degradations and re-encoding
(:mod:`.clip`), base faces and their held-out split (:mod:`.faces`), and the realism check
that the float 68-point model sees the closures (:mod:`.realism`)."""

from .blinks import FULLY_CLOSED, PROFILE_NAMES
from .clip import SynthOptions, synth_clip, synthesize
from .faces import BaseFace, load_base_faces, make_canvas

__all__ = ["FULLY_CLOSED", "PROFILE_NAMES", "BaseFace", "SynthOptions", "load_base_faces",
           "make_canvas", "synth_clip", "synthesize"]
