"""Trajectory plots (speed, throttle/brake, gap against time; as the paper's Figure 4) and outcome maps."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from abts import atomic
from abts.evaluate.metrics import ERROR

OUTCOME_STYLE = {
    "collision": ("tab:red", "x"),
    "early_stop": ("tab:orange", "v"),
    "high_speed": ("tab:purple", "^"),
    "safe": ("tab:green", "o"),
    ERROR: ("tab:gray", "s"),  # the simulation raised on the case
}


def main_parameters(scenario) -> tuple[str, str]:
    """The two case columns an outcome map is drawn against."""
    if scenario.kind == "pedestrian":
        return ("ego_speed", "ego_distance")
    if scenario.follows_lead:
        return ("ego_speed", "lead_speed")
    return ("ego_speed", "obstacle_distance") if scenario.is_static else ("ego_speed", "foe_speed")


def representative_cases(cases, count: int = 3) -> list:
    """The slowest, median and fastest ego among the cases (by initial speed), known before any run."""
    ordered = sorted(cases, key=lambda c: (c.ego_speed, c.case))
    picks = [ordered[0], ordered[len(ordered) // 2], ordered[-1]][:count]
    seen, unique = set(), []
    for case in picks:
        if case.case not in seen:
            seen.add(case.case)
            unique.append(case)
    return unique


def trajectory(path: Path, case, traces: dict, rows: dict, scenario) -> None:
    """``traces``: policy → trace columns; ``rows``: policy → its episodes.csv row (for the legend)."""
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8), sharex=True)
    for policy, trace in traces.items():
        t = trace["time_s"]
        action = [th - br for th, br in zip(trace["throttle"], trace["brake"])]
        (line,) = axes[0].plot(t, trace["ego_speed"], label=f"{policy} ({rows[policy]['outcome']})")
        axes[1].step(t, action, where="pre", color=line.get_color())
        axes[2].plot(t, trace["gap_m"], color=line.get_color())
    axes[0].set_ylabel("ego speed (m/s)")
    axes[1].set_ylabel("throttle (+) / brake (−)")
    axes[1].set_ylim(-1.05, 1.05)
    safety = scenario.episode.safety_distance_m
    if scenario.on_gap:
        axes[2].axhline(safety, color="grey", linestyle="--", linewidth=0.8, label="safety distance")
        axes[2].set_ylabel("gap to the car ahead (m)" if scenario.follows_lead else "gap to obstacle (m)")
    else:
        axes[2].axhline(0.0, color="grey", linestyle="--", linewidth=0.8, label="safety box")
        axes[2].set_ylabel("gap to the pedestrian's box (m)" if scenario.kind == "pedestrian" else "gap to safety box (m)")
    axes[2].legend(loc="upper right", fontsize=8)
    axes[2].set_xlabel("time (s)")
    values = ", ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in case.values().items())
    axes[0].set_title(f"{scenario.name}: case {case.case} ({values})", fontsize=9)
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic.save_figure(fig, path)


def outcome_map(path: Path, rows: list[dict], policies: list[str], scenario) -> None:
    """One panel per policy: each case at its two main parameters, marked by outcome."""
    x_key, y_key = main_parameters(scenario)
    cols = min(3, len(policies))
    nrows = (len(policies) + cols - 1) // cols
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.6 * nrows), squeeze=False, sharex=True, sharey=True)
    for ax, policy in zip(axes.flat, policies):
        mine = [r for r in rows if r["policy"] == policy]
        for outcome, (color, marker) in OUTCOME_STYLE.items():
            xs = [r[x_key] for r in mine if r["outcome"] == outcome]
            ys = [r[y_key] for r in mine if r["outcome"] == outcome]
            if xs:
                ax.scatter(xs, ys, s=14, c=color, marker=marker, label=f"{outcome} ({len(xs)})")
        ax.set_title(policy, fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(policies) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel(f"{x_key} (m/s)")
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{y_key} ({'m' if y_key.endswith('distance') else 'm/s'})")
    fig.suptitle(f"{scenario.name}: outcome by case", fontsize=10)
    fig.tight_layout()
    atomic.save_figure(fig, path)
