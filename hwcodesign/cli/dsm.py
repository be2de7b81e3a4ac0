"""``hwcodesign dsm COMMAND``: driver-state monitoring (``run``: a video, a folder of frames or a
camera through detection, landmarks and the state machine to JSON Lines, an annotated video and
a report; ``bench``: frames per second and per-stage times against the deliverable's UPAT
pipeline; ``synth``: synthetic clips with ground truth; ``eval``: a session's JSON Lines against
ground truth; ``compare``: model variants on the same frames and boxes).  A study's trial
(``--model STUDY_DIR --trial N|best``) is resolved here, through
``explore``, which the ``dsm`` stage does not import."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ConfigError
from .base import Command, non_negative_int, positive_int

_BACKENDS = ("float", "fixed", "kernel", "onnx", "onnx-fixed", "dlib")
_DETECTORS = ("auto", "haar", "hog", "mtcnn")
_MODEL_HELP = ("dlib-68 (default), a 68-point .dat, an exported HLS project folder, an ERT "
               ".onnx file, or a study folder with --trial")
_SHARED_CLIP = Path("..") / "shared" / "data" / "videos" / "WolfgangLanger_Pexels.mp4"


def _add_model(p) -> None:
    p.add_argument("--model", default="dlib-68", help=_MODEL_HELP)
    p.add_argument("--trial", metavar="N|best",
                   help="with --model STUDY_DIR: the exploration trial to monitor with")
    p.add_argument("--quant", metavar="YAML",
                   help="QuantSpec of the fixed-point backends (default: QuantSpec())")
    p.add_argument("--detector", choices=_DETECTORS, default="auto",
                   help="face detector (auto: hog if dlib is installed, else haar)")
    p.add_argument("--mtcnn-weights", metavar="DIR",
                   help="folder of MTCNN pnet.pt/rnet.pt/onet.pt (default: the shared data's)")
    p.add_argument("--mtcnn-compressed", action="append", metavar="STAGE=CHECKPOINT",
                   help="replace an MTCNN stage (pnet, rnet, onet) by a codebook-compressed "
                        "stage-wise checkpoint; repeat for several")
    p.add_argument("--options", metavar="YAML",
                   help="DSM thresholds and windows (hwcodesign.dsm.options.DSMOptions fields)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="one DSMOptions field, e.g. --set ear_closed=0.22 (after --options)")
    p.add_argument("--work-dir", metavar="DIR",
                   help="keep exported kernels / ONNX files here (default: a temporary folder)")


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="monitor a video, a folder of frames or a camera")
    p.add_argument("video", nargs="?", help="video file or folder of frames")
    p.add_argument("--camera", type=non_negative_int, metavar="N", help="camera index")
    _add_model(p)
    p.add_argument("--detect-every", type=positive_int, metavar="K",
                   help="run the detector every K frames (default 5)")
    p.add_argument("--backend", choices=_BACKENDS,
                   help="landmark backend (default: kernel for a project, the graph's for an "
                        ".onnx, else float)")
    p.add_argument("--fps", type=float, help="timestamps index/FPS instead of the container's")
    p.add_argument("--max-frames", type=positive_int, metavar="N", help="stop after N frames")
    p.add_argument("--calibrate", type=float, metavar="S",
                   help="seconds of open-eye calibration (default 10)")
    p.add_argument("--rolling-baseline", action="store_true",
                   help="calibrate on the last --calibrate seconds at every frame")
    p.add_argument("--closed-alarm-s", type=float, metavar="S",
                   help="EYES_CLOSED alarm after S seconds closed (default 1.6)")
    p.add_argument("--closed-alarm-frames", type=positive_int, metavar="N",
                   help="EYES_CLOSED alarm after N closed frames (the deliverable's 48)")
    p.add_argument("--focal-px", type=float, help="camera focal length in pixels (default: "
                                                  "the frame width)")
    p.add_argument("--jsonl", metavar="FILE",
                   help="JSON Lines output (default dsm_out/<name>.jsonl)")
    p.add_argument("--video", dest="video_out", metavar="FILE",
                   help="annotated video (.mp4, .avi, ...)")
    p.add_argument("--report", metavar="DIR", help="report.md/html with plots and events")
    p.add_argument("--quiet", action="store_true", help="no console line per second")
    p.set_defaults(func=run_dsm)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="frames per second and per-stage ms vs the UPAT pipeline")
    p.add_argument("video", nargs="?",
                   help=f"video to time (default {_SHARED_CLIP}, the shared Pexels clip)")
    _add_model(p)
    p.add_argument("--backends", nargs="+", choices=_BACKENDS,
                   help="backends to time (default: all; dlib only where it is installed)")
    p.add_argument("--ks", nargs="+", type=positive_int, default=[1, 2, 5], metavar="K",
                   help="detection intervals to sweep (default 1 2 5)")
    p.add_argument("--max-frames", type=positive_int, metavar="N",
                   help="time the first N frames only")
    p.add_argument("--with-video", action="store_true",
                   help="also time each backend writing the annotated video (largest K)")
    p.add_argument("--no-upat", action="store_true", help="leave the UPAT baseline out")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    p.set_defaults(func=run_bench)


class Dsm(Command):
    """``hwcodesign dsm run|bench`` (see the module notes)."""

    name = "dsm"
    help = "driver-state monitoring: run on a video/camera, or benchmark"

    @staticmethod
    def add_arguments(parser) -> None:
        sub = parser.add_subparsers(dest="dsm_command", required=True, metavar="COMMAND")
        _add_run(sub)
        _add_bench(sub)
        _add_synth(sub)
        _add_eval(sub)
        _add_compare(sub)


def _options(args):
    """DSMOptions from --options, then --set, then the dedicated flags."""
    from .._io import parse_yaml, read_yaml
    from ..dsm.options import DSMOptions

    values = dict(read_yaml(args.options, "DSM options") or {}) if args.options else {}
    if not isinstance(values, dict):
        raise ConfigError(f"{args.options}: expected a mapping of DSM option: value")
    for item in args.set:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set needs KEY=VALUE, got {item!r}")
        try:  # bounded like every YAML read (an alias bomb fits in one argument)
            values[key.strip()] = parse_yaml(text, f"--set {key}")
        except ConfigError:
            raise ConfigError(f"--set {key}: cannot read the value {text[:80]!r}") from None
    flags = {"detect_every": getattr(args, "detect_every", None),
             "calibrate_s": getattr(args, "calibrate", None),
             "closed_alarm_s": getattr(args, "closed_alarm_s", None),
             "closed_alarm_frames": getattr(args, "closed_alarm_frames", None)}
    values.update({k: v for k, v in flags.items() if v is not None})
    if getattr(args, "rolling_baseline", False):
        values["baseline"] = "rolling"
    return DSMOptions.from_mapping(values, "DSM options")


def _checkpoints(items) -> dict:
    out = {}
    for item in items or []:
        stage, sep, path = item.partition("=")
        if not sep or not path:
            raise ConfigError(f"--mtcnn-compressed needs STAGE=CHECKPOINT, got {item!r}")
        out[stage.strip().lower()] = path
    return out


def _model(args):
    """--model (and --trial) as a LandmarkModel."""
    from ..dsm.models import load_model, model_from_memory

    path = Path(args.model)
    if args.trial is not None:
        if not path.is_dir():
            raise ConfigError(f"--trial needs --model STUDY_DIR, got {args.model!r}")
        from ..explore.export import trial_models

        record, ert, fixed = trial_models(path, args.trial)
        if args.quant:
            fixed = None  # the user's spec replaces the trial's
        return model_from_memory(f"{path} trial {record['number']}", ert, fixed)
    if path.is_dir() and (path / "results").is_dir() and not (path / "hwcodesign.yaml").is_file():
        raise ConfigError(f"{path} looks like an exploration folder: add --trial N or --trial "
                          "best")
    return load_model(args.model)


def run_dsm(args) -> int:
    """``hwcodesign dsm run``: monitor, print the summary, say where the outputs are."""
    from ..dsm.monitor import monitor

    if args.video is None and args.camera is None:
        raise ConfigError("give a video file, a folder of frames or --camera N")
    name = f"camera{args.camera}" if args.camera is not None else Path(args.video).stem
    jsonl = Path(args.jsonl) if args.jsonl else Path("dsm_out") / f"{name}.jsonl"
    summary = monitor(args.video, camera=args.camera, model=_model(args), backend=args.backend,
                      quant=args.quant, detector=args.detector, options=_options(args),
                      fps=args.fps, max_frames=args.max_frames, jsonl=jsonl,
                      video_out=args.video_out, report=args.report,
                      console=None if args.quiet else print, work_dir=args.work_dir,
                      mtcnn_weights=args.mtcnn_weights,
                      mtcnn_checkpoints=_checkpoints(args.mtcnn_compressed),
                      focal_px=args.focal_px)
    alarms = ", ".join(f"{k} x{v}" for k, v in summary["alarms"].items()) or "none"
    print(f"{summary['frames']} frames ({summary['frames_with_face']} with a face) at "
          f"{summary['fps'] or 0:.1f} fps; blinks {summary['blinks']}, long closures "
          f"{summary['long_closures']}, yawns {summary['yawns']}; alarms: {alarms}")
    for warning in summary["warnings"]:
        print(f"warning: {warning}")
    written = [str(jsonl)] + [str(p) for p in (args.video_out, args.report) if p]
    print("-> " + ", ".join(written))
    return 130 if summary["interrupted"] else 0


def run_bench(args) -> int:
    """``hwcodesign dsm bench``: the table of frames per second and per-stage milliseconds."""
    from .._io import atomic_write_text
    from ..dsm.bench import format_table
    from ..dsm.bench import run_bench as bench

    video = args.video
    if video is None:  # the shared data folder, found as the tests find it (no torch import)
        import os

        root = os.environ.get("HWCODESIGN_SHARED_DATA")
        data = Path(root) if root else Path(__file__).resolve().parents[2].parent / "shared" \
            / "data"
        video = data / "videos" / _SHARED_CLIP.name
        if not Path(video).is_file():
            raise ConfigError(f"no video given and the shared clip {video} is not there")
    import importlib.util

    have_dlib = importlib.util.find_spec("dlib") is not None
    backends, upat = args.backends, not args.no_upat
    if backends is None:
        backends = [b for b in _BACKENDS if have_dlib or b != "dlib"]
    elif "dlib" in backends and not have_dlib:
        raise ConfigError("the dlib backend needs dlib: pip install dlib-bin")
    if upat and not have_dlib:
        print("note: dlib is not installed: no UPAT baseline and no dlib backend")
        upat = False
    print(f"dsm bench on {video}")
    rows = bench(video, backends=backends, ks=args.ks, model=_model(args),
                 detector=args.detector, options=_options(args), max_frames=args.max_frames,
                 with_video=args.with_video, upat=upat, work_dir=args.work_dir,
                 mtcnn_weights=args.mtcnn_weights,
                 mtcnn_checkpoints=_checkpoints(args.mtcnn_compressed),
                 progress=lambda row: print(f"  {row.name}: {row.fps:.1f} fps", flush=True))
    print(format_table(rows))
    if args.json:
        atomic_write_text(args.json, json.dumps([r.to_dict() for r in rows], indent=1) + "\n")
    return 0


def _add_synth(sub) -> None:
    p = sub.add_parser("synth", help="synthetic clips with exact blink/yawn ground truth")
    p.add_argument("--faces", nargs="+", metavar="XML",
                   help="imglab XMLs of 68-point faces (default: the bundled dlib faces)")
    p.add_argument("--split", choices=("dev", "heldout", "all"), default="all",
                   help="base-face split of the bundled faces (default all)")
    p.add_argument("--video-faces", nargs="+", metavar="VIDEO",
                   help="base faces from frames of these videos instead (landmarks by the "
                        "float dlib-68), e.g. ../shared/data/videos/single_face.mp4")
    p.add_argument("--frames-per-video", type=positive_int, default=3, metavar="N",
                   help="frames taken from each --video-faces video (default 3)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--duration", type=float, default=60.0, metavar="S",
                   help="seconds per clip (default 60)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    p.add_argument("--profile", choices=("alert", "drowsy", "mixed"), default="alert")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--yawns", action="store_true",
                   help="add yawns, with talking and smiles as negatives")
    p.add_argument("--head-turns", action="store_true", help="add head-roll episodes")
    p.add_argument("--nir", action="store_true", help="grey low-contrast night look")
    p.add_argument("--size", default="480x360", metavar="WxH", help="frame size")
    p.add_argument("--max-faces", type=positive_int, metavar="N", help="use the first N faces")
    p.add_argument("--no-realism-check", action="store_true",
                   help="keep faces on which the float model does not see the closure")
    p.set_defaults(func=run_synth)


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    try:
        return int(w), int(h)
    except ValueError:
        raise ConfigError(f"--size must be WIDTHxHEIGHT, got {text!r}") from None


def run_synth(args) -> int:
    """``hwcodesign dsm synth``: the realism check, then one clip per passing base face."""
    from .._io import atomic_write_text
    from ..dsm.synth import SynthOptions, load_base_faces, synthesize
    from ..dsm.synth.realism import format_realism, realism_check

    width, height = _size(args.size)
    options = SynthOptions(args.duration, args.fps, args.profile, args.yawns, args.head_turns,
                           args.nir, width, height).check()
    if args.video_faces:
        from ..dsm.synth.faces import video_faces

        faces = [f for v in args.video_faces
                 for f in video_faces(v, count=args.frames_per_video)]
    else:
        faces = load_base_faces(args.faces, split=args.split)
    if args.max_faces:
        faces = faces[:args.max_faces]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.no_realism_check:
        results = realism_check(faces)
        print(format_realism(results))
        atomic_write_text(out / "realism.json",
                          json.dumps([r.to_dict() for r in results], indent=1) + "\n")
        keep = {r.face for r in results if r.passed}
        dropped = [f.name for f in faces if f.name not in keep]
        if dropped:
            print(f"excluded (the float model does not see the closure): {', '.join(dropped)}")
        faces = [f for f in faces if f.name in keep]
        if not faces:
            raise ConfigError("no base face passed the realism check")
    entries = synthesize(faces, out, options, args.seed,
                         progress=lambda e: print(f"  {e['name']}: {e['frames']} frames, "
                                                  f"{e['events']}", flush=True))
    print(f"{len(entries)} clip(s) -> {out}")
    return 0


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="a session's JSON Lines against ground truth")
    p.add_argument("jsonl", metavar="PRED.jsonl", help="JSON Lines of hwcodesign dsm run")
    p.add_argument("--truth", required=True, metavar="T.tag|T.json",
                   help="an Eyeblink8-format .tag file or a synthetic clip's JSON sidecar")
    p.add_argument("--fps", type=float,
                   help="frame rate of a .tag file (default: its #fps line, else the "
                        "session's)")
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.set_defaults(func=run_eval)


def run_eval(args) -> int:
    """``hwcodesign dsm eval``: blink P/R/F1 under both matching rules and the other figures."""
    from .._io import atomic_write_text
    from ..dsm.evaluate import evaluate_session, format_eval

    if args.fps is not None and not args.fps > 0:
        raise ConfigError(f"--fps must be a number > 0, got {args.fps!r}")
    result = evaluate_session(args.jsonl, args.truth, fps=args.fps)
    print(format_eval(result))
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


def _add_compare(sub) -> None:
    p = sub.add_parser("compare", help="model variants on the same frames from the same boxes")
    p.add_argument("source", metavar="VIDEO|SYNTH_DIR",
                   help="a video, or a folder written by hwcodesign dsm synth (with truth)")
    p.add_argument("--variant", action="append", required=True,
                   metavar="NAME=MODEL[:backend[:quant.yaml]]",
                   help="a variant; the first is the reference that tracks (repeat)")
    p.add_argument("--truth", metavar="T.tag|T.json",
                   help="ground truth of a single video (a synthetic folder has its own)")
    p.add_argument("--detector", choices=_DETECTORS, default="auto")
    p.add_argument("--options", metavar="YAML", help="DSM thresholds (DSMOptions fields)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="one DSMOptions field (after --options)")
    p.add_argument("--relative-threshold", type=float, metavar="R",
                   help="eyes closed below R x each variant's calibrated open EAR (instead of "
                        "the absolute ear_closed)")
    p.add_argument("--max-frames", type=positive_int, metavar="N",
                   help="the first N frames of each clip")
    p.add_argument("--out", metavar="DIR", help="write each variant's JSON Lines here")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    p.add_argument("--work-dir", metavar="DIR", help="keep exported kernels / ONNX files here")
    p.set_defaults(func=run_compare)


def run_compare(args) -> int:
    """``hwcodesign dsm compare``: one row per variant (FPGA figures are estimates)."""
    from ..dsm.compare import compare, format_table, load_clips, parse_variant, write_rows

    if args.relative_threshold is not None and not 0 < args.relative_threshold < 1:
        raise ConfigError(f"--relative-threshold must be in (0, 1), got "
                          f"{args.relative_threshold!r}")
    clips = load_clips(args.source, args.truth)
    variants = [parse_variant(v) for v in args.variant]
    results = compare(clips, variants, _options(args), detector=args.detector,
                      max_frames=args.max_frames, work_dir=args.work_dir,
                      relative_threshold=args.relative_threshold, out_dir=args.out,
                      progress=lambda m: print(f"  {m}", flush=True))
    rows = [r.row() for r in results]
    print(format_table(rows))
    print("FPGA figures are estimates of the cost model (hwcodesign.cost), not measurements.")
    if args.json:
        write_rows(args.json, rows)
    return 0
