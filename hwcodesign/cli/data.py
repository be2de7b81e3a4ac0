"""``hwcodesign data COMMAND``: dataset tools (``distill``: label unlabelled face images with a
teacher model, as an imglab XML dataset)."""

from __future__ import annotations

from .base import Command, int_in, non_negative_int


def _add_distill(sub) -> None:
    from ..data.detect import DETECTORS

    p = sub.add_parser("distill", help="label unlabelled face images with a teacher model "
                                       "(imglab XML)")
    p.add_argument("--teacher", required=True,
                   help="teacher model: a dlib .dat file, or dlib-68 / dlib-5")
    p.add_argument("--images", required=True, metavar="DIR",
                   help="folder of unlabelled images (.jpg/.jpeg/.png/.bmp, not recursive)")
    p.add_argument("--out", required=True, metavar="XML",
                   help="imglab XML dataset to write; augmented images go into "
                        "<XML stem>_images/ beside it")
    p.add_argument("--detector", choices=DETECTORS, default="auto",
                   help="face detector (auto: hog if dlib is installed, else haar)")
    p.add_argument("--augment", type=int_in(0, 1000, " (variants per image)"), default=0,
                   metavar="N",
                   help="augmented variants per image (flip, rotation, scale, brightness; "
                        "default 0)")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="random seed of the augmentation (default 0)")
    p.add_argument("--allow-empty", action="store_true",
                   help="write an empty dataset instead of failing when no face is found")
    p.set_defaults(func=run_distill)


def run_distill(args) -> int:
    """``hwcodesign data distill``: run :func:`hwcodesign.ert.distill.distill`, print its
    report."""
    from ..ert.distill import Augmentation, distill

    report = distill(args.teacher, args.images, args.out, detector=args.detector,
                     augment=args.augment, aug=Augmentation(seed=args.seed),
                     allow_empty=args.allow_empty, progress=True)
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
