"""The console script: commands listed, one-line errors, synth forwarding."""

import subprocess
import sys
from pathlib import Path

from dynlcd.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def test_help_lists_the_commands(capsys):
    text = build_parser().format_help()
    for command in ("synth", "run", "eval", "book"):
        assert f"    {command} " in text


def test_errors_are_one_line_without_traceback(capsys):
    assert main(["book", "run", "no_such_notebook", "--root", str(ROOT)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("dynlcd: error:") and "no_such_notebook" in err and "Traceback" not in err
    assert len(err.splitlines()) == 1


def test_synth_forwards_to_data_synth():
    out = subprocess.run([sys.executable, "-m", "dynlcd.cli", "synth", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "generate" in out.stdout
