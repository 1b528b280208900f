"""Every reward term of the force-aware skills, on its own."""

import math

import pytest

from sim_bridge.skill_envs import rewards


def test_time_penalty_is_a_negative_constant():
    assert rewards.time_penalty(0.02) == pytest.approx(-0.02)
    assert rewards.time_penalty(-0.02) == pytest.approx(-0.02)


def test_distance_term_is_minus_tanh_and_bounded():
    assert rewards.distance_term(0.0, 8.0) == 0.0
    assert rewards.distance_term(0.1, 8.0) == pytest.approx(-math.tanh(0.8))
    assert rewards.distance_term(0.05, 8.0) > rewards.distance_term(0.1, 8.0) > -1.0
    assert rewards.distance_term(100.0, 8.0) == pytest.approx(-1.0)


def test_premature_closure_penalised_only_when_far_and_closed():
    near = rewards.premature_closure_penalty(0.01, 0.04, distance_m=0.005, near_m=0.015, weight=0.3)
    far_open = rewards.premature_closure_penalty(0.08, 0.04, distance_m=0.1, near_m=0.015, weight=0.3)
    far_closed = rewards.premature_closure_penalty(0.02, 0.04, distance_m=0.1, near_m=0.015, weight=0.3)
    assert near == 0.0 and far_open == 0.0
    assert far_closed == pytest.approx(-0.3 * (0.045 - 0.02) / 0.01)


def test_height_reward_needs_a_grasp_and_saturates_at_target():
    assert rewards.height_reward(0.03, 0.05, 2.0, grasped=False) == 0.0
    assert rewards.height_reward(0.025, 0.05, 2.0, grasped=True) == pytest.approx(1.0)
    assert rewards.height_reward(0.2, 0.05, 2.0, grasped=True) == pytest.approx(2.0)
    assert rewards.height_reward(-0.01, 0.05, 2.0, grasped=True) == 0.0


def test_contact_reward_requires_both_pads():
    assert rewards.contact_reward(True, True, 0.25) == 0.25
    assert rewards.contact_reward(True, False, 0.25) == 0.0
    assert rewards.contact_reward(False, False, 0.25) == 0.0


def test_force_penalty_grows_with_excess_force_and_is_removed_by_the_ablation_switch():
    gentle = rewards.force_penalty([1.0, 1.0], [0.0, 0.0], 1.5, 0.1, 6.0, 0.3)
    firm = rewards.force_penalty([5.0, 5.0], [0.0, 0.0], 1.5, 0.1, 6.0, 0.3)
    over = rewards.force_penalty([10.0, 10.0], [0.0, 0.0], 1.5, 0.1, 6.0, 0.3)
    assert gentle == 0.0 and firm == pytest.approx(-0.35)
    assert over == pytest.approx(-0.85 - 0.3 * 4.0)
    assert rewards.force_penalty([3.0, 4.0], [4.0, 3.0], 0.0, 0.1, 100.0, 0.0) == pytest.approx(-0.5)  # |(n, s)| = 5
    assert rewards.force_penalty([10.0, 10.0], [0.0, 0.0], 1.5, 0.1, 6.0, 0.3, enabled=False) == 0.0


def test_success_bonus_and_failure_penalty():
    assert rewards.success_bonus(True, 10.0) == 10.0 and rewards.success_bonus(False, 10.0) == 0.0
    assert rewards.failure_penalty(True, 5.0) == -5.0 and rewards.failure_penalty(False, 5.0) == 0.0


def test_whole_hand_force_charges_unsensed_and_environment_force():
    # Per-pad mean of the pad force (two pads), plus the weighted unsensed and environment forces.
    assert rewards.whole_hand_force_n(8.0, 2, 0.0, 0.0, 1.5, 1.0) == pytest.approx(4.0)
    assert rewards.whole_hand_force_n(8.0, 2, 2.0, 3.0, 1.5, 1.0) == pytest.approx(4.0 + 3.0 + 3.0)
    with pytest.raises(ValueError, match="unsensed_weight"):
        rewards.whole_hand_force_n(1.0, 2, 1.0, 0.0, 0.5, 1.0)
    with pytest.raises(ValueError, match="n_pads"):
        rewards.whole_hand_force_n(1.0, 0, 1.0, 0.0, 1.5, 1.0)


@pytest.mark.parametrize("total_n", [2.0, 6.0, 20.0])
def test_pushing_through_the_fingers_never_lowers_the_force_penalty(total_n):
    # The same total hand-object force, moved from the pads to the rigid fingers, must not cost less.
    def penalty(pad_n: float, finger_n: float) -> float:
        force = rewards.whole_hand_force_n(pad_n, 2, finger_n, 0.0, 1.0, 1.0)
        return rewards.excess_force_penalty(force, 1.5, 0.1, 6.0, 0.3)

    costs = [penalty(total_n * (1 - share), total_n * share) for share in (0.0, 0.25, 0.5, 0.8, 1.0)]
    assert all(later <= earlier for earlier, later in zip(costs[:-1], costs[1:], strict=True))


def test_excess_force_penalty_is_free_then_linear_then_steeper_and_off_in_the_ablation():
    assert rewards.excess_force_penalty(1.0, 1.5, 0.1, 6.0, 0.3) == 0.0
    assert rewards.excess_force_penalty(5.0, 1.5, 0.1, 6.0, 0.3) == pytest.approx(-0.35)
    assert rewards.excess_force_penalty(10.0, 1.5, 0.1, 6.0, 0.3) == pytest.approx(-0.85 - 1.2)
    assert rewards.excess_force_penalty(10.0, 1.5, 0.1, 6.0, 0.3, enabled=False) == 0.0


def test_slip_penalty_charges_only_where_the_slip_grows():
    assert rewards.slip_penalty(0.1, 20.0) == pytest.approx(-2.0)
    assert rewards.slip_penalty(-0.1, 20.0) == 0.0   # the object catching up again is not paid back
    assert rewards.slip_penalty(0.1, 0.0) == 0.0
