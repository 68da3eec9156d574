"""What a viser tab sends is any client's word: a GUI value comes from the page's websocket, and a
client (a script, or a page of another origin where the Origin check lets one through) can send a
slider any number, not only one within the slider's range. viser casts it to the slider's type and
nothing more, so each value the views use is read through `bounded`: a number outside the range is
clamped into it, and a value that is no number at all (NaN, ±inf, a string viser could not cast) is
ignored: the view keeps what it had, and nothing raises."""
from __future__ import annotations

import math


def bounded(value: object, low: float, high: float) -> float | None:
    """`value` as a float clamped to [low, high], or None when it is not a finite number."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return min(max(float(value), low), high)
