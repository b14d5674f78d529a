"""MkDocs hooks of the slider-chain documentation: the parts of the site generated at every build.

Registered in ``mkdocs.yml`` (``hooks: [docs/hooks.py]``). Nothing here is written into the
repository: every generated page and copied figure is a ``File.generated`` of this build.

* API reference (``on_config`` / ``on_files``): one page ``api/<module>.md`` holding
  ``::: <module>`` for every public module of the packages of ``pyproject.toml`` (``slider_env``
  and ``slider_chain_agents``, the latter in ``agents/``; a module is public when no part of its
  dotted name starts with "_"), found with ``pkgutil`` on the source tree (nothing is imported),
  and the nav section "API reference" appended to the nav of ``mkdocs.yml``.
* Result files (``on_files``): every figure of ``agents/results/`` is copied to
  ``assets/results/``; each reproduction report ``examples/<dir>/REPRODUCTION.md`` becomes the
  page ``reproduction/<name>/index.md`` with its figures beside it (``REPORTS``). The markdown
  tables of ``agents/results/`` and the benchmark output ``benchmarks/results.md`` are included
  by ``pymdownx.snippets`` from the repository root; the page ``results/files.md`` lists every
  file of ``agents/results/`` that exists at build time.
* Markers (``on_page_markdown``): ``<!-- generated: NAME [ARG] -->`` in a page is replaced by
  generated Markdown (``MARKERS``): the architecture's layers (from ``LAYERS`` and
  ``INDEPENDENT`` of ``tests/test_architecture.py``, read with ``ast``, not imported), the
  constructor arguments of an env id and the table of ids (``ENV_IDS`` of
  ``slider_env/envs/registration.py``), a module's docstring (the store format), the list of
  result files, the hyperparameter files.
* Missing sources never break the build: a snippet include (``--8<-- "path"``) of a file that is
  not in the checkout, and an image whose target is in no file of the site, are each replaced by
  one line saying what is missing and which command makes it.
* Every page's text (outside code) gets the escapes of ``docs/griffe_markdown.py`` (the star of
  2A*, tokens such as <v_g>), which the API pages get from the same file as a griffe extension.

Module names are never imported here, so a module that does not import (a dependency missing, a
file being edited) still gets its page; mkdocstrings reads the sources statically (griffe).
"""

from __future__ import annotations

import ast
import importlib.util
import logging
import pkgutil
import posixpath
import re
import tomllib
from pathlib import Path

from mkdocs.structure.files import File, Files

log = logging.getLogger("mkdocs.hooks.slider_chain")


def _load_text_escapes():
    """docs/griffe_markdown.py: the same escapes as the API pages get (``escape_text`` for a
    line of Markdown, ``rewrite`` for a whole docstring)."""
    spec = importlib.util.spec_from_file_location("slider_chain_docs_griffe_markdown",
                                                  Path(__file__).with_name("griffe_markdown.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.escape_text, mod.rewrite


escape_text, rewrite_docstring = _load_text_escapes()

ROOT = Path(__file__).resolve().parent.parent
#: Fallback when pyproject.toml cannot be read: top-level import name -> source directory.
DEFAULT_PACKAGES = {"slider_env": "slider_env", "slider_chain_agents": "agents"}
#: Reproduction reports: page directory under reproduction/ -> (source directory, title, command).
REPORTS = {
    "full": ("examples/reproduction", "Reproduction report (paper's lengths)", "make reproduce-full"),
    "quick": ("examples/reproduction_quick", "Reproduction report (quick lengths)",
              "slider-chain reproduce --quick --out examples/reproduction_quick"),
}
RESULTS_DIR = "agents/results"
RESULTS_ASSETS = "assets/results"
#: Commands that make each kind of missing file (for the one-line notices).
MAKES = {
    "agents/results/random_unjam_v1": "slider-chain evaluate --task random_unjam_v1 --out agents/results",
    "agents/results/random_position_v1": "slider-chain evaluate --task random_position_v1 --out agents/results",
    "agents/results/random_": "make agents-random-evaluate",
    "agents/results/": "make agents-evaluate",
    "benchmarks/": "python benchmarks/run.py | tee benchmarks/results.md",
    "examples/reproduction_quick": "slider-chain reproduce --quick --out examples/reproduction_quick",
    "examples/reproduction": "make reproduce-full",
}


# ---------------------------------------------------------------------------------- packages
def packages() -> dict[str, Path]:
    """Top-level packages of the distribution: import name -> source directory."""
    try:
        cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
        pkgs = [p for p in cfg["packages"] if "." not in p]
        dirs = cfg.get("package-dir", {})
        out = {p: ROOT / dirs.get(p, p) for p in pkgs}
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        out = {p: ROOT / d for p, d in DEFAULT_PACKAGES.items()}
    return {p: d for p, d in out.items() if (d / "__init__.py").is_file()}


def is_public(module: str) -> bool:
    return not any(part.startswith("_") for part in module.split("."))


def walk(name: str, path: Path) -> list[tuple[str, bool]]:
    """(module, is_package) for ``name`` and everything below it, in pkgutil's (sorted) order."""
    out = [(name, True)]
    for info in pkgutil.iter_modules([str(path)]):
        sub = f"{name}.{info.name}"
        if info.ispkg:
            out += walk(sub, path / info.name)
        else:
            out.append((sub, False))
    return out


def all_modules() -> list[tuple[str, bool]]:
    """Every module (public or not) of the distribution's packages."""
    return [m for name, path in packages().items() for m in walk(name, path)]


def public_modules() -> list[str]:
    """Every public module of the distribution's packages (what gets an API page)."""
    return [m for m, _ in all_modules() if is_public(m)]


def api_uri(module: str) -> str:
    return f"api/{module}.md"


def api_nav(modules: list[str]) -> list:
    """Nested nav: a package's section holds its own page, its modules, its subpackages."""
    tree: dict = {}
    for m in modules:
        node = tree
        for part in m.split(".")[:-1]:
            node = node.setdefault(part, {})
        node.setdefault(m.split(".")[-1], {})

    def build(prefix: str, node: dict) -> list:
        items = []
        for key, child in node.items():
            full = f"{prefix}.{key}" if prefix else key
            if child:
                items.append({full: [api_uri(full)] + build(full, child)})
            else:
                items.append({full: api_uri(full)})
        return items

    return build("", tree)


# ---------------------------------------------------------------------------------- small parsers
def literal_assignment(path: Path, name: str):
    """The literal value assigned to ``name`` at the top level of a Python file (no import)."""
    tree = ast.parse(path.read_text())
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AnnAssign) else [])
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return ast.literal_eval(node.value)
    raise KeyError(f"{name} is not assigned in {path}")


def make_hint(path: str) -> str:
    for prefix, cmd in MAKES.items():
        if path.startswith(prefix):
            return cmd
    return ""


def missing_line(path: str, what: str = "") -> str:
    cmd = make_hint(path)
    made = f" (made by `{cmd}`)" if cmd else ""
    return f"*{what or 'This content'} is not available in this build: `{path}` is not in the checkout{made}.*"


# ---------------------------------------------------------------------------------- generated text
def layer_of(module: str, layers) -> int | None:
    """The layer of a module: the longest matching prefix decides (as tests/test_architecture.py)."""
    best, layer = -1, None
    for i, prefixes in enumerate(layers):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, layer = len(p), i
    return layer


def architecture_layers(_arg: str = "") -> str:
    src = ROOT / "tests" / "test_architecture.py"
    try:
        layers = literal_assignment(src, "LAYERS")
    except (OSError, KeyError, SyntaxError, ValueError):
        return missing_line("tests/test_architecture.py", "The table of layers")
    try:
        independent = literal_assignment(src, "INDEPENDENT")
    except (KeyError, SyntaxError, ValueError):
        independent = []
    by_layer: dict[int | None, list[str]] = {}
    for m, _ in all_modules():
        by_layer.setdefault(layer_of(m, layers), []).append(m)
    lines = ["| layer | prefixes (`LAYERS`) | modules |", "|---:|---|---|"]
    for i, prefixes in enumerate(layers):
        mods = ", ".join(f"`{m}`" for m in by_layer.get(i, [])) or "—"
        lines.append(f"| {i} | {', '.join(f'`{p}`' for p in prefixes)} | {mods} |")
    if by_layer.get(None):
        lines.append(f"| none | — | {', '.join(f'`{m}`' for m in by_layer[None])} "
                     "(in no layer: `tests/test_architecture.py` fails until they are added) |")
    if independent:
        lines += ["", "Independence rules (`INDEPENDENT`): the importer never imports the listed prefixes.", "",
                  "| importer | never imports |", "|---|---|"]
        for imp, forbidden in independent:
            lines.append(f"| `{imp}` | {', '.join(f'`{f}`' for f in forbidden)} |")
    return "\n".join(lines)


def env_kwargs(env_id: str) -> str:
    reg = ROOT / "slider_env" / "envs" / "registration.py"
    try:
        ids = literal_assignment(reg, "ENV_IDS")
        steps = literal_assignment(reg, "MAX_EPISODE_STEPS")
    except (OSError, KeyError, SyntaxError, ValueError):
        return missing_line("slider_env/envs/registration.py", "The registration")
    if env_id not in ids:
        return f"*`{env_id}` is not registered in `slider_env/envs/registration.py` (`ENV_IDS`).*"
    kw = ", ".join(f"{k}={v!r}" for k, v in ids[env_id].items())
    return (f"Registered by `slider_env.envs.registration.ENV_IDS` as\n\n"
            f"```python\nSliderChainEnv({kw})   # gym.make(\"{env_id}\")\n```\n\n"
            f"with `max_episode_steps={steps}` (Gymnasium's `TimeLimit`), `entry_point` "
            f"`SliderChainEnv` and `vector_entry_point` `SliderChainVectorEnv`. Every other "
            f"argument has the default of `SliderChainEnv`.")


def env_ids_table(_arg: str = "") -> str:
    reg = ROOT / "slider_env" / "envs" / "registration.py"
    try:
        ids = literal_assignment(reg, "ENV_IDS")
    except (OSError, KeyError, SyntaxError, ValueError):
        return missing_line("slider_env/envs/registration.py", "The list of ids")
    lines = ["| id | constructor arguments (`ENV_IDS`) |", "|---|---|"]
    for env_id, kw in ids.items():
        page = f"[{env_id}]({env_id}.md)" if (ROOT / "docs" / "envs" / f"{env_id}.md").is_file() else f"`{env_id}`"
        lines.append(f"| {page} | `{', '.join(f'{k}={v!r}' for k, v in kw.items())}` |")
    return "\n".join(lines)


def result_files(_arg: str = "") -> str:
    d = ROOT / RESULTS_DIR
    if not d.is_dir():
        return missing_line(RESULTS_DIR + "/", "The results directory")
    tables = sorted(d.glob("*.md"))
    figures = sorted(d.glob("*.png"))
    other = sorted(p for p in d.iterdir() if p.is_file() and p.suffix not in (".md", ".png"))
    out = []
    for t in tables:
        out += [f"## `{RESULTS_DIR}/{t.name}`", "", f'--8<-- "{RESULTS_DIR}/{t.name}"', ""]
    if figures:
        out += ["## Figures", ""]
        for f in figures:
            out += [f"### `{f.name}`", "", f"![{f.stem}](../{RESULTS_ASSETS}/{f.name})", ""]
    if other:
        out += ["## Data files (not copied into the site)", ""]
        out += [f"- `{RESULTS_DIR}/{p.name}` ({p.stat().st_size / 1e6:.1f} MB)" for p in other]
    return "\n".join(out) if out else f"*`{RESULTS_DIR}/` holds no result files in this checkout.*"


def hyperparameter_files(_arg: str = "") -> str:
    d = ROOT / "agents" / "hyperparams"
    files = sorted(d.glob("*.yml")) if d.is_dir() else []
    if not files:
        return missing_line("agents/hyperparams/", "The hyperparameter files")
    out = []
    for f in files:
        out += [f"### `{f.name}`", "", "```yaml", f.read_text().rstrip("\n"), "```", ""]
    return "\n".join(out)


def module_path(module: str) -> Path | None:
    """The source file of a module of the distribution's packages (no import)."""
    parts = module.split(".")
    base = packages().get(parts[0])
    if base is None:
        return None
    p = base.joinpath(*parts[1:])
    return p / "__init__.py" if p.is_dir() else p.with_suffix(".py")


def module_docstring(module: str) -> str:
    """A module's docstring as Markdown: rst section titles become level-3 headings, a
    paragraph's closing "::" becomes ":" and a lone "::" disappears (the indented block that
    follows is a code block in both)."""
    path = module_path(module)
    rel = str(path.relative_to(ROOT)) if path is not None else module
    try:
        doc = ast.get_docstring(ast.parse(path.read_text())) if path is not None else None
    except (OSError, SyntaxError):
        doc = None
    if not doc:
        return missing_line(rel, f"The docstring of `{module}`")
    lines, out, i = doc.splitlines(), [], 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and len(nxt) >= 3 and set(nxt.strip()) <= set("-=") and len(nxt.strip()) >= len(line.strip()):
            out += ["", f"### {line.strip()}", ""]
            i += 2
            continue
        if line.strip() == "::":
            i += 1
            continue
        if line.rstrip().endswith("::"):
            line = line.rstrip()[:-1]
        out.append(line)
        i += 1
    return rewrite_docstring("\n".join(out))


def leaderboard(env_id: str) -> str:
    """The shipped reference rows of an id, ranked (``slider_env.benchmark.report.leaderboard``)."""
    try:
        from slider_env.benchmark.report import leaderboard as board
    except ImportError as e:
        return missing_line("slider_env/benchmark/report.py", f"The leaderboard ({e})")
    try:
        return board(env_id)
    except ValueError as e:
        return missing_line(f"slider_env/benchmark/reference/{env_id}/", f"The reference data ({e})")


def policy_kinds(_arg: str = "") -> str:
    """The policy kinds of ``slider-chain evaluate --policy`` (``slider_chain_agents.registry``)."""
    try:
        from slider_chain_agents.registry import markdown_table
    except ImportError as e:
        return missing_line("agents/registry.py", f"The policy table ({e})")
    return markdown_table()


MARKERS = {
    "leaderboard": leaderboard,
    "policy-kinds": policy_kinds,
    "module-docstring": module_docstring,
    "architecture-layers": architecture_layers,
    "env-kwargs": env_kwargs,
    "env-ids": env_ids_table,
    "result-files": result_files,
    "hyperparameter-files": hyperparameter_files,
}
MARKER_RE = re.compile(r"<!--\s*generated:\s*([\w-]+)\s*([^\s>]*)\s*-->")
SNIPPET_RE = re.compile(r'^(?P<indent>[ \t]*)--8<--[ \t]+"(?P<path>[^"]+)"[ \t]*$', re.M)
IMAGE_RE = re.compile(r"!\[(?P<alt>[^\]]*)\]\((?P<src>[^)\s]+)(?P<title>\s+\"[^\"]*\")?\)")


# ---------------------------------------------------------------------------------- hooks
def on_config(config, **kwargs):
    # snippets resolve their base path against the working directory: pin it to the repository
    snippets = config.get("mdx_configs", {}).get("pymdownx.snippets")
    if snippets is not None:
        snippets["base_path"] = [str(ROOT)]
    modules = public_modules()
    nav = config.get("nav")
    if nav is not None:
        nav[:] = [item for item in nav if not (isinstance(item, dict) and "API reference" in item)]
        nav.append({"API reference": ["api/index.md"] + api_nav(modules)})
    return config


def _generated(config, uri: str, content: str | bytes | None = None, abs_src: Path | None = None) -> File:
    if abs_src is not None:
        return File.generated(config, uri, abs_src_path=str(abs_src))
    return File.generated(config, uri, content=content)


def on_files(files: Files, config, **kwargs):
    # API reference
    modules = public_modules()
    index = ["# API reference", "",
             "Generated from the docstrings at every build: one page per public module of "
             + ", ".join(f"`{p}`" for p in packages()) + " (the code keeps contracts; measured results and "
             "decisions are in the [design notes](../design-notes.md)).", "",
             "| module | summary |", "|---|---|"]
    for m in modules:
        files.append(_generated(config, api_uri(m), f"::: {m}\n"))
        index.append(f"| [`{m}`]({m}.md) | {module_summary(m)} |")
    files.append(_generated(config, "api/index.md", "\n".join(index) + "\n"))

    # figures of agents/results
    d = ROOT / RESULTS_DIR
    for f in sorted(d.glob("*.png")) if d.is_dir() else []:
        files.append(_generated(config, f"{RESULTS_ASSETS}/{f.name}", abs_src=f))

    # reproduction reports and their figures
    for name, (src_dir, title, cmd) in REPORTS.items():
        src = ROOT / src_dir
        report = src / "REPRODUCTION.md"
        if report.is_file():
            text = report.read_text()
            lines = text.splitlines()
            note = (f"*This page is `{src_dir}/REPRODUCTION.md`, included as it is at build time "
                    f"(made by `{cmd}`; figures from the same directory).*")
            if lines and lines[0].startswith("# "):
                text = "\n".join([lines[0], "", note, ""] + lines[1:]) + "\n"
            else:
                text = f"# {title}\n\n{note}\n\n{text}"
        else:
            text = f"# {title}\n\n{missing_line(src_dir + '/REPRODUCTION.md', 'The report')}\n"
        files.append(_generated(config, f"reproduction/{name}/index.md", text))
        for fig in sorted(src.glob("*.png")) if src.is_dir() else []:
            files.append(_generated(config, f"reproduction/{name}/{fig.name}", abs_src=fig))
    return files


def module_summary(module: str) -> str:
    """The first paragraph of a module's docstring (read with ast; cut at ~200 characters), for
    the API index."""
    path = module_path(module)
    if path is None:
        return ""
    try:
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    except (OSError, SyntaxError):
        return ""
    first = " ".join(doc.split("\n\n")[0].split())
    if len(first) > 200:
        first = first[:200].rsplit(" ", 1)[0] + " …"
    text = first
    return text.replace("|", "\\|")


def escape_page(markdown: str) -> str:
    """``escape_text`` on every line outside code fences, markers and snippet includes: the star
    of 2A* and tokens such as <v_g> stay text (hand-written pages and the included reports)."""
    out, fence = [], False
    for line in markdown.split("\n"):
        s = line.strip()
        if s.startswith("```") or s.startswith("~~~"):
            fence = not fence
            out.append(line)
        elif fence or s.startswith("<!--") or s.startswith("--8<--"):
            out.append(line)
        else:
            out.append(escape_text(line))
    return "\n".join(out)


def on_page_markdown(markdown: str, page, config, files: Files, **kwargs):
    markdown = escape_page(markdown)

    def marker(m):
        fn = MARKERS.get(m.group(1))
        if fn is None:
            log.warning("%s: unknown marker 'generated: %s'", page.file.src_uri, m.group(1))
            return m.group(0)
        return fn(m.group(2))

    markdown = MARKER_RE.sub(marker, markdown)

    def snippet(m):
        path = m.group("path")
        if (ROOT / path).is_file():
            return m.group(0)
        return m.group("indent") + missing_line(path, "This table")

    markdown = SNIPPET_RE.sub(snippet, markdown)

    page_dir = posixpath.dirname(page.file.src_uri)

    def image(m):
        src = m.group("src")
        if re.match(r"^[a-z]+:", src) or src.startswith("/"):
            return m.group(0)
        target = posixpath.normpath(posixpath.join(page_dir, src.split("#")[0]))
        if files.get_file_from_path(target) is not None:
            return m.group(0)
        origin = origin_of(target)
        return missing_line(origin, f"The figure '{m.group('alt') or posixpath.basename(src)}'")

    return IMAGE_RE.sub(image, markdown)


def origin_of(target: str) -> str:
    """The repository file a generated site path is copied from (for the notices)."""
    if target.startswith(RESULTS_ASSETS + "/"):
        return f"{RESULTS_DIR}/{target[len(RESULTS_ASSETS) + 1:]}"
    for name, (src_dir, _, _) in REPORTS.items():
        prefix = f"reproduction/{name}/"
        if target.startswith(prefix):
            return f"{src_dir}/{target[len(prefix):]}"
    return f"docs/{target}"
