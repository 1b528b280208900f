"""The VASK plan executor: skill envs bound to a task scene, a plan executed end to end, clear binding errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.tasks.cabinet_place import object_inside_drawer
from sim_bridge.world import SimWorld
from vtdp_ros.skills.checkpoints import CheckpointError, load_policy
from vtdp_ros.skills.executor import APPROACH, ExecutionObserver, PlanBindingError, PlanExecutor, bound_skill_env

REPO = Path(__file__).resolve().parents[2]
OS_PLAN = [SkillStep("grasp", {"target_object": "block"}), SkillStep("move", {"target_object": "platform"}),
           SkillStep("open", {})]


def _plan(steps: list[SkillStep], task: str = "OS") -> SkillPlan:
    return SkillPlan(plan_id="test", instruction="test", steps=steps, task=task)


@pytest.fixture()
def os_world():
    world = SimWorld(seed=0)
    world.reset(task="OS", seed=0)
    yield world
    world.close()


def _body_positions(world: SimWorld) -> dict[int, np.ndarray]:
    return {b: np.asarray(p.getBasePositionAndOrientation(b, physicsClientId=world.client)[0])
            for b in world.task_bodies}


@pytest.mark.parametrize("skill", ["grasp", "move", "rotate", "lateral_move"])
def test_bound_observation_has_the_policy_shape_and_keeps_the_scene(os_world, skill):
    executor = PlanExecutor(os_world)
    _, block, _ = executor.resolve("block", ("rigid",), "test")
    bodies_before = _body_positions(os_world)
    tcp_before = os_world.robot.tcp_matrix()

    def bind(env):
        env.block = block
        env.block_start = block.position(env.world).copy()
        env.no_contact_steps = 0
        env.goal = {"grasp": {"target_lift_m": 0.05}, "move": {"target_position_m": np.array([0.45, 0.1, 0.1])},
                    "rotate": {"angle_rad": 1.0},
                    "lateral_move": {"target_xy_m": np.array([0.45, 0.0]), "direction": np.array([1.0, 0.0])}}[skill]
        if skill == "rotate":
            tcp = env.world.robot.tcp_matrix()
            env.axis_base, env.tcp_rotation_start = tcp[:3, 0].copy(), tcp[:3, :3].copy()
            env.object_rotation_start = block.pose(env.world)[:3, :3].copy()

    env = bound_skill_env(skill, os_world, bind, executor.skill_config(skill))
    observation = env._observation()
    assert observation.shape == load_policy(skill).observation_space.shape
    assert env.observation_space.shape == observation.shape
    # Bound, not reset: the task's bodies are the same ones, where they were, and the arm did not move.
    assert set(_body_positions(os_world)) == set(bodies_before)
    assert all(np.allclose(bodies_before[b], q) for b, q in _body_positions(os_world).items())
    assert np.allclose(os_world.robot.tcp_matrix(), tcp_before, atol=1e-6)
    if skill == "grasp":  # the grasp observation sees the task's block: relative position and its size
        relative = (block.position(os_world) - os_world.robot.tcp_matrix()[:3, 3]) * 10
        assert np.allclose(observation[19:22], relative, atol=1e-5)
        assert observation[23] == pytest.approx(block.size_m[1] * 10)


def test_bound_horizontal_pull_observation_on_the_cp_cabinet():
    with SimWorld(seed=0) as world:
        world.reset(task="CP", seed=0)
        cabinet = world.task.cabinet

        def bind(env):
            env.cabinet = cabinet
            env.goal = {"opening_m": 0.12}

        env = bound_skill_env("horizontal_pull", world, bind)
        observation = env._observation()
        assert observation.shape == load_policy("horizontal_pull").observation_space.shape
        assert env.cabinet is cabinet and observation[-2] == pytest.approx(1.2, abs=1e-3)  # (goal - opening) * 10


def test_executor_runs_the_os_plan_and_records_every_step(os_world):
    block_start_m = os_world.task.block.position(os_world)  # before the plan: Move carries the block away
    result = PlanExecutor(os_world).execute(_plan(OS_PLAN))
    assert [(r.skill, r.kind) for r in result.records] == [
        (APPROACH, "scripted helper"), ("grasp", "learned (SAC)"), ("move", "learned (SAC)"), ("open", "primitive")]
    assert result.records[0].scripted and not any(r.scripted for r in result.records[1:])
    approach, grasp = result.records[0], result.records[1]
    assert approach.outcome == "success" and grasp.steps > 0
    # The scripted helper only brings the TCP into the grasp env's start distribution (10-20 cm away).
    start_distance_m = np.linalg.norm(np.asarray(approach.goal["tcp_position_m"]) - block_start_m)
    assert 0.10 <= start_distance_m <= 0.20 + 0.02
    assert grasp.steps <= 80 and set(grasp.contact_forces_n) == set(os_world.robot.pad_names)
    assert all(min(v) > 0.05 for v in grasp.contact_forces_n.values() if v)  # contact periods only
    assert grasp.hand_forces.max_hand_force_n > 0  # the whole hand is measured too
    assert result.control_steps == sum(r.steps for r in result.records)
    assert result.scripted_steps == approach.steps
    assert result.learned_steps + result.scripted_steps + result.primitive_steps == result.control_steps
    assert "step" not in os_world.__dict__  # the step meter gave SimWorld.step back
    figures = result.to_dict()
    new_keys = {"mean_hand_force_n", "max_hand_force_n", "protective_stop", "learned_steps", "primitive_steps"}
    assert new_keys <= set(figures)
    json.dumps(figures)


def test_os_plan_succeeds_with_the_committed_policies():
    # Seed 2: with the block + knob Grasp (gentler: 2.8 N per pad) the block-only Move drops the block of seed 0
    # and times out on seed 1 (`vtdp vask run --task OS --episodes 20 --seed 1000 --loopback`: 0.90, README).
    # Seed 0 had failed before with the base-frame Move, and stacked with the yaw-frame observation.
    with SimWorld(seed=2) as world:
        world.reset(task="OS", seed=2)
        result = PlanExecutor(world).execute(_plan(OS_PLAN))
        assert all(r.outcome == "success" and r.steps > 0 for r in result.records)
        assert result.records[2].segments >= 2  # the ~30 cm carry is split into waypoints within the trained range
        # The task's own predicate judges the end state (seed 2 stacks with the trained policies).
        assert result.task_success and world.task.success() and result.failure is None


def test_a_protective_stop_aborts_the_plan_and_is_reported(os_world):
    from sim_bridge.contacts import ProtectiveStopLimits
    from vtdp_ros.skills.executor import summarize

    # A crush limit below any real grasp force: the first hand-object contact of the grasp trips the stop.
    os_world.protective_stop_limits = ProtectiveStopLimits(max_environment_force_n=150.0, max_hand_object_force_n=0.5)
    result = PlanExecutor(os_world).execute(_plan(OS_PLAN))
    outcomes = [(r.skill, r.outcome) for r in result.records]
    assert outcomes == [(APPROACH, "success"), ("grasp", "protective_stop"), ("move", "not_run"), ("open", "not_run")]
    assert not result.task_success and result.failure == "protective_stop"
    assert result.protective_stop["reason"] == "hand_object_force" and result.protective_stop["force_n"] > 0.5
    assert result.settle_steps == 0  # nothing moves after the stop
    figures = summarize("OS", [{"planned": True, "result": result, "failure": result.failure}])
    assert figures["protective_stops"] == 1 and figures["failures"] == {"protective_stop": 1}
    link = result.protective_stop["link"]
    assert figures["protective_stop_causes"] == {f"grasp:hand_object_force:{link}": 1}  # which step, why, where
    assert figures["learned_step_share"] + figures["scripted_step_share"] + figures["primitive_step_share"] == \
        pytest.approx(1.0, abs=1e-3)
    assert figures["primitive_step_share"] == 0.0 and figures["scripted_step_share"] > 0
    assert figures["mean_hand_force_n"] > 0


class _CountingObserver(ExecutionObserver):
    def __init__(self) -> None:
        self.actions: list[np.ndarray] = []
        self.events: list[tuple[str, int, str]] = []

    def before_control_step(self, action: np.ndarray) -> None:
        self.actions.append(action)

    def skill_started(self, index, step) -> None:
        self.events.append(("started", index, step.skill))

    def skill_finished(self, index, step, records) -> None:
        self.events.append(("finished", index, step.skill))


def test_observer_sees_every_command_and_every_skill_transition(os_world):
    observer = _CountingObserver()
    result = PlanExecutor(os_world).execute(_plan(OS_PLAN), observer=observer)
    # Every command the world executed, scripted approach, primitive and settle steps included, in order.
    assert len(observer.actions) == result.control_steps + result.settle_steps
    assert all(a.shape == (7,) and np.all(np.isfinite(a)) for a in observer.actions)
    run = sorted({r.index for r in result.records if r.outcome != "not_run"})  # stops at the first failed step
    assert run == list(range(len(run))) and run
    assert observer.events == [(kind, i, OS_PLAN[i].skill) for i in run for kind in ("started", "finished")]


def test_unknown_target_object_is_named_and_nothing_moves(os_world):
    tcp_before = os_world.robot.tcp_matrix()
    executor = PlanExecutor(os_world)
    with pytest.raises(PlanBindingError, match=r"plan step 0 \(grasp\): target_object 'teapot' is not an object of "
                                               r"task OS \(scene objects: block, platform\)"):
        executor.execute(_plan([SkillStep("grasp", {"target_object": "teapot"}), *OS_PLAN[1:]]))
    with pytest.raises(PlanBindingError, match=r"plan step 1 \(move\): target_object 'drawer' is not an object"):
        executor.execute(_plan([OS_PLAN[0], SkillStep("move", {"target_object": "drawer"})]))
    with pytest.raises(PlanBindingError, match="'platform' is a platform, which this skill cannot take"):
        executor.execute(_plan([SkillStep("grasp", {"target_object": "platform"})]))
    assert np.allclose(os_world.robot.tcp_matrix(), tcp_before, atol=1e-9)


def test_missing_checkpoint_is_a_clear_error_before_anything_moves(os_world, tmp_path):
    tcp_before = os_world.robot.tcp_matrix()
    executor = PlanExecutor(os_world, models_dir=tmp_path)
    with pytest.raises(CheckpointError, match=r"no checkpoint for skill 'grasp' \(force_penalty\) at .*grasp"):
        executor.execute(_plan(OS_PLAN))
    assert np.allclose(os_world.robot.tcp_matrix(), tcp_before, atol=1e-9)


def test_cli_run_one_episode_prints_the_figures():
    run = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "vask", "run", "--task", "OS", "--episodes", "1",
                          "--loopback", "--json"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    figures = json.loads(run.stdout)
    assert {"task", "episodes", "plan_success_rate", "task_success_rate", "mean_success_path_length_steps",
            "mean_contact_force_n", "skill_step_success", "failures"} <= set(figures)
    assert figures["task"] == "OS" and figures["episodes"] == 1 and figures["plan_success_rate"] == 1.0
    assert {APPROACH, "grasp"} <= set(figures["skill_step_success"]) <= {APPROACH, "grasp", "move", "open"}
    assert figures["scripted_helpers"]["names"] == [APPROACH] and figures["planner"]["loopback"] is True
    assert figures["task_success_rate"] in (0.0, 1.0) and figures["mean_contact_force_n"] > 0
    assert figures["protective_stops"] in (0, 1) and figures["mean_hand_force_n"] > 0
    shares = [figures[k] for k in ("learned_step_share", "scripted_step_share", "primitive_step_share")]
    assert sum(shares) == pytest.approx(1.0, abs=1e-3) and shares[0] > 0 and shares[1] > 0


def test_move_waypoints_rise_first_and_stay_within_the_trained_goal_range(os_world):
    executor = PlanExecutor(os_world)
    start, goal = np.array([0.40, -0.15, 0.08]), np.array([0.46, 0.15, 0.12])
    points = executor.move_waypoints(start, goal)
    assert np.allclose(points[-1], goal) and np.allclose(points[0][:2], start[:2])  # straight up first
    assert points[0][2] == pytest.approx(goal[2])
    steps = np.linalg.norm(np.diff(np.vstack([start, *points]), axis=0), axis=1)
    assert steps.max() <= executor.config.move_max_segment_m + 1e-9
    # A Move to target_object "platform" aims over the platform's top face, the held block's bottom above it.
    _, block, _ = executor.resolve("block", ("rigid",), "test")
    _, platform, kind = executor.resolve("platform", ("platform",), "test")
    target = executor.place_point(platform, kind, block)
    assert np.allclose(target[:2], platform.position(os_world)[:2])
    bottom = target[2] - (block.position(os_world)[2] - block.bottom_z_m(os_world))
    assert bottom == pytest.approx(platform.top_z_m(os_world) + executor.config.place_clearance_m)


def test_drawer_place_point_is_over_the_pulled_out_part_of_the_cavity():
    with SimWorld(seed=0) as world:
        world.reset(task="CP", seed=0)
        executor = PlanExecutor(world)
        cabinet = world.task.cabinet
        p.resetJointState(cabinet.body_id, cabinet.drawer_joint, 0.14, 0.0, physicsClientId=world.client)
        _, body, kind = executor.resolve("drawer", ("drawer",), "test")
        _, held, _ = executor.resolve("object", ("rigid",), "test")
        target = executor.place_point(body, kind, held)
        state = world.task.privileged_state() | {"object_position_m": np.array([*target[:2], 0.05])}
        assert object_inside_drawer(state, world.task.config.success)  # its xy lies inside the drawer's cavity
        front_x = (cabinet.base_pose(world) @ np.array([-cabinet.spec.outer_size_m[0] / 2, 0, 0, 1]))[0]
        assert target[0] < front_x  # in front of the carcass: the part of the drawer that is pulled out


def test_a_move_into_the_cp_drawer_travels_above_the_cabinet():
    """A Move to the drawer carries the held object's bottom above the cabinet's top (level with the drawer's rim
    the fingers met its walls: crush stops), then goes down into the pulled-out part."""
    from vtdp_ros.skills.executor.runners import body_top_z_m

    with SimWorld(seed=0) as world:
        world.reset(task="CP", seed=106)
        executor = PlanExecutor(world)
        _, body, kind = executor.resolve("drawer", ("drawer",), "test")
        _, held, _ = executor.resolve("object", ("rigid",), "test")
        start = held.position(world)
        hang = float(start[2] - held.bottom_z_m(world))
        cabinet_top = body_top_z_m(world, body.body_id)
        assert executor.travel_min_z(body, kind, held) == pytest.approx(
            cabinet_top + executor.config.place_clearance_m + hang)
        goal = executor.place_point(body, kind, held)
        assert goal[2] < cabinet_top  # the rim is below the carcass top: without the travel height, no detour
        points = executor.move_waypoints(start, goal, executor.travel_min_z(body, kind, held))
        assert max(point[2] for point in points) > cabinet_top + hang
        assert executor.travel_min_z(held, "rigid", held) is None  # onto a block or a platform: no detour


def test_a_move_into_the_op_box_travels_above_the_opened_lid_and_aims_behind_the_cavity_centre():
    """The opened lid stands on the box's front (hinge) edge, leaning back over the cavity: a Move to the box
    travels with the held object's bottom above the box's highest point (lid included) and places the object
    box_place_offset_m behind the cavity's centre (box +x), away from the lid."""
    from vtdp_ros.skills.executor.runners import body_top_z_m

    with SimWorld(seed=0) as world:
        world.reset(task="OP", seed=0)
        box = world.task.box
        closed_top = body_top_z_m(world, box.body_id)
        p.resetJointState(box.body_id, box.lid_joint, 1.35, 0.0, physicsClientId=world.client)
        open_top = body_top_z_m(world, box.body_id)
        assert open_top > closed_top + 0.1   # the lid stands up
        executor = PlanExecutor(world)
        _, body, kind = executor.resolve("box", ("box",), "test")
        _, held, _ = executor.resolve("object", ("rigid",), "test")
        goal = executor.place_point(body, kind, held)
        low, high = body.inner_bounds_local_m()
        centre = body.base_pose(world) @ np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, high[2], 1.0])
        box_x = body.base_pose(world)[:3, 0]
        assert executor.config.box_place_offset_m > 0
        assert float((goal[:3] - centre[:3]) @ box_x) == pytest.approx(executor.config.box_place_offset_m, abs=1e-6)
        start = held.position(world)
        hang = float(start[2] - held.bottom_z_m(world))
        points = executor.move_waypoints(start, goal, open_top + executor.config.place_clearance_m + hang)
        assert max(point[2] for point in points) == pytest.approx(open_top + executor.config.place_clearance_m + hang)
        assert np.allclose(points[0][:2], start[:2]) and np.allclose(points[-1], goal)
        assert np.allclose(executor.move_waypoints(start, goal), executor.move_waypoints(start, goal, None))


def test_the_approach_opens_in_place_before_moving_a_hand_that_still_touches_an_object():
    # Seed 2 stacks with the committed policies (test above): after its Grasp the block is held in the air. A
    # replanned step's approach from there must first open without moving (a failed pull leaves the fingers on the
    # handle; rising while clamped dragged it into the pads: 8 crush stops in 20 no-F_p CP episodes).
    from vtdp_ros.skills.executor.metering import StepMeter

    with SimWorld(seed=2) as world:
        world.reset(task="OS", seed=2)
        executor = PlanExecutor(world)
        result = executor.execute(_plan(OS_PLAN[:1]))
        assert result.records[-1].outcome == "success" and world.last_contacts.hand_contact
        trace: list[tuple[np.ndarray, bool, float]] = []
        original = world.step

        def step(action):
            trace.append((world.robot.tcp_matrix()[:3, 3].copy(), world.last_contacts.hand_contact,
                          float(action[6])))
            return original(action)

        world.step = step
        meter = StepMeter(world, 0.05)
        try:
            start = world.robot.tcp_matrix()[:3, 3].copy()
            record = executor._approach(0, "block", start + np.array([0.05, 0.0, 0.05]), 0.0, meter)
        finally:
            meter.close()
            world.step = original
        assert record.outcome == "success"
        released_at = next(i for i, (_, touching, _) in enumerate(trace) if not touching)
        assert released_at >= 1  # it did open in place while touching
        for position, touching, gripper in trace[:released_at]:
            assert touching and gripper > 0.0 and np.linalg.norm(position - start) < 1e-3  # opening, not moving
        assert np.linalg.norm(trace[-1][0] - start) > 0.03  # then it approached
