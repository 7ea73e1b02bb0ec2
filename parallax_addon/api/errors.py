"""The API's one error type and the checks of plain values that every entry point shares."""

import math
import numbers

FLOAT32_MAX = 3.4028234663852886e38  # every value ends in a float socket


class ParallaxError(ValueError):
    """Bad input. The message says what is wrong and how to fix it; nothing was changed."""


def finite(name, value):
    """`value` as a float; refuses non-numbers (bools and strings too: True is not 1.0, "0.05" is text),
    NaN and infinities, naming the setting."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParallaxError("{} must be a number, got {!r}; pass e.g. {}=0.5".format(name, value, name))
    value = float(value)
    if not math.isfinite(value):
        raise ParallaxError("{0} must be a finite number, got {1}; pass e.g. {0}=0.05".format(name, value))
    if abs(value) > FLOAT32_MAX:
        raise ParallaxError(
            "{}={} does not fit a node socket (a 32-bit float, at most {:.4g}); pass a smaller value".format(
                name, value, FLOAT32_MAX
            )
        )
    return value


def whole(name, value):
    """An integral number of any type (17, 17.0, numpy.int64(16), numpy.float64(17.0)) as an int; None
    passes through. Anything else is refused, naming the setting, before anything is built."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise ParallaxError("{} must be a whole number, got {!r}".format(name, value))
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real) and math.isfinite(float(value)) and float(value).is_integer():
        return int(value)
    raise ParallaxError("{} must be a whole number, got {!r}".format(name, value))


def depth_scale(value):
    """A relief depth: finite and not negative."""
    value = finite("scale", value)
    if value < 0:
        raise ParallaxError(
            "scale={} is negative; use a positive depth and flip the heights with invert=True "
            "(and midlevel -> 1 - midlevel)".format(value)
        )
    return value


def reference_plane(reference, midlevel, default):
    """The reference plane from `reference` or from `midlevel` (= 1 - reference), not both."""
    if reference is not None and midlevel is not None:
        raise ParallaxError("give reference or midlevel, not both (reference = 1 - midlevel)")
    if midlevel is not None:
        return 1.0 - finite("midlevel", midlevel)
    return default if reference is None else finite("reference", reference)


def softness(value):
    """The soft shadow's Softness: finite and not negative (None passes through)."""
    if value is None:
        return None
    value = finite("shadow_softness", value)
    if value < 0:
        raise ParallaxError("shadow_softness={} is negative; use 0 or more (e.g. 20)".format(value))
    return value


def flag(name, value):
    """True or False (a numpy bool too); None passes through. "no", 0 and 1 are refused: a string is
    always true, and an on/off setting given a number is a mistake somewhere."""
    if value is None or isinstance(value, bool):
        return value
    if type(value).__name__ == "bool_":  # numpy.bool_, without importing numpy here
        return bool(value)
    raise ParallaxError("{} must be True or False, got {!r}".format(name, value))


def text(name, value, example):
    """A string setting (None passes through): a number or a list here is a mistake, named."""
    if value is None or isinstance(value, str):
        return value
    raise ParallaxError("{} must be a string, got {!r}; pass e.g. {}={!r}".format(name, value, name, example))


def positive(name, value, example):
    """A finite number above 0 (a budget, a distance)."""
    value = finite(name, value)
    if value <= 0:
        raise ParallaxError("{} must be above 0, got {}; {} is usual".format(name, value, example))
    return value


def count(name, value, lo, hi):
    """A whole number in [lo, hi] (frames sampled, points): bounded, so that the work is too."""
    value = whole(name, value)
    if value is None or not lo <= value <= hi:
        raise ParallaxError("{} must be a whole number from {} to {}, got {!r}".format(name, lo, hi, value))
    return value
