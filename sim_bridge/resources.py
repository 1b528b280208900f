"""Where the package's data lives: config/, models/, launch_scripts/ (one resolver for every lookup).

A checkout keeps them beside the code; an installed package (``colcon build`` into a ROS workspace,
``pip install``) has them as data files in ``<prefix>/share/vtdp_ros/``. Each kind is looked up in this
order, the first existing directory wins:

1. the environment variable (``$VTDP_CONFIG_DIR`` / ``$VTDP_MODELS_DIR`` / ``$VTDP_LAUNCH_DIR``): the
   directory itself; set but not a directory is an error, never a silent fall-through;
2. the ament index, when a workspace is sourced and ament_index_python is importable:
   ``get_package_share_directory('vtdp_ros')/<kind>``;
3. ``share/vtdp_ros/<kind>`` beside the install prefix: ``sys.prefix`` and the prefix this module is
   installed under (``<prefix>/lib/pythonX.Y/site-packages/sim_bridge/resources.py``);
4. the source tree (``<checkout>/<kind>``), so ``make demo`` keeps working from a checkout.

One exception: when this code runs from a checkout (setup.py and package.xml beside sim_bridge/), the
checkout's own data comes right after the variable, so an installed copy (a sourced workspace, a
share/ folder in the venv) never shadows the files being edited next to the code.

Nothing is found: :class:`ResourceNotFoundError` listing every place searched and why each was skipped.
ROS-free: ament_index_python is imported lazily and is optional.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

from sim_bridge.validation import ConfigError

PACKAGE = "vtdp_ros"
KINDS = ("config", "models", "launch_scripts")
ENV_VARS = {"config": "VTDP_CONFIG_DIR", "models": "VTDP_MODELS_DIR", "launch_scripts": "VTDP_LAUNCH_DIR"}
# the checkout (or, installed, the site-packages folder holding sim_bridge/)
SOURCE_ROOT = Path(__file__).resolve().parent.parent


class ResourceNotFoundError(ConfigError):
    """No directory for a data kind (config, models, launch_scripts); the message lists the places searched."""


@dataclass(frozen=True)
class Candidate:
    """One place a data directory may be: where the path came from, the path, why it was skipped ('' = usable)."""

    source: str
    path: Path | None
    skipped: str = ""


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"resource kind must be one of {KINDS}, got {kind!r}")


def _ament_share() -> Candidate:
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return Candidate("ament index", None, "ament_index_python not importable")
    if not os.environ.get("AMENT_PREFIX_PATH"):
        return Candidate("ament index", None, "no workspace sourced (AMENT_PREFIX_PATH unset)")
    try:
        return Candidate("ament index", Path(get_package_share_directory(PACKAGE)))
    except (PackageNotFoundError, LookupError, OSError, ValueError):
        return Candidate("ament index", None, f"{PACKAGE} not in AMENT_PREFIX_PATH")


def _installed_prefixes() -> list[tuple[str, Path]]:
    prefixes = [("sys.prefix", Path(sys.prefix))]
    # <prefix>/lib/pythonX.Y/site-packages/sim_bridge/resources.py (a colcon install/<pkg> prefix, --target, ...)
    here = Path(__file__).resolve()
    if len(here.parents) > 4 and here.parents[2].name.startswith("python") and here.parents[3].name == "lib":
        prefixes.append(("install prefix of sim_bridge", here.parents[4]))
    return prefixes


def candidates(kind: str) -> list[Candidate]:
    """Every place ``kind`` is looked for, in order, with the path (or why there is none)."""
    _check_kind(kind)
    env = ENV_VARS[kind]
    value = os.environ.get(env, "")
    variable = Candidate(f"${env}", Path(value).expanduser() if value else None, "" if value else "unset")
    ament = _ament_share()
    installed = [Candidate(ament.source, ament.path / kind if ament.path else None, ament.skipped)]
    for source, prefix in _installed_prefixes():
        share = prefix / "share" / PACKAGE / kind
        if all(share != c.path for c in installed):
            installed.append(Candidate(f"share/{PACKAGE} beside {source}", share))
    source_tree = Candidate("source tree", SOURCE_ROOT / kind)
    if running_from_checkout():
        return [variable, source_tree, *installed]
    return [variable, *installed, source_tree]


def running_from_checkout() -> bool:
    """True when this module is the source tree's (not an installed copy in site-packages)."""
    return (SOURCE_ROOT / "setup.py").is_file() and (SOURCE_ROOT / "package.xml").is_file()


def resolve(kind: str) -> tuple[Path, str]:
    """(directory, where it came from) for ``kind``: the first existing candidate (see module doc)."""
    tried: list[str] = []
    for index, candidate in enumerate(candidates(kind)):
        if candidate.path is None:
            tried.append(f"{candidate.source}: {candidate.skipped}")
            continue
        if candidate.path.is_dir():
            return candidate.path, candidate.source
        if index == 0:  # an explicit variable that points nowhere is a mistake, not a hint
            raise ResourceNotFoundError(
                f"{candidate.source}={candidate.path}: not a directory (it must name the {kind} directory)")
        tried.append(f"{candidate.source}: {candidate.path} (missing)")
    raise ResourceNotFoundError(
        f"no {PACKAGE} {kind} directory found; searched: " + "; ".join(tried)
        + f". Set ${ENV_VARS[kind]}, source the workspace the package was built in, or run from a checkout")


def config_dir() -> Path:
    """The config directory (robot.yaml, sensors.yaml, graphs/, tasks/, policy/, ...)."""
    return resolve("config")[0]


def models_dir() -> Path:
    """The models directory (skills/<skill>/<variant>/policy.zip, policy/<name>/...)."""
    return resolve("models")[0]


def launch_dir() -> Path:
    """The launch scripts directory (sim_graph.py, real_graph.py, ...)."""
    return resolve("launch_scripts")[0]


def describe() -> dict[str, dict[str, object]]:
    """Per kind: the directory used (or the error) and every candidate, for ``vtdp resources``."""
    report: dict[str, dict[str, object]] = {}
    for kind in KINDS:
        entry: dict[str, object] = {
            "searched": [{"source": c.source, "path": str(c.path) if c.path else None,
                          "skipped": c.skipped or None} for c in candidates(kind)]}
        try:
            path, source = resolve(kind)
            entry.update(path=str(path), source=source)
        except ResourceNotFoundError as error:
            entry.update(path=None, error=str(error))
        report[kind] = entry
    return report
