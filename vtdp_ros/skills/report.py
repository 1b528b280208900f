"""`vtdp skills report`: markdown table of eval figures, force box plots (F_p vs no F_p), learning curves."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from vtdp_ros.skills.checkpoints import checkpoint_path, run_dir

SKILLS = ["grasp", "rotate", "move", "lateral_move", "horizontal_pull", "open_lid"]
PAPER_SUCCESS = {"grasp": 0.98, "rotate": 0.96, "move": 0.89, "lateral_move": 0.92, "horizontal_pull": 0.95}
NEW_SKILL_TARGET = 0.9  # Skills v2: a skill the paper does not have (open_lid) must reach this success rate


def _paper_cell(skill: str) -> str:
    return f"{PAPER_SUCCESS[skill]:.2f}" if skill in PAPER_SUCCESS else f"new (target {NEW_SKILL_TARGET:.2f})"


def _action_axes(skill: str) -> list[str]:
    from sim_bridge.skill_envs.base import load_skill_config

    return list(load_skill_config(skill).action_axes)


def _fmt(value: float | int | None, digits: int = 3) -> str:
    """Figures of older eval.json files may lack the whole-hand keys: shown as n/a."""
    return "n/a" if value is None else f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _families_cell(figures: dict) -> str:
    """'block 1.00, knob 0.98, cup* 0.95': success per object family, * where a family expert served it."""
    experts = set(figures.get("family_experts", []))
    by_family = figures.get("success_by_family") or {}
    return ", ".join(f"{family}{'*' if family in experts else ''} {rate:.2f}" for family, rate in by_family.items()) \
        or "n/a"


def _eval_figures(skill: str, force_penalty: bool, models_dir: Path | None, episodes: int) -> dict | None:
    out = run_dir(skill, force_penalty, models_dir)
    if not checkpoint_path(skill, force_penalty, models_dir).exists():
        return None
    if not (out / "eval.json").exists():
        from vtdp_ros.skills.evaluate import evaluate_skill

        evaluate_skill(skill, force_penalty, episodes, models_dir, save=True)
    figures = json.loads((out / "eval.json").read_text())
    figures["forces"] = np.load(out / "eval_contact_forces_n.npy")
    return figures


VARIANTS = ("force_penalty", "no_force_penalty")


def load_vask_force_samples(episodes_dir: Path) -> dict[str, dict[str, dict[str, list[float]]]]:
    """{task: {variant: {"pad": [...], "hand": [...]}}} from `vtdp vask run --episodes-out` files named
    <TASK>_<variant>.json in ``episodes_dir`` (contact steps of every episode, planned or not, pooled)."""
    samples: dict[str, dict[str, dict[str, list[float]]]] = {}
    for path in sorted(Path(episodes_dir).glob("*.json")):
        task, _, variant = path.stem.partition("_")
        if variant not in VARIANTS:
            continue
        try:
            episodes = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path}: not a `vtdp vask run --episodes-out` file ({error})") from error
        if not isinstance(episodes, list):
            raise ValueError(f"{path}: expected a list of episodes (`vtdp vask run --episodes-out`)")
        pads, hand = [], []
        for episode in episodes:
            execution = episode.get("execution") or {}
            if "contact_force_samples_n" not in execution and execution:
                raise ValueError(f"{path}: episode seed {episode.get('seed')} has no contact_force_samples_n; "
                                 "re-run `vtdp vask run --episodes-out` with this version")
            pads += execution.get("contact_force_samples_n", [])
            hand += execution.get("hand_force_samples_n", [])
        samples.setdefault(task, {})[variant] = {"pad": pads, "hand": hand}
    if not samples:
        raise ValueError(f"{episodes_dir}: no <TASK>_force_penalty.json / <TASK>_no_force_penalty.json files")
    return samples


def plot_vask_forces(samples: dict[str, dict[str, dict[str, list[float]]]], path: Path) -> Path:
    """The paper's long-horizon force figure: pad and whole-hand force distributions (contact steps only) over
    `vask run` episodes of each task, executed with the F_p skills vs the no-F_p skills."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted(samples)
    fig, axes = plt.subplots(2, len(tasks), figsize=(max(3.2 * len(tasks), 6.5), 6.0), constrained_layout=True,
                             squeeze=False)
    for column, task in enumerate(tasks):
        for row, (kind, label) in enumerate((("pad", "pad force (N)"), ("hand", "whole-hand force (N)"))):
            axis = axes[row, column]
            data, labels, colours = [], [], []
            for variant, name, colour in (("no_force_penalty", "w/o F_p", "tab:blue"),
                                          ("force_penalty", "with F_p", "tab:red")):
                values = samples[task].get(variant, {}).get(kind, [])
                if values:
                    data.append(values)
                    labels.append(f"{name}\n(n={len(values)})")
                    colours.append(colour)
            if data:
                boxes = axis.boxplot(data, tick_labels=labels, patch_artist=True, showfliers=False)
                for patch, colour in zip(boxes["boxes"], colours, strict=True):
                    patch.set_facecolor(colour)
                    patch.set_alpha(0.6)
            else:
                axis.text(0.5, 0.5, "not run", ha="center", va="center", transform=axis.transAxes)
            axis.set_ylabel(label)
            if row == 0:
                axis.set_title(task)
    fig.suptitle("vask run episodes: F_p skills vs no-F_p skills\n(contact steps only)", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(out_dir: Path, models_dir: Path | None = None, episodes: int = 100,
                 vask_episodes_dir: Path | None = None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    rows, box_data = [], []
    for skill in SKILLS:
        with_fp = _eval_figures(skill, True, models_dir, episodes)
        without_fp = _eval_figures(skill, False, models_dir, episodes)
        for figures in (with_fp, without_fp):
            if figures is not None:
                rows.append(figures)
        box_data.append((skill, with_fp, without_fp))
    lines = ["| skill | variant | action dims | episodes | success rate | paper | mean pad force (N) | "
             "p95 pad force (N) | max pad force (N) | mean hand force (N) | max hand force (N) | protective stops | "
             "success by family |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        axes = r.get("action_axes") or _action_axes(r["skill"])
        lines.append(f"| {r['skill']} | {r['variant']} | {len(axes)} ({', '.join(axes)}) | {r['episodes']} | "
                     f"{r['success_rate']:.2f} | {_paper_cell(r['skill'])} | {r['mean_contact_force_n']:.3f} | "
                     f"{r['p95_contact_force_n']:.3f} | {r['max_contact_force_n']:.3f} | "
                     f"{_fmt(r.get('mean_hand_force_n'))} | {_fmt(r.get('max_hand_force_n'))} | "
                     f"{_fmt(r.get('protective_stops'))} | {_families_cell(r)} |")
    lines.append("")
    lines.append("Action dims: the skill's active axes of the paper's 7-D TCP command {ax, ay, az, arx, ary, arz, ac} "
                 "(the other axes are held at zero); the paper's skills act on the full 7-D command. Pad force: both "
                 "GelSight pads, contact periods only (as the paper); hand force: every robot link vs the task "
                 "object, control steps with any such contact. Success by family: a family marked * has a policy of "
                 "its own (a family expert, `family_experts` in config/skill_training.yaml), the others share the "
                 "skill's base policy.")
    lines.append("")
    lines.append("Force reduction with F_p (mean contact force, vs the no-F_p ablation):")
    for skill, with_fp, without_fp in box_data:
        if with_fp and without_fp and without_fp["mean_contact_force_n"] > 0:
            reduction = 1 - with_fp["mean_contact_force_n"] / without_fp["mean_contact_force_n"]
            line = f"- {skill}: {reduction * 100:.0f}% lower"
            if with_fp.get("mean_hand_force_n") is not None and without_fp.get("mean_hand_force_n"):
                hand = 1 - with_fp["mean_hand_force_n"] / without_fp["mean_hand_force_n"]
                line += f" (mean hand force: {hand * 100:.0f}% lower)"
            lines.append(line)
    table_path = out_dir / "skills_eval.md"
    table_path.write_text("\n".join(lines) + "\n")

    fig, axes = plt.subplots(1, len(SKILLS), figsize=(3.2 * len(SKILLS), 3.6), constrained_layout=True)
    for axis, (skill, with_fp, without_fp) in zip(axes, box_data, strict=True):
        data, labels, colours = [], [], []
        for figures, label, colour in ((without_fp, "w/o F_p", "tab:blue"), (with_fp, "with F_p", "tab:red")):
            if figures is not None and len(figures["forces"]):
                data.append(figures["forces"])
                labels.append(label)
                colours.append(colour)
        if data:
            boxes = axis.boxplot(data, tick_labels=labels, patch_artist=True, showfliers=False)
            for patch, colour in zip(boxes["boxes"], colours, strict=True):
                patch.set_facecolor(colour)
                patch.set_alpha(0.6)
        axis.set_title(skill)
        axis.set_ylabel("contact force per pad (N)")
    fig.suptitle("Contact force during skill execution (contact periods only)")
    box_path = out_dir / "contact_force_boxplots.png"
    fig.savefig(box_path, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, len(SKILLS), figsize=(3.2 * len(SKILLS), 5.5), constrained_layout=True, sharex="col")
    for column, skill in enumerate(SKILLS):
        for force_penalty, colour, label in ((True, "tab:red", "with F_p"), (False, "tab:blue", "w/o F_p")):
            path = run_dir(skill, force_penalty, models_dir) / "episodes.csv"
            if not path.exists():
                continue
            with path.open() as handle:
                records = list(csv.DictReader(handle))
            if not records:
                continue
            steps = np.array([float(r["timesteps"]) for r in records])
            returns = np.array([float(r["episode_return"]) for r in records])
            success = np.array([float(r["success"]) for r in records])
            window = max(1, len(records) // 30)
            kernel = np.ones(window) / window
            axes[0, column].plot(steps[window - 1:], np.convolve(returns, kernel, "valid"), colour, label=label)
            axes[1, column].plot(steps[window - 1:], np.convolve(success, kernel, "valid"), colour, label=label)
        axes[0, column].set_title(skill)
        axes[1, column].set_xlabel("environment steps")
    axes[0, 0].set_ylabel("episode return")
    axes[1, 0].set_ylabel("training success rate")
    axes[0, 0].legend()
    curves_path = out_dir / "learning_curves.png"
    fig.savefig(curves_path, dpi=110)
    plt.close(fig)
    paths = [table_path, box_path, curves_path]
    if vask_episodes_dir is not None:
        paths.append(plot_vask_forces(load_vask_force_samples(vask_episodes_dir), out_dir / "task_contact_forces.png"))
    return paths
