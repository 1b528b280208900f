"""Bookkeeping of one execution: control steps and contact forces per plan step (StepMeter)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sim_bridge.contacts import ForceStatistics


class StepMeter:
    """Counts control steps and collects per-pad normal forces while a pad is in contact.

    It wraps ``world.step`` on this world instance (the original method still runs, clipping included);
    ``close`` restores it. ``before_step(action)`` runs before every control step (the observer hook).
    """

    def __init__(self, world: Any, contact_threshold_n: float,
                 before_step: Callable[[np.ndarray], None] | None = None) -> None:
        self.world = world
        self.threshold_n = contact_threshold_n
        self.pads = list(world.robot.pad_names)
        self.before_step = before_step
        self._original = world.step
        world.step = self._step
        self.take()

    def _step(self, action: np.ndarray) -> Any:
        if self.before_step is not None:
            self.before_step(np.asarray(action, float))
        result = self._original(action)
        self.steps += 1
        self.hand.add(result.contacts)  # whole-hand forces (sim_bridge.contacts), every control step
        forces = self.world.tactile.read_forces()
        for pad in self.pads:
            normal_n = float(forces[pad][0])
            if normal_n > self.threshold_n:
                self.forces[pad].append(normal_n)
        return result

    def take(self) -> tuple[int, dict[str, list[float]]]:
        """(steps, {pad: contact normal forces}) since the last take; starts a new count.

        The whole-hand force statistics of the same steps are left in ``taken_hand``.
        """
        taken = (getattr(self, "steps", 0), getattr(self, "forces", {pad: [] for pad in self.pads}))
        self.taken_hand = getattr(self, "hand", ForceStatistics())
        self.steps, self.forces, self.hand = 0, {pad: [] for pad in self.pads}, ForceStatistics()
        return taken

    def close(self) -> None:
        if self.world.__dict__.get("step") == self._step:
            del self.world.step

