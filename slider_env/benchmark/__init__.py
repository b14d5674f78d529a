"""The v1 benchmark (and every registered id) as a public protocol: score any agent in one call.

* ``protocol``: the evaluation sets of each id, in order, and the fingerprint of its physics
  and banks;
* ``policy``: the policy contract (a batch of observations -> a batch of actions, told where
  episodes start) and ``as_policy``, which brings a callable, a torch module or anything with
  SB3's ``predict`` to it; ``policies``: the project's policy base class and the two policies
  that define the normalised score (fixed amplitude, context oracle);
* ``rollout``: the one rollout loop (the native vector env, or a ``gym.make`` env as a batch of
  one), with the replicas' action perturbations;
* ``stats``: bootstrap CIs, paired differences, the normalised score, IQM and probability of
  improvement over seeds; ``report``: the tables' markdown;
* ``reference``: the shipped per-state outcomes of every committed row of the tables;
* ``score``: ``score(policy, env_id)`` -> ``Result``.

Importable with the base install (numpy, numba, scipy, gymnasium): no SB3 or torch.
"""

from .policy import PolicyError, as_policy
from .protocol import PROTOCOL_VERSION, SETS, fingerprint, sets_of
from .reference import ReferenceError, reference_row, reference_rows
from .score import Result, score
from .stats import iqm, probability_of_improvement


def best_fixed_policy(env_id: str):
    """The shipped best-fixed row's policy (its 2A every half-cycle)."""
    from ..envs.registration import ENV_IDS
    from .policies import FixedAmplitude

    p = reference_row(env_id, "best-fixed").policies[0]
    return FixedAmplitude(p["two_amp"], ENV_IDS[env_id].get("two_amp_max", 0.02))


def oracle_policy(env_id: str):
    """The shipped context oracle's policy (c x 2A* of the true context); it reads the context
    features: score it with ``env_kwargs={"context_obs": True}``."""
    from ..envs.slider_chain import make_components
    from ..envs.observations import ObservationDecoder
    from .policies import ContextOracle
    from .protocol import env_kwargs_of

    r = reference_row(env_id, "oracle")
    c = make_components(**{**env_kwargs_of(env_id), **r.env_kwargs})
    return ContextOracle(ObservationDecoder(c.observer, c.space, c.params, c.action.two_amp_max), r.policies[0]["c"])


__all__ = ["score", "Result", "as_policy", "PolicyError", "SETS", "PROTOCOL_VERSION", "sets_of", "fingerprint",
           "reference_rows", "reference_row", "ReferenceError", "iqm", "probability_of_improvement",
           "best_fixed_policy", "oracle_policy"]
