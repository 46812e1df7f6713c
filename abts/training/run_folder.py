"""A training run's folder: its logs, checkpoints, resume and repair, and ``--init-from`` loading.

::

    runs/<scenario>__<preset>__s<seed>/
        config.json        the resolved configuration, the run's inputs and the versions
        metrics.csv        one row per training episode (METRICS_COLUMNS)
        eval.csv           one row per greedy evaluation (EVAL_COLUMNS)
        tb/                TensorBoard scalars (train/…, eval/…)
        last.pt, best.pt   checkpoints; ``abts.control.policy.load`` reads their "policy" entry
        evals/ep<N>.pt     the policy of every evaluation (0.9 MB each)
        reward_curve.png   accumulated reward per episode (the paper's Figure 3)

Resume is exact: a checkpoint is taken at an episode boundary, and rows that the
logs gained after it are dropped and recomputed (:meth:`RunFolder.open`).  Every
file except the append-only CSVs is written to a temporary file and renamed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from abts import atomic, safe_pt
from abts.agent.ddpg import DDPG
from abts.control.policy import from_dict as policy_from_dict
from abts.envs.rules import OUTCOMES
from abts.safe_pt import UnsafeFileError
from abts.training.config import TrainConfig, flag
from abts.world.scenario import Scenario

PROG = "abts-train"
CHECKPOINT_FORMAT = "abts-train-2"
"""The ``format`` entry of a checkpoint; ``--resume`` and ``--init-from`` take no other."""
METRICS_COLUMNS = (
    "episode",
    "return",
    "steps",
    "outcome",
    "actor_loss",
    "critic_loss",
    "noise_scale",
    "wall_clock_s",
    "env_steps_per_s",
    "shield_rate",
)
"""``shield_rate``: the share of the episode's steps the safety filter overrode (0 without ``--shield``)."""
WALL_CLOCK_COLUMNS = ("wall_clock_s", "env_steps_per_s")
EVAL_COLUMNS = (
    "episode",
    "success_rate",
    *(f"{o}_rate" for o in OUTCOMES),
    "mean_return",
    "mean_steps",
    "jerk_rms_mps3",
    "peak_decel_p95_mps2",
)
"""eval.csv; the comfort figures are abts-eval's (mean per-episode RMS jerk, 95th percentile of the peak
deceleration), so a run's curves compare with its evaluations."""
INIT_MATCH = ("hidden", "critics", "obs_scale_position_m", "obs_scale_velocity_mps", "observe_friction", "observation")
"""What a fine-tune must share with its source: the networks' shape and the scaling of their inputs.
The scenario may differ (e.g. static obstacle → stop sign) where the observation has the same size."""


class TrainError(ValueError):
    """Bad input to the trainer (paths, run folders); printed as one line."""


# -- logs ------------------------------------------------------------------------------------------


def _format(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def check_columns(path: Path, columns: tuple[str, ...]) -> None:
    """A log abts-train appends to must have this abts's columns (a run from an older abts has others)."""
    with path.open(encoding="utf-8") as handle:
        header = tuple(handle.readline().strip().split(","))
    if header != columns:
        raise TrainError(
            f"{path}: its columns {','.join(header)} are not this abts's {','.join(columns)};"
            " continue the run with the abts version that started it"
        )


class CsvLog:
    """An append-only CSV; on resume it is cut back to the rows the checkpoint knows about.

    ``fresh``: a run starting at episode 0 writes a new header, whatever a run killed before
    its first checkpoint (possibly by an older abts, with other columns) left in the file.
    """

    def __init__(self, path: Path, columns: tuple[str, ...], fresh: bool = False):
        self.path, self.columns = path, columns
        if fresh or not path.exists():
            atomic.write_bytes(path, (",".join(columns) + "\n").encode())
        check_columns(path, columns)
        self._handle = open(path, "a", encoding="utf-8", newline="")

    def truncate(self, keep) -> list[dict]:
        """Keep the header and the complete rows for which ``keep(row, index)`` holds, in order; return them."""
        self._handle.close()
        lines = self.path.read_text(encoding="utf-8").split("\n")
        kept: list[dict] = []
        text = [",".join(self.columns)]
        for line in lines[1:]:
            values = line.split(",")
            if len(values) != len(self.columns) or not line.strip():
                break  # a row cut short by a kill: it and anything after it are recomputed
            row = dict(zip(self.columns, values))
            if not keep(row, len(kept)):
                break
            kept.append(row)
            text.append(line)
        atomic.write_bytes(self.path, ("\n".join(text) + "\n").encode())
        self._handle = open(self.path, "a", encoding="utf-8", newline="")
        return kept

    def append(self, row: dict) -> None:
        self._handle.write(",".join(_format(row[c]) for c in self.columns) + "\n")  # one write: one line
        self._handle.flush()

    def close(self) -> None:
        self._handle.close()


def eval_policy_path(run: Path, episode: int) -> Path:
    """Where a run keeps the policy it evaluated after ``episode`` training episodes."""
    return run / "evals" / f"ep{episode:05d}.pt"


def moving_average(values, window: int = 50) -> np.ndarray:
    """Mean over each run of ``window`` consecutive values (fewer values: one window of all)."""
    w = max(1, min(window, len(values)))
    return np.convolve(np.asarray(values, float), np.ones(w) / w, mode="valid")


def plot_reward_curve(path: Path, returns: list[float], title: str, window: int = 50) -> None:
    """Accumulated reward per episode and its moving average (the paper's Figure 3)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.5), dpi=100)
    ax = fig.add_subplot()
    episodes = np.arange(1, len(returns) + 1)
    ax.plot(episodes, returns, lw=0.6, alpha=0.5, color="tab:blue", label="return per episode")
    if len(returns) >= 2:
        w = min(window, len(returns))
        ax.plot(episodes[w - 1 :], moving_average(returns, w), lw=2, color="tab:red", label=f"moving average ({w} episodes)")
    ax.set_xlabel("episode")
    ax.set_ylabel("accumulated reward")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=100)


class RunFolder:
    """The files of one run while it trains: the two logs, TensorBoard, the checkpoints."""

    def __init__(self, out: Path, episodes_done: int, fresh: bool):
        """Open the logs, cut back to ``episodes_done`` episodes (a resumed run recomputes the rest).

        ``fresh``: nothing was trained here yet (``prepare`` let a fresh start into the folder only then).
        """
        from torch.utils.tensorboard import SummaryWriter

        self.out = out
        self.metrics = CsvLog(out / "metrics.csv", METRICS_COLUMNS, fresh)
        self.eval_log = CsvLog(out / "eval.csv", EVAL_COLUMNS, fresh)
        (out / "evals").mkdir(exist_ok=True)
        self.rows = self.metrics.truncate(lambda row, i: i < episodes_done)
        if len(self.rows) != episodes_done:
            raise TrainError(
                f"{out / 'metrics.csv'}: has {len(self.rows)} complete rows, the checkpoint {episodes_done} episodes"
            )
        self.eval_log.truncate(lambda row, i: int(row["episode"]) <= episodes_done)
        # purge_step drops TensorBoard events written after the checkpoint (they are recomputed).
        self.tb = SummaryWriter(str(out / "tb"), purge_step=episodes_done)

    def log_episode(self, row: dict) -> None:
        self.metrics.append(row)
        for key in ("return", "steps", "actor_loss", "critic_loss", "noise_scale", "env_steps_per_s", "shield_rate"):
            if not (isinstance(row[key], float) and np.isnan(row[key])):
                self.tb.add_scalar(f"train/{key}", row[key], row["episode"])

    def log_eval(self, result: dict) -> None:
        self.eval_log.append(result)
        for key, value in result.items():
            if key != "episode":
                self.tb.add_scalar(f"eval/{key}", value, result["episode"])

    def save(self, checkpoint: dict, name: str = "last.pt") -> None:
        self.tb.flush()
        atomic.torch_save(checkpoint, self.out / name)

    def close(self) -> None:
        self.metrics.close()
        self.eval_log.close()
        self.tb.close()


# -- checkpoints -------------------------------------------------------------------------------------


def read_checkpoint(path: Path, data: bytes | None = None) -> dict:
    """The dict in a checkpoint file (``data``: its bytes, if already read), read without running code."""
    try:
        return safe_pt.load(path, "checkpoint", data)
    except UnsafeFileError as err:
        raise TrainError(str(err)) from None


def checkpoint_format(state) -> str | None:
    return state.get("format") if isinstance(state, dict) else None


def load_checkpoint(run_dir: Path) -> dict:
    """``run_dir/last.pt``, to resume from; a file of another format is refused."""
    path = run_dir / "last.pt"
    if not run_dir.is_dir():
        raise TrainError(f"--resume {run_dir}: no such run folder")
    if not path.is_file():
        raise TrainError(f"--resume {run_dir}: no checkpoint last.pt in it (not an abts-train run folder?)")
    state = read_checkpoint(path)
    if checkpoint_format(state) != CHECKPOINT_FORMAT:
        raise TrainError(f"{path}: not an abts-train checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    return state


def repair_best(out: Path, state: dict) -> None:
    """Finish an improving evaluation's checkpoint that a kill cut short.

    There ``last.pt`` is written first, then ``best.pt``, from the same state.  A kill between
    the two leaves a ``last.pt`` that names its own episode as the best and an older
    ``best.pt``: copy ``last.pt`` over it.
    """
    done = state["episodes_done"]
    if done == 0 or state["best"]["episode"] != done:
        return
    best = out / "best.pt"
    try:
        held = safe_pt.load(best, "checkpoint").get("episodes_done")
    except (
        UnsafeFileError,
        FileNotFoundError,
    ):  # missing, damaged, foreign or hostile: last.pt holds the state it should hold
        held = None
    if held != done:
        atomic.write_bytes(best, (out / "last.pt").read_bytes())
        print(f"{PROG}: {best} was cut short by a kill; it now holds episode {done}, as last.pt says")


def check_out(out: Path) -> None:
    """A new run's folder must be new or empty, or hold a run killed before anything was trained."""
    if out.exists() and not out.is_dir():
        raise TrainError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        metrics = out / "metrics.csv"
        unstarted = (
            not (out / "last.pt").exists()
            and not (out / "best.pt").exists()
            and (not metrics.exists() or len(metrics.read_text(encoding="utf-8").splitlines()) <= 1)
        )
        if unstarted and (out / "config.json").exists():
            return  # killed before its first checkpoint: nothing to lose, start it again
        what = "holds another run" if (out / "config.json").exists() or (out / "last.pt").exists() else "is not empty"
        raise TrainError(f"--out {out}: {what}; choose a new folder, or continue it with --resume {out}")


def load_init(source: Path, config: TrainConfig, scenario: Scenario, obs_scale: np.ndarray) -> tuple[dict, dict]:
    """(agent state, what the run records of it) of ``--init-from SOURCE``: a run folder or a checkpoint file."""
    path = source / "last.pt" if source.is_dir() else source
    if not path.is_file():
        raise TrainError(f"--init-from {source}: no such checkpoint (give a run folder or its last.pt / best.pt)")
    data = path.read_bytes()  # once: the hash recorded is that of the networks loaded
    try:
        state = read_checkpoint(path, data)
    except TrainError as err:
        raise TrainError(f"--init-from {err}") from None
    if checkpoint_format(state) != CHECKPOINT_FORMAT:
        raise TrainError(
            f"--init-from {path}: not an abts-train checkpoint (a policy file such as evals/ or "
            "policies/ holds no critics: give a run's last.pt or best.pt)"
        )
    source_config = TrainConfig.from_dict(state["config"], where=str(path))
    for name in INIT_MATCH:
        if getattr(source_config, name) != getattr(config, name):
            raise TrainError(
                f"--init-from {path}: it has {flag(name)} {getattr(source_config, name)!r}, "
                f"this run {getattr(config, name)!r}; they must match"
            )
    policy_from_dict(state["policy"]).check_layout(scenario, f"--init-from {path}")  # the kind may differ
    agent = DDPG(obs_scale, config.agent_config(), config.batch_size)
    try:  # the shapes fit now; a damaged file still may not
        agent.load_networks(state["agent"])
    except (KeyError, RuntimeError) as err:
        raise TrainError(f"--init-from {path}: its networks do not load ({str(err).splitlines()[0]})") from None
    record = {
        "path": str(path.resolve()),
        "episodes_done": state["episodes_done"],
        "scenario_name": state["run"].get("scenario_name"),
        "sha256": hashlib.sha256(data).hexdigest(),
    }
    return state["agent"], record


def write_config(out: Path, resolved: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_bytes(out / "config.json", (json.dumps(resolved, indent=2) + "\n").encode())
