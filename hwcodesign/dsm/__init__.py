"""Driver-state monitoring: the application the co-designed models serve (Section 2.1 of the
reference deliverable).

video / camera / frames (:mod:`.sources`) -> detection every K frames and tracking in between
(:mod:`.detectors`, :mod:`.mtcnn`, :mod:`.tracking`) -> landmarks from any model form, one
interface (:mod:`.backends`, :mod:`.models`) -> EAR, MAR, head pose (:mod:`.metrics`) -> the
state machine in seconds (:mod:`.events`, :mod:`.baseline`, :mod:`.windows`; thresholds in
:mod:`.options`) -> JSON Lines, annotated video, report (:mod:`.jsonl`, :mod:`.annotate`,
:mod:`.report`), run by :mod:`.runner` / :func:`monitor`; :mod:`.bench` times it against the
deliverable's UPAT pipeline.  This stage imports every stage below it, never ``explore`` or
``cli``.
"""

from .backends import BACKENDS, make_backend
from .events import DriverStateMachine, FrameState, Observation
from .metrics import face_metrics, head_pose
from .models import LandmarkModel, load_model, model_from_memory
from .monitor import build_tracker, monitor
from .options import DSMOptions

__all__ = ["BACKENDS", "DSMOptions", "DriverStateMachine", "FrameState", "LandmarkModel",
           "Observation", "build_tracker", "face_metrics", "head_pose", "load_model",
           "make_backend", "model_from_memory", "monitor"]
