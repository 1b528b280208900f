"""Stale-sensor watchdog for consumers: which inputs have gone quiet for too long."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class InputState:
    """Arrival bookkeeping of one input."""

    name: str
    timeout_s: float
    last_s: float | None = None
    count: int = 0
    stale: bool = False


class StaleWatchdog:
    """Tracks arrival times (monotonic seconds) per input. An input goes stale ``timeout_s`` after its
    last arrival; one that never arrived, ``startup_grace_s`` after ``start_s``."""

    def __init__(self, timeouts_s: dict[str, float], start_s: float, startup_grace_s: float = 0.0) -> None:
        self.inputs = {name: InputState(name, timeout) for name, timeout in timeouts_s.items()}
        self.start_s = start_s
        self.startup_grace_s = startup_grace_s

    def feed(self, name: str, now_s: float) -> None:
        state = self.inputs[name]
        state.last_s = now_s
        state.count += 1

    def check(self, now_s: float) -> list[tuple[str, bool]]:
        """Update every input's stale flag; returns (name, stale) for inputs whose flag changed."""
        changed = []
        for state in self.inputs.values():
            if state.last_s is None:
                stale = state.timeout_s > 0 and now_s - self.start_s > max(state.timeout_s, self.startup_grace_s)
            else:
                stale = state.timeout_s > 0 and now_s - state.last_s > state.timeout_s
            if stale != state.stale:
                state.stale = stale
                changed.append((state.name, stale))
        return changed

    def age_s(self, name: str, now_s: float) -> float | None:
        state = self.inputs[name]
        return None if state.last_s is None else now_s - state.last_s

    @property
    def stale_inputs(self) -> list[str]:
        return [s.name for s in self.inputs.values() if s.stale]
