"""Whole-hand contact accounting: every contact between a robot link and the world, every physics substep.

The GelSight pads see only what touches the gel. A policy can also press the rigid fingers or the wrist
into an object or the table; that force is real (it crushes objects, trips a real UR5's protective stop)
but no tactile sensor sees it. Here every robot-link contact is classified and summed:

- hand-object force: robot link vs a movable or articulated task object (a free body, or a link that is
  connected to its base through at least one non-fixed joint: drawer, lid, knob), split into
  pad force (contacts on a gel pad link: what the GelSight sees) and unsensed force (all other links);
- environment force: robot link vs the table or any other fixed body / fixed link (cabinet carcass,
  platform, box body).

Force of one contact point = |normal + both friction directions| (N); a class's force is the sum over its
contact points. On a pad the force is further split along the pad's gel normal (pad +z): normal
component and the rest (shear).

Per control step the substep values are kept as maxima and means (:class:`ContactAccounting`);
:class:`ProtectiveStop` checks every substep against the configured limits.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pybullet as p

from sim_bridge.config import ConfigError, config_dir, load_yaml

HAND_OBJECT = "hand_object"
ENVIRONMENT = "environment"


@dataclasses.dataclass
class SubstepContacts:
    """The contact forces of one physics substep (N)."""

    pad_force_n: float = 0.0           # hand-object force on the gel pads (both pads)
    unsensed_force_n: float = 0.0      # hand-object force on every other robot link
    environment_force_n: float = 0.0   # robot links vs the table / fixed bodies
    pad_normal_force_n: float = 0.0    # component of the pad force along the pad normals
    pad_shear_force_n: float = 0.0     # the rest of the pad force
    environment_link: str | None = None  # robot link carrying most of the environment force
    unsensed_link: str | None = None     # robot link carrying most of the unsensed force

    @property
    def hand_object_force_n(self) -> float:
        return self.pad_force_n + self.unsensed_force_n


@dataclasses.dataclass
class ContactAccounting:
    """Per control step: per-substep maxima and means of the whole-hand contact forces (N)."""

    substeps: int = 0
    max_hand_object_force_n: float = 0.0
    mean_hand_object_force_n: float = 0.0
    max_pad_force_n: float = 0.0
    mean_pad_force_n: float = 0.0
    max_unsensed_force_n: float = 0.0
    mean_unsensed_force_n: float = 0.0
    max_environment_force_n: float = 0.0
    mean_environment_force_n: float = 0.0
    max_pad_normal_force_n: float = 0.0
    max_pad_shear_force_n: float = 0.0
    environment_link: str | None = None   # link of the largest environment-force substep
    unsensed_link: str | None = None      # link of the largest unsensed-force substep

    @property
    def hand_contact(self) -> bool:
        """Any hand-object contact during this control step (the whole-hand contact-periods rule)."""
        return self.max_hand_object_force_n > 0.0

    @classmethod
    def from_substeps(cls, substeps: list[SubstepContacts]) -> ContactAccounting:
        if not substeps:
            return cls()
        hand = np.array([s.hand_object_force_n for s in substeps])
        pad = np.array([s.pad_force_n for s in substeps])
        unsensed = np.array([s.unsensed_force_n for s in substeps])
        env = np.array([s.environment_force_n for s in substeps])
        return cls(
            substeps=len(substeps),
            max_hand_object_force_n=float(hand.max()), mean_hand_object_force_n=float(hand.mean()),
            max_pad_force_n=float(pad.max()), mean_pad_force_n=float(pad.mean()),
            max_unsensed_force_n=float(unsensed.max()), mean_unsensed_force_n=float(unsensed.mean()),
            max_environment_force_n=float(env.max()), mean_environment_force_n=float(env.mean()),
            max_pad_normal_force_n=max(s.pad_normal_force_n for s in substeps),
            max_pad_shear_force_n=max(s.pad_shear_force_n for s in substeps),
            environment_link=substeps[int(env.argmax())].environment_link,
            unsensed_link=substeps[int(unsensed.argmax())].unsensed_link)


class ContactMonitor:
    """Classifies and sums the robot's contacts in one PyBullet world (see the module docstring)."""

    def __init__(self, client: int, robot_body: int, pad_links: dict[str, int], link_names: dict[int, str]) -> None:
        self.client = client
        self.robot_body = robot_body
        self.pad_link_to_name = {link: name for name, link in pad_links.items()}
        self.link_names = link_names
        self._movable: dict[tuple[int, int], bool] = {}

    def forget_bodies(self) -> None:
        """Drop the per-body classification cache (bodies were removed: PyBullet may reuse their ids)."""
        self._movable.clear()

    def is_movable(self, body: int, link: int) -> bool:
        """True for a free body or a link behind a non-fixed joint; False for the table / fixed parts."""
        key = (body, link)
        if key not in self._movable:
            movable = p.getDynamicsInfo(body, -1, physicsClientId=self.client)[0] > 0.0  # fixed base: mass 0
            j = link
            while not movable and j >= 0:
                info = p.getJointInfo(body, j, physicsClientId=self.client)
                movable = info[2] != p.JOINT_FIXED
                j = info[16]  # parent link index
            self._movable[key] = movable
        return self._movable[key]

    def measure(self) -> SubstepContacts:
        """The current contact forces (call right after a physics step)."""
        out = SubstepContacts()
        pad_normals: dict[int, np.ndarray] = {}
        env_by_link: dict[int, float] = {}
        unsensed_by_link: dict[int, float] = {}
        for c in p.getContactPoints(bodyA=self.robot_body, physicsClientId=self.client):
            body_b, link_a, link_b = c[2], c[3], c[4]
            if body_b == self.robot_body:
                continue  # self-contact
            force_vec = np.asarray(c[7]) * c[9] + np.asarray(c[11]) * c[10] + np.asarray(c[13]) * c[12]
            magnitude = float(np.linalg.norm(force_vec))
            if magnitude <= 0.0:
                continue
            if not self.is_movable(body_b, link_b):
                out.environment_force_n += magnitude
                env_by_link[link_a] = env_by_link.get(link_a, 0.0) + magnitude
                continue
            if link_a in self.pad_link_to_name:
                if link_a not in pad_normals:
                    orientation = p.getLinkState(self.robot_body, link_a, physicsClientId=self.client)[5]
                    pad_normals[link_a] = np.asarray(p.getMatrixFromQuaternion(orientation)).reshape(3, 3)[:, 2]
                normal_n = abs(float(force_vec @ pad_normals[link_a]))
                out.pad_force_n += magnitude
                out.pad_normal_force_n += normal_n
                out.pad_shear_force_n += float(np.sqrt(max(0.0, magnitude ** 2 - normal_n ** 2)))
            else:
                out.unsensed_force_n += magnitude
                unsensed_by_link[link_a] = unsensed_by_link.get(link_a, 0.0) + magnitude
        if env_by_link:
            out.environment_link = self.link_names.get(max(env_by_link, key=env_by_link.get), "?")
        if unsensed_by_link:
            out.unsensed_link = self.link_names.get(max(unsensed_by_link, key=unsensed_by_link.get), "?")
        return out


@dataclasses.dataclass(frozen=True)
class ProtectiveStopLimits:
    """config/safety.yaml protective_stop (defaults where the section is absent)."""

    max_environment_force_n: float = 150.0
    max_hand_object_force_n: float = 40.0
    window_substeps: int = 1   # 1: any single substep over a limit stops; N: the mean of the last N substeps


def load_protective_stop_limits(directory: Path | None = None) -> ProtectiveStopLimits:
    """The protective-stop limits from config/safety.yaml; ConfigError naming a bad key."""
    path = (Path(directory) if directory is not None else config_dir()) / "safety.yaml"
    section = load_yaml(path).get("protective_stop", {}) if path.is_file() else {}
    if not isinstance(section, dict):
        raise ConfigError(f"{path.name}: protective_stop must be a mapping")
    unknown = set(section) - {f.name for f in dataclasses.fields(ProtectiveStopLimits)}
    if unknown:
        raise ConfigError(f"{path.name}: protective_stop has unknown key(s) {sorted(unknown)}")
    values: dict[str, float | int] = {}
    for key, value in section.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise ConfigError(f"{path.name}: protective_stop.{key} must be a number > 0, got {value!r}")
        if key == "window_substeps":
            if int(value) != value:
                raise ConfigError(f"{path.name}: protective_stop.window_substeps must be an integer >= 1, "
                                  f"got {value!r}")
            values[key] = int(value)
        else:
            values[key] = float(value)
    return ProtectiveStopLimits(**values)


@dataclasses.dataclass
class ProtectiveStopEvent:
    """Why and when the protective stop tripped."""

    reason: str                 # "environment_force" | "hand_object_force"
    force_n: float              # the substep value that tripped it
    limit_n: float
    link: str | None            # the robot link carrying the largest share of that force
    sim_time_s: float

    def to_dict(self) -> dict:
        return {"reason": self.reason, "force_n": round(self.force_n, 3), "limit_n": self.limit_n,
                "link": self.link, "sim_time_s": round(self.sim_time_s, 4)}


def windowed_mean(window: list[SubstepContacts]) -> SubstepContacts:
    """The mean of consecutive substeps (the links named are those of the latest substep)."""
    last = window[-1]
    return SubstepContacts(
        pad_force_n=float(np.mean([c.pad_force_n for c in window])),
        unsensed_force_n=float(np.mean([c.unsensed_force_n for c in window])),
        environment_force_n=float(np.mean([c.environment_force_n for c in window])),
        pad_normal_force_n=float(np.mean([c.pad_normal_force_n for c in window])),
        pad_shear_force_n=float(np.mean([c.pad_shear_force_n for c in window])),
        environment_link=last.environment_link, unsensed_link=last.unsensed_link)


def check_protective_stop(contacts: SubstepContacts, limits: ProtectiveStopLimits,
                          sim_time_s: float) -> ProtectiveStopEvent | None:
    """The event when this substep exceeds a limit (environment force checked first), else None."""
    if contacts.environment_force_n > limits.max_environment_force_n:
        return ProtectiveStopEvent("environment_force", contacts.environment_force_n,
                                   limits.max_environment_force_n, contacts.environment_link, sim_time_s)
    if contacts.hand_object_force_n > limits.max_hand_object_force_n:
        link = contacts.unsensed_link if contacts.unsensed_force_n > contacts.pad_force_n else "gelsight_pads"
        return ProtectiveStopEvent("hand_object_force", contacts.hand_object_force_n,
                                   limits.max_hand_object_force_n, link, sim_time_s)
    return None


class ForceStatistics:
    """Episode statistics over control steps: the whole-hand contact-periods rule.

    mean_hand_force_n: mean over the control steps with any hand-object contact of that step's mean
    (over substeps) hand-object force; max_hand_force_n: the largest substep hand-object force.
    """

    def __init__(self) -> None:
        self.contact_step_means_n: list[float] = []
        self.max_hand_force_n = 0.0
        self.max_environment_force_n = 0.0

    def add(self, accounting: ContactAccounting) -> None:
        if accounting.hand_contact:
            self.contact_step_means_n.append(accounting.mean_hand_object_force_n)
        self.max_hand_force_n = max(self.max_hand_force_n, accounting.max_hand_object_force_n)
        self.max_environment_force_n = max(self.max_environment_force_n, accounting.max_environment_force_n)

    def extend(self, other: ForceStatistics) -> None:
        self.contact_step_means_n.extend(other.contact_step_means_n)
        self.max_hand_force_n = max(self.max_hand_force_n, other.max_hand_force_n)
        self.max_environment_force_n = max(self.max_environment_force_n, other.max_environment_force_n)

    @property
    def mean_hand_force_n(self) -> float:
        return float(np.mean(self.contact_step_means_n)) if self.contact_step_means_n else 0.0
