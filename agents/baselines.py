"""The baselines' names in one namespace, for scripts and tests: every name is defined in the
module that holds its concern, and re-exported here (no code of its own).

* ``rules``: the hand-made policies (fixed amplitude, context oracle, eq. 11, the tension
  heuristic, the probing and start-theta rules, the escalation ladder); importable without torch;
* ``learned``: the supervised and model-based policies;
* ``planner``: the simulator planner (a ceiling); ``policy``: the policy interface and the
  observation decoder;
* ``registry``: ``make_policy`` (a JSON-able spec -> a policy);
* ``rollouts``: rollouts on bank entries and the per-state cache of their results;
* ``searches``: the grids and searches that tune the baselines, and the per-state bound;
* ``fits``: the supervised baseline's regressor and margin.
"""

from __future__ import annotations

from slider_env.benchmark.rollout import ACTION_NOISE, TRACES  # noqa: F401

from .fits import fit_supervised, fit_with_margin, gbm  # noqa: F401
from .learned import ModelPolicy, Supervised  # noqa: F401
from .planner import SimulatorPlanner  # noqa: F401
from .policy import BaselinePolicy, ObservationDecoder, file_digest, one_thread  # noqa: F401
from .registry import make_policy  # noqa: F401
from .rollouts import (CHUNK, JOBS, Episode, agent_workers, banks_of, cache_dir, cache_key,  # noqa: F401
                       rollout, run_bank, start_observations, state_results)
from .rules import (ONSET_JUMP, PROBE_GROWTH, ContextOracle, Eq11Feedback, FixedAmplitude, Ladder,  # noqa: F401
                    ProbingRule, StartThetaRule, TensionHeuristic, dead_swing, reference_dead_swing)
from .searches import (GRIDS, Search, SearchGrids, _steps, amplitude_table, bank_physics, best_fixed,  # noqa: F401
                       grids_of, per_state_bound, per_state_choice, rule_specs, select_best, train_C, train_indices,
                       tune_oracle, tune_rule)
