"""Output schedules in simulated time (after Oceananigans' schedule objects)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class TimeInterval:
    """Fires at t = k·interval (k = 0, 1, 2, …); interval 0 fires every step.

    ``exact``: the time loop shortens Δt so that the step lands on the next firing time.
    """

    interval: float
    exact: bool = True
    count: int = 0

    def next_time(self) -> float:
        return self.count * self.interval if self.interval > 0 else -math.inf

    def due(self, t: float) -> bool:
        if self.interval <= 0:
            return True
        return t >= self.next_time() - 1e-9 * self.interval

    def fired(self, t: float) -> None:
        """Move past ``t``."""
        if self.interval > 0:
            self.count = int(math.floor(t / self.interval + 1e-9)) + 1

    def limit_dt(self, t: float, dt: float) -> float:
        if not self.exact or self.interval <= 0:
            return dt
        gap = self.next_time() - t
        if 0 < gap < dt * (1 + 1e-9):
            return gap
        if dt < gap < 1.5 * dt:
            return 0.5 * gap
        return dt
