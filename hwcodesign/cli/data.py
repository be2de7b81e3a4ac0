"""``hwcodesign data COMMAND``: dataset tools (``distill``: label unlabelled face images or
video frames with a teacher model, as an imglab XML dataset)."""

from __future__ import annotations

from .base import Command, int_in, non_negative_int, positive_int


def _add_distill(sub) -> None:
    from ..data.detect import DETECTORS

    p = sub.add_parser("distill", help="label unlabelled face images or videos with a teacher "
                                       "model (imglab XML)")
    p.add_argument("--teacher", required=True,
                   help="teacher model: a dlib .dat file, or dlib-68 / dlib-5")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--images", metavar="DIR",
                        help="folder of unlabelled images (.jpg/.jpeg/.png/.bmp, not recursive)")
    source.add_argument("--video", metavar="FILE|DIR", action="append",
                        help="a video, or a folder of videos (repeat for several): faces are "
                             "cropped from the frames, labelled and near-duplicates skipped")
    p.add_argument("--out", required=True, metavar="XML",
                   help="imglab XML dataset to write; augmented images (and video crops) go "
                        "into <XML stem>_images/ beside it")
    p.add_argument("--detector", choices=DETECTORS, default="auto",
                   help="face detector (auto: hog if dlib is installed, else haar)")
    p.add_argument("--augment", type=int_in(0, 1000, " (variants per image)"), default=0,
                   metavar="N",
                   help="augmented variants per image or face (flip, rotation, scale, "
                        "brightness, and what --aug-config adds; default 0)")
    p.add_argument("--aug-config", metavar="YAML",
                   help="augmentation options (hwcodesign.ert.augment.Augmentation fields: "
                        "flip_prob, max_rotation, ..., blur_prob, noise_prob, night_prob)")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="random seed of the augmentation (default 0, or the config's)")
    p.add_argument("--every", type=positive_int, default=1, metavar="K",
                   help="video: use every K-th frame (default 1)")
    p.add_argument("--track", action="store_true",
                   help="video: track faces between detections (detect every 5th frame used; "
                        "a tracked stretch is kept when the next detection confirms it)")
    p.add_argument("--allow-empty", action="store_true",
                   help="write an empty dataset instead of failing when no face is found")
    p.set_defaults(func=run_distill)


def _augmentation(args):
    from ..ert.augment import Augmentation

    aug = Augmentation.load(args.aug_config) if args.aug_config else Augmentation()
    if args.seed is not None:
        aug = Augmentation.from_mapping({**aug.to_dict(), "seed": args.seed})
    return aug


def run_distill(args) -> int:
    """``hwcodesign data distill``: run :func:`hwcodesign.ert.distill.distill` (images) or
    :func:`hwcodesign.ert.distill_video.distill_video` (videos), print its report."""
    from .._io import check_writable

    check_writable(args.out)  # before the labelling, not after it
    aug = _augmentation(args)
    if args.video:
        from ..ert.distill_video import VideoOptions, distill_video

        report = distill_video(args.teacher, args.video, args.out,
                               options=VideoOptions(every=args.every, track=args.track),
                               detector=args.detector, augment=args.augment, aug=aug,
                               allow_empty=args.allow_empty, progress=True)
        print(report)
        for name, counts in report.per_video.items():
            print(f"  {name}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        return 0
    from ..ert.distill import distill

    report = distill(args.teacher, args.images, args.out, detector=args.detector,
                     augment=args.augment, aug=aug, allow_empty=args.allow_empty, progress=True)
    print(report)
    if report.n_without_faces:
        print(f"no face in: {', '.join(report.n_without_faces)}")
    if report.n_faces and not report.source_dir.is_relative_to(report.out_xml.parent):
        print(f"note: the images are outside {report.out_xml.parent}; load the dataset with "
              "--allow-outside / load_imglab(..., allow_outside=True)")
    return 0


class Data(Command):
    name = "data"
    help = "dataset tools"

    @staticmethod
    def add_arguments(parser) -> None:
        sub = parser.add_subparsers(dest="data_command", required=True, metavar="COMMAND")
        _add_distill(sub)
