"""Speed of the environment and the trainer: prints numbers, asserts nothing.

    python benchmark.py                 # everything, about 2 minutes on 2 cores
    python benchmark.py --only env      # one env per robot, and where its step time goes
    python benchmark.py --only vec      # the trainer's vectorised envs, without and with the policy
    python benchmark.py --only train    # end-to-end training steps/s vs rollout-only steps/s
    python benchmark.py --only openloop # how high the scripted open-loop jump goes (not a speed)
    python benchmark.py --only convergence  # scripted jumps at the defaults vs a 4 kHz, 100-iteration solve

The robot is kept standing or jumping (the scripted crouch-and-extend jump of ranger_env.py),
never lying on the ground, which would be cheaper to simulate and flatter the numbers.
"""

from __future__ import annotations

import contextlib
import csv
import os
import tempfile
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import tyro

import ppo_jump
from evaluate import open_loop_jump
from ranger_env import SCRIPTED_JUMPS, STANDING_POSE_DEG, RangerJumpEnv, scripted_jump


@dataclass
class Args:
    only: Literal["all", "env", "vec", "train", "openloop", "convergence"] = "all"
    """which part to measure"""
    seconds: float = 5.0
    """seconds per measurement"""
    num_envs: int = ppo_jump.Args.num_envs
    """envs of the vectorised setup (default: the trainer's)"""
    num_workers: int = 1
    """worker processes besides the trainer process (default: the trainer's)"""


def scripted_actions(env: RangerJumpEnv, mode: str, k: int) -> np.ndarray:
    """Standing: hold the standing pose; jumping: the scripted jump, one every 1.6 s."""
    if mode == "standing":
        return env.action_for(STANDING_POSE_DEG, 1.0)
    return scripted_jump(env, (k % 80) * env.control_dt)


def bench_env(legs: int, mode: str, seconds: float) -> dict[str, float]:
    env = RangerJumpEnv(legs=legs, torque_limit=100.0)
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


def bench_vec(legs: int, num_envs: int, num_workers: int, seconds: float, with_policy: bool) -> float:
    envs = ppo_jump.VecEnv(num_envs, num_workers, legs, 100.0, {}, seed=0)
    probe = RangerJumpEnv(legs=legs)
    agent = ppo_jump.Agent(probe.observation_space.shape[0], probe.action_space.shape[0])
    obs = envs.reset()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if with_policy:
            with torch.no_grad():
                action = agent.get_action_and_value(agent.normalize(torch.as_tensor(obs)))[0].numpy()
        else:
            action = np.tile(scripted_actions(probe, "jumping", steps), (num_envs, 1))
        obs, *_ = envs.step(action)
        steps += 1
    elapsed = time.perf_counter() - start
    envs.close()
    probe.close()
    return steps * num_envs / elapsed


def bench_train(legs: int, num_envs: int, num_workers: int, iterations: int = 8) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        args = ppo_jump.Args(legs=legs, t_a=100.0, num_envs=num_envs, num_workers=num_workers,
                             total_timesteps=iterations * num_envs * 256, save_every=10**9, eval_seconds=0.1,
                             results_dir=tmp, tensorboard=False)  # fmt: skip
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            run_dir = ppo_jump.train(args)
        with open(run_dir / "train.csv") as f:
            rows = list(csv.DictReader(f))[1:]  # the first iteration includes worker start-up
    walls = [float(r["wall_time"]) for r in rows]
    steps = int(rows[-1]["global_step"]) - int(rows[0]["global_step"])
    return {
        "train_sps": steps / (walls[-1] - walls[0]),
        "rollout_sps": float(np.mean([float(r["rollout_sps"]) for r in rows])),
        "update_seconds": float(np.mean([float(r["update_seconds"]) for r in rows])),
    }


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


def main() -> None:
    args = tyro.cli(Args, description=__doc__)
    torch.set_num_threads(1)
    print(f"machine: {os.cpu_count()} cpus; torch threads 1; pybullet DIRECT; defaults of RangerJumpEnv")
    if args.only in ("all", "env"):
        print("\n== one env, one process (target: >= 2,000 steps/s for one leg) ==")
        for legs in (1, 2):
            for mode in ("standing", "jumping"):
                r = bench_env(legs, mode, args.seconds)
                print(f"{legs} leg(s), {mode:8s}: {r['sps']:7,.0f} env steps/s  ({r['falls']} falls)")
                for k, v in r.items():
                    if k not in ("sps", "falls"):
                        print(f"    {k:38s} {v:6.1f} us per env step (with timers on)")
    if args.only in ("all", "vec"):
        print(f"\n== vectorised: {args.num_envs} envs, the trainer process and N worker processes ==")
        for legs in (1, 2):
            for workers in sorted({0, 1, 2, args.num_workers}):
                scripted = bench_vec(legs, args.num_envs, workers, args.seconds, with_policy=False)
                policy = bench_vec(legs, args.num_envs, workers, args.seconds, with_policy=True)
                print(f"{legs} leg(s), N = {workers}: scripted jumping {scripted:7,.0f} steps/s; "
                      f"with the untrained policy {policy:7,.0f} steps/s")  # fmt: skip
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
    if args.only in ("all", "train"):
        print(f"\n== training end to end ({args.num_envs} envs, N = {args.num_workers}, PPO defaults) ==")
        print("(target: training steps/s >= 75 % of rollout-only steps/s)")
        for legs in (1, 2):
            r = bench_train(legs, args.num_envs, args.num_workers)
            ratio = r["train_sps"] / r["rollout_sps"]
            print(f"{legs} leg(s): training {r['train_sps']:7,.0f} steps/s; rollout only {r['rollout_sps']:7,.0f} "
                  f"steps/s; ratio {ratio:.0%}; update {r['update_seconds']:.2f} s per iteration")  # fmt: skip


if __name__ == "__main__":
    main()
