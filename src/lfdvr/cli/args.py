"""Argument types of the `lfdvr` command line: each refuses a bad value with one line
that names what is expected (argparse turns it into `lfdvr render: error: ...`, exit 2)."""

from __future__ import annotations

import argparse
import math
import sys


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (and exit code 2), not the usage
    block followed by the message."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def positive_int(text) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def integer(text) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def number(text) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_number(text) -> float:
    value = number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def non_negative_number(text) -> float:
    value = number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def angle_below(limit: float, name: str):
    """Degrees in (0, limit)."""

    def parse(text) -> float:
        value = number(text)
        if not 0 < value < limit:
            raise argparse.ArgumentTypeError(
                f"{name} must lie between 0 and {limit:g} degrees, got {text!r}"
            )
        return value

    return parse


def elevation(text) -> float:
    value = number(text)
    if not -90 < value < 90:
        raise argparse.ArgumentTypeError(
            f"expected degrees strictly between -90 and 90, got {text!r}"
        )
    return value


def pair(name: str):
    """'8x6' -> (8, 6), both positive."""

    def parse(text) -> tuple[int, int]:
        try:
            a, b = str(text).lower().split("x")
            a, b = int(a), int(b)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must look like 8x6, got {text!r}") from None
        if a < 1 or b < 1:
            raise argparse.ArgumentTypeError(f"{name} must be positive on both sides, got {text!r}")
        return a, b

    return parse


_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def up_vector(text) -> tuple[float, float, float]:
    """'+z', '-y', 'z' or 'x,y,z' -> a non-zero vector."""
    t = str(text).strip().lower()
    sign = -1.0 if t.startswith("-") else 1.0
    if t.lstrip("+-") in _AXES:
        return tuple(sign * c for c in _AXES[t.lstrip("+-")])
    try:
        v = tuple(float(c) for c in t.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(c) for c in v) or not any(v):
        raise argparse.ArgumentTypeError(
            f"up must be an axis (+z, -y, ...) or three numbers x,y,z not all zero, got {text!r}"
        )
    return v


def colour(text):
    """An (r, g, b) in 0..1, or "none" (transparent)."""
    from ..io.writers import parse_color

    try:
        rgb = parse_color(text)
        return "none" if rgb is None else rgb
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def calibration_display(path, device=None):
    """The Looking Glass a calibration (visual.json) is of, by its serial: the display
    the rig takes when no other is named. An explicit `device` that is another display
    is a ValueError naming both; a serial of no known display gives None (and one line on
    stderr, unless `device` names the display)."""
    from ..io.devices import display
    from ..lenticular import Calibration

    cal = Calibration.load(path)
    found = cal.display
    if device is not None:
        chosen = display(device)
        if found is not None and found != chosen:
            raise ValueError(
                f"--calibration {path} is of a {found.title} (serial {cal.serial}), "
                f"--device {device} is a {chosen.title}: give the display's own "
                f"--device {found.name}, or leave --device out"
            )
        return chosen
    if found is None:
        what = (
            f"its serial {cal.serial!r} is of no display lfdvr knows"
            if cal.serial
            else "it has no serial"
        )
        print(
            f"lfdvr: {path}: {what}; --device or --quilt gives the display's quilt",
            file=sys.stderr,
        )
    return found
