"""Speed of the environment and the trainer: prints numbers, asserts nothing.

    python benchmark.py                 # everything, a few minutes on 2 cores
    python benchmark.py --only env      # one env alone, a group of robots in one world, where a step's time goes
    python benchmark.py --only env --env-kwargs '{"solver_iterations": 5}'  # ... with other env settings
    python benchmark.py --only ceiling  # two env processes: groups in one world against single envs
    python benchmark.py --only throughput  # training vs the ceiling of two env processes, where time goes
    python benchmark.py --only previous --previous ../old  # training against another checkout's, alternating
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
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

import ppo_jump
from jumptest import open_loop_jump
from ranger_env import SCRIPTED_JUMPS, STANDING_POSE_DEG, RangerJumpEnv, World, scripted_jump, step_robots
from runfolder import git_commit


@dataclass
class Args:
    only: Literal["all", "env", "ceiling", "throughput", "previous", "openloop", "convergence"] = "all"
    """which part to measure ("previous" needs --previous; "all" runs it when --previous is given)"""
    seconds: float = 5.0
    """seconds per measurement of one env, and of the ceiling"""
    rounds: int = 3
    """ceiling, throughput, previous: alternating rounds (medians are reported)"""
    iterations: int = 9
    """throughput, previous: PPO iterations of each training round (the first, with the start-up, is not counted)"""
    env_kwargs: str = "{}"
    """env, ceiling: JSON object of RangerJumpEnv settings to measure instead of the defaults, e.g. the round-1
    solve '{"physics_hz": 500, "rotor_inertia": [0, 0, 0, 0]}' or '{"solver_iterations": 5}'"""
    previous: str | None = None
    """previous: another checkout of this project (e.g. `git worktree add ../old COMMIT`), whose trainer is
    timed against this one's, the same command in turns"""


def scripted_actions(env: RangerJumpEnv, mode: str, k: int) -> np.ndarray:
    """Standing: hold the standing pose; jumping: the scripted jump, one every 1.6 s."""
    if mode == "standing":
        return env.action_for(STANDING_POSE_DEG, 1.0)
    return scripted_jump(env, (k % 80) * env.control_dt)


def bench_env(legs: int, mode: str, seconds: float, env_kwargs: dict | None = None, robots: int = 1) -> dict:
    """Env steps/s of one env alone (robots 1) or of a group of robots in one World (ranger_env.step_robots),
    and where a step's time goes."""
    envs = make_group(legs, robots, True, env_kwargs or {})
    for i, env in enumerate(envs):
        env.reset(seed=i)
    steps, falls, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        falls += step_scripted(envs, mode, steps)
        steps += 1
    sps = steps * len(envs) / (time.perf_counter() - start)
    return {"sps": sps, "falls": falls, **breakdown(envs, mode, seconds / 2)}


def make_group(legs: int, robots: int, one_world: bool, env_kwargs: dict, spacing: float = 0.0) -> list[RangerJumpEnv]:
    """`robots` envs, as robots of one World (one_world; on one spot, or `spacing` m apart) or each in a world
    of its own."""
    if not one_world:
        return [RangerJumpEnv(legs=legs, torque_limit=100.0, **env_kwargs) for _ in range(robots)]
    world = World.for_settings(env_kwargs, spacing)
    return [RangerJumpEnv(legs=legs, torque_limit=100.0, world=world, **env_kwargs) for _ in range(robots)]


def step_group(envs: list[RangerJumpEnv], actions) -> list[tuple]:
    """Robots of one World together (ranger_env.step_robots), envs of their own worlds one after another."""
    if len(envs) > 1 and envs[0]._world is not envs[1]._world:
        return [env.step(a) for env, a in zip(envs, actions)]
    return step_robots(envs, actions)


def step_scripted(envs: list[RangerJumpEnv], mode: str, k: int) -> int:
    """Step the robots (each a quarter jump period after the last) and reset the ended; returns the falls."""
    actions = [scripted_actions(env, mode, k + 20 * i) for i, env in enumerate(envs)]
    falls = 0
    for i, (env, (_, _, term, trunc, _)) in enumerate(zip(envs, step_group(envs, actions))):
        if term or trunc or (mode == "jumping" and (k + 20 * i) % 80 == 79):
            falls += bool(term)
            env.reset()
    return falls


def breakdown(envs: list[RangerJumpEnv], mode: str, seconds: float) -> dict[str, float]:
    """Where a step's time goes: the same rollout again with timers around the env's parts [us per env step]."""
    spent: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*a, **kw):
            t = time.perf_counter()
            out = fn(*a, **kw)
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
            return out

        return wrapper

    envs[0]._world.step = timed("stepSimulation", envs[0]._world.step)
    for env in envs:
        env._joint_states = timed("getJointStates", env._joint_states)
        env._motor = timed("setJointMotorControlArray", env._motor)
        env._observe = timed("observation + info (eq. 2)", env._observe)
        env._begin_step = timed("action mapping (eq. 7)", env._begin_step)
        env._end_step = timed("end of step", env._end_step)
    for i, env in enumerate(envs):
        env.reset(seed=i)
    steps, stepping, start = 0, 0.0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        t = time.perf_counter()
        step_scripted(envs, mode, steps)
        stepping += time.perf_counter() - t
        steps += 1
    total = time.perf_counter() - start
    for env in envs:
        env.close()
    envs[0]._world.close()
    end = spent.pop("end of step")
    loop = stepping - spent["action mapping (eq. 7)"] - end  # step_robots' substep loop, resets aside
    inner = spent["stepSimulation"] + spent["getJointStates"] + spent["setJointMotorControlArray"]
    spent["PD law (eq. 8) and substep loop"] = loop - inner
    spent["reward, fall check, resets, rest"] = total - loop - spent["action mapping (eq. 7)"] \
        - spent["observation + info (eq. 2)"]  # fmt: skip
    return {k: v / (steps * len(envs)) * 1e6 for k, v in spent.items()}


def _ceiling_process(legs: int, seeds: list[int], groups: int, one_world: bool, spacing: float, env_kwargs: dict,
                     seconds: float, barrier, results) -> None:  # fmt: skip
    """One of the ceiling's two processes: its envs, in `groups` groups as a worker holds them, stepped by the
    untrained policy, nothing else."""
    torch.set_num_threads(1)
    parts = [p.tolist() for p in np.array_split(np.arange(len(seeds)), groups)]
    envs = [make_group(legs, len(p), one_world, env_kwargs, spacing) for p in parts]
    flat = [env for group in envs for env in group]
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(flat, seeds)])
    torch.manual_seed(0)
    agent = ppo_jump.Agent(obs.shape[1], flat[0].action_space.shape[0], init_log_std=ppo_jump.Args.init_log_std)
    actor, std = agent.rollout_actor(), agent.actor_logstd.detach().exp().numpy()[0]
    rng = np.random.default_rng(seeds[0])
    barrier.wait()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions = actor(obs)[1] + std * rng.standard_normal((len(flat), std.shape[0]), dtype=np.float32)
        for group, rows in zip(envs, parts):
            for i, env, (o, _, term, trunc, _) in zip(rows, group, step_group(group, actions[rows])):
                obs[i] = o
                if term or trunc:
                    obs[i] = env.reset()[0]
        steps += len(flat)
    results.put(steps / (time.perf_counter() - start))


def bench_ceiling(legs: int, num_envs: int, seconds: float, one_world: bool = False, env_kwargs: dict | None = None,
                  groups: int = ppo_jump.Args.env_groups, spacing: float = 0.0) -> float:  # fmt: skip
    """The ceiling: two independent processes, each stepping half of the envs with the untrained policy (the
    trainer's first actions), no trainer and no communication; each process's envs in groups of
    num_envs / groups as the trainer's workers hold them, robots of one World each (one_world) or each env in
    a world of its own (the trainer's default). Total steps/s."""
    ctx = mp.get_context("fork")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    halves = np.array_split(np.arange(num_envs), 2)
    procs = [ctx.Process(target=_ceiling_process, args=(legs, h.tolist(), groups // 2, one_world, spacing,
                                                        env_kwargs or {}, seconds, barrier, results))
             for h in halves]  # fmt: skip
    for p in procs:
        p.start()
    total = sum(results.get(timeout=seconds + 120) for _ in procs)
    for p in procs:
        p.join()
    return total


def ceilings(legs: int, rounds: int, seconds: float, env_kwargs: dict) -> None:
    """The two-process ceiling with groups in one world (on one spot, as --one-world runs them, and 2 m apart),
    and with 5 solver iterations, against single envs, in alternating rounds."""
    num_envs, groups = ppo_jump.Args.num_envs, ppo_jump.Args.env_groups
    single, spot, apart, five = [], [], [], []
    for _ in range(rounds):
        single.append(bench_ceiling(legs, num_envs, seconds, False, env_kwargs))
        spot.append(bench_ceiling(legs, num_envs, seconds, True, env_kwargs))
        apart.append(bench_ceiling(legs, num_envs, seconds, True, env_kwargs, spacing=2.0))
        five.append(bench_ceiling(legs, num_envs, seconds, False, {**env_kwargs, "solver_iterations": 5}))
    print(f"{legs} leg(s): single envs (the default) {np.median(single):7,.0f} steps/s; against them:")
    for name, sps in ((f"groups of {num_envs // groups} in one world, on one spot (--one-world)", spot),
                      (f"groups of {num_envs // groups} in one world, 2 m apart", apart),
                      ("single envs, 5 solver iterations", five)):  # fmt: skip
        ratios = [g / s for g, s in zip(sps, single)]
        print(f"    {name:52s} {np.median(sps):7,.0f} steps/s, {np.median(ratios):.2f}x "
              f"(rounds {', '.join(f'{r:.2f}x' for r in ratios)})")  # fmt: skip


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


def train_sps(rows: list[dict]) -> float:
    """Steps/s of a run's train.csv over all but its first iteration (the worker start-up)."""
    walls = [float(r["wall_time"]) for r in rows]
    return (int(rows[-1]["global_step"]) - int(rows[0]["global_step"])) / (walls[-1] - walls[0])


def bench_train_cli(checkout: Path, legs: int, iterations: int) -> float:
    """End-to-end training steps/s of the trainer in `checkout`, run as a user runs it (a fresh process)."""
    steps = iterations * ppo_jump.Args.num_envs * ppo_jump.Args.num_steps
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, str(checkout / "ppo_jump.py"), "--legs", str(legs), "--t-a", "100", "--total-timesteps",
               str(steps), "--save-every", str(10**9), "--eval-seconds", "0.1", "--results-dir", tmp,
               "--no-tensorboard", "--cpus", "2", "--run-name", "bench"]  # fmt: skip
        subprocess.run(cmd, cwd=checkout, check=True, stdout=subprocess.DEVNULL)
        with open(Path(tmp) / "bench" / "train.csv") as f:
            return train_sps(list(csv.DictReader(f)))


def previous(checkout: Path, legs: int, rounds: int, iterations: int) -> None:
    """This checkout's trainer against another's, the same command in alternating rounds."""
    here, before = [], []
    for _ in range(rounds):
        before.append(bench_train_cli(checkout, legs, iterations))
        here.append(bench_train_cli(Path(__file__).resolve().parent, legs, iterations))
    ratios = [h / b for h, b in zip(here, before)]
    print(f"{legs} leg(s): this trainer {np.median(here):7,.0f} steps/s, the previous {np.median(before):7,.0f}: "
          f"{np.median(ratios):.2f}x (rounds {', '.join(f'{r:.2f}x' for r in ratios)})")  # fmt: skip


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
    return {
        "train_sps": train_sps(rows),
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


def short(commit: str) -> str:
    """A commit's first 12 characters, and whether the code differs from it."""
    return commit[:12] + ("-dirty" if commit.endswith("-dirty") else "")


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
    if args.only == "previous" and args.previous is None:
        return "--only previous needs --previous PATH, a checkout of the commit to compare with"
    if args.previous is not None and not (Path(args.previous) / "ppo_jump.py").is_file():
        return f"--previous must be a checkout of this project (a folder with ppo_jump.py), got {args.previous!r}"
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
    changed = f", with {json.dumps(env_kwargs)}" if env_kwargs else ""
    if args.only in ("all", "env"):
        group = ppo_jump.Args.num_envs // ppo_jump.Args.env_groups
        print(f"\n== one process{changed}: one env alone, and a group of {group} robots in one world (--one-world) ==")
        for legs in (1, 2):
            for mode in ("standing", "jumping"):
                for robots in (1, group):
                    r = bench_env(legs, mode, args.seconds, env_kwargs, robots)
                    what = "one env alone" if robots == 1 else f"a group of {robots}"
                    print(f"{legs} leg(s), {mode:8s}, {what:13s}: {r['sps']:7,.0f} env steps/s  ({r['falls']} falls)")
                    for k, v in r.items():
                        if k not in ("sps", "falls"):
                            print(f"    {k:38s} {v:6.1f} us per env step (with timers on)")
    if args.only in ("all", "ceiling"):
        print(f"\n== the ceiling of two env processes: groups in one world against single envs{changed} ==")
        for legs in (1, 2):
            ceilings(legs, args.rounds, args.seconds, env_kwargs)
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
        print(f"\n== training throughput against the ceiling (git {short(git_commit())}, "
              f"{time.strftime('%Y-%m-%d')}) ==")  # fmt: skip
        print("(targets: training end to end >= 85 % of the ceiling for one leg, >= 80 % for two legs)")
        for legs in (1, 2):
            throughput(legs, args.rounds, args.seconds, args.iterations)
    if args.previous is not None and args.only in ("all", "previous"):
        print(f"\n== training end to end, this checkout (git {short(git_commit())}) against {args.previous} "
              f"(git {short(git_commit(Path(args.previous)))}), {args.iterations} iterations per run ==")  # fmt: skip
        for legs in (1, 2):
            previous(Path(args.previous), legs, args.rounds, args.iterations)


if __name__ == "__main__":
    main()
