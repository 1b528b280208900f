"""The datagen demo filter also judges the whole-hand force (issue 9: force through the fingers counts)."""

from vtdp_ros.datagen import filtering as F
from vtdp_ros.datagen.recording import load_datagen_config


def test_whole_hand_force_rejects_a_demo_the_pads_alone_would_keep():
    pads_ok = {"task_success": True, "mean_force_n": 3.0, "peak_force_n": 6.0, "max_mean_n": 5.0, "max_peak_n": 10.0}
    assert F.judge(**pads_ok) is None
    assert F.judge(**pads_ok, hand_mean_n=8.0, hand_peak_n=20.0, max_hand_mean_n=12.0, max_hand_peak_n=40.0) is None
    assert F.judge(**pads_ok, hand_mean_n=15.0, hand_peak_n=20.0, max_hand_mean_n=12.0,
                   max_hand_peak_n=40.0) == F.HAND_MEAN_FORCE
    assert F.judge(**pads_ok, hand_mean_n=8.0, hand_peak_n=60.0, max_hand_mean_n=12.0,
                   max_hand_peak_n=40.0) == F.HAND_PEAK_FORCE
    # null limits switch the hand filter off
    assert F.judge(**pads_ok, hand_mean_n=99.0, hand_peak_n=99.0) is None


def test_datagen_config_loads_the_hand_force_limits():
    config = load_datagen_config()
    assert config.max_mean_hand_force_n == 12.0 and config.max_peak_hand_force_n == 40.0


def test_manifest_entry_carries_hand_forces_and_the_stop():
    entry = F.ManifestEntry("OS_000000", "OS", 0, None, False, "task_failed", False, 10, 10, 1.0, 2.0, ["grasp"],
                            mean_hand_force_n=3.14159, peak_hand_force_n=41.0, protective_stop=True)
    data = entry.to_dict()
    assert data["mean_hand_force_n"] == 3.1416 and data["protective_stop"] is True
