"""The simulator planner: plans of one or two swings searched on a copy of the env (a ceiling,
and the planning step of ``sysid.IdentifyingPlanner``)."""

from __future__ import annotations

import copy
import math

import numpy as np

from .policy import BaselinePolicy


def _non_negative_margin(margin) -> float:
    m = float(margin)
    if not (math.isfinite(m) and m >= 0.0):
        raise ValueError(f"margin must be a finite number >= 0 (distance units), got {margin!r}")
    return m


class SimulatorPlanner(BaselinePolicy):
    """Plans of one or two swings searched on a copy of the env it acts in (a ceiling).

    ``bind(env)`` attaches it to a ``gym.make`` env, whose current observation ``predict`` then
    requires. From the env's state (``get_state``/``set_state`` on a private copy): the cheapest
    single finishing swing (unjam: x >= D; position: in the window), on dense grids of the swing
    that reaches the target (``_finish``: ``scan`` then ``fine`` amplitudes; the v0 tables' planner
    used ``scan`` 12 and ``bisect`` 12), and for first swings ``FIRST`` x that swing
    (0: a phase flip) the cheapest finishing second swing, refined between the best first swing's
    neighbours. It plays the cheapest plan while the env does exactly what the simulation said,
    else replans. Counters: ``n_sims`` (simulated half-cycles), ``n_plans``. ``margin`` (position,
    distance units, default 0) narrows the window the plans land in to D +- (delta - margin): a
    planner whose model is not exactly the env (``sysid.IdentifyingPlanner``) lands with room to
    spare instead of on the window's edge.
    """

    name = "planner"
    FIRST = (0.0, 0.2, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98)

    def __init__(self, two_amp_max: float = 0.03, scan: int = 40, fine: int = 24, bisect: int = 0,
                 margin: float = 0.0):
        super().__init__(two_amp_max)
        self.scan, self.fine, self.bisect = int(scan), int(fine), int(bisect)
        self.margin = _non_negative_margin(margin)
        self.env = self.sim = self._expect = None
        self._plan: list = []
        self.n_sims = self.n_plans = 0

    def bind(self, env) -> "SimulatorPlanner":
        u = env.unwrapped
        self.env, self.sim = env, copy.deepcopy(u)
        self.position = u.task.name == "position"
        if self.position and not self.margin < float(u.task.delta):
            raise ValueError(f"margin must satisfy 0 <= margin < delta = {u.task.delta!r}, got {self.margin!r}")
        self.two_amp_max = float(u.two_amp_max)
        self._plan, self._expect = [], None
        return self

    def step_from(self, snap, two_amp: float):
        """(state after, x, heat, terminated, success, obs) of one half-cycle of 2A from ``snap``."""
        s = self.sim
        s.set_state(snap)
        obs, _, term, _, info = s.step(s.action_for_two_amp(float(two_amp)))
        self.n_sims += 1
        x = float(info["displacement"])
        if self.position:
            t = s.task
            ok = bool(info["is_success"]) and (self.margin == 0.0 or abs(x - float(t.target_distance))
                                                <= float(t.delta) - self.margin)
        else:
            ok = bool(term)
        return s.get_state(), x, float(info["heat"]), bool(term), ok, obs

    def _finish(self, snap):
        """(the smallest swing that reaches the target or None, the cheapest single finishing swing
        (2A, heat, obs) or None): the first of ``scan`` amplitudes over (0, 2A_max] that reaches
        it, then the first of ``fine`` amplitudes between the scan point below and that one (dense
        grids: the displacement of one swing is a staircase, not monotone in the amplitude), or
        with ``bisect`` > 0 that many bisections instead (which assume it is monotone)."""
        t = self.sim.task
        target = float(t.target_distance) - (float(t.delta) - self.margin if self.position else 0.0)
        prev, hit = 0.0, None
        for a in np.linspace(0.0, self.two_amp_max, self.scan + 1)[1:]:
            r = self.step_from(snap, a)
            if r[1] >= target:
                hit = (a, r)
                break
            prev = a
        if hit is None:
            return None, None
        if self.bisect:
            (hi, rhi), lo = hit, prev
            for _ in range(self.bisect):
                mid = 0.5 * (lo + hi)
                r = self.step_from(snap, mid)
                if r[1] >= target:
                    hi, rhi = mid, r
                else:
                    lo = mid
            hit = (hi, rhi)
        else:
            for a in np.linspace(prev, hit[0], self.fine + 2)[1:-1]:
                r = self.step_from(snap, a)
                if r[1] >= target:
                    hit = (a, r)
                    break
        a, r = hit
        return a, ((a, r[2], r[5]) if r[4] else None)

    def _two(self, snap, a1: float):
        r1 = self.step_from(snap, a1)
        if r1[3]:  # the first swing ended the episode: not a two-swing plan
            return None
        _, f = self._finish(r1[0])
        return None if f is None else (r1[2] + f[1], [a1, f[0]], r1[5])

    def plan(self, snap) -> tuple[float, list, np.ndarray | None]:
        """(predicted heat, [2A ...], predicted observation after the first action)."""
        self.n_plans += 1
        reach, one = self._finish(snap)
        best = None if one is None else (one[1], [one[0]], one[2])
        scale = reach if reach is not None else self.two_amp_max
        cands = [(f, self._two(snap, f * scale)) for f in self.FIRST]
        ok = [(f, c) for f, c in cands if c is not None]
        for _, c in ok:
            if best is None or c[0] < best[0]:
                best = c
        if ok:  # refine the best first swing between its grid neighbours
            fb = min(ok, key=lambda fc: fc[1][0])[0]
            j = self.FIRST.index(fb)
            lo = self.FIRST[j - 1] if j > 0 else fb
            hi = self.FIRST[j + 1] if j + 1 < len(self.FIRST) else min(1.0, fb + 0.02)
            for f in np.linspace(lo, hi, 6)[1:-1]:
                c = self._two(snap, float(f) * scale)
                if c is not None and c[0] < best[0]:
                    best = c
        if best is None:  # nothing finishes in two swings: the largest first swing that goes on
            for f in reversed(self.FIRST):
                r = self.step_from(snap, f * scale)
                if not r[3]:
                    return (float("inf"), [f * scale], r[5])
            return (float("inf"), [self.two_amp_max], None)
        return best

    def two_amps(self, obs, state, episode_start):
        if obs.shape[0] != 1:
            raise ValueError("SimulatorPlanner acts in one bound env: obs must be a single observation")
        if self.env is None:
            raise ValueError("SimulatorPlanner is not bound to an env: call bind(env) first")
        u = self.env.unwrapped
        cur = u.observation()
        if not np.array_equal(cur, obs[0]):
            raise ValueError("SimulatorPlanner: the observation is not its bound env's current one")
        start = episode_start is None or bool(np.asarray(episode_start).reshape(-1)[0])
        if start or not self._plan or self._expect is None or not np.array_equal(self._expect, cur):
            _, plan, self._expect = self.plan(u.get_state())
            a, self._plan = plan[0], list(plan[1:])
        else:  # the env did what the simulation said: the plan's next action
            a = self._plan.pop(0)
            self._expect = None
        return np.array([a]), state

