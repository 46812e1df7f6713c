"""tools/results.py's command line: a bad value is one line on stderr and exit status 2, before any work."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import ROOT

from abts.results import cli

BAD = [
    (["--ship-candidates", "0"], "--ship-candidates must be at least 1, got 0"),
    (["--jobs", "0"], "--jobs must be at least 1, got 0"),
    (["--episodes", "-5"], "--episodes must be at least 1, got -5"),
    (["--seeds", "one"], "argument --seeds: invalid int value: 'one'"),
    (["--stage", "publish"], "argument --stage: invalid choice: 'publish'"),
    (["--presets", "td4"], "--presets: td4 is not a preset of abts-train"),
    (["--presets", "td3", "--ship-preset", "paper"], "--ship-preset paper is not among --presets ['td3']"),
    (["--seeds", "1", "1"], "--seeds names one twice: 1 1"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=[" ".join(args) for args, _ in BAD])
def test_a_bad_value_is_one_line_and_exit_2(args, message, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.get_options(args)
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err.startswith(f"tools/results.py: error: {message}") and err.count("\n") == 1


def test_the_script_is_a_thin_entry_point_to_the_package():
    done = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "results.py"), "--ship-candidates", "0"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert (done.returncode, done.stdout) == (2, "")
    assert done.stderr == "tools/results.py: error: --ship-candidates must be at least 1, got 0\n"


def test_help_says_what_publish_writes(capsys):
    with pytest.raises(SystemExit):
        cli.get_options(["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--publish also write the shipped policies into --policies-dir (policies/)" in help_text
    assert "without it nothing outside --work-dir is written" in help_text
