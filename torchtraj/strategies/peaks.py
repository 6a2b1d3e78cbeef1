"""Peak rules shared by the strategies (``docs/method.md``, "distinguished peak")."""

from __future__ import annotations

import numpy as np
from scipy.signal import find_peaks

#: a sequence whose range is below this fraction of its magnitude is flat up to round-off
FLAT_RTOL = 1e-8


def _prominence_threshold(s: np.ndarray, fraction: float) -> float:
    return fraction * float(np.max(s) - np.min(s))


def _is_flat(s: np.ndarray) -> bool:
    return s.size < 3 or float(np.ptp(s)) <= FLAT_RTOL * float(np.max(np.abs(s)))


def distinguished_peak(s, prominence: float = 0.1) -> int | None:
    """Index of the largest interior local maximum of ``s (k,)`` if its prominence
    (scipy's definition) is at least ``prominence`` times the range of ``s``; else None."""
    s = np.asarray(s, dtype=np.float64)
    if _is_flat(s):
        return None
    peaks, props = find_peaks(s, prominence=0.0)
    if peaks.size == 0:
        return None
    best = int(np.argmax(s[peaks]))
    if props["prominences"][best] < _prominence_threshold(s, prominence):
        return None
    return int(peaks[best])


def qualifying_peaks(s, prominence: float = 0.1) -> list[int]:
    """All interior local maxima of ``s (k,)`` whose prominence is at least ``prominence``
    times the range of ``s`` (the adjoint strategy's rule), in time order."""
    s = np.asarray(s, dtype=np.float64)
    if _is_flat(s):
        return []
    peaks, _ = find_peaks(s, prominence=_prominence_threshold(s, prominence))
    return [int(p) for p in peaks]


def rising_start(s, peak: int) -> int:
    """Earliest index ``v <= peak`` from which ``s`` rises strictly up to ``peak``."""
    s = np.asarray(s, dtype=np.float64)
    v = int(peak)
    while v > 0 and s[v - 1] < s[v]:
        v -= 1
    return v
