"""Shared planner fixtures: the VASK config and the skill library, loaded once per module."""

import pytest

from vtdp_ros.planner.knowledge_base import load_vask_config
from vtdp_ros.skills.library import load_skill_library


@pytest.fixture(scope="module")
def config():
    return load_vask_config()


@pytest.fixture(scope="module")
def library():
    return load_skill_library()
