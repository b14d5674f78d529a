"""The architecture, checked over the code: layers that never reach back up, no import cycle
(benchmarks included), no private member of another module's class, grouped constructors, and
no dates or issue numbers in code.

The import graph is grimp's (every import statement of a module, also those inside functions).
Layers, lowest first (``LAYERS``): a module may import its own layer and those below; within a
layer the imports must not form a cycle; and a few independence rules say what the physics,
the analysis and the environments never import.
"""

import ast
import re
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Module prefixes by layer, lowest first (the longest matching prefix decides a module's layer).
LAYERS = [
    ("slider_env.params", "slider_env.version", "slider_env.parallel", "slider_env.checks"),
    ("slider_env.physics",),
    ("slider_env.records", "slider_env.chain"),
    ("slider_env.simulate",),
    ("slider_env.analysis",),
    ("slider_env.sweep",),
    ("slider_env.envs",),
    ("slider_env.benchmark",),
    ("slider_env.sb3",),
    ("slider_env.reproduce",),
    ("slider_env.sweep.cli", "slider_env.envs.cli", "slider_env.reproduce.cli"),
    ("slider_env.cli", "slider_env.benchmark.cli", "slider_env.benchmark.__main__"),
    ("slider_env",),
    ("slider_chain_agents",),
]
#: (importer prefix, forbidden imported prefixes): the kernels import nothing of the package,
#: the analysis never simulates, the env never plots nor reads sweeps.
INDEPENDENT = [
    ("slider_env.physics", ("slider_env.chain", "slider_env.params", "slider_env.envs", "slider_env.sweep")),
    ("slider_env.analysis", ("slider_env.chain", "slider_env.simulate", "slider_env.physics", "slider_env.sweep",
                             "slider_env.envs")),
    ("slider_env.envs", ("slider_env.sweep", "slider_env.analysis", "slider_env.reproduce", "slider_env.sb3",
                         "slider_env.simulate")),
    ("slider_env.sweep", ("slider_env.envs", "slider_env.analysis", "slider_env.reproduce")),
    # inside the agents: the policies (and the registry that names them) never import the training,
    # the rollouts, the searches, the fits or the commands
    *[(f"slider_chain_agents.{m}", tuple(f"slider_chain_agents.{x}" for x in (
        "train", "callbacks", "sb3_policy", "rollouts", "searches", "fits", "evaluate", "grid", "tune", "imitate",
        "leak", "cli", "demo", "kinds", "model_based", "reader", "publish", "baselines", "adapt_fit", "lander_fit")))
      for m in ("policy", "rules", "learned", "planner", "sysid", "probe_policies", "probe_first", "registry",
                "adaptive", "trees", "lander")],
    # the benchmark protocol needs the envs only: importable with the base install
    ("slider_env.benchmark", ("slider_env.sb3", "slider_env.sweep", "slider_env.analysis", "slider_env.reproduce",
                              "slider_env.simulate")),
]


def layer_of(module: str) -> int:
    best, layer = -1, None
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, layer = len(p), i
    assert layer is not None, f"{module} is in no layer: add it to LAYERS"
    return layer


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph("slider_env", "slider_chain_agents", include_external_packages=False, cache_dir=None)


def edges(graph):
    for m in sorted(graph.modules):
        for t in sorted(graph.find_modules_directly_imported_by(m)):
            yield m, t


def test_no_import_reaches_a_higher_layer(graph):
    up = [(a, b) for a, b in edges(graph) if layer_of(b) > layer_of(a)]
    assert not up, "imports that reach a higher layer: " + ", ".join(f"{a} -> {b}" for a, b in up)


def test_independence_rules(graph):
    bad = [(a, b) for a, b in edges(graph) for imp, forbidden in INDEPENDENT
           if (a == imp or a.startswith(imp + ".")) and any(b == f or b.startswith(f + ".") for f in forbidden)]
    assert not bad, "forbidden imports: " + ", ".join(f"{a} -> {b}" for a, b in bad)


def _cycle(adj: dict) -> list | None:
    """A cycle of the directed graph ``adj`` (node -> successors), or None."""
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in adj.get(n, ()):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                c = visit(m)
                if c:
                    return c
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(adj):
        if n not in state:
            c = visit(n)
            if c:
                return c
    return None


def test_no_import_cycle(graph):
    adj = {}
    for a, b in edges(graph):
        # a package's __init__ importing its own submodules is how packages export names
        if b.startswith(a + "."):
            continue
        adj.setdefault(a, []).append(b)
    assert _cycle(adj) is None, f"import cycle: {' -> '.join(_cycle(adj))}"


def test_no_cycle_among_the_benchmark_scripts():
    scripts = {p.stem: p for p in (ROOT / "benchmarks").glob("*.py")}
    adj = {}
    for name, p in scripts.items():
        for node in ast.walk(ast.parse(p.read_text())):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                mods = [node.module.split(".")[0]]
            adj.setdefault(name, []).extend(m for m in mods if m in scripts and m != name)
    assert _cycle(adj) is None, f"import cycle among benchmarks/: {' -> '.join(_cycle(adj))}"


def test_the_cycle_finder_finds_cycles():
    assert _cycle({"a": ["b"], "b": ["c"], "c": ["a"]}) == ["a", "b", "c", "a"]
    assert _cycle({"a": ["b"], "b": ["c"], "c": []}) is None


# ---------------------------------------------------------------------------------- private members
#: Private names of the standard library used on purpose.
ALLOWED_PRIVATE = {("os", "_exit"),
                   # scikit-learn has no public arrays of a HistGradientBoostingRegressor's trees;
                   # trees.TreeEnsemble copies them, and a test pins its predictions to sklearn's
                   ("model", "_predictors"), ("model", "_baseline_prediction")}


def _source_files():
    for pkg in ("slider_env", "agents"):
        yield from sorted((ROOT / pkg).rglob("*.py"))


def _private_uses(path: Path):
    """(line, owner expression, attribute) of every ``x._name`` where x is neither self, cls nor
    super() and ``_name`` is not defined in the same module (a private member of a class of
    another module)."""
    tree = ast.parse(path.read_text())
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            own.add(node.attr)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            own.update(t.id for t in targets if isinstance(t, ast.Name))
    out = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
            continue
        v = node.value
        if isinstance(v, ast.Name) and (v.id in ("self", "cls") or (v.id, node.attr) in ALLOWED_PRIVATE):
            continue
        if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id == "super":
            continue
        if node.attr in own:
            continue
        out.append((node.lineno, ast.unparse(v), node.attr))
    return out


def test_no_private_member_of_another_module_is_used():
    bad = [f"{p.relative_to(ROOT)}:{line}: {owner}.{attr}" for p in _source_files()
           for line, owner, attr in _private_uses(p)]
    assert not bad, "private members used from another module:\n" + "\n".join(bad)


def test_the_private_member_check_finds_them(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f(env):\n    return env.venv._ready, self_like._own\n\n_own = 1\n")
    assert [(a, b) for _, a, b in _private_uses(f)] == [("env.venv", "_ready")]


# ---------------------------------------------------------------------------------- constructors, comments
def test_env_constructors_have_at_most_ten_keyword_groups():
    import inspect

    from slider_env.envs.slider_chain import SliderChainEnv
    from slider_env.envs.vector import SliderChainVectorEnv
    from slider_env.sb3 import SB3VecEnv

    for cls in (SliderChainEnv, SliderChainVectorEnv, SB3VecEnv):
        params = [p for p in inspect.signature(cls.__init__).parameters.values()
                  if p.name != "self" and p.kind != p.VAR_KEYWORD]
        assert len(params) <= 10, (cls.__name__, [p.name for p in params])


DATE_OR_ISSUE = re.compile(r"\b20\d\d-\d\d(-\d\d)?\b|\b[Ii]ssues? \d+|#\d{2,}\b")


def test_no_dates_or_issue_numbers_in_code():
    bad = []
    for p in list(_source_files()) + sorted((ROOT / "benchmarks").glob("*.py")) + sorted((ROOT / "examples").glob("*.py")):
        for i, line in enumerate(p.read_text().splitlines(), 1):
            if DATE_OR_ISSUE.search(line):
                bad.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not bad, "dates or issue numbers in code (they belong in the docs' history):\n" + "\n".join(bad)
