"""The API's one error type and the checks of plain values that every entry point shares."""

import math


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
    return value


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
