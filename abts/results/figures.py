"""The report's figures: learning curves (the paper's Figure 3) and one intersection episode (its Figure 4).

They draw what the other stages read or wrote; they compute nothing the report's text depends on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from abts.results.runs import Learning, read_csv


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only: the pipeline runs headless
    import matplotlib.pyplot as plt

    return plt


def plot_learning(scenario: str, runs: dict[str, list[Learning]], path: Path) -> None:
    """Accumulated reward per episode, each seed's moving average, one panel per preset of ``runs``."""
    from abts.atomic import save_figure
    from abts.training.run_folder import moving_average

    plt = _pyplot()
    fig, axes = plt.subplots(1, len(runs), figsize=(6 * len(runs), 3.6), sharey=True, squeeze=False)
    for ax, (preset, learned) in zip(axes[0], runs.items()):
        for run in learned:
            smooth = moving_average(run.returns)
            ax.plot(np.arange(len(smooth)) + len(run.returns) - len(smooth) + 1, smooth, label=f"seed {run.seed}")
        ax.set_title(f"{scenario}, preset {preset}")
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("accumulated reward (50-episode mean)")
    fig.tight_layout()
    save_figure(fig, path)


def plot_valley(trajectories: Path, policy: str, path: Path) -> bool:
    """Speed and throttle/brake of ``policy``'s episode in abts-eval's ``trajectories.csv``; False if there is none."""
    if not trajectories.exists():
        return False
    from abts.atomic import save_figure

    plt = _pyplot()
    rows = [r for r in read_csv(trajectories) if r["policy"] == policy]
    t = np.array([float(r["time_s"]) for r in rows])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    top.plot(t, [float(r["ego_speed"]) for r in rows], color="tab:blue")
    top.set_ylabel("ego speed (m/s)")
    bottom.plot(t, [float(r["throttle"]) for r in rows], label="throttle", color="tab:green")
    bottom.plot(t, [float(r["brake"]) for r in rows], label="brake", color="tab:red")
    bottom.set_ylabel("pedal [0, 1]")
    bottom.set_xlabel("time (s)")
    bottom.legend()
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    top.set_title("shipped intersection policy, ego and crossing car both 15 m/s, 45 m out")
    fig.tight_layout()
    save_figure(fig, path)
    return True
