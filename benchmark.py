"""Speed of the environment and the trainer: prints numbers, asserts nothing.

    python benchmark.py                 # everything, a few minutes on 2 cores
    python benchmark.py --only env      # one env per robot, and where its step time goes
    python benchmark.py --only env --env-kwargs '{"solver_iterations": 5}'  # ... with other env settings
    python benchmark.py --only throughput  # training vs the ceiling of two env processes, where time goes
    python benchmark.py --only openloop # how high the scripted open-loop jump goes (not a speed)
    python benchmark.py --only convergence  # scripted jumps at the defaults vs a 4 kHz, 100-iteration solve

The robot is kept standing or jumping (the scripted crouch-and-extend jump of ranger_env.py),
never lying on the ground, which would be cheaper to simulate and flatter the numbers.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import multiprocessing as mp
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import tyro

import ppo_jump
from jumptest import open_loop_jump
from ranger_env import SCRIPTED_JUMPS, STANDING_POSE_DEG, RangerJumpEnv, scripted_jump
from runfolder import git_commit


@dataclass
class Args:
    only: Literal["all", "env", "throughput", "openloop", "convergence"] = "all"
    """which part to measure"""
    seconds: float = 5.0
    """seconds per measurement of one env, and of the ceiling"""
    rounds: int = 3
    """throughput: alternating rounds of ceiling and training (medians are reported)"""
    iterations: int = 9
    """throughput: PPO iterations of each training round (the first, with the start-up, is not counted)"""
    env_kwargs: str = "{}"
    """env: JSON object of RangerJumpEnv settings to measure instead of the defaults, e.g. the round-1 solve
    '{"physics_hz": 500, "rotor_inertia": [0, 0, 0, 0]}' or '{"solver_iterations": 5}'"""


def scripted_actions(env: RangerJumpEnv, mode: str, k: int) -> np.ndarray:
    """Standing: hold the standing pose; jumping: the scripted jump, one every 1.6 s."""
    if mode == "standing":
        return env.action_for(STANDING_POSE_DEG, 1.0)
    return scripted_jump(env, (k % 80) * env.control_dt)


def bench_env(legs: int, mode: str, seconds: float, env_kwargs: dict | None = None) -> dict[str, float]:
    env = RangerJumpEnv(legs=legs, torque_limit=100.0, **(env_kwargs or {}))
    env.reset(seed=0)
    steps, falls, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, term, trunc, _ = env.step(scripted_actions(env, mode, steps))
        steps += 1
        if term or trunc or (mode == "jumping" and steps % 80 == 0):
            falls += bool(term)
            env.reset()
    sps = steps / (time.perf_counter() - start)
    return {"sps": sps, "falls": falls, **breakdown(env, mode, seconds / 2)}


def breakdown(env: RangerJumpEnv, mode: str, seconds: float) -> dict[str, float]:
    """Where a step's time goes: the same rollout again with timers around the env's parts [us/step]."""
    spent: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*a, **kw):
            t = time.perf_counter()
            out = fn(*a, **kw)
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
            return out

        return wrapper

    env._step_sim = timed("stepSimulation", env._step_sim)
    env._joint_states = timed("getJointStates", env._joint_states)
    env._motor = timed("setJointMotorControlArray", env._motor)
    env._pd_substeps = timed("substep loop (eq. 8), all", env._pd_substeps)
    env._observe = timed("observation + info (eq. 2)", env._observe)
    env.reset(seed=0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, term, trunc, _ = env.step(scripted_actions(env, mode, steps))
        steps += 1
        if term or trunc or (mode == "jumping" and steps % 80 == 0):
            env.reset()
    total = time.perf_counter() - start
    env.close()
    loop = spent.pop("substep loop (eq. 8), all")
    inner = spent["stepSimulation"] + spent["getJointStates"] + spent["setJointMotorControlArray"]
    spent["PD arithmetic in Python"] = loop - inner
    spent["action mapping, reward, reset, rest"] = total - loop - spent["observation + info (eq. 2)"]
    return {k: v / steps * 1e6 for k, v in spent.items()}


def _ceiling_process(legs: int, seeds: list[int], seconds: float, barrier, results) -> None:
    """One of the ceiling's two processes: its envs stepped by the untrained policy, nothing else."""
    torch.set_num_threads(1)
    envs = [RangerJumpEnv(legs=legs, torque_limit=100.0) for _ in seeds]
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds)])
    torch.manual_seed(0)
    agent = ppo_jump.Agent(obs.shape[1], envs[0].action_space.shape[0], init_log_std=ppo_jump.Args.init_log_std)
    actor, std = agent.rollout_actor(), agent.actor_logstd.detach().exp().numpy()[0]
    rng = np.random.default_rng(seeds[0])
    barrier.wait()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions = actor(obs)[1] + std * rng.standard_normal((len(envs), std.shape[0]), dtype=np.float32)
        for i, (env, a) in enumerate(zip(envs, actions)):
            o, _, term, trunc, _ = env.step(a)
            obs[i] = env.reset()[0] if term or trunc else o
        steps += len(envs)
    results.put(steps / (time.perf_counter() - start))


def bench_ceiling(legs: int, num_envs: int, seconds: float) -> float:
    """The ceiling: two independent processes, each stepping half of the envs with the untrained
    policy (the trainer's first actions), no trainer and no communication. Total steps/s."""
    ctx = mp.get_context("fork")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    halves = np.array_split(np.arange(num_envs), 2)
    procs = [ctx.Process(target=_ceiling_process, args=(legs, h.tolist(), seconds, barrier, results)) for h in halves]
    for p in procs:
        p.start()
    total = sum(results.get() for _ in procs)
    for p in procs:
        p.join()
    return total


class NoPhysicsEnv:
    """An env that does no work: stepping it through VecEnv measures the transport alone."""

    def __init__(self, legs: int = 1, torque_limit: float = 100.0, **_) -> None:
        probe = RangerJumpEnv(legs=legs)
        self.observation_space, self.action_space = probe.observation_space, probe.action_space
        probe.close()
        self.torque_limit, self.obs = torque_limit, np.zeros(self.observation_space.shape, np.float32)

    def reset(self, seed=None):
        return self.obs, {}

    def step(self, action):
        return self.obs, 0.0, False, False, {"jump_height": 0.0}

    def set_torque_limit(self, t: float) -> None:
        self.torque_limit = t

    def close(self) -> None:
        pass


def bench_transport(legs: int, seconds: float = 2.0) -> float:
    """Microseconds per group step spent on the way (pipe message and shared memory, both ways), with
    envs that do no work: the trainer's groups of the default setup, two workers."""
    args = ppo_jump.Args(legs=legs)
    envs = ppo_jump.VecEnv(args.num_envs, args.env_groups, 2, legs, 100.0, {}, 0, make_env=NoPhysicsEnv)
    envs.reset()
    for g in range(envs.num_groups):
        envs.step_async(g)
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        g, _ = envs.wait_any()
        envs.step_async(g)
        count += 1
    elapsed = time.perf_counter() - start
    for _ in range(envs.num_groups):
        envs.wait_any()
    envs.close()
    return elapsed / count * 1e6 * 2  # two workers answer at once: each group step takes twice the interval


def bench_train(legs: int, iterations: int, cpus: int) -> dict:
    """End-to-end training at the defaults; steps/s over all but the first iteration (worker start-up),
    the rollout-only steps/s of train.csv, and the trainer's timers."""
    timers: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        args = ppo_jump.Args(legs=legs, t_a=100.0, total_timesteps=iterations * ppo_jump.Args.num_envs * 256,
                             save_every=10**9, eval_seconds=0.1, results_dir=tmp, tensorboard=False,
                             cpus=cpus)  # fmt: skip
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            run_dir = ppo_jump.train(args, timers=timers)
        with open(run_dir / "train.csv") as f:
            rows = list(csv.DictReader(f))
    walls = [float(r["wall_time"]) for r in rows]
    steps = int(rows[-1]["global_step"]) - int(rows[0]["global_step"])
    return {
        "train_sps": steps / (walls[-1] - walls[0]),
        "rollout_sps": float(np.median([float(r["rollout_sps"]) for r in rows[1:]])),
        "timers": timers,
        "steps": int(rows[-1]["global_step"]),
        "setup": (args.num_workers, args.env_groups, args.update_threads),
    }


def throughput(legs: int, rounds: int, seconds: float, iterations: int) -> None:
    num_envs = ppo_jump.Args.num_envs
    ceilings, trains, rollouts, last = [], [], [], None
    for _ in range(rounds):  # alternate, so that a slow minute of the machine hits both
        ceilings.append(bench_ceiling(legs, num_envs, seconds))
        last = bench_train(legs, iterations, cpus=2)
        trains.append(last["train_sps"])
        rollouts.append(last["rollout_sps"])
    ceiling, train, rollout = (float(np.median(x)) for x in (ceilings, trains, rollouts))
    train_ratio = [t / c for t, c in zip(trains, ceilings)]  # each round against its own ceiling
    rollout_ratio = [r / c for r, c in zip(rollouts, ceilings)]
    workers, groups, threads = last["setup"]
    print(f"{legs} leg(s): ceiling {ceiling:7,.0f} steps/s (2 processes x {num_envs // 2} envs); "
          f"rollout only {rollout:7,.0f}; training end to end {train:7,.0f}")  # fmt: skip
    print(f"    against the ceiling of the same round: rollout only {np.median(rollout_ratio):.0%} "
          f"({', '.join(f'{x:.0%}' for x in rollout_ratio)}), training end to end {np.median(train_ratio):.0%} "
          f"({', '.join(f'{x:.0%}' for x in train_ratio)})")  # fmt: skip
    print(f"    {rounds} alternating rounds (medians above); ceilings {', '.join(f'{x:,.0f}' for x in ceilings)}; "
          f"training {', '.join(f'{x:,.0f}' for x in trains)}")  # fmt: skip
    print(f"    setup: {num_envs} envs in {groups} groups, {workers} env workers, {threads} update thread(s)")
    t, steps = last["timers"], last["steps"]
    per_step = lambda s: s / steps * 1e6  # noqa: E731 - microseconds per env step
    busy = t.pop("env stepping")
    rollout_s = t["trainer, rollout"]
    print(f"    where the time goes (last round, {steps:,} steps; us per env step of the whole run):")
    print(f"      env stepping, in each worker: {', '.join(f'{per_step(x) * len(busy):.0f}' for x in busy)} us "
          f"per env step it takes; busy {', '.join(f'{x / rollout_s:.0%}' for x in busy)} of the rollout")  # fmt: skip
    for name in ppo_jump.TIMED_PHASES:
        print(f"      trainer: {name:24s} {per_step(t[name]):7.1f} us")
    after_rollout = ("values and log-probs", "rewards and GAE", "PPO update", "logs and checkpoints")
    iteration = t["trainer, rollout"] + sum(t[name] for name in after_rollout)  # the rollout includes the rest
    print(f"      the PPO update is {t['PPO update'] / iteration:.0%} of the trainer's time; while it runs the "
          "env workers wait (the next rollout needs the updated policy)")  # fmt: skip
    transport = bench_transport(legs)
    print(f"      transport alone (no-physics envs): {transport:.0f} us per group step, "
          f"{transport / (num_envs / groups):.1f} us per env step")  # fmt: skip


OLD = {"physics_hz": 500, "rotor_inertia": (0.0, 0.0, 0.0, 0.0), "kd": (5.0, 5.0, 5.0, 0.5)}
REFERENCE = {"physics_hz": 4000, "solver_iterations": 100}


def convergence_row(legs: int, limit: float, jump: str, extra: dict) -> str:
    base = RangerJumpEnv(legs=legs, **extra).config
    solves = {
        "at these settings": {},
        "2x rate": {"physics_hz": 2 * base["physics_hz"]},
        "5x iterations": {"solver_iterations": 5 * base["solver_iterations"]},
    }
    ref = open_loop_jump(legs, limit, jump, **{**extra, **REFERENCE})
    cells = [f"reference {ref['jump_height']:.3f} / {ref['foot_clearance']:.3f}"]
    for name, solve in solves.items():
        r = open_loop_jump(legs, limit, jump, **{**extra, **solve})
        dh, dc = (100 * (r[k] / ref[k] - 1) for k in ("jump_height", "foot_clearance"))
        cells.append(f"{name} {dh:+5.1f} % / {dc:+5.1f} %")
    return " | ".join(cells)


def check(args: Args) -> str | None:
    """What is wrong with the flags (None: nothing)."""
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        return f"--seconds must be a finite number > 0, got {args.seconds}"
    if args.rounds < 1:
        return f"--rounds must be >= 1, got {args.rounds}"
    if args.iterations < 2:
        return f"--iterations must be >= 2 (the first, with the start-up, is not counted), got {args.iterations}"
    try:
        kwargs = json.loads(args.env_kwargs)
        if not isinstance(kwargs, dict):
            raise ValueError("not an object")
        for legs in (1, 2):
            RangerJumpEnv(legs=legs, torque_limit=100.0, **kwargs).close()
    except (ValueError, TypeError) as e:
        return f"--env-kwargs must be a JSON object of RangerJumpEnv settings, got {args.env_kwargs!r} ({e})"
    return None


def main() -> None:
    args = tyro.cli(Args, description=__doc__)
    problem = check(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)
    torch.set_num_threads(1)
    env_kwargs = json.loads(args.env_kwargs)
    print(f"machine: {os.cpu_count()} cpus; torch threads 1; pybullet DIRECT; defaults of RangerJumpEnv")
    if args.only in ("all", "env"):
        changed = f", with {json.dumps(env_kwargs)}" if env_kwargs else ""
        print(f"\n== one env, one process{changed} (target: >= 2,000 steps/s for one leg) ==")
        for legs in (1, 2):
            for mode in ("standing", "jumping"):
                r = bench_env(legs, mode, args.seconds, env_kwargs)
                print(f"{legs} leg(s), {mode:8s}: {r['sps']:7,.0f} env steps/s  ({r['falls']} falls)")
                for k, v in r.items():
                    if k not in ("sps", "falls"):
                        print(f"    {k:38s} {v:6.1f} us per env step (with timers on)")
    if args.only in ("all", "openloop"):
        print("\n== scripted open-loop jump (ranger_env.scripted_jump): apex of h [m] ==")
        for legs in (1, 2):
            for w0 in (None, 30.0):
                motor = "ideal torque source" if w0 is None else f"motor line, no-load speed {w0:g} rad/s"
                apex = {t: open_loop_jump(legs, t, motor_no_load_speed=w0)["jump_height"] for t in (50.0, 100.0, 150.0)}
                heights = ", ".join(f"{t:g} N·m {h:.2f} m" for t, h in apex.items())
                print(f"{legs} leg(s), {motor}: {heights}")
    if args.only in ("all", "convergence"):
        print("\n== convergence: first-flight max jump height / max foot clearance [m] of the scripted jumps ==")
        print("(columns: the solve; % = difference from the 4 kHz, 100-iteration reference)")
        old_title = "500 Hz, no rotor inertia, APD kd 0.5 (the round-1 solve; today's motor and friction)"
        for title, extra in (("defaults", {}), (old_title, OLD)):
            print(f"-- {title}")
            for jump in SCRIPTED_JUMPS:
                for legs, limit in ((1, 50.0), (1, 100.0), (1, 150.0), (2, 100.0)):
                    print(f"{jump:6s} {legs} leg(s) {limit:3.0f} N·m: " + convergence_row(legs, limit, jump, extra))
    if args.only in ("all", "throughput"):
        print(f"\n== training throughput against the ceiling (git {git_commit()[:12]}, "
              f"{time.strftime('%Y-%m-%d')}) ==")  # fmt: skip
        print("(targets: training end to end >= 85 % of the ceiling for one leg, >= 80 % for two legs)")
        for legs in (1, 2):
            throughput(legs, args.rounds, args.seconds, args.iterations)


if __name__ == "__main__":
    main()
