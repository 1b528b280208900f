"""Reward terms of the force-aware atomic skills, one named function per term.

The grasp reward follows the paper: R = T - tanh(D_e) + PC_p + H_r + C_r + F_p + S_r. The other skills
reuse the same structure for their own objective (distance-to-goal term, contact term, force penalty,
success bonus). Every term returns a float; weights come from config/skill_training.yaml.
"""

from __future__ import annotations

import numpy as np


def time_penalty(weight: float) -> float:
    """T: a constant cost per step, so faster completion scores higher (weight > 0)."""
    return -abs(weight)


def distance_term(distance_m: float, scale_per_m: float) -> float:
    """-tanh(D_e): smooth, bounded attraction towards the goal (finger-object distance for grasp)."""
    return -float(np.tanh(scale_per_m * max(0.0, distance_m)))


def premature_closure_penalty(commanded_width_m: float, object_width_m: float, distance_m: float,
                              near_m: float, weight: float) -> float:
    """PC_p: penalise closing the gripper below the object's width while still away from the object."""
    if distance_m <= near_m:
        return 0.0
    closure_m = max(0.0, object_width_m + 0.005 - commanded_width_m)
    return -weight * closure_m / 0.01


def height_reward(lift_m: float, target_lift_m: float, weight: float, grasped: bool) -> float:
    """H_r: reward for the lifted height (only while grasped, so knocking the object up pays nothing)."""
    if not grasped:
        return 0.0
    return weight * float(np.clip(lift_m / target_lift_m, 0.0, 1.0))


def contact_reward(left_in_contact: bool, right_in_contact: bool, weight: float) -> float:
    """C_r: reward for holding the object with both pads."""
    return weight if (left_in_contact and right_in_contact) else 0.0


def force_penalty(normal_forces_n: list[float], shear_forces_n: list[float], free_n: float, weight_per_n: float,
                  limit_n: float, over_limit_weight_per_n: float, enabled: bool = True) -> float:
    """F_p: cost of excessive contact force, from the mean over the pads of |(normal, shear)|.

    Force up to `free_n` (what a gentle, secure hold needs) is free; above it the cost is linear, and
    steeper again above `limit_n`. `enabled=False` is the no-F_p ablation: the term is removed.
    """
    if not enabled:
        return 0.0
    magnitudes = [float(np.hypot(n, s)) for n, s in zip(normal_forces_n, shear_forces_n, strict=True)]
    mean_n = float(np.mean(magnitudes)) if magnitudes else 0.0
    return -weight_per_n * max(0.0, mean_n - free_n) - over_limit_weight_per_n * max(0.0, mean_n - limit_n)


def whole_hand_force_n(pad_force_n: float, n_pads: int, unsensed_force_n: float, environment_force_n: float,
                       unsensed_weight: float, environment_weight: float) -> float:
    """The force F_p is charged on: per-pad mean pad force + weighted unsensed + weighted environment force.

    ``pad_force_n`` is the summed |contact force| on all pads (one pad's share is pad_force_n / n_pads, as the
    per-pad mean of :func:`force_penalty`); ``unsensed_force_n`` is the hand-object force through every other
    robot link (fingers, gripper body, wrist: the pads do not see it), ``environment_force_n`` the robot
    against the table / fixed bodies. A newton through a finger costs ``unsensed_weight`` >= 1, at least as
    much as a newton through the pads (1 / n_pads each), so moving the push from the pads to the fingers
    cannot lower the penalty.
    """
    if n_pads < 1:
        raise ValueError(f"n_pads must be >= 1, got {n_pads}")
    if unsensed_weight < 1.0 or environment_weight < 0.0:
        raise ValueError(f"unsensed_weight must be >= 1 (the pads' weight per newton is 1/{n_pads}) and "
                         f"environment_weight >= 0; got {unsensed_weight}, {environment_weight}")
    return (max(0.0, pad_force_n) / n_pads + unsensed_weight * max(0.0, unsensed_force_n)
            + environment_weight * max(0.0, environment_force_n))


def excess_force_penalty(force_n: float, free_n: float, weight_per_n: float, limit_n: float,
                         over_limit_weight_per_n: float, enabled: bool = True) -> float:
    """F_p on one force value (e.g. :func:`whole_hand_force_n`): free up to free_n, linear, steeper above limit_n."""
    if not enabled:
        return 0.0
    return -weight_per_n * max(0.0, force_n - free_n) - over_limit_weight_per_n * max(0.0, force_n - limit_n)


def slip_penalty(slip_growth_rad: float, weight_per_rad: float) -> float:
    """Cost of the held object slipping in the grip: how much further the object lags the gripper's turn this
    step (rad; only growth counts, so a slip already happened is charged once, where it happened)."""
    return -abs(weight_per_rad) * max(0.0, slip_growth_rad)


def success_bonus(success: bool, weight: float) -> float:
    """S_r: a large one-off reward when the skill's success condition is met."""
    return weight if success else 0.0


def failure_penalty(failed: bool, weight: float) -> float:
    """Cost of an unrecoverable failure (object dropped / knocked away); ends the episode."""
    return -abs(weight) if failed else 0.0
