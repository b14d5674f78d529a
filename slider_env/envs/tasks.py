"""The tasks of the slider-chain environments: reward and termination, nothing else.

A task sees, per half-cycle, the centre-of-mass displacement since reset before (``x_prev``)
and after (``x_new``) the half-cycle and the half-cycle's heat-like cost ``heat`` (its
temperature swing |theta_new - theta_old|). ``evaluate`` works elementwise on NumPy arrays (the
native vector env) and on scalars (the single env) with the same operations in the same order,
so both give bit-identical rewards.

Rewards are in units of one temperature swing of ``heat_unit`` (``HEAT_UNIT`` = 0.01, about one
swing of the largest amplitudes used): the heat term of a half-cycle is -heat / heat_unit.

* ``UnjamTask`` (D = target_distance = 10, B = progress_bonus = 10)::

      r_t = -heat_t / heat_unit + B * (min(x_t, D) - min(x_{t-1}, D)) / D,
      terminated  <=>  x_t >= D.

* ``PositionTask`` (D = 20, delta = 1, B = progress_bonus = 10, S = success_bonus = 10),
  phi(x) = min(x, D - delta) / (D - delta)::

      r_t = -heat_t / heat_unit + B * (phi(x_t) - phi(x_{t-1}))
            + S * [D - delta <= x_t <= D + delta] - S * [x_t > D + delta],
      terminated  <=>  x_t >= D - delta   (landed in the window: success; beyond it: failure).

The optimality argument is in ``slider_chain.SliderChainEnv``'s docstring.
"""

from __future__ import annotations

import math

import numpy as np

#: Reward unit of heat: rewards count temperature swings in units of 0.01.
HEAT_UNIT = 0.01


#: Largest task number accepted (distances, bonuses) and the range of the heat unit: rewards
#: are heat / heat_unit (a swing's heat is < 2) and bonuses, so these keep every reward within
#: ~1e9 of zero, far from overflow (a reward must be a finite Python float).
TASK_NUMBER_MAX = 1e6
HEAT_UNIT_RANGE = (1e-6, 1e3)


def _positive(name: str, value, hi: float = TASK_NUMBER_MAX, lo: float = 0.0) -> float:
    allowed = f"{lo:g} < {name} <= {hi:g}" if lo == 0.0 else f"{lo:g} <= {name} <= {hi:g}"
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number with {allowed}, got {value!r}") from None
    if not (math.isfinite(x) and x > 0.0 and lo <= x <= hi):
        raise ValueError(f"{name} must satisfy {allowed}, got {value!r}")
    return x


def _non_negative(name: str, value, hi: float = TASK_NUMBER_MAX) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number with 0 <= {name} <= {hi:g}, got {value!r}") from None
    if not (math.isfinite(x) and 0.0 <= x <= hi):
        raise ValueError(f"{name} must satisfy 0 <= {name} <= {hi:g}, got {value!r}")
    return x


class Task:
    """Base class: a task has a name, a target distance and ``evaluate``; every task defines
    success (``info["is_success"]`` of the envs)."""

    name = "task"
    has_success = True

    def __init__(self, target_distance: float, heat_unit: float = HEAT_UNIT, progress_bonus: float = 10.0):
        self.target_distance = _positive("target_distance", target_distance)
        self.heat_unit = _positive("heat_unit", heat_unit, HEAT_UNIT_RANGE[1], HEAT_UNIT_RANGE[0])
        self.progress_bonus = _non_negative("progress_bonus", progress_bonus)

    def evaluate(self, x_prev, x_new, heat):
        """(reward, terminated, success) for half-cycles, elementwise on arrays (vector env)."""
        raise NotImplementedError

    def evaluate_one(self, x_prev: float, x_new: float, heat: float) -> tuple[float, bool, bool]:
        """The same for one half-cycle in Python floats (the single env; ~1 us instead of ~6 us).

        The same IEEE operations in the same order as ``evaluate``, so the results agree bit for
        bit (``tests/test_env.py::test_scalar_and_array_rewards_agree``)."""
        raise NotImplementedError

    def progress_affine(self) -> tuple[float, float]:
        """(c0, c1): the observation shows the progress p = (c0 + c1 x) / D (then squashed)."""
        raise NotImplementedError

    def progress_feature(self, x):
        """p = (c0 + c1 x) / D, see ``progress_affine``."""
        c0, c1 = self.progress_affine()
        return (c0 + c1 * x) / self.target_distance

    def describe(self) -> dict:
        return {k: v for k, v in vars(self).items()}


class UnjamTask(Task):
    """Creep the centre of mass by ``target_distance`` with minimal heat (see module docstring)."""

    name = "unjam"
    default_distance = 10.0

    def __init__(self, target_distance: float = 10.0, heat_unit: float = HEAT_UNIT,
                 progress_bonus: float = 10.0):
        super().__init__(target_distance, heat_unit, progress_bonus)

    def evaluate(self, x_prev, x_new, heat):
        D = self.target_distance
        reward = (-heat / self.heat_unit
                  + self.progress_bonus * (np.minimum(x_new, D) - np.minimum(x_prev, D)) / D)
        terminated = x_new >= D
        return reward, terminated, terminated

    def evaluate_one(self, x_prev, x_new, heat):
        D = self.target_distance
        reward = -heat / self.heat_unit + self.progress_bonus * (min(x_new, D) - min(x_prev, D)) / D
        terminated = x_new >= D
        return reward, terminated, terminated

    def progress_affine(self):
        """p = x / D: the displacement so far."""
        return 0.0, 1.0


class PositionTask(Task):
    """Land the centre of mass in [D - delta, D + delta] with minimal heat (see module docstring)."""

    name = "position"
    has_success = True
    default_distance = 20.0

    def __init__(self, target_distance: float = 20.0, delta: float = 1.0, heat_unit: float = HEAT_UNIT,
                 progress_bonus: float = 10.0, success_bonus: float = 10.0):
        super().__init__(target_distance, heat_unit, progress_bonus)
        self.delta = _positive("delta", delta)
        if not self.delta < self.target_distance:
            raise ValueError(f"delta must satisfy 0 < delta < target_distance (={self.target_distance!r}), "
                             f"got {delta!r}")
        self.success_bonus = _non_negative("success_bonus", success_bonus)

    def evaluate(self, x_prev, x_new, heat):
        D = self.target_distance
        d = self.delta
        near = D - d
        landed = (x_new >= near) & (x_new <= D + d)
        beyond = x_new > D + d
        reward = (-heat / self.heat_unit
                  + self.progress_bonus * (np.minimum(x_new, near) / near - np.minimum(x_prev, near) / near)
                  + self.success_bonus * landed - self.success_bonus * beyond)
        return reward, landed | beyond, landed

    def evaluate_one(self, x_prev, x_new, heat):
        D = self.target_distance
        d = self.delta
        near = D - d
        landed = near <= x_new <= D + d
        beyond = x_new > D + d
        reward = (-heat / self.heat_unit
                  + self.progress_bonus * (min(x_new, near) / near - min(x_prev, near) / near)
                  + self.success_bonus * landed - self.success_bonus * beyond)
        return reward, landed or beyond, landed

    def progress_affine(self):
        """p = (D - x) / D: the distance left to the window's centre."""
        return self.target_distance, -1.0


TASKS = {"unjam": UnjamTask, "position": PositionTask}


def make_task(task: str, target_distance=None, delta: float = 1.0, heat_unit: float = HEAT_UNIT,
              progress_bonus: float = 10.0, success_bonus: float = 10.0) -> Task:
    if not isinstance(task, str) or task not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {task!r}")
    cls = TASKS[task]
    D = cls.default_distance if target_distance is None else target_distance
    if task == "unjam":
        return UnjamTask(D, heat_unit, progress_bonus)
    return PositionTask(D, delta, heat_unit, progress_bonus, success_bonus)
