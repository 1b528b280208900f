"""Where skill checkpoints live, and loading them with clear errors."""

from __future__ import annotations

import zipfile
from pathlib import Path

from sim_bridge import resources


def skills_dir() -> Path:
    """models/skills of the resolved models directory ($VTDP_MODELS_DIR, installed share/, the checkout)."""
    return resources.models_dir() / "skills"


class CheckpointError(ValueError):
    """A skill checkpoint is missing or unreadable (the message names the file and the problem)."""


def variant_name(force_penalty: bool) -> str:
    return "force_penalty" if force_penalty else "no_force_penalty"


def run_dir(skill: str, force_penalty: bool, models_dir: Path | None = None) -> Path:
    return (models_dir or skills_dir()) / skill / variant_name(force_penalty)


def checkpoint_path(skill: str, force_penalty: bool, models_dir: Path | None = None) -> Path:
    return run_dir(skill, force_penalty, models_dir) / "policy.zip"


def load_policy(skill: str, force_penalty: bool = True, models_dir: Path | None = None, path: Path | None = None):
    """Load a trained SAC skill policy; raise CheckpointError naming the file if missing or corrupt."""
    from stable_baselines3 import SAC

    path = Path(path) if path is not None else checkpoint_path(skill, force_penalty, models_dir)
    if not path.is_file():
        raise CheckpointError(
            f"no checkpoint for skill {skill!r} ({variant_name(force_penalty)}) at {path}; "
            f"train it with `vtdp skills train --skill {skill}"
            f"{'' if force_penalty else ' --no-force-penalty'}`")
    try:
        return SAC.load(str(path), device="cpu")
    except (zipfile.BadZipFile, EOFError, KeyError, ValueError, RuntimeError, OSError) as error:
        raise CheckpointError(f"checkpoint {path} is corrupt or not a SAC policy: {error}") from error
