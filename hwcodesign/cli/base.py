"""What every command of the CLI is, and the argument types several of them share."""

from __future__ import annotations

import argparse

from ..errors import ConfigError

#: the MODEL argument of the ERT commands
MODEL_HELP = "a dlib .dat file, or dlib-68 / dlib-5 for dlib's trained models"


class Command:
    """One ``hwcodesign`` command: its ``name``, one line of ``help``, its arguments and what
    it runs.  ``run`` returns the exit code; a sub-command may set its own ``func`` default in
    ``add_arguments``, which then replaces ``run``."""

    name = ""
    help = ""

    @staticmethod
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        """Add the command's arguments to ``parser``."""

    @staticmethod
    def run(args: argparse.Namespace) -> int:
        """Run the command on parsed ``args``; the exit code."""
        raise NotImplementedError


def non_negative_int(text: str) -> int:
    """An argparse type: a whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") \
            from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    value = non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def int_in(low: int, high: int, why: str = ""):
    """An argparse type: a whole number in [low, high] (``why`` says what the bound is for)."""
    from ..config import Integer, check_value

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text[:40]!r}") \
                from None
        try:
            return check_value("option", "value", value, Integer(low, high))
        except ConfigError:
            raise argparse.ArgumentTypeError(f"expected a whole number in [{low}, {high:,}]"
                                             f"{why}, got {text[:40]!r}") from None

    return parse


def boolean(text: str) -> bool:
    """An argparse type: true/false, 1/0, yes/no, on/off."""
    if text.lower() in ("true", "1", "yes", "on"):
        return True
    if text.lower() in ("false", "0", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def parse_box(text: str) -> tuple[int, int, int, int]:
    """``--box X,Y,W,H`` in whole pixels as an inclusive (left, top, right, bottom) box."""
    from ..data.imglab import MAX_COORD

    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--box must be x,y,w,h in whole pixels, got {text[:80]!r}") \
            from None
    if w < 1 or h < 1:
        raise ConfigError(f"--box width and height must be at least 1, got {text!r}")
    if max(abs(x), abs(y), w, h) > MAX_COORD:
        raise ConfigError(f"--box {text!r}: coordinates and sizes must be within "
                          f"+-{MAX_COORD:,} pixels")
    return (x, y, x + w - 1, y + h - 1)


def warn_degenerate_boxes(boxes, image_shape, source: str) -> None:
    """Warn (one line each) about boxes under 2 pixels wide or high, or wholly outside the
    image of ``image_shape``: their landmarks are meaningless, not an error."""
    import warnings

    height, width = image_shape[:2]
    for i, (left, top, right, bottom) in enumerate(boxes):
        if min(right - left + 1, bottom - top + 1) < 2:
            warnings.warn(f"{source}: box {i} is {right - left + 1}x{bottom - top + 1} "
                          "pixels; its landmarks are meaningless", stacklevel=2)
        elif right < 0 or bottom < 0 or left >= width or top >= height:
            warnings.warn(f"{source}: box {i} ({left},{top})-({right},{bottom}) lies outside "
                          f"the {width}x{height} image", stacklevel=2)


def parse_input_size(text: str | None) -> tuple[int, int]:
    """``--input-size H,W`` (or one number for a square input); (16, 16) when not given."""
    if text is None:
        return (16, 16)
    try:
        parts = [int(v) for v in str(text).split(",")]
    except ValueError:
        parts = []
    if len(parts) == 1:
        parts *= 2
    if len(parts) != 2 or min(parts) < 1:
        raise ConfigError(f"--input-size must be H,W in positive integers, got {text!r}")
    return parts[0], parts[1]


def fpga_target(name: str):
    """The target ``name`` (bundled name or YAML path), which must be an FPGA."""
    from ..cost import load_target

    target = load_target(name)
    if target.kind != "fpga":
        raise ConfigError(f"target {target.name!r} is a {target.kind}; HLS export needs an FPGA "
                          "target")
    return target
