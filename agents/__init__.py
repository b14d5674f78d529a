"""Agents for the slider-chain environments: baselines, SB3 training and evaluation.

* ``agents.baselines``: hand-made controllers with the SB3 ``predict`` interface
  (``FixedAmplitude``, ``Eq11Feedback``, ``TensionHeuristic``), the best-fixed-amplitude search
  and the per-state best fixed amplitude (a bound, not a policy).
* ``agents.train``: PPO / SAC (stable-baselines3) on the native batched vector env through
  ``slider_env.sb3.SB3VecEnv`` (``slider-chain train``).
* ``agents.evaluate``: every policy on the held-out "eval" bank in fixed order, with bootstrap
  confidence intervals, a markdown table and plots (``slider-chain evaluate``).

Heavy dependencies (torch, stable-baselines3, matplotlib) are imported only where needed.
"""

from .baselines import TASK_ENV_IDS

TASKS = tuple(TASK_ENV_IDS)

__all__ = ["TASK_ENV_IDS", "TASKS"]
