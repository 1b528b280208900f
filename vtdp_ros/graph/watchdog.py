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
    """Tracks arrival times (monotonic seconds) per input; an input that has never arrived is stale
    only after ``timeout_s`` from :meth:`start`."""

    def __init__(self, timeouts_s: dict[str, float], start_s: float) -> None:
        self.inputs = {name: InputState(name, timeout) for name, timeout in timeouts_s.items()}
        self.start_s = start_s

    def feed(self, name: str, now_s: float) -> None:
        state = self.inputs[name]
        state.last_s = now_s
        state.count += 1

    def check(self, now_s: float) -> list[tuple[str, bool]]:
        """Update every input's stale flag; returns (name, stale) for inputs whose flag changed."""
        changed = []
        for state in self.inputs.values():
            reference = state.last_s if state.last_s is not None else self.start_s
            stale = state.timeout_s > 0 and now_s - reference > state.timeout_s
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
