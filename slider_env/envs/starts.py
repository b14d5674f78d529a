"""The start of an episode: where the chain's state comes from and what is done to it first.

``BankStart`` draws the state a reset starts from: an entry of the env's banks (``banks``),
drawn with the env's generator, or what ``reset(options=...)`` asks for. Its *kind* is what was
done to the jammed state before the first step (``banks.START_KINDS``: "jammed" leaves theta at
+-A0, "settled" carries the chain to theta = 0); the banks it loads hold states of that kind, and
the states it makes on the fly for pinned contexts get the same treatment.

Reset options (``options``; unknown keys, wrong types and out-of-range values raise
``ValueError`` naming the key, before anything changes):

* ``{}`` / ``None``: an entry of the default set (the constructor's ``bank``), drawn with the
  env's generator (``np_random.integers(len(bank))``);
* ``{"bank": name}``, ``{"bank": name, "index": i}``: that set; entry i (no draw);
* ``{"state": s}``: a given ``ChainState`` or dict (u, theta[, offset]) of real numbers,
  validated (shape (N,), finite, -1 < theta < 1, every slider at rest for the env's physics);
* box spaces only (the context varies): ``{"context": ctx}`` pins a context (a dict of
  tan_alpha, l0, mu_s, mu_d, optionally two_amp_critical, or a ``Context``, inside the space's
  envelope): the bank entry with exactly that context if there is one, else a state made for
  it by the bank procedure, seeded by the context's bits and ``"state_seed"`` (default 0), and
  cached (set "pinned", index = state_seed); ``{"context": ctx, "state": s}`` starts from a given
  state, validated against that context's physics.

Every start state is recentred (``driving.recentre``: an exact shift of u into the offset), so
the kernel's own recentring never changes it between the reset and the first half-cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..chain import ChainState
from ..params import ChainParams
from ..physics import layout as L
from ..physics.driving import recentre
from . import banks as B
from .context import Context

#: Keys ``reset`` accepts in ``options`` (one-point and box spaces).
POINT_OPTIONS = ("bank", "index", "state")
BOX_OPTIONS = ("bank", "index", "state", "context", "state_seed")


@dataclass
class StartDraw:
    """A drawn start: the recentred state (u [N], sc [SC_SIZE]), its context and parameters, and
    where it came from (set name, or "state" / "pinned"; index, -1 for a given state)."""

    u: np.ndarray
    sc: np.ndarray
    context: Context
    params: ChainParams
    bank: str
    index: int


def _state_seed(value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not (0 <= value < 2**63):
        raise ValueError(f"options['state_seed'] must be an integer with 0 <= state_seed < 2**63, got {value!r}")
    return int(value)


class BankStart:
    """Starts from the banks of a context space (module docstring).

    Args: ``space`` (``ContextPoint`` or ``ContextSpace``), ``solver``/``dt`` (the env's: start
    states are validated with its parameters), ``kind`` ("jammed" | "settled"), ``bank`` (the
    default set of a reset) and ``bank_file`` (a bank file made for exactly this space and kind;
    None: the shipped file or the cache, ``banks.get_banks``).
    """

    def __init__(self, space, solver: str = "exact", dt: float = 1e-3, kind: str = "jammed",
                 bank: str = "train", bank_file=None):
        import os

        self.space = space
        self.kind = B.check_start_kind(kind)
        self.solver, self.dt = solver, dt
        if bank_file is not None and not isinstance(bank_file, (str, os.PathLike)):
            raise ValueError(f"bank_file must be None or a path (str or os.PathLike), got {bank_file!r}")
        if not isinstance(bank, str) or bank not in space.bank_names:
            raise ValueError(f"bank must be one of {space.bank_names}, got {bank!r}")
        self.banks = B.get_banks(space, bank_file, self.kind, solver, dt)
        self.default_bank = bank
        self.nominal = space.nominal(solver, dt)
        self.options = BOX_OPTIONS if space.varies else POINT_OPTIONS
        self.bank_index = B.bank_index(self.banks) if space.varies else {}

    def params_of(self, ctx: Context) -> ChainParams:
        return self.nominal if not self.space.varies else self.space.params_of(ctx, self.solver, self.dt)

    # ------------------------------------------------------------------ options
    def _parse(self, options) -> dict:
        opts = {} if options is None else options
        if not isinstance(opts, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        unknown = set(opts) - set(self.options)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(map(str, unknown))}; allowed: {self.options}")
        if "context" not in opts:
            if "state" in opts and ("bank" in opts or "index" in opts):
                raise ValueError("options['state'] excludes options['bank'] and options['index']")
            if self.space.varies and "state" in opts:
                raise ValueError("options['state'] needs options['context'] in a randomised env (the physical "
                                 "parameters the state is for)")
            if "state_seed" in opts:
                raise ValueError("options['state_seed'] needs options['context']")
            return opts
        if "bank" in opts or "index" in opts:
            raise ValueError("options['context'] excludes options['bank'] and options['index'] (a bank entry "
                             "brings its own context)")
        if "state" in opts and "state_seed" in opts:
            raise ValueError("options['state'] excludes options['state_seed']")
        return opts

    def _bank_and_index(self, opts: dict, rng_getter):
        name = opts.get("bank", self.default_bank)
        if not isinstance(name, str) or name not in self.banks:
            raise ValueError(f"options['bank'] must be one of {tuple(self.banks)}, got {name!r}")
        b = self.banks[name]
        if "index" not in opts:
            return name, (None if rng_getter is None else int(rng_getter().integers(len(b))))
        index = opts["index"]
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)) or not (0 <= index < len(b)):
            raise ValueError(f"options['index'] must be an integer with 0 <= index < {len(b)} "
                             f"(bank {name!r}), got {index!r}")
        return name, int(index)

    def check(self, options) -> None:
        """Validate reset options exactly as ``draw`` does, without drawing or generating
        anything (a pinned context's state is made only by ``draw``)."""
        opts = self._parse(options)
        if "context" not in opts:
            if "state" in opts:
                B.validate_start_state(opts["state"], self.nominal)
            else:
                self._bank_and_index(opts, None)
            return
        ctx = self.space.validate_context(opts["context"])
        if "state" in opts:
            B.validate_start_state(opts["state"], self.params_of(ctx))
        elif "state_seed" in opts:
            _state_seed(opts["state_seed"])

    # ------------------------------------------------------------------ draw
    def draw(self, rng_getter, options) -> StartDraw:
        """The start of a reset; ``rng_getter()`` returns the env's generator (called only when
        an entry is drawn at random)."""
        opts = self._parse(options)
        if "context" not in opts:
            if "state" in opts:
                st = B.validate_start_state(opts["state"], self.nominal)
                return self._draw(st.u, st.theta, st.offset, self.space_context(None), "state", -1)
            name, index = self._bank_and_index(opts, rng_getter)
            b = self.banks[name]
            ctx = b.context_of(index) if self.space.varies else self.space.context
            return self._draw(b.u[index], float(b.theta[index]), float(b.offset[index]), ctx, name, index)
        ctx = self.space.validate_context(opts["context"])
        if "state" in opts:
            st = B.validate_start_state(opts["state"], self.params_of(ctx))
            return self._draw(st.u, st.theta, st.offset, ctx, "state", -1)
        if "state_seed" not in opts and ctx.as_tuple() in self.bank_index:
            name, index = self.bank_index[ctx.as_tuple()]
            b = self.banks[name]
            return self._draw(b.u[index], float(b.theta[index]), float(b.offset[index]), ctx, name, index)
        seed = _state_seed(opts.get("state_seed", 0))
        u, theta, offset = B.pinned_state(self.space, ctx, seed, self.kind)[:3]
        return self._draw(u, theta, offset, ctx, "pinned", seed)

    def space_context(self, ctx):
        return self.space.context if ctx is None else ctx

    def _draw(self, u, theta, offset, ctx, name, index) -> StartDraw:
        u = np.array(u, dtype=np.float64)
        sc = np.zeros(L.SC_SIZE)
        sc[L.SC_THETA] = theta
        sc[L.SC_OFFSET] = offset
        recentre(u, sc)
        return StartDraw(u, sc, ctx, self.params_of(ctx), name, index)
