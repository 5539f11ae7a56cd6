"""The paper's 30-second jump test (Sect. 5), and the one rollout loop and one definition of a flight that
every test of a policy uses: the trainer's jump test of each checkpoint, evaluate.py's commands and
bound.py's open-loop jumps.

A jump test rolls out the deterministic policy (the mean action) at T_A for 30 s, in the env the run was
trained in, started standing; its figure is the max jump height, beside the flights it landed, whether it
fell, and how much the pelvis tilted, turned and wandered (`stability`, `jumps_stably`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Container, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# pb: pybullet, imported without its banner
from ranger_env import SCRIPTED_JUMPS, TEST_START, RangerJumpEnv, pb

# ============================================================================ one rollout, one flight
MIN_FLIGHT_SECONDS = 0.06  # a flight shorter than this (3 control steps) is contact chatter, not a jump


@dataclass
class Trace:
    """One rollout of a deterministic policy, per control step (the state after step k+1)."""

    start_clearance: float  # m, foot clearance after the reset
    heights: np.ndarray  # m, jump height h
    clearance: np.ndarray  # m, lowest foot point above the ground
    airborne: np.ndarray  # bool: no body touched the ground at any physics substep of the step
    terminated: bool  # the rollout ended in a fall
    frames: dict[int, np.ndarray] = field(default_factory=dict)
    dt: float = 0.02  # s per control step
    pelvis_xy: np.ndarray | None = None  # m, horizontal position of the pelvis, from the reset on (n + 1 rows)
    pelvis_rpy: np.ndarray | None = None  # rad, roll, pitch, yaw of the pelvis, from the reset on (n + 1 rows)


def rollout(env: Any, act: Callable[[np.ndarray], np.ndarray], steps: int, seed: int,
            render_at: Container[int] = (), render_all: bool = False) -> Trace:  # fmt: skip
    """Run `act` for up to `steps` control steps (until a fall or the env's time limit). A policy
    with a reset() method (an open-loop trajectory, which keeps a clock) is reset first."""
    if hasattr(act, "reset"):
        act.reset()
    env.watch_substep_contacts = True  # flights see every physics substep, not only the 50 Hz samples
    obs, info = env.reset(seed=seed)
    start = float(info["foot_clearance"])
    heights, clearance, airborne, frames = [], [], [], {}
    poses = [_pelvis_pose(info)]
    terminated = False
    for k in range(steps):
        obs, _, terminated, truncated, info = env.step(act(obs))
        heights.append(float(info["jump_height"]))
        clearance.append(float(info["foot_clearance"]))
        airborne.append(bool(info.get("airborne_all_step", info["airborne"])))
        poses.append(_pelvis_pose(info))
        if render_all or k in render_at:
            frames[k] = env.render()
        if terminated or truncated:
            break
    pose = np.array(poses, dtype=float).reshape(len(poses), -1)
    xy, rpy = (pose[:, :2], pose[:, 2:]) if pose.shape[1] == 5 else (None, None)
    return Trace(start, np.array(heights), np.array(clearance), np.array(airborne, dtype=bool), bool(terminated),
                 frames, float(env.control_dt), xy, rpy)  # fmt: skip


def _pelvis_pose(info: dict[str, Any]) -> tuple[float, ...]:
    """(x, y, roll, pitch, yaw) of the pelvis; () for an env whose info does not say."""
    if "pelvis_position" not in info:
        return ()
    x, y, _ = info["pelvis_position"]
    return (x, y, *pb.getEulerFromQuaternion(info["pelvis_orientation"]))


# A jump in place, on the 3-D robot as on the planar one: the pelvis upright at the top of every
# flight, its heading kept, and the robot where it started.
MAX_APEX_TILT_DEG = 30.0  # pelvis roll and pitch at every flight's apex
MAX_YAW_DRIFT_DEG = 45.0  # heading, against the start, over the whole test
MAX_HORIZONTAL_DRIFT_M = 1.0  # pelvis, against the start, over the whole test
MIN_FLIGHTS = 5


def stability(trace: Trace) -> dict[str, float]:
    """How much the pelvis tilts at the apex of the flights, and how far it turns and wanders over the rollout:
    apex_tilt_deg (the largest |roll| or |pitch| at any flight's apex; 0 without a flight), yaw_drift_deg
    and horizontal_drift_m (the largest change from the reset). The yaw is the Euler yaw: past 90° of pitch or
    roll, on the floor after a fall, it flips by 180°."""
    if trace.pelvis_rpy is None:
        return {"apex_tilt_deg": math.nan, "yaw_drift_deg": math.nan, "horizontal_drift_m": math.nan}
    tilt = 0.0
    for takeoff, landing in find_flights(trace):
        apex = takeoff + int(np.argmax(trace.heights[takeoff:landing]))
        roll, pitch, _ = trace.pelvis_rpy[apex + 1]  # row 0 is the reset
        tilt = max(tilt, abs(roll), abs(pitch))
    yaw = np.unwrap(trace.pelvis_rpy[:, 2])
    return {
        "apex_tilt_deg": math.degrees(tilt),
        "yaw_drift_deg": math.degrees(float(np.abs(yaw - yaw[0]).max())),
        "horizontal_drift_m": float(np.linalg.norm(trace.pelvis_xy - trace.pelvis_xy[0], axis=1).max()),
    }


def describe_jump_test(result: dict[str, float]) -> str:
    """One line: height, flights, fall, and the pelvis' tilt and drift."""
    fell = "fell" if result["fell"] else "did not fall"
    flights = f"{result['num_jumps']} flight" + ("" if result["num_jumps"] == 1 else "s")
    line = f"max jump height {result['max_jump_height']:.3f} m, {flights}, {fell}"
    if not math.isnan(result.get("apex_tilt_deg", math.nan)):
        verdict = "a stable jump in place" if jumps_stably(result) else "not a stable jump in place"
        line += (f"; pelvis tilt at apex {result['apex_tilt_deg']:.0f} deg, yaw drift {result['yaw_drift_deg']:.0f} "
                 f"deg, horizontal drift {result['horizontal_drift_m']:.2f} m ({verdict})")  # fmt: skip
    return line


def jumps_stably(result: dict[str, float]) -> bool:
    """The jump test's verdict on a jump in place: at least MIN_FLIGHTS flights, no fall, and the
    pelvis within the tilt, yaw and horizontal drift limits above."""
    return bool(
        result["num_jumps"] >= MIN_FLIGHTS
        and not result["fell"]
        and result["apex_tilt_deg"] < MAX_APEX_TILT_DEG
        and result["yaw_drift_deg"] < MAX_YAW_DRIFT_DEG
        and result["horizontal_drift_m"] < MAX_HORIZONTAL_DRIFT_M
    )


def find_flights(trace: Trace, min_seconds: float = MIN_FLIGHT_SECONDS) -> list[tuple[int, int]]:
    """The jumps of a rollout, as (take-off, landing) step indices; landing is the first grounded step.

    A flight is a stretch of steps with no ground contact at any substep, at least `min_seconds`
    long, that ends in a landing: not in a fall, and not still in the air when the rollout ends.
    """
    flags = np.concatenate([[0], trace.airborne.astype(int), [0]])
    edges = np.diff(flags)
    pairs = zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist())
    n = len(trace.airborne)
    landed = [(a, b) for a, b in pairs if b < n and not (trace.terminated and b == n - 1)]
    return [(a, b) for a, b in landed if (b - a) * trace.dt >= min_seconds - 1e-9]


# ============================================================================ the jump test (Sect. 5)
def standing_start(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The options of `env_kwargs` that a jump test undoes (TEST_START), set as it wants them (standing)."""
    return {k: v for k, v in TEST_START.items() if k in env_kwargs}


def rises(test: dict[str, float]) -> bool:
    """A jump test that jumps: a flight, and the pelvis above its standing height (a robot that shuffles its
    feet off the ground from a crouch has flights, and rises 0 m)."""
    return test["num_jumps"] > 0 and test["max_jump_height"] > 0


def jump_test_env(legs: int, t_a: float, seconds: float, env_kwargs: dict[str, Any], render_mode: str | None = None,
                  make_env=RangerJumpEnv, start_yaw: float = 0.0, overrides: dict[str, Any] | None = None) -> Any:
    """The env of a jump test: the run's settings (`env_kwargs`) at T_A, started standing (facing d, or with
    `start_yaw` > 0 turned by U(-start_yaw, start_yaw) degrees), without randomised dynamics, noise or pushes
    (`TEST_START`), `seconds` long; then `overrides`, the test's own changes (another solve, sensor noise)."""
    turned = {"reset_yaw": start_yaw} if start_yaw > 0 else {}
    start = {**standing_start(env_kwargs), **turned, "max_episode_seconds": seconds}
    settings = {**env_kwargs, **start, **(overrides or {})}
    return make_env(legs=legs, torque_limit=t_a, render_mode=render_mode, **settings)


def jump_test(act, legs: int, t_a: float, seconds: float, env_kwargs: dict[str, Any], seed: int = 0,
              render_mode: str | None = None, frames: list | None = None,
              make_env=RangerJumpEnv, start_yaw: float = 0.0,
              overrides: dict[str, Any] | None = None) -> dict[str, float]:  # fmt: skip
    """Roll out the mean action for `seconds` at T_A; the paper's figure is max_jump_height.

    num_jumps counts the flights of `find_flights`; airtime is every step in the air.
    first_jump_height is the apex of the first flight that rises above the start (a drop, the feet
    leaving the ground as the robot falls into its crouch, does not): a jump from standing, the
    figure to hold beside a single open-loop jump (bound.py). `frames` (a list) collects rendered
    images when given. With `start_yaw` > 0 (two legs) the robot starts turned, and start_yaw_deg says by how much.
    `overrides` (env settings) are the test's own changes to the run's env (`jump_test_env`).
    """
    env = jump_test_env(legs, t_a, seconds, env_kwargs, render_mode, make_env, start_yaw, overrides)
    trace = rollout(env, act, env.max_steps, seed, render_all=frames is not None)
    env.close()
    if frames is not None:
        frames.extend(trace.frames[k] for k in sorted(trace.frames))
    flights = find_flights(trace)
    apexes = [float(trace.heights[a:b].max()) for a, b in flights]
    return {
        "max_jump_height": max(0.0, float(trace.heights.max(initial=0.0))),
        "first_jump_height": next((h for h in apexes if h > 0), 0.0),
        "max_foot_clearance": max(trace.start_clearance, float(trace.clearance.max(initial=-math.inf))),
        "airtime": _airtime(trace),
        "num_jumps": len(flights),
        "fell": int(trace.terminated),
        **stability(trace),
        **({"start_yaw_deg": math.degrees(trace.pelvis_rpy[0][2])} if start_yaw > 0 else {}),
    }


def _airtime(trace: Trace) -> float:
    airtime = 0.0
    for airborne in trace.airborne:  # summed step by step, as the logs always have been
        if airborne:
            airtime += trace.dt
    return airtime


def open_loop_jump(legs: int, torque_limit: float, jump: str = "crouch", **env_kwargs) -> dict[str, float]:
    """Run a scripted jump (`ranger_env.SCRIPTED_JUMPS`) for 1.6 s; the highest jump_height and
    foot_clearance [m] of its first flight (up to its first landing, or a fall).

    After the first landing these open-loop jumps often tumble, and a tumble is chaotic: it says
    nothing about the accuracy of the physics, while the first flight's apex does (it is set by
    the push-off).
    """
    policy = SCRIPTED_JUMPS[jump]
    env = RangerJumpEnv(legs=legs, torque_limit=torque_limit, **env_kwargs)
    clock = {"k": 0}

    def act(_obs):
        a = policy(env, clock["k"] * env.control_dt)
        clock["k"] += 1
        return a

    trace = rollout(env, act, int(1.6 / env.control_dt), seed=0)
    env.close()
    flights = find_flights(trace)
    end = flights[0][1] + 1 if flights else len(trace.heights)
    return {"jump_height": float(trace.heights[:end].max()), "foot_clearance": float(trace.clearance[:end].max())}


def save_gif(frames: Sequence[np.ndarray], dt: float, path: Path, max_fps: float = 50.0) -> None:
    """Real-time GIF, dropping frames to stay at or below `max_fps`: browsers slow down GIFs
    with delays under 20 ms."""
    from PIL import Image

    stride = max(1, math.ceil(1.0 / (dt * max_fps) - 1e-6))
    images = [Image.fromarray(np.asarray(f)[..., :3]) for f in frames[::stride]]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 * dt * stride), loop=0)
