"""A SAC replay buffer whose batches draw a fixed share from a separate demo buffer (as in RLPD).

With the scripted solver's demos only in the ordinary buffer they made ~5% of each batch after 30k steps, and
SAC still had ~1 success in 25 training episodes at 30-40k steps (grasp: premature closure, a fingertip on
the table). Module-level, so SB3 can pickle it with the replay buffer for resume.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples


class DemoMixReplayBuffer(ReplayBuffer):
    def __init__(self, buffer_size: int, *args, demo_fraction: float = 0.5, demo_capacity: int = 20_000,
                 **kwargs) -> None:
        super().__init__(buffer_size, *args, **kwargs)
        if not 0.0 < demo_fraction < 1.0:
            raise ValueError(f"demo_fraction must be in (0, 1), got {demo_fraction}")
        self.demo_fraction = float(demo_fraction)
        self.demo = ReplayBuffer(demo_capacity, *args, **kwargs)

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        if self.demo.size() == 0 or self.size() == 0:
            return super().sample(batch_size, env)
        n_demo = int(round(batch_size * self.demo_fraction))
        online, demo = super().sample(batch_size - n_demo, env), self.demo.sample(n_demo, env)
        # fields this SB3 version leaves unset (None, e.g. discounts) stay None
        return ReplayBufferSamples(*(None if a is None else torch.cat([a, b])
                                     for a, b in zip(online, demo, strict=True)))
