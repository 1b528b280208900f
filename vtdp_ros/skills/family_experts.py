"""The committed cup experts switched on: a copy of config/ whose skill_training.yaml serves the PB cup with
Grasp's and Move's cup experts (models/skills/{grasp,move}/<variant>/experts/cup/). They are off in the committed
config (README "Family experts"; Grasp's handle expert is on there); select the copy with VTDP_CONFIG_DIR:

    .venv/bin/python -m vtdp_ros.skills.family_experts --out /tmp/config_experts
    VTDP_CONFIG_DIR=/tmp/config_experts vtdp skills eval --skill grasp --episodes 100 --json
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

# The keys commented out in config/skill_training.yaml, per skill entry (the recipe the experts were trained with).
EXPERT_KEYS: dict[str, dict[str, Any]] = {
    "grasp": {"family_weight_cup": 1.0, "family_experts": ["handle", "cup"]},
    "move": {"family_weight_block": 1.0, "family_weight_cup": 1.0, "family_experts": ["cup"],
             "base_observes_family": 0,
             "expert_settings": {"cup": {"demo_episodes": 50, "demo_batch_fraction": 0.5, "bc_pretrain_steps": 3000,
                                         "critic_pretrain_steps": 3000, "bc_weight": 10.0}}},
}


def write_experts_config(out: Path, source: Path | None = None) -> Path:
    """Copy ``source`` (default: the resolved config directory) to ``out`` with EXPERT_KEYS in its
    skill_training.yaml; returns ``out``. An existing ``out`` is an error (nothing is overwritten)."""
    import yaml

    from sim_bridge.config import config_dir

    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists; choose a new directory for the config copy")
    shutil.copytree(source or config_dir(), out)
    path = out / "skill_training.yaml"
    training = yaml.safe_load(path.read_text())
    for skill, keys in EXPERT_KEYS.items():
        training["skills"][skill].update(keys)
    path.write_text(yaml.safe_dump(training, sort_keys=False))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="a new directory for the config copy")
    args = parser.parse_args(argv)
    print(write_experts_config(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
