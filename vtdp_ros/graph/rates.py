"""FPS sampler: rate and latency statistics from stamps (robust to a few late deliveries)."""

from __future__ import annotations

from collections import deque

import numpy as np


class RateSampler:
    """Keeps the last ``window`` stamps (seconds) of a stream."""

    def __init__(self, window: int = 200) -> None:
        self.stamps_s: deque[float] = deque(maxlen=window)

    def add(self, stamp_s: float) -> None:
        self.stamps_s.append(stamp_s)

    def __len__(self) -> int:
        return len(self.stamps_s)

    def median_hz(self) -> float:
        """1 / median period; 0 with fewer than 2 samples."""
        if len(self.stamps_s) < 2:
            return 0.0
        periods = np.diff(np.asarray(self.stamps_s))
        periods = periods[periods > 0]
        return 0.0 if periods.size == 0 else float(1.0 / np.median(periods))

    def mean_hz(self) -> float:
        """Samples per second over the whole window."""
        if len(self.stamps_s) < 2:
            return 0.0
        span = self.stamps_s[-1] - self.stamps_s[0]
        return 0.0 if span <= 0 else float((len(self.stamps_s) - 1) / span)


def percentiles_ms(latencies_s: list[float], qs: tuple[float, ...] = (50, 99)) -> list[float]:
    """Percentiles of latencies in milliseconds."""
    if not latencies_s:
        return [float("nan")] * len(qs)
    return [float(v) for v in np.percentile(np.asarray(latencies_s) * 1e3, qs)]
