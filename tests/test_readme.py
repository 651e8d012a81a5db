"""The README's examples stay true: its Python block runs and prints what its comments say,
and every ``hevgym`` command line it shows parses with the current command line."""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from hevgym.cli import build_parser

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def _blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, re.S)


def test_the_python_example_runs_and_prints_the_distance_it_states():
    (block,) = _blocks("python")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README.md", "exec"), {})
    distance, mpg = (float(line) for line in out.getvalue().split())
    stated = re.search(r"distance_m\)\s*#\s*(\d+) m", block).group(1)
    assert round(distance) == int(stated)
    assert 30.0 < mpg < 80.0  # the episode's SOC-corrected MPG under ECMS


COMMANDS = [
    line.split("#")[0].strip()
    for block in _blocks("bash")
    for line in block.splitlines()
    if line.startswith("hevgym ")
]


def test_the_readme_shows_command_lines():
    assert len(COMMANDS) >= 4


@pytest.mark.parametrize("command", COMMANDS)
def test_each_command_line_parses(command):
    args = build_parser().parse_args(shlex.split(command)[1:])
    assert callable(args.func)
