"""Decimation for the screen: min/max per pixel bucket.

The samples inside the visible time window are cut into as many buckets as the plot has
pixel columns; each bucket keeps its smallest and its largest sample, in time order. A
line through those points covers, in every pixel column, exactly the extent the full
line covers there, so no peak (a spike, a trip) disappears, and at most two points per
pixel reach the browser whatever the length of the run. A window with fewer samples
than two per pixel is sent whole."""
from __future__ import annotations

import numpy as np

PIXELS = 1200   # buckets of a plot, about its width on a screen


def window(time: np.ndarray, start: float | None, end: float | None) -> slice:
    """The samples of `time` (sorted) in [start, end], one more on each side, so that the
    line runs off the plot's edges instead of stopping short of them."""
    lo = 0 if start is None else max(int(np.searchsorted(time, start, "left")) - 1, 0)
    hi = len(time) if end is None else min(int(np.searchsorted(time, end, "right")) + 1, len(time))
    return slice(lo, hi)


def min_max(time: np.ndarray, values: np.ndarray, start: float | None = None, end: float | None = None,
            pixels: int = PIXELS) -> tuple[np.ndarray, np.ndarray]:
    """(time, values) of at most 2 `pixels` points (module docstring) over [start, end]."""
    part = window(time, start, end)
    t, y = time[part], values[part]
    if len(t) <= 2 * pixels:
        return t, y
    per = -(-len(t) // pixels)   # samples per bucket, the last bucket padded with its last sample
    padded = np.concatenate([y, np.full(per * pixels - len(y), y[-1])]).reshape(pixels, per)
    base = np.arange(pixels) * per
    # NaN samples (an FMU's undefined output) are ignored by the bucket's min and max
    filled = np.where(np.isnan(padded), np.inf, padded)
    lo = base + np.argmin(filled, axis=1)
    filled = np.where(np.isnan(padded), -np.inf, padded)
    hi = base + np.argmax(filled, axis=1)
    keep = np.unique(np.concatenate([lo, hi, [0, len(t) - 1]]).clip(0, len(t) - 1))
    return t[keep], y[keep]
