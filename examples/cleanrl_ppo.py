"""A CleanRL-style single-file PPO in pure torch (no SB3) on the native vector env, then scored.

    NUMBA_NUM_THREADS=2 python examples/cleanrl_ppo.py [--total-timesteps 20000]

Readable top to bottom, after CleanRL's ``ppo_continuous_action.py``: a Gaussian policy whose
mean is a tanh network (the action space is [-1, 1]; samples are clipped, the env clips
nothing), generalised advantage estimation, the clipped surrogate objective. The trained mean
network is a plain ``torch.nn.Module``: ``slider_env.benchmark.score`` takes it as it is.
20 000 steps take a few minutes on 2 cores; the smoke test runs a few hundred.
"""

import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

import slider_env  # noqa: F401  (registers the ids)
from slider_env.benchmark import score


@dataclass
class Args:
    env_id: str = "SliderChainRandom-v1"
    """the registered id (the benchmark: hidden context, settled starts)"""
    seed: int = 1
    """seed of torch, of the action noise and of the env's start draws (train bank)"""
    total_timesteps: int = 20_000
    """half-cycles of training over all envs"""
    num_envs: int = 16
    """chains stepped together by the native vector env"""
    num_steps: int = 32
    """steps per env per rollout"""
    learning_rate: float = 3e-4
    """Adam's step size"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE's lambda"""
    update_epochs: int = 4
    """passes over each rollout"""
    num_minibatches: int = 4
    """minibatches per pass"""
    clip_coef: float = 0.2
    """the surrogate's clipping"""
    ent_coef: float = 0.0
    """entropy bonus"""
    vf_coef: float = 0.5
    """value loss weight"""
    max_grad_norm: float = 0.5
    """gradient clipping"""
    n_states: int | None = None
    """held-out entries of the final score (None: the protocol's 384, and every extrapolation entry)"""


def layer(i, o, std=np.sqrt(2)):
    lin = nn.Linear(i, o)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.constant_(lin.bias, 0.0)
    return lin


class Agent(nn.Module):
    def __init__(self, obs_dim: int):
        super().__init__()
        self.critic = nn.Sequential(layer(obs_dim, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, 1, 1.0))
        self.actor_mean = nn.Sequential(layer(obs_dim, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, 1, 0.01),
                                        nn.Tanh())
        self.actor_logstd = nn.Parameter(torch.full((1, 1), -1.0))

    def value(self, x):
        return self.critic(x)

    def act(self, x, action=None):
        mean = self.actor_mean(x)
        dist = torch.distributions.Normal(mean, self.actor_logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), self.critic(x)


def main(args: Args) -> None:
    torch.manual_seed(args.seed)
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs)  # the native vector env (NEXT_STEP autoreset)
    obs_dim = envs.single_observation_space.shape[0]
    agent = Agent(obs_dim)
    opt = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    T, E = args.num_steps, args.num_envs
    obs_b, act_b = torch.zeros((T, E, obs_dim)), torch.zeros((T, E, 1))
    logp_b, rew_b, done_b, val_b = (torch.zeros((T, E)) for _ in range(4))
    next_obs, _ = envs.reset(seed=args.seed)
    next_obs, next_done = torch.as_tensor(next_obs), torch.zeros(E)
    t0, step, returns = time.time(), 0, []
    ep_ret = np.zeros(E)
    for update in range(max(1, args.total_timesteps // (T * E))):
        for t in range(T):
            step += E
            obs_b[t], done_b[t] = next_obs, next_done
            with torch.no_grad():
                action, logp, _, value = agent.act(next_obs)
            act_b[t], logp_b[t], val_b[t] = action, logp, value.flatten()
            o, r, term, trunc, _ = envs.step(action.clamp(-1.0, 1.0).numpy())
            ep_ret += r
            for i in np.flatnonzero(term | trunc):
                returns.append(ep_ret[i])
                ep_ret[i] = 0.0
            rew_b[t] = torch.as_tensor(r, dtype=torch.float32)
            next_obs, next_done = torch.as_tensor(o), torch.as_tensor(term | trunc, dtype=torch.float32)
        with torch.no_grad():  # GAE
            next_value = agent.value(next_obs).flatten()
            adv, last = torch.zeros_like(rew_b), 0.0
            for t in reversed(range(T)):
                nonterm = 1.0 - (next_done if t == T - 1 else done_b[t + 1])
                nv = next_value if t == T - 1 else val_b[t + 1]
                delta = rew_b[t] + args.gamma * nv * nonterm - val_b[t]
                adv[t] = last = delta + args.gamma * args.gae_lambda * nonterm * last
            ret = adv + val_b
        b_obs, b_act, b_logp = obs_b.reshape(-1, obs_dim), act_b.reshape(-1, 1), logp_b.reshape(-1)
        b_adv, b_ret = adv.reshape(-1), ret.reshape(-1)
        n, mb = T * E, (T * E) // args.num_minibatches
        for _ in range(args.update_epochs):
            for idx in torch.randperm(n).split(mb):
                _, logp, ent, v = agent.act(b_obs[idx], b_act[idx])
                ratio = (logp - b_logp[idx]).exp()
                a = (b_adv[idx] - b_adv[idx].mean()) / (b_adv[idx].std() + 1e-8)
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                loss = pg + args.vf_coef * 0.5 * ((v.flatten() - b_ret[idx]) ** 2).mean() - args.ent_coef * ent.mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                opt.step()
        if returns:
            print(f"step {step}: mean episode return {np.mean(returns[-50:]):.2f} ({time.time() - t0:.0f} s)")
    envs.close()
    # the benchmark: the deterministic policy (the mean network) on the held-out and extrapolation sets
    res = score(agent.actor_mean, args.env_id, label=f"CleanRL-style PPO ({step} steps, seed {args.seed})",
                n_states=args.n_states, n_extrap=None if args.n_states is None else 0)
    print(res.table(n_boot=2000))
    n = res.normalized(n_boot=2000)
    print(f"normalised score {n['normalized']:.1f} [{n['normalized_ci'][0]:.1f}, {n['normalized_ci'][1]:.1f}]")


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f, v in Args.__dataclass_fields__.items():
        p.add_argument(f"--{f.replace('_', '-')}", type=(int if f == "n_states" else type(v.default)), default=v.default)
    main(Args(**vars(p.parse_args())))
