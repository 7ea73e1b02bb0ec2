"""The API's one error type and the checks of plain values that every entry point shares."""

import math
import numbers

FLOAT32_MAX = 3.4028234663852886e38  # every value ends in a float socket


class ParallaxError(ValueError):
    """Bad input. The message says what is wrong and how to fix it; nothing was changed."""


def finite(name, value):
    """`value` as a float; refuses non-numbers, NaN and infinities, naming the setting."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParallaxError("{} must be a number, got {!r}".format(name, value)) from None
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
