"""The project's policy kinds, registered in ``registry`` (loaded by it on first use).

Each entry names its class's module and its tuning or fitting hook; the hooks import the
searches and fits they run inside their bodies, so this module is cheap to import (no torch)."""

from __future__ import annotations

from typing import Callable

from . import components, task_spec
from .registry import REGISTRY, Arg, Kind, Resolved, register
from .rules import PROBE_GROWTH


def _kw(spec: dict, digest: bool = False) -> dict:
    return {k: v for k, v in spec.items() if k != "policy" and (digest or k != "digest")}


def _decoder(env):
    from .policy import ObservationDecoder

    return ObservationDecoder.from_env(env)


def _varying(what: str) -> Callable:
    def applies(task: str):
        return None if task_spec(task).varies else \
            f"{what} reads the context of a varying context: {task} has one known context"
    return applies


def _full_varying(name: str) -> Callable:
    def applies(task: str):
        if task_spec(task).varies and components(task).observer.mode == "full":
            return None
        return f"{name} reads the tensions of a varying context: {task} is not a randomised task of the full view"
    return applies


def _settled(name: str) -> Callable:
    inner = _full_varying(name)

    def applies(task: str):
        why = inner(task)
        if why is None and task_spec(task).kwargs.get("start") != "settled":
            return f"{name} identifies the context of a chain at rest at theta = 0: {task} starts jammed (a v0 id)"
        return why
    return applies


def _make_fixed(spec, env, task):
    from slider_env.benchmark.policies import FixedAmplitude

    return FixedAmplitude(two_amp_max=env.unwrapped.two_amp_max, **_kw(spec))


def _resolve_fixed(task, nums, kw):
    ta = nums[0]
    return Resolved([{"policy": "fixed", "two_amp": ta}], f"fixed 2A = {ta:g}")


def _check_fixed(nums, task):
    tam = components(task).action.two_amp_max
    return None if nums[0] <= tam else f"2A must be <= two_amp_max = {tam}"


def _resolve_best_fixed(task, nums, kw):
    from . import searches

    tol = nums[0] if nums else 0.0
    res = searches.best_fixed(task, tol, **kw)
    ta = res.best
    info = {"two_amp": ta, "train_success_rate": res.best_success_rate, "train_mean_heat": res.best_mean_heat,
            "success_tol": tol, "search": res.to_dict()}
    label = (f"best fixed (2A = {ta:.5f})" if not nums or nums[0] == 0
             else f"cheapest fixed within {100 * nums[0]:g} pts of max success (2A = {ta:.5f})")
    return Resolved([{"policy": "fixed", "two_amp": ta}], label, {}, info)


def _rule(name: str, label: str, cls_name: str):
    """A rule of the baselines: its spec from the numbers, or tuned on the train bank."""

    def make(spec, env, task):
        from . import rules

        return getattr(rules, cls_name)(_decoder(env), **_kw(spec))

    def resolve(task, nums, kw):
        from . import searches

        kind = REGISTRY[name]
        ts = task_spec(task)
        specs, env_kwargs = searches.rule_specs(task, name)
        if nums:
            p = {**specs[0], **kind.optional, **{a.name: x for a, x in zip(kind.args, nums)}}
            info = {}
        elif name == "oracle":
            res = searches.tune_oracle(task, **kw)
            p, info = {**specs[0], "c": res.best}, {"search": res.to_dict()}
        else:
            res = searches.tune_rule(task, name, **kw)
            p, info = res.best, {"search": res.to_dict()}
        text = label.format(**p, milli=1e3 * p.get("first_swing", 0.0), milli2=1e3 * p.get("first", 0.0),
                            how=", true parameters" if ts.varies else " feedback",
                            optional="".join(f", {a} {p[a]:g}" for a, d in kind.optional.items()
                                             if p.get(a, d) != d))
        return Resolved([p], text, env_kwargs, info)

    return make, resolve


def _settled_task(name: str, env_task: str, learns: str) -> Callable:
    """Where ``_settled(name)`` applies and the env task is ``env_task`` (``learns``: what the kind
    learns, for the message)."""
    inner = _settled(name)
    other = "position" if env_task == "unjam" else "unjam"

    def applies(task: str):
        why = inner(task)
        if why is None and task_spec(task).env_task != env_task:
            return f"{name} learns {learns}: {task} is a{'n' if other == 'unjam' else ''} {other} task"
        return why
    return applies


def _unjam_settled(name: str) -> Callable:
    return _settled_task(name, "unjam", "the unjamming swing")


def _make_learned(module: str, cls_name: str):
    def make(spec, env, task):
        import importlib

        mod = importlib.import_module(f"{__package__}.{module}")
        return getattr(mod, cls_name)(_decoder(env), **_kw(spec, digest=True))
    return make


def _resolve_model(task, nums, kw):
    from .model_based import fit

    res = fit(task, **kw)
    return Resolved([res["spec"]], "model-based agent (learned jump model, inverted)", {},
                    {"search": res["search"].to_dict(), "n_samples": res["n_samples"]})


def _resolve_supervised(task, nums, kw):
    from . import fits

    res = fits.fit_supervised(task, **kw)
    return Resolved([res.best], f"supervised, reads the chain (margin {res.best['margin']:+.2f}, out-of-fold R² "
                                f"{res.extra['oof_r2']:.2f})", {}, {"search": res.to_dict()})


def _resolve_probe_read(task, nums, kw):
    from .reader import PROBE, fit_reader

    res = fit_reader(task, nums[0] if nums else PROBE, **kw)
    return Resolved([res.best], f"probe and read (a probe of 2A = {1e3 * res.best['probe']:g}e-3, then a learned "
                                f"swing: margin {res.best['margin']:+.2f}, out-of-fold R² {res.extra['oof_r2']:.2f})",
                    {}, {"search": res.to_dict()})


def _resolve_adaptive(base: str, name: str, probe: str, module: str):
    """The resolver of the adaptive agent with ``base`` (``adapt_fit.BASES``); its row's label is
    ``name (a <probe> of 2A = ..., a swing read by <module>: ...)``."""
    def resolve(task, nums, kw):
        from .adapt_fit import fit_adaptive

        res = fit_adaptive(task, base=base, **{k: v for k, v in kw.items() if k != "workers"})
        b, r2 = res.best, res.extra["per_probe"][f"{res.best['probe']:g}"]["r2"]
        return Resolved([b], f"{name} ({probe} of 2A = {1e3 * b['probe']:g}e-3, a swing read by {module}: out-of-fold "
                             f"R² {r2['adapted']:.2f}, margin {b['margin']:+.2f} + {b['spread']:g} x its spread, retry "
                             f"x {b['growth']:g})",
                        {}, {"search": res.to_dict()})
    return resolve


_resolve_adapt = _resolve_adaptive("trees", "adaptive, RMA", "a learned probe", "the adaptation module")
_resolve_adapt_linear = _resolve_adaptive("linear", "adaptive, RMA, linear + trees", "a probe",
                                          "a ridge-plus-trees adaptation module")


def _resolve_land(task, nums, kw):
    from .lander_fit import fit_lander

    res = fit_lander(task, **{k: v for k, v in kw.items() if k != "workers"})
    b, r = res.best, res.extra["readers"]
    return Resolved([b], f"learned lander (a probe of 2A = {1e3 * b['probe']:g}e-3, swings read by two window readers: "
                         f"out-of-fold R² {r['first']['r2']:.2f} / {r['next']['r2']:.2f}, margins "
                         f"{b['margin_first']:+.2f} / {b['margin_next']:+.2f})", {}, {"search": res.to_dict()})


def _make_per_state(spec, env, task):
    raise ValueError("per-state is a bound: each state plays its own best fixed amplitude (evaluate makes it)")


def _resolve_per_state(task, nums, kw):
    return Resolved([{"policy": "per-state"}], "per-state best fixed (bound)")


def _make_planner(spec, env, task):
    from .planner import SimulatorPlanner

    return SimulatorPlanner(**_kw(spec)).bind(env)


def _resolve_planner(task, nums, kw):
    from . import searches

    return Resolved([{"policy": "planner", **searches.grids_of(task).planner}], "simulator planner, 1-2 swings (ceiling)")


def _make_identify(spec, env, task):
    from .sysid import IdentifyingPlanner

    return IdentifyingPlanner(two_amp_max=env.unwrapped.two_amp_max, **_kw(spec)).bind(env)


def _resolve_identify(task, nums, kw):
    from . import searches
    from .sysid import PROBE, ROBUST

    p = {"policy": "identify", **searches.grids_of(task).planner, "probe": nums[0] if nums else PROBE, "robust": ROBUST}
    return Resolved([p], f"identify the context from a probe of 2A = {1e3 * p['probe']:g}e-3, then plan")


def _resolve_identify_rest(task, nums, kw):
    res = _resolve_identify(task, nums, kw)
    p = {**res.policies[0], "rest_check": True, "max_refits": 2}
    return Resolved([p], f"identify the context from a probe of 2A = {1e3 * p['probe']:g}e-3 by a fit that keeps every "
                         "observed chain at rest, then plan")


def _make_sb3(spec, env, task):
    from .sb3_policy import load_sb3_policy

    return load_sb3_policy(task=task, **_kw(spec, digest=False))


register(Kind("fixed", "the same 2A every half-cycle", _make_fixed, _resolve_fixed,
              (Arg("two_amp", "2A", 0.0, False),), exactly=True, reads="nothing", check=_check_fixed))
register(Kind("best-fixed", "the fixed 2A of the highest training success, then least heat (with a tolerance: "
              "the cheapest within tol of the highest success)", _make_fixed, _resolve_best_fixed,
              (Arg("tol", "the success tolerance", 0.0, False, 1.0),), reads="nothing"))
for _name, _summary, _label, _cls, _args, _opt, _reads, _applies, _al in (
        ("oracle", "2A = c x 2A* of the true context", "context oracle ({c:g} x 2A*)", "ContextOracle",
         (Arg("c", "c"),), {}, "the true context", None, ()),
        ("eq11", "eq. 11: the next swing 2A* + safety x distance left / slope (true parameters of a varying context)",
         "eq. 11{how} (safety {safety:g})", "Eq11Feedback", (Arg("safety", "the safety factor"),), {},
         "the true context (varying) or the known point", None, ("eq11-true",)),
        ("tension", "eq. 11 with 2A* corrected by the spring tensions (a known point)",
         "tension heuristic (gain {gain:g}, safety {safety:g})", "TensionHeuristic",
         (Arg("gain", "the gain", 0.0, False), Arg("safety", "the safety factor")), {}, "full view",
         lambda t: (f"the tension heuristic needs known physical parameters, not the varying context of {t}"
                    if task_spec(t).varies else None), ()),
        ("probe", "growing swings until the chain creeps, then 2A* estimated from the jump",
         "probing rule (first swing {milli:g}e-3, safety {safety:g}{optional})", "ProbingRule",
         (Arg("first_swing", "the first swing"), Arg("safety", "the safety factor"),
          Arg("growth", "the growth", 1.0)), {"growth": PROBE_GROWTH}, "partial view", None, ()),
        ("start-theta", "2A* estimated from theta at reset (the v0 leak)", "start-theta rule (k {k:g}, safety {safety:g})",
         "StartThetaRule", (Arg("k", "k"), Arg("safety", "the safety factor")), {}, "partial view", None, ()),
        ("ladder", "a fixed first 2A, then growth x the last swing while nothing creeps",
         "escalation ladder (first 2A {milli2:g}e-3, growth {growth:g})", "Ladder",
         (Arg("first", "the first 2A"), Arg("growth", "the growth", 1.0, False)), {}, "partial view", None, ())):
    _make, _resolve = _rule(_name, _label, _cls)
    register(Kind(_name, _summary, _make, _resolve, _args, _opt, reads=_reads, applies=_applies, aliases=_al))
register(Kind("supervised", "gradient boosting of each training state's best amplitude on the reset view",
              _make_learned("learned", "Supervised"), _resolve_supervised, reads="full view"))
register(Kind("model", "quantile models of the jump, inverted for the swing that reaches the target",
              _make_learned("learned", "ModelPolicy"), _resolve_model, row="learned", reads="full view"))
register(Kind("identify", "a probe, the context fitted by least squares on the simulator, then the simulator "
              "planner on the fit (not learned)", _make_identify, _resolve_identify,
              (Arg("probe", "the probe 2A"),), reads="full view", applies=_settled("identify")))
register(Kind("identify-rest", "identify, with a fit that must also keep every observed chain at rest (fitted again "
              "when a later state contradicts it), then the simulator planner (not learned)", _make_identify,
              _resolve_identify_rest, (Arg("probe", "the probe 2A"),), reads="full view",
              applies=_settled("identify-rest")))
register(Kind("probe-read", "a probe, then one swing regressed on the views before and after it",
              _make_learned("probe_policies", "ProbeReader"), _resolve_probe_read, (Arg("probe", "the probe 2A"),),
              row="learned", reads="full view", applies=_full_varying("probe-read")))
register(Kind("adapt", "RMA: a probe chosen by the fit, the context estimated from the views by a learned adaptation "
              "module, a base regressor of the swing on it, a learned retry", _make_learned("adaptive", "AdaptivePolicy"),
              _resolve_adapt, row="learned", reads="full view", applies=_unjam_settled("adapt")))
register(Kind("adapt-linear", "adapt with a ridge regression plus trees on its residual as the context estimators and "
              "the base (they extrapolate beyond the training box)", _make_learned("adaptive", "AdaptivePolicy"),
              _resolve_adapt_linear, row="learned", reads="full view", applies=_unjam_settled("adapt-linear")))
register(Kind("land", "a probe, then swings read by two learned regressors of the landing window (the first "
              "swing's from the probe's response, each later one's from the view the last left)",
              _make_learned("lander", "LanderPolicy"), _resolve_land, row="learned", reads="full view",
              applies=_settled_task("land", "position", "landing windows")))
register(Kind("per-state", "each state's own best fixed amplitude (a bound: it has seen every outcome)",
              _make_per_state, _resolve_per_state, row="bound", reads="the future"))
register(Kind("planner", "plans of one or two swings searched on a copy of the env (a ceiling)", _make_planner,
              _resolve_planner, row="ceiling", reads="the simulator"))
# built from specs only (no grammar): the reader's probe-then-fixed tables, saved SB3 models
register(Kind("probe-fixed", "a probe, then a fixed 2A (the reader's labels)",
              _make_learned("probe_policies", "ProbeThenFixed")))
register(Kind("sb3", "a saved SB3 model", _make_sb3))
