"""The registry of policy kinds: one entry per kind, from which the spec grammar, its checks, the
CLI help, the docs' policy table and the policies themselves come.

A kind (``Kind``) says: its name (the head of a spec ``name[:<arg>...]``), its numbers with their
bounds (``Arg``) and which trailing ones may be left out (``optional``, with their values), what
its row is (``row``: baseline, learned, bound, ceiling) and reads, where it applies
(``applies(task)`` -> None or why not), ``make(spec, env, task)`` (a JSON-able spec -> the
policy acting in a ``gym.make`` env) and ``resolve(task, nums, kw)`` (its tuning or fitting
hook: the numbers given, or None, -> ``Resolved``: the JSON-able policy specs of its seeds, the
env kwargs, the search's record and the row's default label). A kind that is only built from
specs (a saved model, the reader's probe-then-fixed tables) has no ``resolve`` and no grammar.

Adding an agent is one policy class (``slider_env.benchmark.policies.BaselinePolicy``: SB3's
``predict`` around ``two_amps``) and one ``register(Kind(...))`` (plus a fit hook in
``resolve`` if it learns): ``evaluate`` runs it by spec, ``slider-chain evaluate --help`` lists
it and the docs' policy table shows it (``tests/test_registry.py`` adds one with exactly these
two touches).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable



@dataclass(frozen=True)
class Arg:
    """A number of a spec: ``name`` (the spec dict's key), ``what`` (for messages), ``lo`` and
    whether it is excluded (``open``); ``hi`` an upper bound excluded (None: none)."""

    name: str
    what: str
    lo: float = 0.0
    open: bool = True
    hi: float | None = None

    def check(self, x: float) -> str | None:
        import math

        ok = math.isfinite(x) and (x > self.lo if self.open else x >= self.lo) and (self.hi is None or x < self.hi)
        if ok:
            return None
        if self.hi is not None:
            return f"{self.what} must be in [{self.lo:g}, {self.hi:g})"
        return f"{self.what} must be a finite number {'>' if self.open else '>='} {self.lo:g}"


@dataclass(frozen=True)
class Resolved:
    """What ``resolve`` gives: one JSON-able policy spec per seed, the env kwargs the policies
    read, the search's record (``info``) and the row's default label."""

    policies: list
    label: str
    env_kwargs: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Kind:
    """One kind of policy (module docstring)."""

    name: str
    summary: str
    make: Callable
    resolve: Callable | None = None
    args: tuple = ()
    optional: dict = field(default_factory=dict)
    exactly: bool = False
    row: str = "baseline"
    reads: str = "full view"
    applies: Callable | None = None
    check: Callable | None = None
    aliases: tuple = ()

    def grammar(self) -> str:
        """``name[:<a>:<b>[:<c>]]`` (numbers that may be left out in brackets)."""
        if not self.args:
            return self.name
        n_req = len(self.args) - len(self.optional)
        req = "".join(f":<{a.name}>" for a in self.args[:n_req])
        opt = "".join(f"[:<{a.name}>" for a in self.args[n_req:]) + "]" * len(self.optional)
        return f"{self.name}{req}{opt}" if self.exactly else f"{self.name}[{req}{opt}]"

    def counts(self) -> set:
        """The numbers of numbers a spec of this kind may have after its name."""
        if self.exactly:
            return {len(self.args)}
        return {0, len(self.args) - len(self.optional), len(self.args)}


def ref(obj) -> Callable:
    """A callable, or the object a ``"module:name"`` string names (imported on first use, as an
    entry point: the registry sits below the modules whose classes and hooks it names)."""
    if not isinstance(obj, str):
        return obj
    import importlib

    mod, _, name = obj.partition(":")
    return getattr(importlib.import_module(mod if not mod.startswith(".") else __package__ + mod), name)


REGISTRY: dict[str, Kind] = {}
ALIASES: dict[str, str] = {}
_BUILTIN = False


def _builtin() -> None:
    """Register the project's kinds (``kinds``) once, on first use, as entry points are loaded:
    the registry imports none of the modules whose classes and hooks it names."""
    global _BUILTIN
    if not _BUILTIN:
        import importlib

        _BUILTIN = True
        importlib.import_module(f"{__package__}.kinds")


def lookup(name: str) -> Kind | None:
    """The kind of a spec head (an alias resolved), or None."""
    _builtin()
    return REGISTRY.get(ALIASES.get(name, name))


def register(kind: Kind) -> Kind:
    """Add a kind (its name and aliases must be new)."""
    _builtin()  # the project's kinds first (a no-op while they register themselves)
    for n in (kind.name, *kind.aliases):
        if n in REGISTRY or n in ALIASES:
            raise ValueError(f"policy kind {n!r} is registered already")
    REGISTRY[kind.name] = kind
    for a in kind.aliases:
        ALIASES[a] = kind.name
    return kind


def spec_kinds() -> list:
    """The kinds a spec can name (those with a ``resolve`` hook), in registration order."""
    _builtin()
    return [k for k in REGISTRY.values() if k.resolve is not None]


def grammar_help() -> str:
    """Every spec form, for the CLI's help and the error messages."""
    return ", ".join(k.grammar() for k in spec_kinds()) + " or PATH.zip (a saved SB3 model; a glob pools seeds)"


def markdown_table() -> str:
    """The docs' policy table: spec, what it is, what it reads, its row."""
    lines = ["| spec | policy | reads | row |", "|---|---|---|---|"]
    for k in spec_kinds():
        al = f" (alias {', '.join(f'`{a}`' for a in k.aliases)})" if k.aliases else ""
        lines.append(f"| `{k.grammar()}`{al} | {k.summary} | {k.reads} | {k.row} |")
    lines.append("| `PATH.zip` (a glob pools seeds) | a saved SB3 model with its run's manifest | its run's "
                 "observation | learned |")
    return "\n".join(lines)


def make_policy(spec: dict, env, task: str):
    """The policy of a JSON-able spec ``{"policy": kind, its arguments...}`` acting in ``env``."""
    kind = lookup(spec.get("policy")) if isinstance(spec.get("policy"), str) else None
    if kind is None:
        raise ValueError(f"unknown policy {spec.get('policy')!r}")
    return ref(kind.make)(spec, env, task)


def resolve(kind: Kind, task: str, nums, kw: dict) -> Resolved:
    """A kind's tuning or fitting hook (``Kind.resolve``) on the numbers of a spec."""
    return ref(kind.resolve)(task, nums, kw)
