"""Where skill checkpoints live, and loading them with clear errors."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge import resources


def skills_dir() -> Path:
    """models/skills of the resolved models directory ($VTDP_MODELS_DIR, installed share/, the checkout)."""
    return resources.models_dir() / "skills"


class CheckpointError(ValueError):
    """A skill checkpoint is missing or unreadable (the message names the file and the problem)."""


def variant_name(force_penalty: bool) -> str:
    return "force_penalty" if force_penalty else "no_force_penalty"


def run_dir(skill: str, force_penalty: bool, models_dir: Path | None = None, family: str | None = None) -> Path:
    """models/skills/<skill>/<variant>/, or a family expert's experts/<family>/ below it."""
    base = (models_dir or skills_dir()) / skill / variant_name(force_penalty)
    return base / "experts" / family if family is not None else base


def checkpoint_path(skill: str, force_penalty: bool, models_dir: Path | None = None,
                    family: str | None = None) -> Path:
    return run_dir(skill, force_penalty, models_dir, family) / "policy.zip"


def _load_sac(path: Path, skill: str, force_penalty: bool, family: str | None = None):
    from stable_baselines3 import SAC

    if not path.is_file():
        raise CheckpointError(
            f"no checkpoint for skill {skill!r} ({variant_name(force_penalty)}"
            f"{f', {family} expert' if family else ''}) at {path}; train it with `vtdp skills train --skill {skill}"
            f"{'' if force_penalty else ' --no-force-penalty'}{f' --family {family}' if family else ''}`")
    try:
        return SAC.load(str(path), device="cpu")
    except (zipfile.BadZipFile, EOFError, KeyError, ValueError, RuntimeError, OSError) as error:
        raise CheckpointError(f"checkpoint {path} is corrupt or not a SAC policy: {error}") from error


class FamilyExpertPolicy:
    """A skill's base policy together with its family experts (skill_training.yaml ``family_experts``).

    Each observation goes to the policy of the family its one-hot names (families.family_of_observation): the
    expert where there is one, the base policy otherwise. Every expert saw that one-hot in training; so did the
    base policy, unless it was trained before families (``base_observes_family: 0``, a block-only base whose
    observation is 4 entries shorter): it is then given the observation without the one-hot, exactly what it
    was trained on. The spaces are the library's (the experts'); num_timesteps and the rest, the base policy's."""

    def __init__(self, base: Any, experts: dict[str, Any]) -> None:
        from sim_bridge.skill_envs.families import FAMILIES

        if not experts:
            raise ValueError("a FamilyExpertPolicy needs at least one expert")
        first = next(iter(experts.values()))
        for family, expert in experts.items():
            if expert.observation_space.shape != first.observation_space.shape \
                    or expert.action_space.shape != base.action_space.shape:
                raise CheckpointError(f"the {family} expert's spaces {expert.observation_space.shape} -> "
                                      f"{expert.action_space.shape} differ from the library's "
                                      f"{first.observation_space.shape} -> {base.action_space.shape}")
        (library_dim,), (base_dim,) = first.observation_space.shape, base.observation_space.shape
        if base_dim not in (library_dim, library_dim - len(FAMILIES)):
            raise CheckpointError(f"the base policy observes {base_dim} entries, the family experts "
                                  f"{library_dim}: neither the same nor the experts' without the family one-hot")
        from sim_bridge.skill_envs.families import family_of_observation

        self.base, self.experts = base, dict(experts)
        self.base_sees_family = base_dim == library_dim
        self.observation_space, self.action_space = first.observation_space, base.action_space
        self._family_of, self._one_hot_size = family_of_observation, len(FAMILIES)   # resolved once, not per step

    def policy_for(self, observation: np.ndarray) -> tuple[Any, np.ndarray]:
        """The policy for this observation, and the observation as that policy was trained to see it."""
        family = self._family_of(observation)
        if family in self.experts:
            return self.experts[family], observation
        if self.base_sees_family:
            return self.base, observation
        return self.base, np.concatenate([observation[:-1 - self._one_hot_size], observation[-1:]])

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> tuple[np.ndarray, Any]:
        observation = np.asarray(observation)
        if observation.ndim == 1:
            policy, seen = self.policy_for(observation)
            return policy.predict(seen, state, episode_start, deterministic)
        actions = []
        for row in observation:
            policy, seen = self.policy_for(row)
            actions.append(policy.predict(seen, None, None, deterministic)[0])
        return np.stack(actions), None

    def __getattr__(self, name: str) -> Any:
        if name in ("base", "experts"):   # not yet set (unpickling, a failed __init__): no recursion
            raise AttributeError(name)
        return getattr(self.base, name)


def load_policy(skill: str, force_penalty: bool = True, models_dir: Path | None = None, path: Path | None = None,
                family: str | None = None, experts: bool = True):
    """Load a trained SAC skill policy; raise CheckpointError naming the file if missing or corrupt.

    With its family experts (the default, when the skill has any and no explicit ``path``): a
    FamilyExpertPolicy, each expert loaded from experts/<family>/ (a missing one is an error naming it).
    ``family``: that expert alone; ``experts=False``: the base policy alone."""
    if path is not None:
        return _load_sac(Path(path), skill, force_penalty, family)
    if family is not None:
        return _load_sac(checkpoint_path(skill, force_penalty, models_dir, family), skill, force_penalty, family)
    base = _load_sac(checkpoint_path(skill, force_penalty, models_dir), skill, force_penalty)
    if not experts:
        return base
    from sim_bridge.skill_envs.base import family_experts, load_skill_config

    names = family_experts(load_skill_config(skill, force_penalty).extra)
    if not names:
        return base
    return FamilyExpertPolicy(base, {name: _load_sac(checkpoint_path(skill, force_penalty, models_dir, name),
                                                     skill, force_penalty, name) for name in names})
