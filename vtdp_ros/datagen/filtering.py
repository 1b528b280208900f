"""The paper's demo filter and the output directory's manifest.

Keep an episode only if the task succeeded and its contact force was low: mean (both pads, contact periods
only) <= max_mean_contact_force_n and peak <= max_peak_contact_force_n. Kept bags stay at
``<out>/<episode_id>``; rejected ones move to ``<out>/rejected/<episode_id>`` (kept for inspection).
``<out>/manifest.json`` holds one entry per episode and is rewritten atomically after every episode.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

# reject reasons (keys of the run's {reason: count})
EXECUTION_ERROR = "execution_error"
PLAN_FAILED = "plan_failed"
TASK_FAILED = "task_failed"
NO_CONTACT = "no_contact"
MEAN_FORCE = "mean_contact_force_above_max"
PEAK_FORCE = "peak_contact_force_above_max"
HAND_MEAN_FORCE = "mean_hand_force_above_max"
HAND_PEAK_FORCE = "peak_hand_force_above_max"
MANIFEST = "manifest.json"
REJECTED_DIR = "rejected"


def judge(task_success: bool, mean_force_n: float | None, peak_force_n: float | None, max_mean_n: float | None,
          max_peak_n: float | None, error: str | None = None, planned: bool = True, *,
          hand_mean_n: float | None = None, hand_peak_n: float | None = None,
          max_hand_mean_n: float | None = None, max_hand_peak_n: float | None = None) -> str | None:
    """The reject reason, or None when the episode is kept. Checked in this order: planning, execution
    error, task success, contact (a success without any contact is not a manipulation demo), mean, peak.
    A limit of None switches that force check off (null in config/datagen.yaml)."""
    if not planned:
        return PLAN_FAILED
    if error is not None:
        return EXECUTION_ERROR
    if not task_success:
        return TASK_FAILED
    if mean_force_n is None or peak_force_n is None:
        return NO_CONTACT
    if max_mean_n is not None and mean_force_n > max_mean_n:
        return MEAN_FORCE
    if max_peak_n is not None and peak_force_n > max_peak_n:
        return PEAK_FORCE
    # The whole hand (sim_bridge.contacts): force through the fingers / gripper body counts too.
    if max_hand_mean_n is not None and hand_mean_n is not None and hand_mean_n > max_hand_mean_n:
        return HAND_MEAN_FORCE
    if max_hand_peak_n is not None and hand_peak_n is not None and hand_peak_n > max_hand_peak_n:
        return HAND_PEAK_FORCE
    return None


@dataclasses.dataclass
class ManifestEntry:
    episode_id: str
    task: str
    seed: int
    bag: str | None                    # relative to the manifest's folder; None when nothing was recorded
    kept: bool
    reject_reason: str | None
    task_success: bool
    path_length_steps: int | None      # the executor's control steps (what the paper's path length counts)
    recorded_steps: int                # control steps in the bag (path length + settle steps)
    mean_contact_force_n: float | None
    peak_contact_force_n: float | None
    plan_skills: list[str]
    failure: str | None = None         # the executor's failure / the error / the planning error
    seconds: float = 0.0
    mean_hand_force_n: float | None = None  # whole hand, control steps with hand-object contact
    peak_hand_force_n: float | None = None  # whole hand, largest physics substep
    protective_stop: bool = False
    replans: int = 0                   # plans asked for after failed steps (the demo shows the recovery)

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        for key in ("mean_contact_force_n", "peak_contact_force_n", "mean_hand_force_n", "peak_hand_force_n"):
            if data[key] is not None:
                data[key] = round(float(data[key]), 4)
        data["seconds"] = round(float(data["seconds"]), 2)
        return data


class Manifest:
    """manifest.json of an output folder: entries by episode_id, in recording order."""

    def __init__(self, out_dir: Path, filter_config: dict[str, float]) -> None:
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / MANIFEST
        self.filter = dict(filter_config)
        self.entries: dict[str, dict[str, Any]] = {}
        if self.path.is_file():
            try:
                episodes = json.loads(self.path.read_text()).get("episodes", [])
                for entry in episodes:
                    self.entries[entry["episode_id"]] = entry
            except (ValueError, AttributeError, TypeError, KeyError) as error:
                raise ValueError(f"{self.path}: not a datagen manifest ({type(error).__name__}: {error}); "
                                 "move it away or choose another --out") from None

    def add(self, entry: ManifestEntry) -> None:
        self.entries[entry.episode_id] = entry.to_dict()
        self.write()

    def write(self) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        data = {"version": 1, "filter": self.filter, "episodes": list(self.entries.values())}
        tmp = self.path.with_name(f".{MANIFEST}.tmp")
        # tmp + fsync + rename + fsync of the folder: after a crash or power loss the manifest is the old or
        # the new one, never a torn file
        with open(tmp, "w") as handle:
            handle.write(json.dumps(data, indent=1))
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, self.path)
        folder = os.open(self.out_dir, os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)


def place_bag(out_dir: Path, bag_path: Path, kept: bool) -> Path:
    """Leave a kept bag where it is; move a rejected one to ``rejected/`` (a directory rename)."""
    if kept:
        return bag_path
    target = Path(out_dir) / REJECTED_DIR / bag_path.name
    target.parent.mkdir(parents=True, exist_ok=True)
    bag_path.rename(target)
    return target
