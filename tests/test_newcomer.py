"""The newcomer's path (issue 28, item 8): what a new user meets on a fresh clone.

The licence and the citation file exist and parse; the package metadata has its URLs,
classifiers and licence file; ``slider-chain --version``; plain-text ``--help`` in every
subcommand; a render mode that draws frames fails at the env's construction, in one line naming
the plot extra, when Pillow is missing; the store and Ray name their extras; the agents' cache
honours ``XDG_CACHE_HOME``; the numba compilation says so in one line, once, and never on a
cached run (the end-to-end run from an empty ``NUMBA_CACHE_DIR`` is slow: ``-m slow``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from inprocess_cli import run

ROOT = Path(__file__).resolve().parent.parent
NOTICE = "slider-chain: compiling the numba kernels"
#: reST markup that must not reach a --help text.
MARKUP = re.compile(r"``|:(?:func|class|mod|meth|attr|data|obj|ref|doc|exc|const):`|`[^`\s][^`]*`_|\*\*\w")


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


# ---------------------------------------------------------------------------------- licence, citation
def test_license_file_is_the_declared_mit_licence():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "Permission is hereby granted, free of charge" in text
    project = _pyproject()["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]


def test_citation_file_cites_the_software_and_the_paper():
    import yaml

    from slider_env import __version__

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["title"].startswith("slider-chain") and cff["message"] and cff["authors"]
    assert str(cff["version"]) == __version__ and cff["license"] == "MIT"
    refs = {r["title"]: r for r in cff["references"]}
    paper = refs["Intermittent creep of a model frictional system"]
    assert paper["type"] == "article" and paper["journal"] == "The European Physical Journal E"
    assert (paper["volume"], str(paper["start"]), paper["year"]) == (37, "112", 2014)
    for r in cff["references"]:  # what CFF 1.2.0 requires of a reference
        assert r["authors"] and all(a.get("family-names") or a.get("name") for a in r["authors"])


def test_package_metadata_has_urls_classifiers_and_every_extra_in_all():
    from slider_env import __version__

    project = _pyproject()["project"]
    assert project["version"] == __version__
    urls = project["urls"]
    assert {"Homepage", "Documentation", "Source", "Issues"} <= set(urls)
    assert all(u.startswith("https://") for u in urls.values())
    site_url = re.search(r"^site_url:\s*(\S+)", (ROOT / "mkdocs.yml").read_text(), flags=re.M)[1]
    assert urls["Documentation"] == site_url
    cls = project["classifiers"]
    for c in ("Intended Audience :: Science/Research", "Topic :: Scientific/Engineering :: Physics",
              "Programming Language :: Python :: 3.10", "Programming Language :: Python :: 3.11",
              "Programming Language :: Python :: 3.12"):
        assert c in cls
    # setuptools refuses "License ::" classifiers beside a licence expression (PEP 639)
    assert not [c for c in cls if c.startswith("License ::")]
    extras = project["optional-dependencies"]
    inner = re.fullmatch(r"slider-chain\[(.*)\]", extras["all"][0])[1].split(",")
    assert set(inner) == set(extras) - {"all"}, "the all extra lacks some extras"


# ---------------------------------------------------------------------------------- command line
def test_version():
    from slider_env import __version__

    rc, out, err = run(["--version"])
    assert (rc, out.strip()) == (0, f"slider-chain {__version__}")


def test_version_of_the_installed_script():
    script = Path(sys.executable).parent / "slider-chain"
    if not script.exists():
        pytest.skip("no slider-chain script beside this interpreter")
    r = subprocess.run([str(script), "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("slider-chain "), r.stderr


def _parsers():
    import argparse

    from slider_chain_agents.cli import REGISTRARS
    from slider_env.cli import build_parser

    parser = build_parser(REGISTRARS)
    yield "slider-chain", parser
    todo = [("slider-chain", parser)]
    while todo:
        name, p = todo.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    yield f"{name} {sub_name}", sub
                    todo.append((f"{name} {sub_name}", sub))


def test_help_texts_are_plain_text():
    names = []
    for name, parser in _parsers():
        names.append(name)
        text = parser.format_help()
        bad = sorted({m.group(0) for m in MARKUP.finditer(text)})
        assert not bad, f"{name} --help shows reST markup {bad}:\n{text}"
    for cmd in ("simulate", "warm", "train", "evaluate", "sweep", "render", "demo"):
        assert f"slider-chain {cmd}" in names


def test_plain_text_strips_the_markup():
    from slider_env.cli import plain_text

    assert plain_text("The ``slider-chain`` command") == "The slider-chain command"
    assert plain_text(":func:`~slider_env.chain.warm_up` and :class:`Chain`") == "warm_up and Chain"
    assert plain_text("run `slider-chain warm` first; see `the docs`_") == "run 'slider-chain warm' first; see the docs"
    assert plain_text("**bold** 2A* = x * y") == "bold 2A* = x * y"
    assert plain_text(None) is None


def test_warm_compiles_or_loads_every_kernel():
    rc, out, err = run(["warm"])
    assert rc == 0, err
    assert re.fullmatch(r"slider-chain warm: the kernels of 6 env ids, the vector env and the simulator "
                        r"(compiled|loaded from numba's cache \(nothing to compile\)) in [\d.]+ s\n", out), out


# ---------------------------------------------------------------------------------- missing extras
@pytest.mark.parametrize("vector", [False, True])
def test_rgb_array_without_pillow_fails_at_construction_in_one_line(monkeypatch, vector):
    import gymnasium as gym

    import slider_env  # noqa: F401
    from slider_env.envs.render import PlotExtraMissing

    monkeypatch.setitem(sys.modules, "PIL", None)  # as if Pillow (the plot extra) were not installed
    make = (lambda **kw: gym.make_vec("SliderChain-v0", num_envs=2, **kw)) if vector else \
        (lambda **kw: gym.make("SliderChain-v0", **kw))
    with pytest.raises(PlotExtraMissing) as e:
        make(render_mode="rgb_array")
    msg = str(e.value)
    assert "\n" not in msg and "pip install 'slider-chain[plot]'" in msg and "rgb_array" in msg
    assert isinstance(e.value, ModuleNotFoundError) and e.value.name == "PIL"
    assert isinstance(e.value, gym.error.DependencyNotInstalled)
    make(render_mode="ansi").close()  # text needs no extra
    make().close()


def test_rgb_array_needs_pillow_only(monkeypatch):
    import gymnasium as gym

    import slider_env  # noqa: F401

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    env = gym.make("SliderChain-v0", render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (400, 640, 3)
    env.close()


def test_render_command_without_pillow_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "PIL", None)
    rc, out, err = run(["render", "--env", "SliderChain-v0", "--out", tmp_path / "e.gif", "--max-steps", "2"])
    assert rc == 2 and err.strip().count("\n") == 0, err
    assert "pip install 'slider-chain[plot]'" in err
    assert not (tmp_path / "e.gif").exists()


def test_store_and_ray_name_their_extras(monkeypatch):
    from slider_env import parallel
    from slider_env.sweep.store import StoreError

    try:  # where the store opens zarr
        from slider_env.sweep.store.format import _zarr
    except ImportError:
        from slider_env.sweep.store import _zarr
    monkeypatch.setitem(sys.modules, "zarr", None)
    with pytest.raises(StoreError, match=re.escape("pip install 'slider-chain[store]'")):
        _zarr()
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ValueError, match=re.escape("pip install 'slider-chain[cluster]'")):
        parallel.init_ray(None, 1)


# ---------------------------------------------------------------------------------- caches
def test_agents_cache_honours_xdg_cache_home(monkeypatch, tmp_path):
    from slider_chain_agents import baselines as B

    monkeypatch.delenv("SLIDER_CHAIN_AGENTS_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert B.cache_dir() == tmp_path / "xdg" / "slider-chain" / "agents" and B.cache_dir().is_dir()
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "own"))
    assert B.cache_dir() == tmp_path / "own"
    monkeypatch.delenv("SLIDER_CHAIN_AGENTS_CACHE")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert B.cache_dir() == tmp_path / "home" / ".cache" / "slider-chain" / "agents"


def test_readme_names_the_cache_variables():
    readme = (ROOT / "README.md").read_text()
    for var in ("SLIDER_CHAIN_AGENTS_CACHE", "SLIDER_CHAIN_CACHE", "XDG_CACHE_HOME", "NUMBA_CACHE_DIR"):
        assert f"${var}" in readme, var
    assert 'pip install -c constraints.txt -e ".[all]"' in readme
    docs = (ROOT / "docs" / "index.md").read_text()
    install = re.findall(r"^pip install .*$", readme, flags=re.M)
    assert install and install == re.findall(r"^pip install .*$", docs, flags=re.M), "one install text"
    for cmd in re.findall(r"^slider-chain .*(?:\\\n.*)*", docs, flags=re.M):
        for flag, path in re.findall(r"(--out|--store)\s+(\S+)", cmd):
            assert path.startswith("slider-chain-out/"), (cmd, path)


# ---------------------------------------------------------------------------------- compile notice
def _fresh_notice(monkeypatch):
    from slider_env.physics import compile_notice

    assert compile_notice.install()
    monkeypatch.setitem(compile_notice._STATE, "shown", False)
    monkeypatch.setenv("SLIDER_CHAIN_COMPILE_NOTICE", "1")
    return compile_notice


def _jit(module: str):
    """A new numba function that claims to live in ``module`` (compiled at its first call)."""
    from numba import njit

    def f(x):
        return x + 1

    f.__module__ = module
    return njit(f)


def test_the_notice_is_one_line_once_for_the_package_kernels(monkeypatch, capsys):
    cn = _fresh_notice(monkeypatch)
    _jit("somebody_else")(1)
    assert capsys.readouterr().err == "" and not cn.shown()  # other people's functions: nothing
    _jit("slider_env.physics.fake")(1)
    _jit("slider_env.envs.fake")(1.0)
    err = capsys.readouterr().err
    assert err.count(NOTICE) == 1 and err.count("\n") == 1 and "'slider-chain warm'" in err, err
    assert cn.shown()


def test_the_notice_can_be_turned_off(monkeypatch, capsys):
    _fresh_notice(monkeypatch)
    monkeypatch.setenv("SLIDER_CHAIN_COMPILE_NOTICE", "0")
    _jit("slider_env.physics.fake")(1)
    assert capsys.readouterr().err == ""


_STEP = ("import gymnasium as gym, slider_env\n"
         "env = gym.make('SliderChainRandom-v1'); env.reset(seed=0)\n"
         "env.step(env.unwrapped.action_for_two_amp(0.014))\n"
         "venv = gym.make_vec('SliderChainRandom-v1', num_envs=2); venv.reset(seed=0)\n"
         "venv.step(venv.action_space.sample() * 0)\n")


def _step_process(env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _STEP], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=1800)


def test_no_notice_on_a_cached_run():
    """After ``slider-chain warm`` (which compiles only if the cache is stale), a process that
    steps an env and the vector env loads every kernel from the cache and says nothing."""
    env = dict(os.environ, SLIDER_CHAIN_COMPILE_NOTICE="1")
    w = subprocess.run([sys.executable, "-c", "from slider_chain_agents.cli import main; main(['warm'])"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert w.returncode == 0, w.stderr
    r = _step_process(env)
    assert r.returncode == 0, r.stderr
    assert NOTICE not in r.stderr, r.stderr


@pytest.mark.slow
def test_the_notice_with_an_empty_numba_cache(tmp_path):
    """An empty NUMBA_CACHE_DIR (a fresh install): the first process compiles (20-60 s) and says
    so in exactly one line naming the cache; the second loads from the cache and says nothing;
    ``slider-chain warm`` then reports a load."""
    env = dict(os.environ, SLIDER_CHAIN_COMPILE_NOTICE="1", NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    first = _step_process(env)
    assert first.returncode == 0, first.stderr
    lines = [ln for ln in first.stderr.splitlines() if NOTICE in ln]
    assert len(lines) == 1 and str(tmp_path / "numba") in lines[0], first.stderr
    second = _step_process(env)
    assert second.returncode == 0 and NOTICE not in second.stderr, second.stderr
    w = subprocess.run([sys.executable, "-c", "from slider_chain_agents.cli import main; main(['warm'])"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert w.returncode == 0, w.stderr
    assert "slider-chain warm:" in w.stdout
