"""``score``: any agent measured by the benchmark protocol, in one call.

    from slider_env.benchmark import score
    res = score(my_policy, "SliderChainRandom-v1")          # a callable, a torch module, SB3
    print(res.table())                                      # the row beside the reference rows
    res.normalized()                                        # gap closed: 0 best fixed, 100 oracle

Every policy (one per seed) plays every entry of every set of the id (``protocol.SETS``, in
order) on the native vector env (``batch`` chains stepped together in one compiled call,
parallel over ``threads`` numba threads), deterministic, at ``replicas`` R: replica 0
unperturbed, 1..R-1 with the actions perturbed by ``rollout.ACTION_NOISE`` (the tables use R =
3 for v1). The policy is called in this process once per half-cycle on the whole batch, never
pickled. A network's output can depend on the batch size in its last float32 bit (BLAS
blocking), which can move a rare episode: ``batch`` is recorded in the result, and ``batch=1``
plays one chain at a time as the tables' evaluation does.

The result holds the per-state outcomes ``[seeds, replicas, states]`` and gives the tables'
statistics (``stats``): success rate, mean and median heat with bootstrap CIs over states;
the normalised score 100 (H_bf - H) / (H_bf - H_oracle) with a paired CI against the shipped
best-fixed and context-oracle rows (randomised ids; the paper ids have one known context and
no oracle row); paired comparisons with any other result or reference row; per-seed rows and
the pooled row (each state averaged over seeds first); over seeds, the interquartile mean of
the normalised score and the probability of improvement over another result's seeds.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import protocol, reference, stats
from .policy import as_policy
from .report import markdown_table
from .rollout import run_episodes

#: The result file's format version.
RESULT_FORMAT = 1


def _env(env_id: str, num_envs: int, env_kwargs: dict):
    from ..envs.registration import MAX_EPISODE_STEPS
    from ..envs.vector import SliderChainVectorEnv

    return SliderChainVectorEnv(num_envs=num_envs, max_episode_steps=MAX_EPISODE_STEPS, autoreset_mode="Disabled",
                                **{**protocol.env_kwargs_of(env_id), **env_kwargs})


def _arrays(records: list) -> dict:
    """``records[seed][replica][state]`` -> ``{field: [seeds, replicas, states]}``."""
    return {k: np.array([[[e[k] for e in rep] for rep in per] for per in records], dtype=dt)
            for k, dt in stats.FIELDS.items()}


def _cut(outcomes: dict, sets: dict) -> dict:
    return {b: {k: a[:, :, :n] for k, a in outcomes[b].items()} for b, n in sets.items()}


@dataclass
class Result:
    """A scored row: per-state outcomes and what they were measured on (module docstring)."""

    env_id: str
    label: str
    sets: dict
    replicas: int
    outcomes: dict                       # {set: {field: [seeds, replicas, states]}}
    batch: int = 1
    env_kwargs: dict = field(default_factory=dict)
    fingerprint: str = ""
    protocol_version: int = protocol.PROTOCOL_VERSION
    wall_s: float = 0.0

    # ------------------------------------------------------------------ rows
    @property
    def n_seeds(self) -> int:
        return int(self.outcomes[next(iter(self.sets))]["heat"].shape[0])

    def seed(self, s: int) -> "Result":
        """The row of seed ``s`` alone."""
        if not 0 <= s < self.n_seeds:
            raise ValueError(f"seed must be in 0..{self.n_seeds - 1}, got {s!r}")
        return Result(**{**self.__dict__, "label": f"{self.label} (seed {s})",
                         "outcomes": {b: {k: a[s:s + 1] for k, a in per.items()} for b, per in self.outcomes.items()}})

    def per_seed(self) -> list:
        return [self.seed(s) for s in range(self.n_seeds)]

    def _set(self, set: str | None) -> str:
        b = set or "eval"
        if b not in self.sets:
            raise ValueError(f"set must be one of {list(self.sets)}, got {set!r}")
        return b

    # ------------------------------------------------------------------ statistics
    def summary(self, set: str | None = None, n_boot: int = stats.N_BOOT) -> dict:
        """Success rate, mean / median heat with CIs, half-cycles, work, dissipation (pooled)."""
        return stats.summarize(self.outcomes[self._set(set)], n_boot)

    def references(self) -> list:
        """The shipped reference rows of the id, cut to this result's sets."""
        return [reference.ReferenceRow(**{**r.__dict__, "outcomes": _cut(r.outcomes, self.sets)})
                for r in reference.reference_rows(self.env_id)]

    def _other(self, other, b: str) -> dict:
        if isinstance(other, Result):
            if other.env_id != self.env_id or other.sets.get(b) != self.sets[b]:
                raise ValueError(f"cannot pair {self.env_id} {b} ({self.sets[b]} states) with {other.env_id} "
                                 f"({other.sets.get(b)} states)")
            return other.outcomes[b]
        return _cut(reference.reference_row(self.env_id, other).outcomes, {b: self.sets[b]})[b]

    def compare(self, other="best-fixed", set: str | None = None, n_boot: int = stats.N_BOOT) -> dict:
        """Paired comparison with another ``Result`` or a reference row (its spec or label): the
        relative difference of mean heat (self / other - 1) and of success rate, paired CIs."""
        b = self._set(set)
        return stats.paired_delta(self.outcomes[b], self._other(other, b), n_boot)

    def normalized(self, set: str | None = None, n_boot: int = stats.N_BOOT) -> dict:
        """The normalised score in % (0 = best fixed, 100 = context oracle) with its paired
        bootstrap CI against the shipped rows; NaN where the id has no oracle row."""
        b = self._set(set)
        try:
            bf, orc = (self._other(s, b) for s in ("best-fixed", "oracle"))
        except ValueError:
            return {"normalized": float("nan"), "normalized_ci": [float("nan")] * 2}
        g = stats.gap_closed(self.outcomes[b], bf, orc, n_boot)
        return {"normalized": 100 * g["gap_closed"], "normalized_ci": [100 * v for v in g["gap_closed_ci"]],
                "gap": g["gap"]}

    def aggregate(self, set: str | None = None) -> dict:
        """Over seeds: each seed's normalised score, their IQM with a bootstrap CI over seeds."""
        b = self._set(set)
        per = [s.normalized(b, n_boot=200)["normalized"] for s in self.per_seed()]
        return {"per_seed_normalized": per, "iqm": stats.iqm(per), "iqm_ci": stats.iqm_ci(per),
                "mean": float(np.mean(per))}

    def probability_of_improvement(self, other, set: str | None = None) -> float:
        """P(a seed of self has a higher normalised score than a seed of ``other``)."""
        b = self._set(set)
        mine = [s.normalized(b, n_boot=200)["normalized"] for s in self.per_seed()]
        if isinstance(other, Result):
            theirs = [s.normalized(b, n_boot=200)["normalized"] for s in other.per_seed()]
        else:
            r = reference.reference_row(self.env_id, other)
            theirs = [Result(self.env_id, r.label, self.sets, 1, _cut(r.outcomes, self.sets)).seed(s)
                      .normalized(b, n_boot=200)["normalized"] for s in range(r.n_seeds)]
        return stats.probability_of_improvement(mine, theirs)

    # ------------------------------------------------------------------ reports
    def table(self, references: bool = True, n_boot: int = stats.N_BOOT) -> str:
        """This row (bold) below the shipped reference rows, in the tables' format (markdown):
        Δ against the best fixed amplitude, gap closed where the id has an oracle row."""
        refs = self.references() if references else []
        full = all(self.sets[b] == protocol.SETS[self.env_id][b] for b in self.sets)
        by_spec = {r.spec: r for r in refs}
        bf, orc = by_spec.get("best-fixed"), by_spec.get("oracle")
        rows = []
        for r in [*refs, self]:
            out = r.outcomes
            summary = r.summary if (r is not self and full and r.summary) else \
                {b: stats.summarize(out[b], n_boot) for b in self.sets}
            rows.append({"label": r.label if r is not self else f"**{self.label}**", "summary": summary,
                         "vs_ref": None if bf is None or r is bf else
                         {b: stats.paired_delta(out[b], bf.outcomes[b], n_boot) for b in self.sets},
                         "gap": None if bf is None or orc is None else
                         {b: stats.gap_closed(out[b], bf.outcomes[b], orc.outcomes[b], n_boot) for b in self.sets}})
        ref = {"label": bf.label if bf is not None else self.label}
        why = "the best fixed amplitude" if bf is not None else "no reference row"
        table = markdown_table(self.env_id, self.env_id, rows, self.sets, ref, why, n_boot)
        return table + (f" The bold row, scored here: {self.replicas} replica(s) per state, {self.n_seeds} seed(s), "
                        f"batch {self.batch}.")

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        return {"format": RESULT_FORMAT, "env_id": self.env_id, "label": self.label, "sets": self.sets,
                "replicas": self.replicas, "batch": self.batch, "env_kwargs": self.env_kwargs,
                "fingerprint": self.fingerprint, "protocol_version": self.protocol_version, "wall_s": self.wall_s,
                "outcomes": {b: {k: a.tolist() for k, a in per.items()} for b, per in self.outcomes.items()}}

    def save(self, path, force: bool = False) -> Path:
        """The result as JSON, atomically; an existing file is refused unless ``force``."""
        path = Path(path)
        if path.exists() and not force:
            raise FileExistsError(f"{path} exists: choose another --out or pass --force to replace it")
        path.parent.mkdir(parents=True, exist_ok=True)
        reference.atomic_write(path, json.dumps(self.to_dict()).encode())
        return path

    @classmethod
    def load(cls, path) -> "Result":
        """A saved result, checked (format, id, sets, arrays) before use."""
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a readable result ({e})") from None
        if not isinstance(d, dict) or d.get("format") != RESULT_FORMAT:
            raise ValueError(f"{path}: not a benchmark result of format {RESULT_FORMAT}")
        env_id = protocol.check_env_id(d.get("env_id"))
        sets = d.get("sets")
        if not isinstance(sets, dict) or not sets or any(b not in protocol.SETS[env_id] for b in sets):
            raise ValueError(f"{path}: sets {sets!r} are not sets of {env_id}")
        arrays = reference.outcomes_to_arrays({b: {k: np.asarray(v) for k, v in per.items()}
                                               for b, per in d["outcomes"].items()})
        out: dict = {}
        for k, a in arrays.items():
            b, _, f = k.partition("/")
            out.setdefault(b, {})[f] = a
        if set(out) != set(sets) or any(out[b]["heat"].shape[2] != n for b, n in sets.items()):
            raise ValueError(f"{path}: outcomes do not match the sets {sets}")
        return cls(env_id, str(d.get("label", "")), sets, int(d["replicas"]), out, int(d.get("batch", 1)),
                   dict(d.get("env_kwargs") or {}), str(d.get("fingerprint", "")),
                   int(d.get("protocol_version", 0)), float(d.get("wall_s", 0.0)))


def score(policy, env_id: str, *, label: str | None = None, replicas: int = 1, n_states: int | None = None,
          n_extrap: int | None = None, batch: int | None = None, threads: int | None = None,
          env_kwargs: dict | None = None, progress=None) -> Result:
    """Score ``policy`` (or a list of policies: one per seed) on the id's sets (module docstring).

    ``replicas`` R in 1..100; ``n_states`` / ``n_extrap`` shorten the sets (the comparisons then
    cut the reference rows the same way); ``batch``: chains stepped together (default: a whole
    set); ``threads``: numba threads of the batched step (default: numba's); ``env_kwargs``: the
    env's other arguments the policy needs (e.g. ``{"observation": "partial"}``; the reference
    oracle reads ``{"context_obs": True}``); ``progress``: None (a bar or log records for long
    runs), True or False."""
    import numba

    policies = list(policy) if isinstance(policy, (list, tuple)) else [policy]
    if not policies:
        raise ValueError("policy: give at least one policy")
    sets = protocol.sets_of(env_id, n_states, n_extrap)
    if isinstance(replicas, bool) or not isinstance(replicas, int) or not 1 <= replicas <= 100:
        raise ValueError(f"replicas must be an integer in 1..100, got {replicas!r}")
    n_max = max(sets.values())
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 4096):
        raise ValueError(f"batch must be an integer in 1..4096, got {batch!r}")
    K = min(batch or n_max, n_max)
    kw = dict(env_kwargs or {})
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or
                                not 1 <= threads <= numba.config.NUMBA_NUM_THREADS):
        raise ValueError(f"threads must be an integer in 1..{numba.config.NUMBA_NUM_THREADS}, got {threads!r}")
    t0 = time.perf_counter()
    env = _env(env_id, K, kw)
    old = numba.get_num_threads()
    try:
        if threads:
            numba.set_num_threads(threads)
        pols = [as_policy(p) for p in policies]
        outcomes = {}
        total = len(pols) * replicas * sum(sets.values())
        done = 0
        for b, n in sets.items():
            recs = []
            for p in pols:
                per = []
                for r in range(replicas):
                    desc = f"score {env_id} {b}: {done}/{total} episodes before"
                    per.append(run_episodes(p, env, protocol.entries(env_id, b, n), replica=r,
                                            progress=progress if total > 2000 or progress else False, desc=desc))
                    done += n
                recs.append(per)
            outcomes[b] = _arrays(recs)
    finally:
        numba.set_num_threads(old)
        env.close()
    name = label or getattr(policies[0], "__name__", None) or type(policies[0]).__name__
    return Result(env_id, name, sets, replicas, outcomes, K, kw, protocol.fingerprint(env_id),
                  protocol.PROTOCOL_VERSION, time.perf_counter() - t0)
