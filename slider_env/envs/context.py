"""Context spaces: the physical parameters an episode of the environment may have.

A *context* is the tuple (tan_alpha, l0, mu_s, mu_d) of one episode; N (``n_sliders``) is fixed
per environment. The environment takes its physics from a context space (as CARL does), one of:

* ``ContextPoint``: a single context, the chain of ``ChainParams`` (the v0 ids: the paper's
  parameters). Its tension bound is the chain's own at-rest bound (``tension_bounds``).
* ``ContextSpace``: a box of ranges (the randomised ids), validated once, with everything derived
  from it that must not depend on the episode's own context: the sampling, the extrapolation
  envelope, the context features and their bounds, and the fixed tension bounds of the
  observations.

Both answer the same questions (``n_sliders``, ``varies``, ``nominal``, ``validate_context``,
``params_of``, ``tension_bounds``, ``features``, ``feature_bounds``, ``bank_names``,
``to_dict``), so the environment, its banks and its observations are written once for both.

Ranges (constructor arguments of ``ContextSpace`` and of the randomised envs; each a pair
(lo, hi) with lo <= hi, lo == hi fixing the parameter):

* ``tan_alpha_range`` (default (0.20, 0.30)): the slope of the incline;
* ``l0_range`` (default (800, 1250)): the springs' rest length;
* ``friction_gap_range`` (default (0.05, 0.20)): mu_s - mu_d (the static-dynamic gap; (0, 0) is
  the quasi-static limit mu_s = mu_d, a range from 0 to > 0 is refused: gaps in (0, 1e-3) are);
* ``mu_d_range`` (default (0.5, 0.5), fixed): the dynamic friction coefficient;
* ``extrap_margin`` (default 0.25): the width of the extrapolation envelope (below).

Over the default box 2A* = (N / l0) (mu_d cos(alpha) - sin(alpha)) spans 4.598e-3 to
1.1032e-2 for N = 30 (a factor 2.40) and the eq.-11 creep slope l0 (N/2) tan(alpha) / mu_d spans
4,800 to 11,250 (the reasons for these ranges are in the documentation's design notes).

Sampling (``sample``): tan_alpha, l0, mu_s - mu_d and mu_d independently uniform in their
ranges, drawn in that order from the given generator (a fixed range still consumes its draw),
and mu_s = mu_d + (mu_s - mu_d).

Extrapolation envelope: each range widened by ``extrap_margin`` times its width on both sides,
(lo - m (hi - lo), hi + m (hi - lo)); a fixed range stays fixed. With the defaults: tan_alpha
in [0.175, 0.325], l0 in [687.5, 1362.5], mu_s - mu_d in [0.0125, 0.2375]; 2A* from 3.665e-3 to
1.3970e-2. An *extrapolation context* (``sample_extrap``) is drawn uniformly from the envelope
and rejected until it lies outside the training box (at least one parameter outside its range,
by at most the margin). The envelope is also the set of contexts an env accepts in
``reset(options={"context": ...})``, and every bound below is taken over it, so episodes of
the extrapolation set stay inside the observation space. Validation (``ValueError`` naming
the range and its allowed values) requires every context of the envelope to be valid for
``ChainParams``: 0 <= tan_alpha < mu_d, 0 < l0 <= 1e6, mu_s - mu_d = 0 or >= 1e-3, mu_s <= 10.

Context features (``features``; appended to the observation with ``context_obs=True``): the
five numbers (tan_alpha, l0, mu_s - mu_d, mu_d, 2A*), each mapped affinely from its *training*
range to [-1, 1], f = 2 (v - lo) / (hi - lo) - 1 (0 for a fixed parameter; 2A*'s range is its
minimum and maximum over the training box). Training contexts give features in [-1, 1],
extrapolation contexts up to 1 + 2 m in the widened parameter (1.5 with the defaults), 2A* a
little more (its extremes over the envelope: [-1.29, 1.91] with the defaults). The Box bounds
are those extremes over the envelope, rounded outwards to float32 and never narrower than
[-1, 1] (``feature_bounds``).

Tension bounds (``tension_bounds``): the full observation divides each spring tension T_i by a
bound B_i that depends only on N and the envelope, never on the episode's context (dividing by
the episode's own at-rest bound, as v0 does with its fixed physics, would leak mu_s and alpha
into the observation). Proof: with every slider at rest, |F_n| <= m := mu_s cos(alpha), and
(``observations``) -(i+1)(m + s) <= T_i <= (i+1)(m - s) and -(N-1-i)(m - s) <= T_i <=
(N-1-i)(m + s), s = sin(alpha). Over the envelope m - s <= M- := max(mu_s cos a - sin a) and
m + s <= M+ := max(mu_s cos a + sin a), so the same four inequalities hold with M-, M+, and
|T_i| <= B_i := max(min((i+1) M-, (N-1-i) M+), min((i+1) M+, (N-1-i) M-)) (min and max are
non-decreasing in each argument). mu_s cos a - sin a decreases with a and grows with mu_s: M- is
at (mu_s max, alpha min). mu_s cos a + sin a = sqrt(1 + mu_s^2) cos(a - atan(1 / mu_s)) grows with
mu_s and is unimodal in a with its peak at atan(1 / mu_s): M+ is at mu_s max and a clipped to
the range. For a single context B_i equals ``observations.tension_bounds`` exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import MIN_FRICTION_GAP, ChainParams

_EPS = float(np.finfo(np.float64).eps)

#: The four parameters of a context, in the order of the bank files' ``context`` arrays.
CONTEXT_KEYS = ("tan_alpha", "l0", "mu_s", "mu_d")
#: The sampled coordinates, in the order they are drawn.
COORDS = ("tan_alpha", "l0", "friction_gap", "mu_d")
DEFAULT_RANGES = {"tan_alpha": (0.20, 0.30), "l0": (800.0, 1250.0), "friction_gap": (0.05, 0.20),
                  "mu_d": (0.5, 0.5)}
DEFAULT_EXTRAP_MARGIN = 0.25
#: Features appended with ``context_obs=True``.
FEATURE_NAMES = ("tan_alpha", "l0", "friction_gap", "mu_d", "two_amp_critical")
#: Keys of ``info["context"]``.
INFO_KEYS = ("tan_alpha", "l0", "mu_s", "mu_d", "two_amp_critical")
#: Relative slack of the containment tests: the envelope's ends (lo - m (hi - lo), ...) and
#: mu_s - mu_d (mu_s = mu_d + gap rounds) are off the exact values by an ulp or so; a context
#: within 1e-12 (relative to max(1, |lo|, |hi|)) of a range still belongs to it. The bounds
#: derived from the envelope then hold up to ~1e-16 relative, which is rounding (absorbed by the
#: clip of the tensions; the float32 feature bounds are wider by an ulp of float32).
GAP_TOL = 1e-12


def tension_bounds(params: ChainParams) -> np.ndarray:
    """b_i: |T_i| <= b_i for every chain of ``params`` at rest (proof: ``observations``)."""
    m = params.static_threshold
    s = params.sin_alpha
    n = params.n_sliders
    i = np.arange(n - 1, dtype=np.float64)
    top = i + 1.0
    bottom = (n - 1) - i
    hi = np.minimum(top * (m - s), bottom * (m + s))
    lo = np.minimum(top * (m + s), bottom * (m - s))
    return np.maximum(hi, lo)


def two_amp_critical_tolerance(params: ChainParams) -> float:
    """Absolute rounding bound of 2A* = (N / l0) (mu_d cos a - sin a) computed another way.

    cos a and sin a from tan a (directly, or through atan) carry a few ulps each; the difference
    mu_d cos a - sin a amplifies a relative error by (mu_d cos a + sin a) / (mu_d cos a - sin a),
    and the product and quotient by N / l0 add an ulp each: 16 eps times that factor, relative,
    covers every evaluation order (2e-15 relative for the paper's chain)."""
    c, s = params.cos_alpha, params.sin_alpha
    amp = (params.mu_d * c + s) / (params.mu_d * c - s)
    return 16.0 * _EPS * (1.0 + amp) * abs(params.two_amp_critical)


def _within(v: float, r: tuple[float, float]) -> bool:
    lo, hi = r
    tol = GAP_TOL * max(1.0, abs(lo), abs(hi))
    return lo - tol <= v <= hi + tol


@dataclass(frozen=True)
class Context:
    """One episode's physical parameters (Python floats)."""

    tan_alpha: float
    l0: float
    mu_s: float
    mu_d: float

    @property
    def friction_gap(self) -> float:
        return self.mu_s - self.mu_d

    def as_tuple(self) -> tuple:
        return (self.tan_alpha, self.l0, self.mu_s, self.mu_d)

    def params(self, n_sliders: int, solver: str = "exact", dt: float = 1e-3) -> ChainParams:
        return ChainParams(n_sliders=n_sliders, l0=self.l0, tan_alpha=self.tan_alpha, mu_s=self.mu_s,
                           mu_d=self.mu_d, solver=solver, dt=dt)

    @classmethod
    def from_array(cls, a) -> "Context":
        return cls(*(float(x) for x in a))


def context_info(params: ChainParams) -> dict:
    """``info["context"]``: plain Python floats tan_alpha, l0, mu_s, mu_d, two_amp_critical."""
    return {"tan_alpha": float(params.tan_alpha), "l0": float(params.l0), "mu_s": float(params.mu_s),
            "mu_d": float(params.mu_d), "two_amp_critical": float(params.two_amp_critical)}


def _real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _pair(name: str, value) -> tuple[float, float]:
    msg = f"{name} must be a pair (lo, hi) of real numbers with lo <= hi, got {value!r}"
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(msg)
    lo, hi = value
    if not (_real(lo) and _real(hi)):
        raise ValueError(msg)
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if lo > hi:
        raise ValueError(f"{name} must satisfy lo <= hi, got {value!r}")
    return lo, hi


def _widen(r: tuple[float, float], m: float) -> tuple[float, float]:
    lo, hi = r
    w = hi - lo
    return (lo - m * w, hi + m * w) if w > 0 else (lo, hi)


def _affine(v: float, r: tuple[float, float]) -> float:
    lo, hi = r
    if hi == lo:
        return 0.0
    return 2.0 * (v - lo) / (hi - lo) - 1.0


def _check_two_amp_critical(d: dict, params: ChainParams, name: str) -> None:
    """A ``two_amp_critical`` given with a context must agree with its other keys up to the
    rounding of another evaluation order (``two_amp_critical_tolerance``)."""
    if "two_amp_critical" not in d:
        return
    v = d["two_amp_critical"]
    if not _real(v) or not math.isfinite(float(v)):
        raise ValueError(f"{name}['two_amp_critical'] must be a finite real number, got {v!r}")
    tol = two_amp_critical_tolerance(params)
    if not abs(float(v) - params.two_amp_critical) <= tol:
        raise ValueError(f"{name}['two_amp_critical'] = {v!r} disagrees with the other keys "
                         f"(2A* = {params.two_amp_critical!r}, rounding tolerance {tol:.2g})")


def parse_context(value, name: str = "options['context']") -> tuple[Context, dict]:
    """(Context, the given dict) from a dict with the keys ``CONTEXT_KEYS`` (and optionally
    ``two_amp_critical``, e.g. a copy of ``info["context"]``) or a ``Context``; ``ValueError``
    naming the key for anything else (the ranges are the space's business)."""
    if isinstance(value, Context):
        return value, dict(zip(CONTEXT_KEYS, value.as_tuple()))
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a dict with keys {CONTEXT_KEYS} or a Context, got "
                         f"{type(value).__name__}")
    extra = set(value) - set(CONTEXT_KEYS) - {"two_amp_critical"}
    missing = set(CONTEXT_KEYS) - set(value)
    if extra or missing:
        raise ValueError(f"{name} must have the keys {CONTEXT_KEYS} (and optionally "
                         f"'two_amp_critical'); unknown {sorted(map(str, extra))}, missing {sorted(missing)}")
    vals = {}
    for k in CONTEXT_KEYS:
        v = value[k]
        if not _real(v):
            raise ValueError(f"{name}[{k!r}] must be a real number, got {v!r}")
        if not math.isfinite(float(v)):
            raise ValueError(f"{name}[{k!r}] must be finite, got {v!r}")
        vals[k] = float(v)
    return Context(**vals), dict(value)


_PAPER = ChainParams()


@dataclass(frozen=True)
class ContextPoint:
    """The one-point context space: every episode has the physics of one ``ChainParams``.

    Defaults are the paper's (those of ``ChainParams``). Validated once by ``ChainParams``
    (``ValueError`` naming the parameter); the env checks N against its solver. The tension
    bound of the observations is this chain's own at-rest bound, which leaks nothing: there is
    nothing hidden to leak.
    """

    n_sliders: int = _PAPER.n_sliders
    l0: float = _PAPER.l0
    tan_alpha: float = _PAPER.tan_alpha
    mu_s: float = _PAPER.mu_s
    mu_d: float = _PAPER.mu_d

    #: The context does not change between episodes (``info`` carries no "context").
    varies = False
    has_extrapolation = False
    bank_names = ("train", "eval")

    def __post_init__(self):
        p = ChainParams(n_sliders=self.n_sliders, l0=self.l0, tan_alpha=self.tan_alpha, mu_s=self.mu_s,
                        mu_d=self.mu_d, solver="plain")
        for k in CONTEXT_KEYS + ("n_sliders",):
            object.__setattr__(self, k, getattr(p, k))

    @classmethod
    def of(cls, params: ChainParams) -> "ContextPoint":
        return cls(params.n_sliders, params.l0, params.tan_alpha, params.mu_s, params.mu_d)

    @property
    def context(self) -> Context:
        return Context(self.tan_alpha, self.l0, self.mu_s, self.mu_d)

    def nominal(self, solver: str = "exact", dt: float = 1e-3) -> ChainParams:
        """The chain's ``ChainParams`` with the env's solver."""
        return ChainParams(n_sliders=self.n_sliders, l0=self.l0, tan_alpha=self.tan_alpha, mu_s=self.mu_s,
                           mu_d=self.mu_d, solver=solver, dt=dt)

    def params_of(self, ctx: Context, solver: str = "exact", dt: float = 1e-3) -> ChainParams:
        return self.nominal(solver, dt)

    def validate_context(self, value, name: str = "options['context']") -> Context:
        ctx, d = parse_context(value, name)
        if ctx != self.context:
            raise ValueError(f"{name} must be this env's only context {self.context}, got {ctx}")
        _check_two_amp_critical(d, self.nominal(), name)
        return ctx

    def tension_bounds(self) -> np.ndarray:
        return tension_bounds(self.nominal("plain"))

    def features(self, ctx: Context) -> np.ndarray:
        return np.zeros(len(FEATURE_NAMES))

    def feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        one = np.ones(len(FEATURE_NAMES), dtype=np.float32)
        return -one, one

    def is_default(self) -> bool:
        return self == ContextPoint()

    def to_dict(self) -> dict:
        return {"n_sliders": self.n_sliders, **dict(zip(CONTEXT_KEYS, self.context.as_tuple()))}


@dataclass(frozen=True)
class ContextSpace:
    """A box of contexts and what derives from it (module docstring).

    Raises ``ValueError`` naming the argument and its allowed values for an invalid range.
    """

    n_sliders: int = 30
    tan_alpha_range: tuple = DEFAULT_RANGES["tan_alpha"]
    l0_range: tuple = DEFAULT_RANGES["l0"]
    friction_gap_range: tuple = DEFAULT_RANGES["friction_gap"]
    mu_d_range: tuple = DEFAULT_RANGES["mu_d"]
    extrap_margin: float = DEFAULT_EXTRAP_MARGIN

    def __post_init__(self):
        ChainParams(n_sliders=self.n_sliders, solver="plain")  # validates N (the env checks it against its solver)
        object.__setattr__(self, "n_sliders", int(self.n_sliders))
        if not _real(self.extrap_margin):
            raise ValueError(f"extrap_margin must be a real number with 0 <= extrap_margin <= 1, "
                             f"got {self.extrap_margin!r}")
        m = float(self.extrap_margin)
        if not (math.isfinite(m) and 0.0 <= m <= 1.0):
            raise ValueError(f"extrap_margin must satisfy 0 <= extrap_margin <= 1, got {self.extrap_margin!r}")
        object.__setattr__(self, "extrap_margin", m)
        for c in COORDS:
            object.__setattr__(self, f"{c}_range", _pair(f"{c}_range", getattr(self, f"{c}_range")))
        E = self.envelope
        note = f" (its extrapolation envelope, widened by extrap_margin={m!r} of its width on each side, is {{}})"
        t_lo, t_hi = E["tan_alpha"]
        md_lo, md_hi = E["mu_d"]
        g_lo, g_hi = E["friction_gap"]
        l_lo, l_hi = E["l0"]
        if not md_lo > 0.0:
            raise ValueError(f"mu_d_range must satisfy 0 < mu_d, got {self.mu_d_range!r}"
                             + note.format(E["mu_d"]))
        if not t_lo >= 0.0:
            raise ValueError(f"tan_alpha_range must satisfy 0 <= tan_alpha, got {self.tan_alpha_range!r}"
                             + note.format(E["tan_alpha"]))
        if not t_hi < md_lo:
            raise ValueError(f"tan_alpha_range must satisfy tan_alpha < mu_d (smallest mu_d {md_lo!r}: "
                             f"else a sliding chain never stops), got {self.tan_alpha_range!r}"
                             + note.format(E["tan_alpha"]))
        if not (l_lo > 0.0 and l_hi <= 1e6):
            raise ValueError(f"l0_range must satisfy 0 < l0 <= 1e6, got {self.l0_range!r}"
                             + note.format(E["l0"]))
        if g_hi == 0.0 and g_lo == 0.0:
            pass  # the quasi-static limit mu_s == mu_d for every context
        elif not g_lo >= MIN_FRICTION_GAP + GAP_TOL:
            raise ValueError(f"friction_gap_range (mu_s - mu_d) must be (0, 0) (the quasi-static limit) "
                             f"or lie in [{MIN_FRICTION_GAP}, ...), got {self.friction_gap_range!r}"
                             + note.format(E["friction_gap"]))
        if not md_hi + g_hi <= 10.0:
            raise ValueError(f"mu_d_range and friction_gap_range must keep mu_s = mu_d + gap <= 10, got "
                             f"{self.mu_d_range!r} and {self.friction_gap_range!r}")

    #: The context is drawn with each episode's start (``info["context"]`` reports it).
    varies = True

    # ------------------------------------------------------------------ ranges
    @property
    def bank_names(self) -> tuple:
        return ("train", "eval", "extrap") if self.has_extrapolation else ("train", "eval")

    def nominal(self, solver: str = "exact", dt: float = 1e-3) -> ChainParams:
        """The ``ChainParams`` of the box's centre (the env's physics before its first reset)."""
        R = self.ranges
        mid = Context(0.5 * sum(R["tan_alpha"]), 0.5 * sum(R["l0"]),
                      0.5 * sum(R["mu_d"]) + 0.5 * sum(R["friction_gap"]), 0.5 * sum(R["mu_d"]))
        return mid.params(self.n_sliders, solver, dt)

    def params_of(self, ctx: Context, solver: str = "exact", dt: float = 1e-3) -> ChainParams:
        return ctx.params(self.n_sliders, solver, dt)

    @property
    def ranges(self) -> dict:
        """The training ranges by coordinate (tan_alpha, l0, friction_gap, mu_d)."""
        return {c: getattr(self, f"{c}_range") for c in COORDS}

    @property
    def envelope(self) -> dict:
        """The extrapolation envelope: each range widened by ``extrap_margin`` of its width."""
        return {c: _widen(r, self.extrap_margin) for c, r in self.ranges.items()}

    @property
    def quasistatic(self) -> bool:
        return self.friction_gap_range == (0.0, 0.0)

    def to_dict(self) -> dict:
        d = {"n_sliders": self.n_sliders, "extrap_margin": self.extrap_margin}
        d.update({f"{c}_range": list(r) for c, r in self.ranges.items()})
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ContextSpace":
        return cls(n_sliders=int(d["n_sliders"]), extrap_margin=float(d["extrap_margin"]),
                   **{f"{c}_range": tuple(d[f"{c}_range"]) for c in COORDS})

    def is_default(self) -> bool:
        return self.to_dict() == ContextSpace(n_sliders=self.n_sliders).to_dict()

    # ------------------------------------------------------------------ sampling
    def _make(self, v: dict) -> Context:
        return Context(float(v["tan_alpha"]), float(v["l0"]), float(v["mu_d"] + v["friction_gap"]),
                       float(v["mu_d"]))

    def sample(self, rng: np.random.Generator) -> Context:
        """A training context: every coordinate uniform in its range (module docstring)."""
        v = {c: float(rng.uniform(*r)) for c, r in self.ranges.items()}
        return self._make(v)

    def sample_extrap(self, rng: np.random.Generator, max_tries: int = 10_000) -> Context:
        """An extrapolation context: uniform in the envelope, outside the training box."""
        if not self.has_extrapolation:
            raise ValueError("no extrapolation contexts: extrap_margin is 0 or every range is fixed")
        R = self.ranges
        for _ in range(max_tries):
            v = {c: float(rng.uniform(*r)) for c, r in self.envelope.items()}
            if any(not (R[c][0] <= v[c] <= R[c][1]) for c in COORDS):
                return self._make(v)
        raise RuntimeError("sample_extrap: no context outside the training box in "
                           f"{max_tries} draws")  # pragma: no cover - probability ~0

    @property
    def has_extrapolation(self) -> bool:
        return self.extrap_margin > 0 and any(hi > lo for lo, hi in self.ranges.values())

    # ------------------------------------------------------------------ membership, validation
    def _inside(self, ctx: Context, box: dict) -> bool:
        return (_within(ctx.tan_alpha, box["tan_alpha"]) and _within(ctx.l0, box["l0"])
                and _within(ctx.mu_d, box["mu_d"]) and _within(ctx.mu_s - ctx.mu_d, box["friction_gap"]))

    def in_training_box(self, ctx: Context) -> bool:
        return self._inside(ctx, self.ranges)

    def in_envelope(self, ctx: Context) -> bool:
        return self._inside(ctx, self.envelope)

    def validate_context(self, value, name: str = "options['context']") -> Context:
        """A ``Context`` from a dict (``parse_context``) or a ``Context``; ``ValueError`` naming the
        key unless it lies in the envelope (``envelope``) and makes valid ``ChainParams``."""
        ctx, d = parse_context(value, name)
        vals = dict(zip(CONTEXT_KEYS, ctx.as_tuple()))
        E = self.envelope
        for k in ("tan_alpha", "l0", "mu_d"):
            lo, hi = E[k]
            if not _within(vals[k], E[k]):
                raise ValueError(f"{name}[{k!r}] must lie in the env's envelope [{lo!r}, {hi!r}] "
                                 f"(its range widened by extrap_margin), got {vals[k]!r}")
        g = ctx.mu_s - ctx.mu_d
        lo, hi = E["friction_gap"]
        if not _within(g, E["friction_gap"]):
            raise ValueError(f"{name}['mu_s'] - {name}['mu_d'] must lie in the env's envelope "
                             f"[{lo!r}, {hi!r}], got mu_s={ctx.mu_s!r}, mu_d={ctx.mu_d!r} (gap {g!r})")
        params = ctx.params(self.n_sliders)  # ChainParams' own checks (never fails inside the envelope)
        _check_two_amp_critical(d, params, name)
        return ctx

    # ------------------------------------------------------------------ derived bounds
    def _corner_params(self, box: dict, tan_alpha: float, l0: float, mu_d: float, gap: float) -> ChainParams:
        return ChainParams(n_sliders=self.n_sliders, tan_alpha=tan_alpha, l0=l0, mu_d=mu_d,
                           mu_s=mu_d + gap)

    def two_amp_critical_range(self, box: str = "train") -> tuple[float, float]:
        """(min, max) of 2A* over the training box ("train") or the envelope ("envelope").

        2A* = (N / l0) cos(a) (mu_d - tan a) decreases with l0 and alpha and grows with mu_d."""
        B = self.ranges if box == "train" else self.envelope
        g = B["friction_gap"][0]
        hi = self._corner_params(B, B["tan_alpha"][0], B["l0"][0], B["mu_d"][1], g).two_amp_critical
        lo = self._corner_params(B, B["tan_alpha"][1], B["l0"][1], B["mu_d"][0], g).two_amp_critical
        return lo, hi

    def tension_extremes(self) -> tuple[float, float]:
        """(M-, M+): the maxima of mu_s cos(a) - sin(a) and mu_s cos(a) + sin(a) over the envelope."""
        E = self.envelope
        mu_s = E["mu_d"][1] + E["friction_gap"][1]
        t_lo, t_hi = E["tan_alpha"]
        p_minus = ChainParams(n_sliders=self.n_sliders, tan_alpha=t_lo, mu_s=mu_s, mu_d=E["mu_d"][1])
        t_peak = min(max(1.0 / mu_s, t_lo), t_hi)  # tan(atan(1 / mu_s)) clipped to the range
        p_plus = ChainParams(n_sliders=self.n_sliders, tan_alpha=t_peak, mu_s=mu_s, mu_d=E["mu_d"][1])
        return (p_minus.static_threshold - p_minus.sin_alpha, p_plus.static_threshold + p_plus.sin_alpha)

    def tension_bounds(self) -> np.ndarray:
        """B_i, |T_i| <= B_i for every chain at rest with a context of the envelope."""
        m_minus, m_plus = self.tension_extremes()
        n = self.n_sliders
        i = np.arange(n - 1, dtype=np.float64)
        top = i + 1.0
        bottom = (n - 1) - i
        hi = np.minimum(top * m_minus, bottom * m_plus)
        lo = np.minimum(top * m_plus, bottom * m_minus)
        return np.maximum(hi, lo)

    def features(self, ctx: Context) -> np.ndarray:
        """The context features (float64 [5], ``FEATURE_NAMES``), normalised by the training ranges."""
        R = self.ranges
        a = self.two_amp_critical_range("train")
        tac = ctx.params(self.n_sliders).two_amp_critical
        return np.array([_affine(ctx.tan_alpha, R["tan_alpha"]), _affine(ctx.l0, R["l0"]),
                         _affine(ctx.mu_s - ctx.mu_d, R["friction_gap"]), _affine(ctx.mu_d, R["mu_d"]),
                         _affine(tac, a)], dtype=np.float64)

    def feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """float32 (low, high) containing ``features`` of every context of the envelope."""
        R = self.ranges
        E = self.envelope
        a = self.two_amp_critical_range("train")
        ea = self.two_amp_critical_range("envelope")
        lo = [_affine(E[c][0], R[c]) for c in COORDS] + [_affine(ea[0], a)]
        hi = [_affine(E[c][1], R[c]) for c in COORDS] + [_affine(ea[1], a)]
        low = np.nextafter(np.array(lo, dtype=np.float32), np.float32(-np.inf))
        high = np.nextafter(np.array(hi, dtype=np.float32), np.float32(np.inf))
        # never narrower than [-1, 1] (a fixed parameter's feature is 0: [-1, 1] contains it)
        return np.minimum(low, np.float32(-1.0)), np.maximum(high, np.float32(1.0))
