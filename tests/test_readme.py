"""Every command and code block of the README runs with empty caches and leaves ``git status`` as
it was: a smoke test per block, with shortened lengths.

The commands run in a fresh directory that holds a link to the repository's ``agents/`` (the
README's paths are relative to the repository's root, and its outputs all go under
``slider-chain-out/``, which ``.gitignore`` lists: ``test_readme_outputs_are_ignored``), so a run
leaves neither files nor changes in the checkout (checked with ``git status``).

The README's ``sh`` blocks are split into commands (continuation lines joined); ``make`` and
``pip`` commands (the set-up: what ``make test`` itself runs) are not run here. Long commands run
with the substitutions of ``SHORTER`` (fewer steps or half-cycles, fewer evaluated states); the
``python`` blocks likewise. A block's commands run in order (a later one may use an earlier one's
output). The README's examples finish in minutes as written (its text says how long each takes):
none tunes a best-fixed row from an empty cache (a search of 101 amplitudes on 512 training
states, 25-35 min), ``test_readme_examples_skip_the_long_searches``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
#: (pattern, replacement) applied to a command or code block before it runs.
SHORTER = [
    (r"--timesteps 30000", "--timesteps 300"),
    (r"--half-cycles 20000", "--half-cycles 30"),
    (r"--half-cycles 2000", "--half-cycles 30"),
    (r"--two-amp-range 0\.0070:0\.0080:0\.0002", "--two-amp-range 0.0070:0.0072:0.0002"),
    (r"--replicas 3", "--replicas 2 --n-states 4 --n-extrap 2 --no-plots"),
    (r"-n 30000", "-n 300 -params learning_starts:100 n_envs:2 gradient_steps:2 --eval-freq -1"),
    (r"reproduce --quick", "reproduce --quick --figs 7"),
    (r"total_timesteps=2_000", "total_timesteps=200"),
]


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def _command_blocks() -> list[list[str]]:
    """The sh blocks' commands (``make`` and ``pip`` left out), blocks without any dropped."""
    out = []
    for block in _blocks("sh"):
        text = re.sub(r"\\\n\s*", " ", block)
        cmds = [ln.split("  #")[0].strip() for ln in text.splitlines()]
        cmds = [c for c in cmds if c and not c.startswith(("make ", "pip ", "#"))]
        if cmds:
            out.append(cmds)
    return out


def _short(text: str) -> str:
    for pat, rep in SHORTER:
        text = re.sub(pat, rep, text)
    return text


def _env(tmp_path) -> dict:
    env = dict(os.environ)
    env.update(SLIDER_CHAIN_CACHE=str(tmp_path / "cache"), SLIDER_CHAIN_AGENTS_CACHE=str(tmp_path / "agents-cache"),
               XDG_CACHE_HOME=str(tmp_path / "xdg"), MPLBACKEND="Agg")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    return env


def _status() -> str:
    return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT, capture_output=True,
                          text=True).stdout


BLOCKS = _command_blocks()


def test_the_readme_has_the_two_commands_first():
    first = _blocks("sh")[0].splitlines()
    assert first[0].startswith("make demo") and first[1].startswith("make test")
    assert len(README.splitlines()) <= 250


def _run_block(cmds: list[str], tmp_path) -> None:
    before = _status()
    work = tmp_path / "work"
    work.mkdir()
    (work / "agents").symlink_to(ROOT / "agents")
    for cmd in cmds:
        run = _short(cmd).replace("python -m", f"{sys.executable} -m", 1)
        r = subprocess.run(run, shell=True, cwd=work, env=_env(tmp_path), capture_output=True, text=True,
                           timeout=1800)
        assert r.returncode == 0, f"{run}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
        assert _status() == before, f"{cmd} changed git status"


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_readme_commands_run(k, tmp_path):
    _run_block(BLOCKS[k], tmp_path)


def test_readme_examples_skip_the_long_searches():
    """No README command tunes a best-fixed row (25-35 min from an empty cache): the evaluation
    example names the tuned amplitude, and the text says how long each example takes."""
    cmds = [c for b in BLOCKS for c in b]
    assert not [c for c in cmds if re.search(r"--policy\s+\"?([^\s\"=]*=)?best-fixed", c)]
    assert any("evaluate" in c for c in cmds)
    assert re.search(r"the evaluation [\d.]+ min", " ".join(README.split()))


def test_readme_outputs_are_ignored():
    """Every output path of a README command lies under slider-chain-out/ (git-ignored)."""
    assert "/slider-chain-out/" in (ROOT / ".gitignore").read_text().split()
    for cmd in (c for b in BLOCKS for c in b):
        for flag, path in re.findall(r"(--out|--store|--log-folder|--verify)\s+(\S+)", cmd):
            assert path.startswith("slider-chain-out/"), (cmd, flag, path)


@pytest.mark.parametrize("k", range(len(_blocks("python"))))
def test_readme_python_block_runs(k, tmp_path):
    before = _status()
    code = _short(_blocks("python")[k])
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, f"{code}\n{r.stderr[-3000:]}"
    assert _status() == before
