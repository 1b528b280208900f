"""The real graph's driver switch (``drivers:`` in config/graphs/real.yaml): our driver nodes or the vendors'.

    drivers:
      default: ours                 # launch_scripts/real_graph.py --drivers ours|vendor overrides it
      ours:
        processes: [{name: ur_rtde, node: ur_rtde_node}, ...]   # started by the launcher in this mode only
      vendor:
        processes: []               # Universal_Robots_ROS2_Driver, MoveIt Servo, realsense-ros run outside
        remap: {twin_merger: {/joint_states: /ur/joint_states}}  # process -> {from: to} (ROS remapping)
        driver_groups: [ur_driver, realsense, gripper, gelsight, pad_poses]   # replaces the graph's

A mode's processes join the graph's own (which run in every mode), and each remap becomes ``--ros-args -r
from:=to --`` on that process's command line: a vendor topic under another name (a namespace, a tf_prefix)
is taken where the vendor publishes it, without touching a node.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from sim_bridge import validation as v

MODES = ("ours", "vendor")
_MODE_KEYS = ("processes", "remap", "driver_groups")


@dataclass(frozen=True)
class DriverMode:
    """One choice of drivers: its extra processes, remaps per process, and the driver topic groups to check."""

    processes: list[Any] = field(default_factory=list)  # ProcessConfig
    remap: dict[str, dict[str, str]] = field(default_factory=dict)
    driver_groups: list[str] | None = None


@dataclass(frozen=True)
class DriverSwitch:
    default: str
    modes: dict[str, DriverMode]


def parse_drivers(data: Any, where: str) -> DriverSwitch:
    """The ``drivers`` section, every field checked (errors name the key)."""
    from vtdp_ros.graph.config import _PROCESS_KEYS, GraphConfigError, ProcessConfig

    data = v.mapping(data, where)
    v.check_keys(data, ("default", *MODES), where)
    default = v.text(v.require_key(data, "default", where), v.join(where, "default"), choices=MODES)
    modes = {}
    for mode in MODES:
        at = v.join(where, mode)
        section = v.mapping(data.get(mode) or {}, at)
        v.check_keys(section, _MODE_KEYS, at)
        processes = []
        entries = section.get("processes") or []
        if not isinstance(entries, list):
            raise v.fail(v.join(at, "processes"), "a list of {name, node} mappings", entries)
        for i, entry in enumerate(entries):
            pat = v.join(at, f"processes[{i}]")
            if not isinstance(entry, dict) or "name" not in entry or "node" not in entry:
                raise GraphConfigError(f"{pat}: needs 'name' and 'node'")
            v.check_keys(entry, _PROCESS_KEYS, pat)
            processes.append(ProcessConfig(
                name=v.text(entry["name"], f"{pat}.name"), node=v.text(entry["node"], f"{pat}.node"),
                required=v.boolean(entry.get("required", True), f"{pat}.required"),
                args=v.string_list(entry.get("args", []), f"{pat}.args")))
        remap: dict[str, dict[str, str]] = {}
        for process, pairs in v.mapping(section.get("remap") or {}, v.join(at, "remap")).items():
            pairs_at = v.join(at, f"remap.{process}")
            remap[str(process)] = {}
            for source, target in v.mapping(pairs, pairs_at).items():
                for name in (source, target):
                    if not isinstance(name, str) or not name.startswith("/") or " " in name:
                        raise v.fail(pairs_at, "absolute topic names ('/a/b: /c/d')", name)
                remap[str(process)][source] = target
        groups = section.get("driver_groups")
        modes[mode] = DriverMode(processes, remap, None if groups is None else v.string_list(
            groups, v.join(at, "driver_groups")))
    return DriverSwitch(default, modes)


def apply_drivers(config: Any, mode: str | None = None) -> Any:
    """The GraphConfig with driver mode ``mode`` (default: the file's) applied: its processes added, remaps on
    the processes' command lines, its driver groups. A graph without a ``drivers`` section is returned as is
    (asking for a mode there is an error)."""
    from msgs_py.topics import GROUPS
    from vtdp_ros.graph.config import GraphConfigError

    switch: DriverSwitch | None = getattr(config, "drivers", None)
    if switch is None:
        if mode is not None:
            raise GraphConfigError(f"graph {config.name!r} has no drivers section; --drivers {mode} does not apply")
        return config
    mode = mode or switch.default
    if mode not in switch.modes:
        raise GraphConfigError(f"drivers: unknown mode {mode!r}; expected one of {list(MODES)}")
    chosen = switch.modes[mode]
    processes = list(config.processes) + list(chosen.processes)
    names = [p.name for p in processes]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise GraphConfigError(f"drivers.{mode}.processes: process name(s) {duplicated} already in the graph")
    unknown = sorted(set(chosen.remap) - set(names))
    if unknown:
        raise GraphConfigError(f"drivers.{mode}.remap: no process named {unknown} in the graph (have {names})")
    groups = config.driver_groups if chosen.driver_groups is None else chosen.driver_groups
    bad_groups = sorted(set(groups) - set(GROUPS))
    if bad_groups:
        raise GraphConfigError(f"drivers.{mode}.driver_groups: unknown topic group(s) {bad_groups}")
    remapped = []
    for process in processes:
        pairs = chosen.remap.get(process.name, {})
        if pairs:
            extra = ["--ros-args", *[arg for source, target in pairs.items() for arg in ("-r", f"{source}:={target}")],
                     "--"]
            process = dataclasses.replace(process, args=[*process.args, *extra])
        remapped.append(process)
    return dataclasses.replace(config, processes=remapped, driver_groups=list(groups), drivers_mode=mode)
