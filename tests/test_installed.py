"""The package as a user installs it: a wheel built from this checkout, installed without ``-e`` into a fresh
virtual environment, used from a folder outside the checkout."""

from __future__ import annotations

import os
import site
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(bin folder, work folder): the wheel installed into a new venv that borrows only the dependencies.

    The dependencies (torch, SUMO, ...) come from this environment's site-packages through a ``.pth`` line, so
    the test needs no registry; abts itself is imported from the new venv's own site-packages, never from the
    checkout (``.pth`` files inside a borrowed folder are not run, so this checkout's editable hook stays off).
    """
    base = tmp_path_factory.mktemp("installed")
    wheels = base / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(ROOT)],
        check=True,
        cwd=base,
    )
    (wheel,) = wheels.glob("abts-*.whl")
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)  # ensurepip: offline
    python = env_dir / "bin" / "python"
    target = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    (target / "borrowed_dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)], check=True)
    work = base / "elsewhere"
    work.mkdir()
    return env_dir / "bin", work


def _run(bin_dir: Path, work: Path, *command: str, timeout: float = 240) -> str:
    environment = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    done = subprocess.run(command, cwd=work, env=environment, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{command[0]} exited {done.returncode}:\n{done.stderr[-3000:]}"
    return done.stdout


def test_abts_is_imported_from_the_install_not_the_checkout(installed):
    bin_dir, work = installed
    where = _run(
        bin_dir, work, str(bin_dir / "python"), "-c", "import abts, abts.data; print(abts.__file__, abts.data.NETS_DIR)"
    )
    assert str(ROOT) not in where and "site-packages" in where
    assert str(bin_dir.parent) in where


def test_gym_make_finds_the_packaged_network(installed):
    bin_dir, work = installed
    code = (
        "import gymnasium as gym, abts\n"
        "env = gym.make('abts/Intersection-v0')\n"
        "obs, info = env.reset(seed=1)\n"
        "obs, *_ = env.step(env.action_space.sample())\n"
        "print(obs.shape, env.unwrapped.core.network.path)\n"
        "env.close()\n"
    )
    out = _run(bin_dir, work, str(bin_dir / "python"), "-c", code)
    assert "(40,)" in out and str(ROOT) not in out


def test_abts_eval_plays_the_shipped_policy_on_a_network_of_sumos_wheel(installed):
    import sumo

    bin_dir, work = installed
    net = Path(sumo.SUMO_HOME) / "tools" / "game" / "cross" / "cross.net.xml"
    out = work / "eval"
    _run(
        bin_dir,
        work,
        str(bin_dir / "abts-eval"),
        "--net",
        str(net),
        "--policy",
        "pretrained",
        "--policy",
        "ttc-aeb",
        "--episodes",
        "5",
        "--workers",
        "1",
        "--plots",
        "0",
        "--out",
        str(out),
    )
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 5


def test_abts_train_runs_on_the_packaged_intersection(installed):
    bin_dir, work = installed
    out = work / "train"
    _run(
        bin_dir,
        work,
        str(bin_dir / "abts-train"),
        "--net",
        "sumo_nets/intersection.net.xml",
        "--episodes",
        "3",
        "--out",
        str(out),
    )
    assert len((out / "metrics.csv").read_text().splitlines()) == 1 + 3
