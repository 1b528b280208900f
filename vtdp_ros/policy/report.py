"""`vtdp policy report`: the paper's Tables 3 and 4 with our figures beside the paper's, and two plots.

Inputs are eval JSON files, never typed-in numbers:
- ``<results>/<task>/<method>.json`` written by ``vtdp policy eval ... --save`` (methods vtdp, dp3, rgb_tactile,
  rgb, oracle_demos); ``<method>_perturbed.json`` (``--perturb --save``) gives the robustness table;
- Table 4's VLM Planning row: ``<results>/<task>/vlm_planning.json`` or ``--vlm-planning FILE`` (the JSON of
  ``vtdp vask run --mode waypoints --json``: task_success_rate, mean_success_path_length_steps,
  mean_contact_force_n; a file whose "mode" is not "waypoints" is refused).
A cell without a result says "not run". Outputs: report.md, success.png (grouped bars per task and method),
contact_forces.png (per-sample pad contact force and whole-hand force distributions per task and method).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

TASKS = ("OS", "OP", "CP", "PB")
MODALITY_METHODS = ("vtdp", "dp3", "rgb_tactile", "rgb")
POLICY_METHODS = MODALITY_METHODS + ("oracle_demos",)
VLM_PLANNING = "vlm_planning"
NOT_RUN = "not run"


def _per_task(values: tuple) -> dict[str, Any]:
    return dict(zip(TASKS, values, strict=True))


# Paper, Table 3 (modalities; 30 trials per task): success rates, Freq (Hz, RTX 3060), Avg(SR), Task Var.
PAPER_TABLE3: dict[str, dict[str, Any]] = {
    "vtdp": {"label": "PC (vision w/ tactile): VT-DP", "sr": _per_task((0.90, 0.73, 0.63, 0.90)),
             "freq_hz": 28, "avg": 0.79, "var": 0.0134},
    "dp3": {"label": "PC (vision w/o tactile): DP3", "sr": _per_task((0.83, 0.30, 0.33, 0.86)),
            "freq_hz": 28, "avg": 0.58, "var": 0.0705},
    "rgb_tactile": {"label": "RGB (vision w/ tactile)", "sr": _per_task((0.50, 0.20, 0.00, 0.43)),
                    "freq_hz": 9, "avg": 0.28, "var": 0.0389},
    "rgb": {"label": "RGB (vision w/o tactile): DP", "sr": _per_task((0.43, 0.23, 0.00, 0.37)),
            "freq_hz": 8, "avg": 0.26, "var": 0.0274},
}
# Paper, Table 4 (methods): success rate, average success path length (steps), average contact force (N);
# None where the paper prints "/" (no success, so no path length or force).
PAPER_TABLE4: dict[str, dict[str, Any]] = {
    "vtdp": {"label": "VASK+VT-DP (ours)", "sr": _per_task((0.90, 0.73, 0.63, 0.90)),
             "spl": _per_task((85, 184, 179, 175)), "acf": _per_task((0.322, 0.170, 0.489, 0.091))},
    VLM_PLANNING: {"label": "VLM Planning", "sr": _per_task((0.63, 0.50, 0.00, 0.37)),
                   "spl": _per_task((170, 306, None, 345)), "acf": _per_task((0.672, 0.482, None, 0.205))},
    "oracle_demos": {"label": "Human data+VT-DP", "sr": _per_task((0.30, 0.47, 0.27, 0.60)),
                     "spl": _per_task((304, 648, 763, 582)), "acf": _per_task((0.809, 0.493, 0.932, 0.196))},
}
OUR_LABELS = {"vtdp": "VT-DP", "dp3": "DP3 (visual cloud)", "rgb_tactile": "RGB + tactile", "rgb": "RGB",
              "oracle_demos": "oracle_demos + VT-DP (privileged scripted demos, stand-in for human data)",
              VLM_PLANNING: "VLM Planning (vask run --mode waypoints)"}
TABLE4_LABELS = {**OUR_LABELS, "vtdp": "VASK+VT-DP"}
# the figures each row reads: ours (policy eval JSON) and vask run's names for the VLM Planning row
POLICY_KEYS = {"sr": "success_rate", "spl": "avg_success_path_length", "acf": "avg_contact_force_n"}
VASK_KEYS = {"sr": "task_success_rate", "spl": "mean_success_path_length_steps", "acf": "mean_contact_force_n"}


class ReportError(ValueError):
    """An input file of the report is unreadable or not the eval JSON it claims to be (named in the message)."""


def read_json(path: Path) -> dict[str, Any]:
    """One JSON object from ``path``; a file captured from stdout may start with native banners (PyBullet's
    build line), so the last line holding a whole object is taken when the whole text is not JSON."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ReportError(f"{path}: cannot read ({error})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        lines = [line for line in text.splitlines() if line.strip().startswith("{")]
        try:
            data = json.loads(lines[-1]) if lines else None
        except json.JSONDecodeError:
            data = None
        if data is None:
            raise ReportError(f"{path}: not a JSON object") from None
    if not isinstance(data, dict):
        raise ReportError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _number(data: dict[str, Any], key: str, path: Path, allow_none: bool = True) -> float | None:
    value = data.get(key)
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ReportError(f"{path}: {key}: expected a finite number{' or null' if allow_none else ''}, got {value!r}")
    return float(value)


def load_policy_result(path: Path, task: str, method: str) -> dict[str, Any]:
    """A `vtdp policy eval --save` JSON, checked against the task and method its file name claims."""
    data = read_json(path)
    for key, want in (("task", task), ("method", method)):
        if data.get(key) != want:
            raise ReportError(f"{path}: {key} is {data.get(key)!r}, but the file is for {key} {want!r}")
    episodes = data.get("episodes")
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ReportError(f"{path}: episodes: expected an integer >= 1, got {episodes!r}")
    figures = {name: _number(data, key, path, allow_none=name != "sr") for name, key in POLICY_KEYS.items()}
    figures.update(episodes=episodes, inference_hz=_number(data, "inference_hz", path),
                   protective_stops=data.get("protective_stops"), source=str(path),
                   avg_hand_force_n=_number(data, "avg_hand_force_n", path),
                   forces_n=_flat(data.get("episode_contact_forces_n"), path, "episode_contact_forces_n"),
                   hand_forces_n=_flat(data.get("episode_hand_forces_n"), path, "episode_hand_forces_n"),
                   perturbation=data.get("perturbation"), stop_causes=_stop_causes(data, path),
                   subgoal_rates=_subgoal_rates(data, path), inference=_inference(data, path))
    return figures


def _inference(data: dict[str, Any], path: Path) -> dict[str, Any]:
    """How the policy ran: ``n_action_steps`` (None: not recorded) and ``temporal_ensemble`` (None: off; an eval
    JSON from before the key existed ran without it)."""
    steps, ensemble = data.get("n_action_steps"), data.get("temporal_ensemble")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise ReportError(f"{path}: n_action_steps: expected an integer >= 1, got {steps!r}")
    if ensemble is not None and (isinstance(ensemble, bool) or not isinstance(ensemble, int | float)
                                 or not math.isfinite(ensemble) or ensemble < 0):
        raise ReportError(f"{path}: temporal_ensemble: expected null (off) or a number >= 0, got {ensemble!r}")
    return {"n_action_steps": steps, "temporal_ensemble": ensemble}


def _subgoal_rates(data: dict[str, Any], path: Path) -> dict[str, float] | None:
    """``subgoal_reached_rates`` (sub-goal -> share of episodes), or None where the eval predates the key."""
    rates = data.get("subgoal_reached_rates")
    if rates is None:
        return None
    if not isinstance(rates, dict) or not all(
            isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v <= 1.0
            for k, v in rates.items()):
        raise ReportError(f"{path}: subgoal_reached_rates: expected {{\"<sub-goal>\": share in [0, 1]}}, "
                          f"got {rates!r}")
    return {k: float(v) for k, v in rates.items()}


def _stop_causes(data: dict[str, Any], path: Path) -> dict[str, int] | None:
    """``protective_stop_causes`` ("<reason>:<link>" -> episodes), or None where the eval predates the key."""
    causes = data.get("protective_stop_causes")
    if causes is None:
        return None
    if not isinstance(causes, dict) or not all(isinstance(k, str) and isinstance(n, int) and not isinstance(n, bool)
                                               and n >= 0 for k, n in causes.items()):
        raise ReportError(f"{path}: protective_stop_causes: expected {{\"<reason>:<link>\": episodes}}, got {causes!r}")
    return causes


def load_vlm_planning(path: Path, task: str | None = None) -> dict[str, Any]:
    """A `vtdp vask run --mode waypoints --json` JSON (its task from the file)."""
    data = read_json(path)
    mode = data.get("mode")
    if mode is not None and mode != "waypoints":
        raise ReportError(f"{path}: mode is {mode!r}; Table 4's VLM Planning row needs `vask run --mode waypoints`")
    if data.get("task") not in TASKS or (task is not None and data.get("task") != task):
        raise ReportError(f"{path}: task is {data.get('task')!r}, expected " + (task or f"one of {list(TASKS)}"))
    missing = [key for key in VASK_KEYS.values() if key not in data]
    if missing:
        raise ReportError(f"{path}: not a `vask run --json` result (missing {', '.join(missing)})")
    figures = {name: _number(data, key, path, allow_none=name != "sr") for name, key in VASK_KEYS.items()}
    figures.update(episodes=data.get("episodes"), source=str(path), mode=mode, task=data["task"],
                   protective_stops=data.get("protective_stops"),
                   forces_n=_flat(data.get("episode_contact_forces_n"), path, "episode_contact_forces_n"),
                   hand_forces_n=[])
    return figures


def _flat(value: Any, path: Path, key: str) -> list[float]:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(e, list) for e in value):
        raise ReportError(f"{path}: {key}: expected a list of per-episode lists")
    return [float(f) for episode in value for f in episode]


def collect(results_dir: Path, vlm_planning: list[Path] | None = None) -> dict[str, Any]:
    """{"nominal": {method: {task: figures}}, "perturbed": {...}} from the results folder (+ VLM Planning files)."""
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        raise ReportError(f"--results: no such directory: {results_dir}")
    nominal: dict[str, dict[str, Any]] = {}
    perturbed: dict[str, dict[str, Any]] = {}
    for task in TASKS:
        for method in POLICY_METHODS:
            for suffix, table in (("", nominal), ("_perturbed", perturbed)):
                path = results_dir / task / f"{method}{suffix}.json"
                if path.is_file():
                    table.setdefault(method, {})[task] = load_policy_result(path, task, method)
        path = results_dir / task / f"{VLM_PLANNING}.json"
        if path.is_file():
            nominal.setdefault(VLM_PLANNING, {})[task] = load_vlm_planning(path, task)
    for path in vlm_planning or []:
        figures = load_vlm_planning(Path(path))
        nominal.setdefault(VLM_PLANNING, {})[figures["task"]] = figures  # an explicit file wins over the folder's
    return {"nominal": nominal, "perturbed": perturbed}


# ---- markdown ----------------------------------------------------------------------------------------------
def _fmt(value: float | None, digits: int, missing: str = "/") -> str:
    return missing if value is None else f"{value:.{digits}f}"


def _cell(figures: dict[str, Any] | None, name: str, digits: int) -> str:
    """Our cell: the value with its episode count; "not run" without a result; "/" for no successes (the
    paper's mark)."""
    if figures is None:
        return NOT_RUN
    value = figures.get(name)
    if name == "acf" and value is None:  # no pad force sample above the contact threshold in any episode
        return f"no contact (n={figures['episodes']})"
    return f"{_fmt(value, digits)} (n={figures['episodes']})"


def _variance(values: list[float]) -> float:
    mean = sum(values) / len(values)
    return sum((v - mean) ** 2 for v in values) / len(values)  # population variance, as the paper's Task Var


def table3(nominal: dict[str, Any]) -> list[str]:
    lines = ["## Table 3: perception modalities (success rate per task)", "",
             "| Method | Source | OS | OP | CP | PB | Freq (Hz) | Avg (SR) | Task Var |",
             "|---|---|---|---|---|---|---|---|---|"]
    for method in MODALITY_METHODS:
        paper = PAPER_TABLE3[method]
        lines.append(f"| {paper['label']} | paper | " + " | ".join(f"{paper['sr'][t]:.2f}" for t in TASKS)
                     + f" | {paper['freq_hz']} | {paper['avg']:.2f} | {paper['var']:.4f} |")
        ours = nominal.get(method, {})
        rates = [ours[t]["sr"] for t in TASKS if t in ours]
        hz = [ours[t]["inference_hz"] for t in TASKS if t in ours and ours[t]["inference_hz"] is not None]
        if len(rates) == len(TASKS):
            avg, var = f"{sum(rates) / len(rates):.2f}", f"{_variance(rates):.4f}"
        elif rates:  # a partial average is not the paper's figure: say over how many tasks
            avg = f"{sum(rates) / len(rates):.2f} ({len(rates)}/4 tasks)"
            var = f"{_variance(rates):.4f} ({len(rates)}/4 tasks)"
        else:
            avg = var = NOT_RUN
        freq = f"{sum(hz) / len(hz):.1f}" if hz else NOT_RUN
        lines.append(f"| {OUR_LABELS[method]} | ours | " + " | ".join(_cell(ours.get(t), "sr", 2) for t in TASKS)
                     + f" | {freq} | {avg} | {var} |")
    lines += ["", "Ours: success rate over n closed-loop episodes (`vtdp policy eval`); Freq: predictions per second "
              "of compute in the loop (this machine's CPU; the paper's on an RTX 3060); Task Var: population "
              "variance of the four success rates.", ""]
    return lines


def table4(nominal: dict[str, Any]) -> list[str]:
    lines = ["## Table 4: VASK + VT-DP against VLM Planning and human-data VT-DP", ""]
    blocks = (("sr", "Success Rate", 2), ("spl", "Average Success Path Length (steps)", 0),
              ("acf", "Average Contact Force (N)", 3))
    for name, title, digits in blocks:
        lines += [f"**{title}**", "", "| Method | Source | OS | OP | CP | PB |", "|---|---|---|---|---|---|"]
        for method in ("vtdp", VLM_PLANNING, "oracle_demos"):
            paper = PAPER_TABLE4[method]
            lines.append(f"| {paper['label']} | paper | "
                         + " | ".join(_fmt(paper[name][t], digits) for t in TASKS) + " |")
            ours = nominal.get(method, {})
            lines.append(f"| {TABLE4_LABELS[method]} | ours | "
                         + " | ".join(_cell(ours.get(t), name, digits) for t in TASKS) + " |")
        lines.append("")
    lines += ["**Protective stops (episodes; ours only, the paper reports none)**", "",
              "| Method | OS | OP | CP | PB |", "|---|---|---|---|---|"]
    for method in ("vtdp", VLM_PLANNING, "oracle_demos"):
        ours = nominal.get(method, {})
        cells = [NOT_RUN if t not in ours else f"{ours[t].get('protective_stops')} of {ours[t]['episodes']}"
                 for t in TASKS]
        lines.append(f"| {TABLE4_LABELS[method]} | " + " | ".join(cells) + " |")
    lines.append("")
    vlm = nominal.get(VLM_PLANNING, {})
    if vlm:
        lines += ["VLM Planning inputs: " + "; ".join(
            f"{t}: `{f['source']}` (mode {f['mode']!r})" if f["mode"] else
            f"{t}: `{f['source']}` (the file does not state its mode: check it is `--mode waypoints`)"
            for t, f in sorted(vlm.items())), ""]
    lines += ["Path length: control steps of the successful episodes (\"/\": no success). Contact force: both pads' "
              "normal force over contact periods (as datagen and the paper: non-contact periods excluded). "
              "The human-data row is oracle_demos: VT-DP trained on demos of the privileged scripted reference, "
              "not on human teleoperation.", ""]
    return lines


def _per_method_table(nominal: dict[str, Any], has: Any, heading: list[str], cell: Any) -> list[str]:
    """One row per method and task whose figures ``has(figures)``: "| Method | Task | <cell(figures)> |"."""
    rows = [(method, task, figures) for method in POLICY_METHODS for task, figures in
            sorted(nominal.get(method, {}).items()) if has(figures)]
    if not rows:
        return []
    return heading + [f"| {OUR_LABELS[method].split(' (')[0]} | {task} | {cell(figures)} |"
                      for method, task, figures in rows] + [""]


def stop_causes_table(nominal: dict[str, Any]) -> list[str]:
    """Where the policies' protective stops happen (eval JSONs with ``protective_stop_causes``; {} reads "none")."""
    def cell(figures: dict[str, Any]) -> str:
        causes = ", ".join(f"{cause} {n}" for cause, n in figures["stop_causes"].items()) or "none"
        return f"{figures.get('protective_stops')} of {figures['episodes']} | {causes}"

    heading = ["## Where the protective stops happen", "",
               "Episodes per cause (`<reason>:<robot link>`; hand_object_force: the 40 N crush limit against a "
               "movable object, environment_force: the 150 N limit against the table or a fixed body).", "",
               "| Method | Task | Stops | Causes |", "|---|---|---|---|"]
    return _per_method_table(nominal, lambda figures: figures.get("stop_causes") is not None, heading, cell)


def inference_table(nominal: dict[str, Any]) -> list[str]:
    """How each saved result ran: the actions executed per prediction and ACT's temporal ensembling (on or off),
    so that two rows are compared knowing whether they ran the same way."""
    def cell(figures: dict[str, Any]) -> str:
        steps, ensemble = figures["inference"]["n_action_steps"], figures["inference"]["temporal_ensemble"]
        return (f"{'not recorded' if steps is None else steps} | "
                f"{'off' if ensemble is None else f'on, m = {ensemble:g}'}")

    heading = ["## How each result ran", "",
               "Actions executed per prediction and temporal ensembling (`temporal_ensemble`: each step the weighted "
               "mean over every kept prediction covering it; off in every eval JSON from before 2026-12-25).", "",
               "| Method | Task | Actions per prediction | Temporal ensembling |", "|---|---|---|---|"]
    return _per_method_table(nominal, lambda figures: "inference" in figures, heading, cell)


def subgoals_table(nominal: dict[str, Any]) -> list[str]:
    """Where the episodes got to (eval JSONs with ``subgoal_reached_rates``): the share of episodes in which each
    of the task's sub-goals held at some step, in the task's order, so a low success rate reads as a stage."""
    heading = ["## Where the episodes got to", "",
               "Share of the episodes in which each sub-goal of the task held at some control step (the task's "
               "predicates, in its order; the last one is the task's success condition or part of it).", "",
               "| Method | Task | Sub-goals reached |", "|---|---|---|"]
    return _per_method_table(nominal, lambda figures: bool(figures.get("subgoal_rates")), heading, lambda figures:
                             " -> ".join(f"{name} {rate:.2f}" for name, rate in figures["subgoal_rates"].items()))


def robustness_table(nominal: dict[str, Any], perturbed: dict[str, Any]) -> list[str]:
    lines = ["## Robustness (`vtdp policy eval --perturb`): success rate nominal -> perturbed", "",
             "| Method | OS | OP | CP | PB |", "|---|---|---|---|---|"]
    settings = None
    for method in POLICY_METHODS:
        if method not in perturbed and method not in nominal:
            continue
        cells = []
        for task in TASKS:
            before, after = nominal.get(method, {}).get(task), perturbed.get(method, {}).get(task)
            if after is not None and settings is None:
                settings = after.get("perturbation")
            out = ""
            if after is not None and isinstance(after.get("perturbation"), dict):
                out = f", {after['perturbation'].get('episodes_out_of_range')} ep. out of range"
            cells.append(f"{_cell(before, 'sr', 2)} -> "
                         + (f"{_fmt(after['sr'], 2)} (n={after['episodes']}{out})" if after else NOT_RUN))
        lines.append(f"| {OUR_LABELS[method].split(' (')[0]} | " + " | ".join(cells) + " |")
    if settings:
        lines += ["", f"Perturbation ({settings.get('source')}): scene {json.dumps(settings.get('scene'))}, "
                  f"observation noise {json.dumps(settings.get('noise'))}."]
    lines.append("")
    return lines


def write_markdown(collected: dict[str, Any], out: Path, plots: dict[str, str]) -> Path:
    nominal, perturbed = collected["nominal"], collected["perturbed"]
    sources = sorted(f["source"] for table in (nominal, perturbed) for per_task in table.values()
                     for f in per_task.values())
    lines = ["# VT-DP report: our figures beside the paper's", "",
             "Generated by `vtdp policy report` from the eval JSON files listed at the end; \"not run\" marks a "
             "cell without a result file.", ""]
    lines += (table3(nominal) + table4(nominal) + stop_causes_table(nominal) + subgoals_table(nominal)
              + inference_table(nominal))
    if perturbed:
        lines += robustness_table(nominal, perturbed)
    lines += ["## Plots", ""] + [f"![{title}]({name})" for title, name in plots.items()] + [""]
    lines += ["## Inputs", ""] + [f"- `{s}`" for s in sources] + ([] if sources else ["- none"]) + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# ---- plots -------------------------------------------------------------------------------------------------
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


ROW_ORDER = POLICY_METHODS + (VLM_PLANNING,)


def plot_success(nominal: dict[str, Any], path: Path) -> Path:
    """Grouped bars: per task, one bar per method (ours, left panel) beside the paper's (right panel)."""
    plt = _plt()
    paper = {m: PAPER_TABLE3[m]["sr"] for m in MODALITY_METHODS}
    paper.update({VLM_PLANNING: PAPER_TABLE4[VLM_PLANNING]["sr"], "oracle_demos": PAPER_TABLE4["oracle_demos"]["sr"]})
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2), sharey=True)
    width = 0.8 / len(ROW_ORDER)
    colours = plt.get_cmap("tab10")
    for ax, title, table in ((axes[0], "ours", nominal), (axes[1], "paper", None)):
        for i, method in enumerate(ROW_ORDER):
            for j, task in enumerate(TASKS):
                x = j - 0.4 + width * (i + 0.5)
                if table is None:
                    value = paper[method][task]
                else:
                    figures = table.get(method, {}).get(task)
                    value = None if figures is None else figures["sr"]
                if value is None:
                    ax.text(x, 0.01, "not run", rotation=90, ha="center", va="bottom", fontsize=6, color="grey")
                else:
                    ax.bar(x, value, width, color=colours(i), label=OUR_LABELS[method].split(" (")[0] if j == 0
                           else None)
                    ax.text(x, value + 0.01, f"{value:.2f}", ha="center", va="bottom", fontsize=6)  # 0 is visible
        ax.set_xticks(range(len(TASKS)), TASKS)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"success rate: {title}")
    axes[0].set_ylabel("success rate")
    handles = {label: h for ax in axes for h, label in zip(*ax.get_legend_handles_labels(), strict=True)}
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=len(handles), fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_forces(nominal: dict[str, Any], path: Path) -> Path:
    """Box plots per task and method from every per-step sample: the pads' normal contact force (the paper's
    force figure) and the whole-hand force; a method without samples is marked, not drawn."""
    plt = _plt()
    fig, axes = plt.subplots(2, len(TASKS), figsize=(14, 6.5), squeeze=False)
    kinds = (("forces_n", "pad contact force (N)"), ("hand_forces_n", "whole-hand force (N)"))
    for row, (key, title) in enumerate(kinds):
        for col, task in enumerate(TASKS):
            ax = axes[row][col]
            labels, samples, empty = [], [], []
            for method in ROW_ORDER:
                figures = nominal.get(method, {}).get(task)
                if figures is None:
                    continue
                if figures[key]:
                    labels.append(method)
                    samples.append(figures[key])
                else:
                    empty.append(method)
            if samples:
                ax.boxplot(samples, showfliers=True, flierprops={"markersize": 2})
                ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, fontsize=7)
            else:
                ax.set_xticks([])
            note = ("no samples: " + ", ".join(empty)) if empty else ("" if samples else NOT_RUN)
            if note:
                ax.text(0.5, 0.95, note, transform=ax.transAxes, ha="center", va="top", fontsize=7, color="grey")
            ax.set_title(f"{task}: {title}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(results_dir: Path, out: Path | None = None, vlm_planning: list[Path] | None = None) -> dict[str, Any]:
    """report.md + success.png + contact_forces.png into ``out`` (default: the results folder); returns what was
    written and which cells have results."""
    collected = collect(results_dir, vlm_planning)
    out = Path(out) if out is not None else Path(results_dir)
    out.mkdir(parents=True, exist_ok=True)
    success = plot_success(collected["nominal"], out / "success.png")
    forces = plot_forces(collected["nominal"], out / "contact_forces.png")
    report = write_markdown(collected, out, {"success per method and task": success.name,
                                             "contact-force distributions": forces.name})
    cells = {kind: {m: sorted(per_task) for m, per_task in table.items()} for kind, table in collected.items()}
    return {"report": str(report), "plots": [str(success), str(forces)], "results": cells}
