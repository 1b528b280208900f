"""open_planner: each backend behind the same ChatClient interface; the endpoint needs one configured."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.config import ConfigError
from vtdp_ros.planner.backends import open_planner
from vtdp_ros.planner.vask import plan_task

RGB = np.zeros((8, 8, 3), np.uint8)


def test_keyword_is_the_loopback_fixture_and_stops_with_the_block(config, library):
    with open_planner("loopback", config, library, max_plan_attempts=1) as backend:
        assert backend.name == "keyword" and backend.loopback and not backend.is_vlm
        assert "a rule table, not a VLM" in backend.describe()
        result = plan_task("Grasp the block and stack it onto the platform", RGB, backend.client, library,
                           backend.config, task="OS")
        url = backend.base_url
    assert [s.skill for s in result.plan.steps] == ["grasp", "move", "open"] and url.startswith("http://127.0.0.1:")
    assert backend.info() == {"planner": "keyword", "base_url": url, "model": "loopback-keyword-planner",
                              "loopback": True}


def test_grounded_applies_the_overrides_and_needs_no_network(config, library):
    with open_planner("grounded", config, library, max_plan_attempts=1, base_url=None) as backend:
        assert backend.base_url is None and backend.config.vlm.max_plan_attempts == 1
        result = plan_task("Pour the ball into the bowl", RGB, backend.client, library, backend.config, task="PB")
    assert [s.skill for s in result.plan.steps] == ["grasp", "move", "rotate", "rotate"]


def test_endpoint_without_one_configured_says_what_to_give(config, library):
    with pytest.raises(ConfigError, match="no VLM endpoint configured .* give --base-url and --model"):
        with open_planner("endpoint", config, library):
            pass
    with pytest.raises(ConfigError, match="planner: expected one of grounded, smollm2, keyword, endpoint"):
        with open_planner("gpt5", config, library):
            pass
