"""VT-DP model: parameter count, shapes per method, fast path == reference, training lowers the loss (and
resumes), checkpoint round trip, clear errors for corrupt checkpoints and bad configs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from sim_bridge.config import config_dir
from vtdp_ros.policy.checkpoint import CheckpointError, load_policy, save_checkpoint
from vtdp_ros.policy.config import (
    EncoderConfig,
    PolicyConfig,
    PolicyConfigError,
    TrainConfig,
    TransformerConfig,
    config_from_dict,
    load_policy_config,
)
from vtdp_ros.policy.dataset import STATE_DIM, STATE_MIN_SPAN, Episode, write_zarr
from vtdp_ros.policy.policy import make_policy, model_method, parameter_breakdown, parameter_count
from vtdp_ros.policy.train import train

SHAPES = {"point_cloud": [256, 3], "tactile_point_cloud": [128, 3], "state": [STATE_DIM], "action": [7],
          "img": [32, 32, 3]}
TINY = PolicyConfig(
    encoder=EncoderConfig(point_mlp=(16, 32), point_out=16, tactile_mlp=(16, 32), tactile_out=16, state_mlp=(16,),
                          state_out=16, image_channels=(8, 16), image_out=16, image_size=32),
    transformer=TransformerConfig(n_emb=32, n_heads=2, n_cond_layers=1, n_layers=1, ffn_mult=2, dropout=0.0),
    train=TrainConfig(batch_size=8, lr=2e-3, epochs=2, warmup_steps=5, val_ratio=0.25, checkpoint_every_epochs=1,
                      num_threads=1))


def _obs(config: PolicyConfig, batch: int = 1) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    n = config.n_obs_steps
    obs = {"point_cloud": torch.rand(batch, n, 256, 3, generator=g),
           "tactile_point_cloud": torch.rand(batch, n, 128, 3, generator=g),
           "state": torch.rand(batch, n, STATE_DIM, generator=g),
           "img": torch.randint(0, 255, (batch, n, 32, 32, 3), generator=g, dtype=torch.uint8)}
    return {k: obs[k] for k in config.obs_keys}


def test_paper_sized_parameter_count():
    config = load_policy_config(config_dir() / "policy" / "vtdp.yaml")
    policy = make_policy(config, SHAPES)
    assert parameter_count(policy) == 13_266_471  # 13.27 M, the paper's size
    # deep encoder, shallow decoder: most weights run once per prediction, not at every DDIM step
    breakdown = parameter_breakdown(policy)
    assert breakdown["decoder"] < 0.15 * breakdown["total"] < breakdown["cond_encoder"]
    assert config.horizon == 8 and config.n_obs_steps == 2 and config.n_action_steps == 2
    assert config.n_pred_actions == 5 and config.diffusion.num_train_timesteps == 100
    assert config.diffusion.num_inference_steps == 10


@pytest.mark.parametrize("method", ["vtdp", "dp3", "rgb_tactile", "rgb"])
def test_shapes_and_fast_path_equals_reference(method):
    torch.manual_seed(0)
    config = dataclasses.replace(TINY, method=method)
    policy = make_policy(config, SHAPES).eval()
    obs = _obs(config, batch=2)
    fast = policy.predict_action(obs, torch.Generator().manual_seed(5))
    slow = policy.predict_action_reference(obs, torch.Generator().manual_seed(5))
    assert fast["action_pred"].shape == (2, 8, 7) and fast["action"].shape == (2, 2, 7)
    assert fast["chunk"].shape == (2, 5, 7)
    torch.testing.assert_close(fast["action_pred"], slow["action_pred"], atol=1e-5, rtol=1e-5)
    assert set(policy.encoders) == set(config.obs_keys)
    batch = {k: torch.cat([v, v[:, -1:].expand(-1, 6, *v.shape[2:])], 1) for k, v in obs.items()}
    batch["action"] = torch.rand(2, 8, 7)
    assert policy.compute_loss(batch).ndim == 0


def _tiny_dataset(path: Path, episodes: int = 4, steps: int = 30) -> Path:
    rng = np.random.default_rng(0)
    items = []
    for e in range(episodes):
        t = np.linspace(0, 1, steps, dtype=np.float32)
        state = np.zeros((steps, STATE_DIM), np.float32)
        state[:, 0] = t + 0.1 * e
        action = np.zeros((steps, 7), np.float32)
        action[:, 0] = 0.01 * np.sin(6 * t + e)   # learnable from the state
        action[:, 6] = 0.002 * np.cos(6 * t)
        cloud = rng.uniform(0, 0.5, (steps, 256, 3)).astype(np.float32)
        items.append(Episode(f"e{e}", e, "stack", cloud, cloud[:, :128].copy(), state, action, ["grasp"] * steps))
    write_zarr(items, path)
    return path


def test_training_lowers_loss_and_resumes(tmp_path):
    data = _tiny_dataset(tmp_path / "tiny.zarr")
    config = dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, epochs=6))
    first = train(config, data, tmp_path / "run", epochs=3, progress=False, log=lambda *_: None)
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert len(history) == 3 and first["epochs"] == 3
    summary = train(config, data, tmp_path / "run", epochs=6, progress=False, log=lambda *_: None)
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert [h["epoch"] for h in history] == [1, 2, 3, 4, 5, 6]  # resumed at epoch 3
    assert history[-1]["train_loss"] < 0.8 * history[0]["train_loss"], history
    assert summary["final_val_loss"] is not None and (tmp_path / "run" / "loss_curve.png").stat().st_size > 1000
    for name in ("policy.safetensors", "policy_fp16.safetensors", "policy.json", "latest.resume.pt"):
        assert (tmp_path / "run" / name).is_file(), name
    # the demos' scene seeds travel in the checkpoint (the evaluation refuses them)
    info = json.loads((tmp_path / "run" / "policy_fp16.json").read_text())["info"]
    assert info["demo_seeds"] == [0, 1, 2, 3]
    # training floors the state's spans (the tiny demos hold every state dimension but x constant)
    assert info["normalizer_state_min_span"] == STATE_MIN_SPAN.tolist()
    scale = load_policy(tmp_path / "run" / "policy_fp16.safetensors").normalizer.state_scale.numpy()
    np.testing.assert_allclose(scale[1:], 2.0 / STATE_MIN_SPAN[1:], rtol=1e-6)
    other = dataclasses.replace(config, horizon=6)
    with pytest.raises(ValueError, match="config differs"):
        train(other, data, tmp_path / "run", progress=False, log=lambda *_: None)


def test_checkpoint_round_trip_identical_actions(tmp_path):
    torch.manual_seed(1)
    policy = make_policy(TINY, SHAPES).eval()
    policy.normalizer.fit({"action": np.random.default_rng(0).uniform(-0.01, 0.01, (50, 7)),
                           "state": np.ones((3, STATE_DIM)), "point_cloud": np.zeros((2, 256, 3)),
                           "tactile_point_cloud": np.ones((2, 128, 3))})
    path = save_checkpoint(tmp_path / "p.safetensors", policy, policy, {"epoch": 1})
    loaded = load_policy(path)
    obs = _obs(TINY)
    a = policy.predict_action(obs, torch.Generator().manual_seed(3))["action_pred"]
    b = loaded.predict_action(obs, torch.Generator().manual_seed(3))["action_pred"]
    assert torch.equal(a, b)
    assert json.loads(path.with_suffix(".json").read_text())["config"]["method"] == "vtdp"
    half = load_policy(save_checkpoint(tmp_path / "h.safetensors", policy, policy, fp16=True, weights="ema"))
    c = half.predict_action(obs, torch.Generator().manual_seed(3))["action_pred"]
    torch.testing.assert_close(a, c, atol=5e-4, rtol=0.05)


def test_corrupt_checkpoint_and_bad_config_fail_clearly(tmp_path):
    policy = make_policy(TINY, SHAPES)
    path = save_checkpoint(tmp_path / "p.safetensors", policy, policy)
    raw = path.read_bytes()
    (tmp_path / "cut.safetensors").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="not a readable safetensors checkpoint"):
        load_policy(tmp_path / "cut.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError):
        load_policy(tmp_path / "junk.safetensors")
    with pytest.raises(CheckpointError, match="not found"):
        load_policy(tmp_path / "missing.safetensors")
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(CheckpointError, match="no VT-DP metadata"):
        load_policy(tmp_path / "foreign.safetensors")
    with pytest.raises(PolicyConfigError, match="unknown key"):
        config_from_dict({"horizn": 8})
    with pytest.raises(PolicyConfigError, match="n_action_steps"):
        config_from_dict({"n_action_steps": 9})
    with pytest.raises(PolicyConfigError, match="transformer.n_layers: expected an integer"):
        config_from_dict({"transformer": {"n_layers": "four"}})
    with pytest.raises(PolicyConfigError, match="method"):
        config_from_dict({"method": "unet"})
    assert model_method("oracle_demos") == "vtdp"
    with pytest.raises(ValueError, match="unknown policy method"):
        model_method("bc")


def test_tcp_cloud_frame_centres_clouds_on_the_tcp_for_encoders_and_normalizer(tmp_path):
    """encoder.cloud_frame: tcp subtracts the step's TCP position (state[:3]) from every cloud point, both in the
    normalizer's fit and in the encoders; moving the clouds with the TCP leaves the cloud tokens unchanged; the
    setting travels in the checkpoint; a bad value is a config error naming the key."""
    config = dataclasses.replace(TINY, encoder=dataclasses.replace(TINY.encoder, cloud_frame="tcp"))
    torch.manual_seed(2)
    policy = make_policy(config, SHAPES).eval()
    rng = np.random.default_rng(0)
    state = rng.uniform(-0.3, 0.3, (40, STATE_DIM))
    cloud = state[:, None, :3] + rng.uniform(-0.05, 0.05, (40, 256, 3))  # points within 5 cm of the TCP
    policy.fit_normalizer({"action": rng.uniform(-0.01, 0.01, (40, 7)), "state": state, "point_cloud": cloud,
                           "tactile_point_cloud": state[:, None, :3] + rng.uniform(-0.02, 0.02, (40, 128, 3))})
    scale = policy.normalizer.point_cloud_scale.numpy()
    assert np.allclose(scale, 2.0 / 0.1, rtol=0.05)  # the relative span (10 cm), not the base-frame one (70 cm)
    obs = _obs(config)
    shifted = dict(obs)
    offset = torch.tensor([0.1, -0.2, 0.05])
    shifted["point_cloud"] = obs["point_cloud"] + offset
    shifted["tactile_point_cloud"] = obs["tactile_point_cloud"] + offset
    shifted["state"] = obs["state"].clone()
    shifted["state"][..., :3] += offset
    n_obs = config.n_obs_steps
    a, b = policy.cond_tokens(obs), policy.cond_tokens(shifted)
    torch.testing.assert_close(a[:, : 2 * n_obs], b[:, : 2 * n_obs])  # the cloud tokens (state's differ)
    assert not torch.allclose(a[:, 2 * n_obs:], b[:, 2 * n_obs:])
    loaded = load_policy(save_checkpoint(tmp_path / "t.safetensors", policy, policy))
    assert loaded.config.encoder.cloud_frame == "tcp"
    assert torch.equal(loaded.cond_tokens(obs), a)
    with pytest.raises(PolicyConfigError, match="encoder.cloud_frame"):
        config_from_dict({"encoder": {"cloud_frame": "camera"}})


def test_a_constant_action_dimension_maps_back_to_its_constant_whatever_the_network_outputs():
    """The scripted reference's demos never roll or pitch (span 4e-7 rad): scaled with 1 (centred only), the
    network's output passed through in raw units and the policy rolled the hand into the table. Now any output
    in [-1, 1] maps back to within MIN_SPAN of the constant; a varying dimension keeps its min-max scaling."""
    torch.manual_seed(0)
    policy = make_policy(TINY, SHAPES).eval()
    rng = np.random.default_rng(0)
    action = rng.uniform(-0.01, 0.01, (50, 7))
    action[:, 3] = 2e-7 * rng.standard_normal(50)   # roll: numerically constant
    action[:, 4] = 0.0                                # pitch: exactly constant
    policy.fit_normalizer({"action": action, "state": rng.uniform(-0.3, 0.3, (50, STATE_DIM)),
                           "point_cloud": rng.uniform(0, 1, (50, 256, 3)),
                           "tactile_point_cloud": rng.uniform(0, 1, (50, 128, 3))})
    extremes = torch.tensor([[-1.0] * 7, [1.0] * 7])
    back = policy.normalizer.unnormalize("action", extremes).numpy()
    min_span = policy.normalizer.MIN_SPAN
    assert np.all(np.abs(back[:, 3:5]) <= 2 * min_span)
    assert np.allclose(back[0, [0, 1, 2, 5, 6]], action.min(0)[[0, 1, 2, 5, 6]], atol=1e-7)
    assert np.allclose(back[1, [0, 1, 2, 5, 6]], action.max(0)[[0, 1, 2, 5, 6]], atol=1e-7)
    normalized = policy.normalizer.normalize("action", torch.as_tensor(action, dtype=torch.float32))
    assert float(normalized.abs().max()) <= 1.0 + 1e-4   # the training targets stay in the diffusion range


def test_a_constant_input_dimension_keeps_its_training_value_and_passes_deviations_in_raw_units():
    """The pad torques about x and y are 0 in every demo: scaled by 2 / MIN_SPAN, 0.5 mN m of noise reached the
    network as +-1000 and every perturbed OS episode ended in a protective stop. An input's constant dimension
    now maps to -1 at its constant (as before) and moves one-for-one with a deviation; varying ones keep min-max."""
    policy = make_policy(TINY, SHAPES).eval()
    rng = np.random.default_rng(0)
    state = rng.uniform(-0.3, 0.3, (50, STATE_DIM))
    state[:, 3] = 0.0                 # exactly constant
    state[:, 4] = 0.25                # constant, not at 0
    action = rng.uniform(-0.01, 0.01, (50, 7))
    action[:, 4] = 0.0
    policy.fit_normalizer({"action": action, "state": state, "point_cloud": rng.uniform(0, 1, (50, 256, 3)),
                           "tactile_point_cloud": rng.uniform(0, 1, (50, 128, 3))})
    norm = policy.normalizer
    at_constant = norm.normalize("state", torch.as_tensor(state[:2], dtype=torch.float32)).numpy()
    assert np.allclose(at_constant[:, 3:5], -1.0) and float(np.abs(at_constant).max()) <= 1.0 + 1e-5
    moved = state[:1].copy()
    moved[0, 3] += 5e-4
    moved[0, 4] -= 5e-4
    shifted = norm.normalize("state", torch.as_tensor(moved, dtype=torch.float32)).numpy()
    assert np.allclose(shifted[0, 3:5], [-1.0 + 5e-4, -1.0 - 5e-4], atol=1e-6)
    varying = 2.0 / (state[:, 0].max() - state[:, 0].min())
    assert np.isclose(float(norm.state_scale[0]), varying, rtol=1e-5)
    assert float(norm.action_scale[4]) == pytest.approx(2.0 / norm.MIN_SPAN)  # outputs keep the MIN_SPAN rule


def test_a_span_floor_keeps_noise_on_a_nearly_constant_input_small_and_centres_its_demo_range():
    """The TCP's tilt entries span 3e-4 in the OS demos: scaled by 1e4, 0.01 rad of rotation noise reached the
    network as +-100 and every perturbed episode stopped. With a floor, a dimension narrower than it is scaled for
    the floor and centred (a deviation of half the floor reads as 1); wider ones keep min-max; outputs refuse one."""
    policy = make_policy(TINY, SHAPES).eval()
    rng = np.random.default_rng(0)
    state = rng.uniform(-0.3, 0.3, (50, STATE_DIM))
    state[:, 5] = 1e-4 + rng.uniform(0.0, 3e-4, 50)     # a tilt entry: varies, but by far less than its floor
    state[:, 13] = 0.0                                   # a pad torque: constant
    floor = np.full(STATE_DIM, 1e-3)
    floor[5], floor[13] = 0.5, 0.01
    data = {"action": rng.uniform(-0.01, 0.01, (50, 7)), "state": state,
            "point_cloud": rng.uniform(0, 1, (50, 256, 3)), "tactile_point_cloud": rng.uniform(0, 1, (50, 128, 3))}
    policy.fit_normalizer(data, {"state": floor})
    norm = policy.normalizer
    normalized = norm.normalize("state", torch.as_tensor(state, dtype=torch.float32)).numpy()
    middle = (state[:, 5].min() + state[:, 5].max()) / 2
    assert np.allclose(normalized[:, 5], (state[:, 5] - middle) * 2 / 0.5, atol=1e-5)
    assert np.allclose(normalized[:, 13], 0.0) and float(np.abs(normalized).max()) <= 1.0 + 1e-5
    tilted = state[:1].copy()
    tilted[0, 5] += 0.01                                 # 0.01 rad of tilt noise
    tilted[0, 13] += 5e-4                                # 0.5 mN m of torque noise
    shifted = norm.normalize("state", torch.as_tensor(tilted, dtype=torch.float32)).numpy()
    assert np.allclose(shifted[0, [5, 13]] - normalized[0, [5, 13]], [0.04, 0.1], atol=1e-5)
    assert np.isclose(float(norm.state_scale[0]), 2.0 / (state[:, 0].max() - state[:, 0].min()), rtol=1e-5)
    with pytest.raises(ValueError, match="output"):
        norm.fit(data, {"action": np.ones(7)})
    with pytest.raises(ValueError, match="finite and > 0"):
        norm.fit(data, {"state": np.zeros(STATE_DIM)})


def test_gripper_target_action_trains_on_widths_and_runs_as_the_delta_that_reaches_them(tmp_path):
    from vtdp_ros.policy.checkpoint import load_policy
    from vtdp_ros.policy.dataset import gripper_targets_from_deltas, load_replay, robot_limits
    from vtdp_ros.policy.runner import PolicyRunner

    with pytest.raises(PolicyConfigError, match="gripper_action"):
        config_from_dict({"gripper_action": "absolute"})
    # the executed deltas integrate per episode from the open gripper: each episode restarts at the initial width
    deltas = np.zeros((5, 7), np.float32)
    deltas[:, 6] = [-0.01, -0.01, 0.005, -0.02, 0.01]
    targets = gripper_targets_from_deltas(deltas, np.array([3, 5]), 0.085)
    np.testing.assert_allclose(targets[:, 6], [0.075, 0.065, 0.070, 0.065, 0.075], atol=1e-7)
    np.testing.assert_array_equal(targets[:, :6], deltas[:, :6])

    data = _tiny_dataset(tmp_path / "tiny.zarr")
    config = dataclasses.replace(TINY, gripper_action="target")
    train(config, data, tmp_path / "run", epochs=1, progress=False, log=lambda *_: None)
    policy = load_policy(tmp_path / "run" / "policy.safetensors")
    assert policy.config.gripper_action == "target"  # travels in the checkpoint
    # the normalizer spans the widths the demos' targets reach, not the per-step deltas
    replay = load_replay(data, ["action"])
    widths = gripper_targets_from_deltas(replay.data["action"], replay.episode_ends,
                                         robot_limits()["initial_target_m"])[:, 6]
    lo = float(policy.normalizer.unnormalize("action", -torch.ones(7))[6])
    hi = float(policy.normalizer.unnormalize("action", torch.ones(7))[6])
    assert lo == pytest.approx(widths.min(), abs=1e-5) and hi == pytest.approx(widths.max(), abs=1e-5)

    obs = {k: v[0, 0].numpy() for k, v in _obs(policy.config).items()}
    runner = PolicyRunner(policy)
    runner.reset(3)
    with pytest.raises(ValueError, match="gripper_target_m"):
        runner.act(obs)
    runner.reset(3)
    first = runner.act(obs, 0.05)
    runner.reset(3)
    again = runner.act(obs, 0.03)  # same sample: the same target, so the delta differs by the current width
    assert first[6] - again[6] == pytest.approx(0.03 - 0.05, abs=1e-9)
    np.testing.assert_array_equal(first[:6], again[:6])
    assert lo - 1e-3 <= first[6] + 0.05 <= hi + 1e-3
    # policy_node's path: its tracked target turns the delta back into the predicted width on the gripper topic
    from vtdp_ros.policy.runner import GripperTarget

    tracker = GripperTarget(initial_m=0.03, width_min_m=0.0, width_max_m=0.085, max_delta_m=0.002)
    assert tracker.command(float(again[6])) == pytest.approx(0.03 + again[6], abs=1e-12)


class _ChunkSource(torch.nn.Module):
    """Stands in for a policy where only the runner's arithmetic is under test: prediction k returns the chunk
    whose action j is 10 * k + j in every dimension."""

    def __init__(self) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(1))
        self.config = dataclasses.replace(TINY, n_pred_actions=5, n_action_steps=2)
        self.predictions = 0

    def predict_action(self, obs, generator=None):
        chunk = (10.0 * self.predictions + torch.arange(5.0))[None, :, None].expand(1, 5, 7).clone()
        self.predictions += 1
        return {"chunk": chunk, "action": chunk[:, :2]}


def test_temporal_ensemble_averages_every_prediction_that_covers_the_step():
    from vtdp_ros.policy.runner import PolicyRunner

    source = _ChunkSource()
    obs = {k: v[0, 0].numpy() for k, v in _obs(source.config).items()}
    decay = 0.5
    runner = PolicyRunner(source, temporal_ensemble=decay)
    runner.reset(0)
    executed = [runner.act(obs)[0] for _ in range(6)]
    assert source.predictions == 3  # as often as without ensembling: steps 0, 2, 4

    def mean(values):  # oldest prediction first, weight exp(-m * i)
        w = np.exp(-decay * np.arange(len(values)))
        return float((w * np.array(values)).sum() / w.sum())

    # step t: prediction k (made at step 2k) contributes its action t - 2k while that is < 5
    expected = [0, 1, mean([2, 10]), mean([3, 11]), mean([4, 12, 20]), mean([13, 21])]
    np.testing.assert_allclose(executed, expected, atol=1e-12)
    runner.replan()  # what policy_node does on stale observations: no earlier chunk is averaged in
    assert runner.act(obs)[0] == pytest.approx(30.0)
    with pytest.raises(ValueError, match="temporal_ensemble"):
        PolicyRunner(source, temporal_ensemble=-1.0)
    with pytest.raises(ValueError, match="temporal_ensemble"):
        PolicyRunner(source, temporal_ensemble=float("nan"))


def test_temporal_ensemble_with_one_prediction_per_step_changes_nothing(tmp_path):
    """Executing the whole chunk (n_action_steps = n_pred_actions), each step has one covering prediction: the
    ensemble of a real policy is then exactly the plain runner."""
    from vtdp_ros.policy.runner import PolicyRunner

    policy = make_policy(TINY, SHAPES).eval()
    obs = {k: v[0, 0].numpy() for k, v in _obs(TINY).items()}
    plain, ensembled = PolicyRunner(policy, TINY.n_pred_actions), PolicyRunner(policy, TINY.n_pred_actions, 0.0)
    plain.reset(7)
    ensembled.reset(7)
    for _ in range(2 * TINY.n_pred_actions):
        np.testing.assert_allclose(ensembled.act(obs), plain.act(obs), atol=1e-12)


def test_temporal_ensemble_travels_in_the_checkpoint_and_set_inference_changes_only_that(tmp_path):
    """The setting is part of the config (default off), a copy made by `vtdp policy set-inference` has the same
    tensors and runs ensembled by default; the runner's argument overrides it either way."""
    from vtdp_ros.cli import main
    from vtdp_ros.policy.checkpoint import read_checkpoint
    from vtdp_ros.policy.runner import PolicyRunner

    assert config_from_dict({}).temporal_ensemble is None
    assert config_from_dict({"temporal_ensemble": 0}).temporal_ensemble == 0.0
    for bad in (-0.5, "fast", True):
        with pytest.raises(PolicyConfigError, match="temporal_ensemble"):
            config_from_dict({"temporal_ensemble": bad})
    torch.manual_seed(0)
    policy = make_policy(TINY, SHAPES).eval()
    source = save_checkpoint(tmp_path / "plain.safetensors", policy, policy, info={"demo_seeds": [1, 2]}, fp16=True)
    out = tmp_path / "ensembled.safetensors"
    assert main(["policy", "set-inference", "--checkpoint", str(source), "--out", str(out),
                 "--temporal-ensemble", "0.25"]) == 0
    (meta_a, tensors_a), (meta_b, tensors_b) = read_checkpoint(source), read_checkpoint(out)
    assert tensors_a.keys() == tensors_b.keys()
    assert all(torch.equal(tensors_a[k], tensors_b[k]) for k in tensors_a)
    assert meta_b["config"] == {**meta_a["config"], "temporal_ensemble": 0.25}
    assert meta_b["info"]["demo_seeds"] == [1, 2] and json.loads(out.with_suffix(".json").read_text()) == meta_b
    assert PolicyRunner(load_policy(out)).temporal_ensemble == 0.25  # the checkpoint's, by default
    assert PolicyRunner(load_policy(out), temporal_ensemble=None).temporal_ensemble is None
    assert PolicyRunner(load_policy(source)).temporal_ensemble is None
    # refused: overwriting the source, a bad value; nothing is written
    assert main(["policy", "set-inference", "--checkpoint", str(source), "--out", str(source),
                 "--temporal-ensemble", "off"]) != 0
    with pytest.raises(SystemExit):
        main(["policy", "set-inference", "--checkpoint", str(source), "--out", str(tmp_path / "x.safetensors"),
              "--temporal-ensemble", "-1"])
    assert not (tmp_path / "x.safetensors").exists()
    assert read_checkpoint(source)[0] == meta_a
