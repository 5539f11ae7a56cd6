"""Ranger Max high-jump environment (PyBullet), after "Recovery from Injury" (Sect. 3.2, 4).

One file, one class: `RangerJumpEnv`. Registered as `RangerJump1Leg-v0` (planar, 3 joints)
and `RangerJump2Leg-v0` (3-D, 8 joints). The class docstring is the spec.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import sys
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np


def _import_pybullet_quietly():
    """pybullet prints its build time on stderr when imported; keep a user's stderr for real errors."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (e.g. captured): nothing to hide
        import pybullet

        return pybullet
    sys.stderr.flush()
    saved, devnull = os.dup(fd), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        import pybullet
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)
    return pybullet


pb = _import_pybullet_quietly()
import pybullet_data  # noqa: E402

URDF_DIR = Path(__file__).resolve().parent / "urdf"

# Names the URDFs (urdf/build_urdf.py) give to the links and joints the env uses.
SIDES = ("left", "right")
LINKS_1, JOINTS_1 = ["hip", "thigh", "shank", "foot"], ["hfe", "kfe", "apd"]
LEG_LINKS = {1: LINKS_1, 2: [f"{s}_{n}" for s in SIDES for n in LINKS_1]}
JOINTS = {1: JOINTS_1, 2: [f"{s}_{n}" for s in SIDES for n in ("haa", *JOINTS_1)]}
PLANAR_JOINTS = ["planar_x", "planar_z", "planar_pitch"]
STANDING_POSE_DEG = (10.0, -20.0, 10.0)  # HFE, KFE, APD [deg]: slightly bent knees
REWARD_TERMS = ("reward_height", "reward_angular", "reward_fall")  # eqs. (4), (5), (6); info keys


def _load_build_urdf():
    """urdf/build_urdf.py, the one table of the robot's dimensions."""
    if "build_urdf" in sys.modules:
        return sys.modules["build_urdf"]
    spec = importlib.util.spec_from_file_location("build_urdf", URDF_DIR / "build_urdf.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["build_urdf"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


_URDF = _load_build_urdf()
# the foot's collision box in the foot frame, for the foot clearance
FOOT_BOX = {"size": (_URDF.FOOT.sx, _URDF.FOOT.sy, _URDF.FOOT.sz), "centre": (_URDF.ANKLE_X, 0.0, -_URDF.FOOT.sz / 2)}


def obs_layout(legs: int, observe_spot: bool = False) -> dict[str, slice]:
    """Index ranges of each part of eq. (2) in the observation vector (and, with `observe_spot`, of the
    offset from the start spot after it)."""
    n_links = 1 + len(LEG_LINKS[legs])
    sizes = {
        "h": 1, "d": 3, "theta_d": 1, "G": n_links, "p": 3 * (n_links - 1), "p_dot": 3 * n_links,
        "Theta": 4 * n_links, "Theta_dot": 3 * n_links, "a": len(JOINTS[legs]),
    }  # fmt: skip
    if observe_spot:
        sizes["spot"] = 2 if legs == 2 else 1  # the planar robot cannot move sideways
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def mirror_maps(legs: int = 2, observe_spot: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The two-legged robot's left-right mirror image (about the pelvis' x-z plane, y -> -y) as signed
    permutations: `obs[obs_perm] * obs_sign` is the observation of the mirrored state and
    `action[act_perm] * act_sign` the mirrored action. The legs swap; positions and velocities negate
    y; orientations (quaternions, x y z w) and angular velocities negate x and z (the rotation of a
    mirrored body is mirrored); theta_d, the HAA joint (target and torque) and the sideways offset from
    the start spot (`observe_spot`) negate. Each map is its own
    inverse. The robot and its start are mirror images of themselves, so stepping the mirrored state with
    the mirrored action gives the mirrored observation (to within the contact solver's order of work)."""
    if legs != 2:
        raise ValueError(f"mirror_maps needs legs=2: the planar robot has no mirror image, got legs={legs}")
    n_leg, n_joint = len(LINKS_1), 1 + len(JOINTS_1)
    body = [0, *range(1 + n_leg, 1 + 2 * n_leg), *range(1, 1 + n_leg)]  # pelvis, then the other leg's links
    perm, sign = [], []

    def part(idx, sgn):
        perm.extend(idx)
        sign.extend(sgn)

    lay = obs_layout(2, observe_spot)
    part([lay["h"].start], [1])
    part(range(lay["d"].start, lay["d"].stop), [1, -1, 1])
    part([lay["theta_d"].start], [-1])
    part([lay["G"].start + b for b in body], [1] * len(body))
    for name, width, sgn in (("p", 3, (1, -1, 1)), ("p_dot", 3, (1, -1, 1)), ("Theta", 4, (-1, 1, -1, 1)),
                             ("Theta_dot", 3, (-1, 1, -1))):  # fmt: skip
        bodies = [b - 1 for b in body[1:]] if name == "p" else body  # p: the leg links only
        for b in bodies:
            part([lay[name].start + width * b + k for k in range(width)], sgn)
    joint = [*range(n_joint, 2 * n_joint), *range(n_joint)]
    joint_sign = [-1 if j % n_joint == 0 else 1 for j in joint]  # HAA
    part([lay["a"].start + j for j in joint], joint_sign)
    if observe_spot:
        part([lay["spot"].start, lay["spot"].start + 1], [1, -1])
    act_perm = [*joint, *(2 * n_joint + j for j in joint)]  # targets, then torque shares
    act_sign = [*joint_sign, *([1] * 2 * n_joint)]  # a share is a magnitude: it does not negate
    return np.array(perm), np.array(sign, float), np.array(act_perm), np.array(act_sign, float)


def _is_real(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _finite(x) -> bool:
    return _is_real(x) and math.isfinite(x)


def _int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _reals(n: int, ok):
    return lambda v: isinstance(v, (tuple, list)) and len(v) == n and all(_finite(x) and ok(x) for x in v)


# What each argument of RangerJumpEnv accepts: (test, what is allowed).
_ARG_RULES = {
    "legs": (lambda v: _int(v) and v in (1, 2), "1 or 2 (an int)"),
    "torque_limit": (lambda v: _finite(v) and v > 0, "a finite number > 0 [N·m]"),
    "render_mode": (lambda v: v in (None, "human", "rgb_array"), "None, 'human' or 'rgb_array'"),
    "kp": (_reals(4, lambda x: x >= 0), "4 finite gains >= 0 (HAA, HFE, KFE, APD) [N·m/rad]"),
    "kd": (_reals(4, lambda x: x >= 0), "4 finite gains >= 0 (HAA, HFE, KFE, APD) [N·m·s/rad]"),
    "physics_hz": (lambda v: _int(v) and v > 0, "an int > 0 [Hz], a multiple of control_hz"),
    "control_hz": (lambda v: _int(v) and v > 0, "an int > 0 [Hz] that divides physics_hz"),
    "max_episode_seconds": (lambda v: _finite(v) and v > 0, "a finite number > 0 [s]"),
    "k_h": (_finite, "a finite number"),
    "h_stimulus": (lambda v: v is None or _finite(v), "None (the robot's default) or a finite number [m]"),
    "h_penalty": (_finite, "a finite number [m]"),
    "v_max": (lambda v: _finite(v) and v > 0, "a finite number > 0 [m/s]"),
    "k_a": (lambda v: _finite(v) and v >= 0, "a finite number >= 0"),
    "yaw_max": (lambda v: v is None or (_finite(v) and 0 < v <= 180), "None (no gate) or a number in (0, 180] [deg]"),
    "spot_radius": (lambda v: v is None or (_finite(v) and v > 0), "None (no gate) or a finite number > 0 [m]"),
    "drift_max": (lambda v: v is None or (_finite(v) and v > 0), "None (no gate) or a finite number > 0 [m/s]"),
    "soft_gates": (lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
    "p_fall": (lambda v: v is None or (_finite(v) and v >= 0), "None (the robot's default) or a finite number >= 0"),
    "h_min": (lambda v: _finite(v) and v < 0, "a finite number < 0 [m]"),
    "h_kmin": (lambda v: _finite(v) and v >= 0, "a finite number >= 0 [m]"),
    "init_pose_deg": (_reals(3, lambda x: True), "3 finite angles (HFE, KFE, APD) [deg]"),
    "reset_noise": (lambda v: _finite(v) and v >= 0, "a finite number >= 0 [rad]"),
    "reset_yaw": (lambda v: _finite(v) and 0 <= v <= 180, "a number in [0, 180] [deg]"),
    "solver_iterations": (lambda v: _int(v) and v > 0, "an int > 0"),
    "max_joint_velocity": (lambda v: _finite(v) and v > 0, "a finite number > 0 [rad/s]"),
    "motor_no_load_speed": (lambda v: v is None or (_finite(v) and v > 0), "None or a finite number > 0 [rad/s]"),
    "rotor_inertia": (_reals(4, lambda x: x >= 0), "4 finite inertias >= 0 (HAA, HFE, KFE, APD) [kg·m²]"),
    "motor_strength": (lambda v: _finite(v) and v > 0, "a finite factor > 0"),
    "friction": (lambda v: _finite(v) and v > 0, "a finite number > 0"),
    "mass_scale": (lambda v: _finite(v) and v > 0, "a finite factor > 0"),
    "obs_noise": (lambda v: _finite(v) and v >= 0, "a finite standard deviation >= 0"),
    "push_force": (lambda v: _finite(v) and v >= 0, "a finite force >= 0 [N]"),
    "push_interval": (lambda v: _finite(v) and v > 0, "a finite number > 0 [s]"),
    "action_delay": (lambda v: _finite(v) and v >= 0, "a finite number >= 0 [s], at most one control period"),
    "randomize_dynamics": (lambda v: _finite(v) and 0 <= v < 1, "a finite fraction in [0, 1)"),
    "normalize_torque_obs": (lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
    "heading_frame": (lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
    "theta_d_clip": (lambda v: v is None or (_finite(v) and 0 < v <= 180),
                     "None (no clip) or a number in (0, 180] [deg]"),
    "observe_spot": (lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
    "render_size": (lambda v: isinstance(v, (tuple, list)) and len(v) == 2 and all(_int(x) and x > 0 for x in v),
                    "2 ints > 0 (width, height) [px]"),
}  # fmt: skip


def check_env_args(args: dict[str, Any]) -> None:
    """Raise ValueError naming the first argument of RangerJumpEnv that is not allowed, and what is."""
    for name, value in args.items():
        test, allowed = _ARG_RULES[name]
        if not test(value):
            raise ValueError(f"{name} must be {allowed}, got {value!r}")
    if args["physics_hz"] % args["control_hz"]:
        raise ValueError(
            f"physics_hz ({args['physics_hz']}) must be a positive multiple of control_hz ({args['control_hz']})"
        )
    if not delay_fits(args["action_delay"], args["control_hz"]):
        raise ValueError(f"action_delay ({args['action_delay']} s) must be at most one control period "
                         f"(1 / control_hz = {1 / args['control_hz']:g} s)")  # fmt: skip
    hz = args["control_hz"]
    if args["push_force"] > 0 and push_interval_steps(args["push_interval"], hz) <= push_steps(hz):
        raise ValueError(f"push_interval ({args['push_interval']:g} s) must be longer than one push "
                         f"({PUSH_SECONDS:g} s at control_hz): each push ends before the next begins")  # fmt: skip
    if args["reset_yaw"] > 0 and args["legs"] != 2:
        raise ValueError(f"reset_yaw ({args['reset_yaw']}) needs legs=2: the planar robot cannot turn; use 0")
    if args["render_mode"] == "human" and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        # PyBullet's GUI would end the whole process with "cannot connect to X server"
        raise ValueError("render_mode='human' needs a display and DISPLAY is not set; use 'rgb_array' instead")


# The robots' reward constants that the paper does not give, per robot: the argument's default is None and
# this gives the value. Both robots are tuned to the same values, each on its own failure:
# h_stimulus: paid from 0.05 m, the 3-D robot (which, unlike the planar one, can fall sideways) learned
# to crouch at h near h_penalty, where nothing is paid and it falls least, and never jumped in 4.8M steps;
# the planar one at 50 N·m earned about 0.1 per step for its first random hops against a fall penalty of 100,
# learned to stand still, and never hopped. Paid from -0.10 m, the cubic reward grows from that crouch to
# upright standing and on to the first hops, and both learn to jump.
# p_fall: at 100 the 3-D robot's every training episode ended in a fall after one to five jumps, in 10M
# steps; at 300 (with mirror-image exploration noise, ppo_jump.py) falls became rarer million steps by
# million steps and its jump tests at 50 N·m began to land. At 100 the planar robot at 150 N·m jumped once
# (about 2,000 of height reward) and fell, in every test; at 300 (with a longer horizon, settings.GAMMA) it
# hops on, and lands in about half of its tests. The 3-D robot then gets 1,000, about the height reward of
# one 0.5-m jump: at 300 its 150 -> 50 curriculum jumped once (0.5 m) and fell in every test, at 1,000 it
# lands (5 of 5 reset seeds, through finer solves), and 100 -> 50 still lands.
_TUNED_REWARD = {"h_stimulus": -0.10, "p_fall": 300.0}
ROBOT_DEFAULTS = {1: _TUNED_REWARD, 2: {**_TUNED_REWARD, "p_fall": 1000.0}}

# The reward constants, which may change between two steps (set_reward_args): a reward that tightens at
# a curriculum switch (ppo_jump.py --switch-env-kwargs).
REWARD_ARGS = ("k_h", "h_stimulus", "h_penalty", "v_max", "yaw_max", "spot_radius", "drift_max", "soft_gates",
               "k_a", "p_fall")
# What the policy observes beyond the robot's state (eq. (2)'s frames and extras): a policy replays only in an
# env that observes as its training env did, whatever the physics (bound.py --start-from).
OBS_ARGS = ("normalize_torque_obs", "heading_frame", "theta_d_clip", "observe_spot")
# What a switch may change: the reward, and how long an episode lasts (a task that tightens to jumping in
# place for as long as a jump test).
SWITCH_ARGS = (*REWARD_ARGS, "max_episode_seconds")

# The drift gate's average: an exponential average of the pelvis' horizontal velocity with this time
# constant, about three hops, so that the velocity swings within a hop average out and a steady drift of
# a few cm per hop does not.
DRIFT_SECONDS = 2.0

# push_force: each push lasts this long [s] (5 control steps at 50 Hz).
PUSH_SECONDS = 0.1


def push_steps(control_hz: int) -> int:
    """How many control steps a push lasts: PUSH_SECONDS, rounded to whole steps (at least one)."""
    return max(1, int(round(PUSH_SECONDS * control_hz)))


def push_interval_steps(push_interval: float, control_hz: int) -> int:
    """How many control steps lie between the starts of two pushes (at least one)."""
    return max(1, int(round(push_interval * control_hz)))


def delay_fits(action_delay: float, control_hz: int) -> bool:
    """Whether an action_delay [s] is at most one control period (what the env accepts)."""
    return action_delay * control_hz <= 1 + 1e-9

# observe_spot: the offset from the start spot is clipped to +-this [m] in each axis, so that a robot that
# has wandered far sees itself as far as this, and the normaliser's statistics stay those of a jump in place.
SPOT_OBS_CLIP = 1.0


def resolved_config(args: dict[str, Any]) -> dict[str, Any]:
    """Every argument of RangerJumpEnv, defaults filled in (those of `ROBOT_DEFAULTS` for the robot of
    `args["legs"]`), as JSON values (tuples become lists)."""
    full = {"legs": 1, "torque_limit": 50.0, "render_mode": None, **dataclasses.asdict(EnvConfig()), **args}
    for name, value in ROBOT_DEFAULTS.get(full["legs"], ROBOT_DEFAULTS[1]).items():
        if full[name] is None:
            full[name] = value
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in full.items()}


ENV_ARGS = tuple(_ARG_RULES)
ENV_SETTINGS = tuple(a for a in ENV_ARGS if a not in ("legs", "torque_limit", "render_mode"))  # EnvConfig's fields
# Arguments the trainer and the jump test set themselves: a run's recorded env config leaves them out.
NOT_ENV_KWARGS = ("legs", "torque_limit", "render_mode")

# What a jump test (jumptest.jump_test_env) undoes of a run's env: it starts every robot standing, facing d, on the
# nominal dynamics, with exact sensors and no pushes (unless the test itself asks for other settings). Training
# takes only randomize_dynamics of these (settings.PROBE_ONLY refuses the rest). action_delay is not among them:
# a latency is the robot's, and its jump tests have it too.
TEST_START = {"reset_yaw": 0.0, "randomize_dynamics": 0.0, "obs_noise": 0.0,
              "push_force": 0.0}


def to_heading_frame(orn: np.ndarray, ang: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """World-frame body quaternions (x, y, z, w) and angular velocities (rows) about the heading frame:
    the world frame turned about the vertical by `yaw` [rad]. q_heading = q_z(-yaw) * q_world, and
    w_heading = R_z(-yaw) w_world."""
    c, s = math.cos(yaw), math.sin(yaw)
    cz, sz = math.cos(yaw / 2), -math.sin(yaw / 2)  # q_z(-yaw) = (0, 0, sz, cz)
    x, y, z, w = orn.T
    q = np.stack([cz * x - sz * y, cz * y + sz * x, cz * z + sz * w, cz * w - sz * z], 1)
    wx, wy, wz = ang.T
    return q, np.stack([c * wx + s * wy, -s * wx + c * wy, wz], 1)


@dataclass(frozen=True)
class EnvConfig:
    """Every setting of RangerJumpEnv beside the robot (legs), the torque limit T_max and the render mode, in
    four groups; each is described in RangerJumpEnv's Arguments table. `RangerJumpEnv(legs, torque_limit,
    config=EnvConfig(...))`, or keywords that override the config, e.g. `RangerJumpEnv(1, 100, physics_hz=4000)`.
    A run's config.json keeps them all (`env_config`), so that a checkpoint replays in the env it was trained in."""

    # --- the paper's task (Sect. 4): controller gains and rates, reward eqs. (3)-(6) and (9), fall, start
    kp: tuple[float, float, float, float] = (300.0, 300.0, 300.0, 300.0)
    kd: tuple[float, float, float, float] = (5.0, 5.0, 5.0, 5.0)
    control_hz: int = 50
    max_episode_seconds: float = 10.0
    k_h: float = 100.0
    h_stimulus: float | None = None
    h_penalty: float = -0.20
    v_max: float = 1.0
    k_a: float = 0.05
    p_fall: float | None = None
    h_min: float = -0.60
    h_kmin: float = 0.15
    init_pose_deg: tuple[float, float, float] = STANDING_POSE_DEG
    reset_noise: float = 0.02
    normalize_torque_obs: bool = True

    # --- physics fidelity: the solve and the actuator, chosen so that the jumps converge (see the class docstring)
    physics_hz: int = 1000
    solver_iterations: int = 10
    max_joint_velocity: float = 200.0
    motor_no_load_speed: float | None = 30.0
    rotor_inertia: tuple[float, float, float, float] = (0.02, 0.02, 0.02, 0.02)

    # --- the world and robustness: what a robustness report perturbs, and training's randomised dynamics
    friction: float = 1.0
    mass_scale: float = 1.0
    motor_strength: float = 1.0
    randomize_dynamics: float = 0.0
    obs_noise: float = 0.0
    push_force: float = 0.0
    push_interval: float = 2.0
    action_delay: float = 0.0
    reset_yaw: float = 0.0

    # --- jumping in place: the two-legged options beyond the paper (reward gates, what the policy observes)
    yaw_max: float | None = None
    spot_radius: float | None = None
    drift_max: float | None = None
    soft_gates: bool = False
    heading_frame: bool = False
    theta_d_clip: float | None = None
    observe_spot: bool = False

    # --- rendering
    render_size: tuple[int, int] = (480, 360)

# Bullet's collision filter: a robot's links are dynamic bodies (group 1) that collide with static ones
# (mask 2: the ground) only; the ground (static, group 2) collides with every dynamic body.
COLLIDES_AS, COLLIDES_WITH = 1, 2


class World:
    """One PyBullet world: the ground, gravity, the solver, and the robots of a group.

    With --one-world the trainer steps a group of envs as robots of one world (`step_robots`): one `stepSimulation`
    per substep for all of them. Each robot collides with the ground only, never with another robot (Bullet's
    collision filter), so the robots may stand on the same spot: by default they do (spacing 0), and then a robot
    moves in a group exactly as it does alone, bit for bit (tested). With `spacing` > 0 [m] they stand side by side
    along y, which is easier to look at, but a two-legged robot's coordinates are then rounded differently (a pelvis
    at y = 2 m has coarser floats than one at 0) and its trajectory leaves the lone robot's by float rounding: about
    5e-6 in the observation over 2 s (tested), growing like any chaotic difference after that. A one-legged robot
    moves in its plane through joints and is exact either way."""

    def __init__(self, physics_hz: int = 1000, solver_iterations: int = 10, gui: bool = False,
                 spacing: float = 0.0) -> None:  # fmt: skip
        self.physics_hz, self.solver_iterations = physics_hz, solver_iterations
        self.cid = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.cid < 0:
            raise RuntimeError("could not connect to PyBullet (only one GUI window is allowed per process)")
        c = {"physicsClientId": self.cid}
        pb.resetSimulation(**c)
        pb.setGravity(0, 0, -9.81, **c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / physics_hz, numSolverIterations=solver_iterations,
            deterministicOverlappingPairs=1, **c,
        )  # fmt: skip
        if gui:
            pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, **c)
        self.plane = pb.loadURDF(str(Path(pybullet_data.getDataPath()) / "plane.urdf"), **c)
        self.step = partial(pb.stepSimulation, **c)
        self.spacing, self.robots = float(spacing), 0  # how many robots have joined

    @classmethod
    def for_settings(cls, settings: dict[str, Any], spacing: float = 0.0) -> World:
        """The world for robots of these RangerJumpEnv settings (their physics rate and solver iterations)."""
        c = dataclasses.replace(EnvConfig(), **{k: v for k, v in settings.items()
                                                if k in ("physics_hz", "solver_iterations")})  # fmt: skip
        return cls(c.physics_hz, c.solver_iterations, spacing=spacing)

    def join(self) -> float:
        """A place for one more robot: its offset along y [m]."""
        self.robots += 1
        return (self.robots - 1) * self.spacing

    def close(self) -> None:
        if self.cid >= 0:
            pb.disconnect(physicsClientId=self.cid)
            self.cid = -1


class RangerJumpEnv(gym.Env):
    """Ranger Max learns to high-jump in place.

    ## Description
    The Ranger Max humanoid of the paper (Table 1): a 2 kg pelvis and legs of hip (0.10 m, 1 kg),
    thigh (0.40 m, 6.4 kg), shank (0.35 m, 1.3 kg) and foot (0.20 m, 0.3 kg). `legs=1` is the
    planar one-legged robot (pelvis confined to the x-z plane, joints HFE, KFE, APD; 11 kg);
    `legs=2` the 3-D robot (floating pelvis, joints HAA, HFE, KFE, APD per leg; 20 kg). Joint
    positions are tracked by a PD controller whose torque is clipped by a torque limiter,
    eq. (8), at every physics substep. The limit T_max (N·m) is `torque_limit`; the curriculum
    changes it between steps with `set_torque_limit` (T_E in stage 1, T_A afterwards).

    ## Action Space
    `Box(-1, 1, (2n,))`, n = 3 (one leg) or 8 (two legs), eq. (7): `[p_target, T_lim]`.
    | index | meaning | mapping |
    |---|---|---|
    | 0 .. n-1 | joint target p_target, joints in the order below | [-1, 1] -> joint range (Table 1) |
    | n .. 2n-1 | torque-limit share T_lim of the same joints | [-1, 1] -> [0, 1] x T_max |
    Joint order, one leg: hfe, kfe, apd. Two legs: left_haa, left_hfe, left_kfe, left_apd,
    right_haa, right_hfe, right_kfe, right_apd. Ranges [deg]: HAA (-20, 0) left, (0, 20) right;
    HFE (-50, 50) (+ = flexion, thigh forward); KFE (-110, 10) (- = flexion); APD (-50, 50)
    (+ = dorsiflexion, toes up). Actions outside [-1, 1] are clipped; NaN/inf raise ValueError.
    The paper normalises T_lim to [-1, 1] without saying how a negative value acts; we map it
    linearly to a share in [0, 1], so -1 means a limp joint and +1 the full limit.

    ## Control, eq. (8), and the actuator
    At every physics substep: `T_PD = kp (q_target - q) - kd q_dot`, then the motor's limits:
    `T = clip(clip(T_PD, -T_m (1 + q_dot / w0), T_m (1 - q_dot / w0)), -share * T_m, share * T_m)`
    with `T_m = motor_strength * T_max`. The outer clip is eq. (8): |T| never exceeds share x T_m.
    The inner clip is what a geared DC motor with a voltage limit does (a deviation from the
    paper's ideal torque source, which is `motor_no_load_speed=None`): the back-EMF leaves less
    torque the faster the joint turns in the direction it drives (zero at the no-load speed w0),
    and more when it brakes a joint turning against it, so braking is limited only by eq. (8)
    (the current limit). Each joint also carries the reflected inertia of its motor's rotor
    (`rotor_inertia`, J_rotor x gear ratio^2), added to the link the joint moves, about the joint
    axis. Real geared joints have it; it is also what makes the physics converge: without it the
    0.3 kg foot swings at about 0.002 kg·m², which the explicit PD and motor terms at 2 ms steps
    cannot resolve, and the jumps depend on the physics rate and the solver iterations.
    At the defaults (1 kHz, 10 solver iterations) two different scripted jumps reach within 3 % of
    a 4 kHz, 100-iteration solve (tests/test_env.py::test_defaults_are_converged).

    ## Observation Space
    `Box(-inf, inf, (75,))` for one leg, `(136,)` for two legs (76 and 138 with `observe_spot`): eq. (2),
    `o = [h, d, theta_d, G, p, p_dot, Theta, Theta_dot, a]`. L = number of bodies: the pelvis
    and then the leg links in the order hip, thigh, shank, foot (two legs: left leg first).
    L = 5 (one leg) or 9 (two legs); J = number of joints = 3 or 8.
    | part | one leg | two legs | meaning | unit |
    |---|---|---|---|---|
    | h | 0 | 0 | jump height: height of the reference point above its standing height | m |
    | d | 1-3 | 1-3 | target direction, unit vector (always +x: jumps are in place) | - |
    | theta_d | 4 | 4 | yaw of the pelvis' forward axis from d, (-pi, pi] | rad |
    | G | 5-9 | 5-13 | 1 if that body touches the ground, else 0 (L values) | - |
    | p | 10-21 | 14-37 | leg-link frame origins (their proximal joint) in the pelvis frame, (L-1) x 3 | m |
    | p_dot | 22-36 | 38-64 | pelvis velocity, then leg-link origin velocities minus it, pelvis axes, L x 3 | m/s |
    | Theta | 37-56 | 65-100 | body orientations, world frame, quaternion (x, y, z, w), L x 4 | - |
    | Theta_dot | 57-71 | 101-127 | body angular velocities, world frame, L x 3 | rad/s |
    | a | 72-74 | 128-135 | joint torques applied in the last substep / T_max, joint order above | - |
    `obs_layout(legs)` returns these ranges as slices.
    With `heading_frame`, Theta and Theta_dot are about the heading frame instead: the world frame
    turned about the vertical by the pelvis' yaw (theta_d), so that a robot turned by any angle sees
    the same Theta and Theta_dot as one facing d, and only theta_d says which way it faces. With
    `theta_d_clip`, the observed theta_d is clipped to +-theta_d_clip (info["yaw"], which the facing
    gate reads, is not).
    With `observe_spot` the observation has more values at its end (`obs_layout(legs, True)["spot"]`):
    the pelvis' horizontal offset from where the episode started, in the heading frame, each clipped to
    +-SPOT_OBS_CLIP m: forward and left for two legs (136-137), forward only for the planar robot (75).
    The paper's robot does not observe it; without it a policy sees only its velocities and cannot
    steer back to where it began (a real robot would estimate it by odometry, as it estimates h).

    ## Rewards, eqs. (3)-(6), (9)
    `r = r_height + r_angular + r_fall`, each term also in `info` as `reward_<term>`:
    - `r_height = k_h (h - h_stimulus)^3` if h > h_stimulus, `k_h (h - h_penalty)^3` if
      h < h_penalty, else 0; paid only while both horizontal pelvis velocities are within
      (-v_max, v_max), and (only if set; the paper has neither gate) while |theta_d| < yaw_max
      and while the pelvis is less than `spot_radius` from where the episode started (a jump in
      place; the policy observes that position only with `observe_spot`), and while its
      average horizontal velocity over about the last DRIFT_SECONDS (an exponential average) is
      slower than `drift_max`: a steady drift, which the v_max gate lets through as long as each
      instant is slow enough. With `soft_gates`, the spot and drift gates do not withhold the
      height reward but scale it, by spot_radius / distance and drift_max / drift beyond them, so
      that a robot far outside them is still paid more for drifting less (and they no longer
      withhold the penalty below h_penalty, which the v_max gate and a hard yaw gate still do:
      the whole height term is 0 while either is closed).
      (The paper writes K_h twice, in eqs. (4) and (9); we apply it once.)
    - `set_reward_args(**changes)` changes these constants (`REWARD_ARGS`), and the episode's time limit
      (`max_episode_seconds`), between two steps.
    - `r_angular = -k_a (|w_x| + |w_y| + |w_z|)`, pelvis angular velocity.
    - `r_fall = -p_fall` when the robot falls (see Episode End).

    ## Starting State
    The standing pose `init_pose_deg` (HFE, KFE, APD; HAA 0) with the feet flat on the ground,
    every joint angle perturbed by U(-reset_noise, reset_noise) rad from `self.np_random`,
    zero velocity. h = 0 in the unperturbed pose. With `reset_yaw` > 0 (two legs) its pelvis
    faces U(-reset_yaw, reset_yaw) degrees away from d (a probe: evaluate.py jump-test --start-yaw).

    ## Episode End
    Termination (a fall, eq. (6)): h < h_min, or a knee (KFE joint) lower than h_kmin above the
    ground. Truncation: after `max_episode_seconds` (`info["TimeLimit.truncated"]` is not
    used; `truncated` is True).

    ## Info
    `jump_height` (h, m), `foot_clearance` (lowest foot point above the ground, m; negative
    when it sinks in), `airborne` (no body touches the ground), `torques` (N·m, applied in the
    last substep), `torque_limit` (T_max, N·m), `reward_height`, `reward_angular`,
    `reward_fall`.

    ## Many robots in one world
    `RangerJumpEnv(..., world=World(...))` puts the robot into a shared PyBullet `World` instead of one of its
    own, and `step_robots(envs, actions)` steps the robots of one world together: one `stepSimulation` per
    substep for all of them. The trainer's env groups do this with --one-world (measured no faster than one
    world per env, so off by default: benchmark.py --only ceiling); `step` is `step_robots([self], [action])`,
    so the equations exist once. The robots
    collide with the ground only, and a robot moves in a group bit for bit as it does alone (tested).

    ## Arguments
    `RangerJumpEnv(legs, torque_limit, render_mode, config=EnvConfig(...), world=None, **settings)`: every row
    below but the first three is a field of `EnvConfig` (grouped there: the paper's task, physics fidelity, the
    world and robustness, jumping in place), and a keyword overrides the config's value.
    | argument | default | meaning |
    |---|---|---|
    | legs | 1 | 1 (planar) or 2 (3-D) |
    | torque_limit | 50.0 | T_max of eq. (8) [N·m], > 0 |
    | render_mode | None | None, "human" (PyBullet GUI) or "rgb_array" (offscreen image) |
    | kp | (300, 300, 300, 300) | P gains of HAA, HFE, KFE, APD [N·m/rad]: 150 N·m at 0.5 rad error |
    | kd | (5, 5, 5, 5) | D gains [N·m·s/rad]: about critically damped on the foot with its rotor inertia |
    | physics_hz | 1000 | physics rate [Hz]: the lowest rate at which the scripted jumps converge within 3 % |
    | control_hz | 50 | policy rate [Hz]; must divide physics_hz |
    | max_episode_seconds | 10.0 | episode time limit (truncation) [s] |
    | k_h | 100.0 | height reward gain K_h |
    | h_stimulus | None | h above which height is rewarded [m]; None: -0.10 (both robots), see |
    |            |      | `ROBOT_DEFAULTS` for why both are paid from a slight crouch on |
    | h_penalty | -0.20 | h below which squatting is penalised [m] |
    | v_max | 1.0 | horizontal pelvis speed above which r_height is withheld [m/s] |
    | yaw_max | None | facing gate: r_height is withheld while the pelvis faces yaw_max or more [deg] away |
    |         |      | from d (theta_d, which the paper observes "for when facing direction is added to the |
    |         |      | reward"); None: no gate, the paper's reward |
    | spot_radius | None | spot gate: r_height is withheld while the pelvis is this far [m] or more from |
    |             |      | its start (horizontally); None: no gate, the paper's reward |
    | drift_max | None | drift gate: r_height is withheld while the pelvis' horizontal velocity, averaged |
    |           |      | exponentially over DRIFT_SECONDS (from 0 at reset), is this fast [m/s] or faster; |
    |           |      | None: no gate, the paper's reward |
    | soft_gates | False | the spot and drift gates scale r_height (by spot_radius / distance, drift_max / |
    |            |       | drift) instead of withholding it |
    | k_a | 0.05 | pelvis angular-velocity penalty gain K_a [1/(rad/s)] |
    | p_fall | None | fall penalty P_fall; None: 300 (one leg), 1000 (two legs), see `ROBOT_DEFAULTS` |
    | h_min | -0.60 | fall when h drops below this [m]: the pelvis top (0.97 m standing) is then 0.37 m |
    |       |       | above the ground (chosen under the round-1 motors, whose landings sank deeper) |
    | h_kmin | 0.15 | fall when a knee is lower than this [m] (0.38 m standing) |
    | init_pose_deg | (10, -20, 10) | standing HFE, KFE, APD [deg]: slightly bent knees |
    | reset_noise | 0.02 | joint-angle noise at reset [rad]; the pelvis is then moved so the feet touch the ground |
    | reset_yaw | 0.0 | a probe (two legs): the pelvis starts facing U(-this, this) [deg] away from d |
    | solver_iterations | 10 | PyBullet solver iterations (its default is 50; with rotor inertia the jumps |
    |                   |    | change by < 1 % between 5 and 100) |
    | max_joint_velocity | 200.0 | PyBullet's joint-speed clamp [rad/s] (its default is 100) |
    | motor_no_load_speed | 30.0 | w0 [rad/s]: the joint speed at which a motor driving at full voltage has no |
    |                     |      | torque left. None: the paper's ideal torque source |
    | rotor_inertia | (0.02, 0.02, 0.02, 0.02) | reflected rotor inertia of the HAA, HFE, KFE, APD motors [kg·m²]: |
    |               |        | e.g. a 5e-5 kg·m² rotor through a 20:1 gear; humanoid leg joints have 0.01-0.1 |
    | motor_strength | 1.0 | factor on every motor's torque (1: T_max as given; 0.9: 10 % weaker motors) |
    | friction | 1.0 | lateral friction of ground and robot links (PyBullet multiplies the two: 1.0) |
    | mass_scale | 1.0 | factor on every link's mass and inertia (rotor inertia excluded) |
    | obs_noise | 0.0 | std of Gaussian noise added to every observation value, in its own unit; in a |
    |           |     | run's training env: training only (its jump tests see exact values unless asked) |
    | push_force | 0.0 | a probe of balance: every push_interval seconds a horizontal force of this size [N] |
    |            |     | pushes the pelvis at its centre of mass for PUSH_SECONDS (0.1 s), in a direction drawn |
    |            |     | from `self.np_random` at each push (two legs: any heading; one leg: forward or back); |
    |            |     | 0: no push (and no draw). 100 N on the 20-kg robot is a 10 N·s shove, 0.5 m/s. In a |
    |            |     | run's training env: training only (its jump tests are not pushed unless asked) |
    | push_interval | 2.0 | time between the starts of two pushes [s], longer than one push; the first |
    |               |     | comes push_interval after the reset |
    | action_delay | 0.0 | a probe of latency [s], at most 1 / control_hz: a new action takes effect this long |
    |              |     | after the step starts (rounded to physics substeps); until then the PD controller |
    |              |     | tracks the last step's action (at an episode's first step, the new one at once) |
    | randomize_dynamics | 0.0 | training only: each episode scales the ground contact's friction (on the robot's |
    |                    |     | side), every link's mass and |
    |                    |     | inertia (rotor inertia included) and the motors' strength by factors drawn from |
    |                    |     | U(1 - this, 1 + this), one each; 0: no draw (jump tests always run at 0) |
    | normalize_torque_obs | True | a_t of eq. (2) as shares of T_max (the policy then sees the same inputs |
    |                      |      | after a curriculum switch); False: in N·m |
    | heading_frame | False | Theta and Theta_dot about the heading frame (see Observation Space), not the |
    |               |       | world frame of the paper: in the world frame every turn of the robot changes |
    |               |       | 63 of its 136 inputs, and a policy trained facing d meets inputs it never saw |
    | theta_d_clip | None | the observed theta_d is clipped to +-this [deg]: a robot turned further sees itself |
    |              |      | turned by this much, a state it has learned to turn back from. None: no clip |
    | observe_spot | False | the observation ends with the pelvis' horizontal offset from its start spot (see |
    |              |       | Observation Space), so that the policy can return to it; False: the paper's eq. (2) |
    | render_size | (480, 360) | width, height of "rgb_array" images [px] |
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(self, legs: int = 1, torque_limit: float = 50.0, render_mode: str | None = None,
                 config: EnvConfig | None = None, world: World | None = None, **settings: Any) -> None:
        unknown = sorted(set(settings) - set(ENV_SETTINGS))
        if unknown:
            raise ValueError(f"unknown RangerJumpEnv setting(s) {unknown}; allowed: {list(ENV_SETTINGS)}")
        c = dataclasses.replace(config or EnvConfig(), **settings)
        args = {"legs": legs, "torque_limit": torque_limit, "render_mode": render_mode, **dataclasses.asdict(c)}
        check_env_args(args)
        self.config = resolved_config(args)
        self.legs = legs
        self.render_mode = render_mode
        per_joint = [1, 2, 3] if legs == 1 else [0, 1, 2, 3] * 2  # which of (HAA, HFE, KFE, APD) each joint is
        self.kp = [float(c.kp[k]) for k in per_joint]
        self.kd = [float(c.kd[k]) for k in per_joint]
        self.k_h = c.k_h
        self.h_stimulus = self.config["h_stimulus"]
        self.h_penalty = c.h_penalty
        self.v_max = c.v_max
        self.yaw_max = c.yaw_max
        self.spot_radius = c.spot_radius
        self._spot = (0.0, 0.0)  # where the pelvis started this episode (x, y), world
        self.drift_max = c.drift_max
        self.soft_gates = c.soft_gates
        self._drift = [0.0, 0.0]  # the drift gate's average of the horizontal pelvis velocity [m/s]
        self.k_a = c.k_a
        self.p_fall = self.config["p_fall"]
        self.h_min = c.h_min
        self.h_kmin = c.h_kmin
        self.reset_noise = c.reset_noise
        self.reset_yaw = float(c.reset_yaw)
        self.render_size = tuple(c.render_size)
        self.motor_no_load_speed = c.motor_no_load_speed
        self.motor_strength = float(c.motor_strength)
        self.obs_noise = float(c.obs_noise)
        self.push_force = float(c.push_force)
        self._push_every = push_interval_steps(c.push_interval, c.control_hz)  # [steps]
        self._push_steps = push_steps(c.control_hz)
        self._push = None  # the force [N] (world x, y, z) of the push under way
        self._delay_substeps = int(round(c.action_delay * c.physics_hz))
        self._last_command = None  # (target, bound) of the last step, which a delayed action keeps for a while
        self.normalize_torque_obs = c.normalize_torque_obs
        self.heading_frame = bool(c.heading_frame)
        self.theta_d_clip = None if c.theta_d_clip is None else math.radians(c.theta_d_clip)
        self.observe_spot = bool(c.observe_spot)
        self.substeps = c.physics_hz // c.control_hz
        self.control_dt = 1.0 / c.control_hz
        self.max_steps = int(round(c.max_episode_seconds * c.control_hz))
        self.metadata = {**self.metadata, "render_fps": c.control_hz}
        self.set_torque_limit(torque_limit)

        self._connect(c.physics_hz, c.solver_iterations, world)
        self._load_robot(c.friction, c.max_joint_velocity, c.rotor_inertia, c.mass_scale)
        self.randomize_dynamics = float(c.randomize_dynamics)
        self._nominal = self._nominal_dynamics(c.friction) if self.randomize_dynamics > 0 else None
        self._init_pose = self._pose_vector(c.init_pose_deg)
        self._place_standing()

        n = len(self._joints)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
        self.layout = obs_layout(legs, self.observe_spot)
        obs_dim = max(s.stop for s in self.layout.values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self._torques = [0.0] * n
        self._steps = 0
        # The jump test sets this: info["airborne_all_step"] is then True only if no body touched the
        # ground at any physics substep of the step (a touch-and-go between two control steps counts).
        self.watch_substep_contacts, self._touched = False, False
        # "rgb_array" camera heading [deg]: 0 looks at the robot's side (the planar robot's plane), 90 at its front.
        self.camera_yaw_deg = 0.0

    # ------------------------------------------------------------------ setup
    def _connect(self, physics_hz: int, solver_iterations: int, world: World | None) -> None:
        if world is None:
            world = World(physics_hz, solver_iterations, gui=self.render_mode == "human")
            self._owns_world = True
        else:
            if (world.physics_hz, world.solver_iterations) != (physics_hz, solver_iterations):
                raise ValueError(f"a World of {world.physics_hz} Hz and {world.solver_iterations} solver iterations "
                                 f"cannot hold a robot of {physics_hz} Hz and {solver_iterations}")
            if self.render_mode == "human":
                raise ValueError("render_mode 'human' needs a World of its own (pass no world)")
            self._owns_world = False
        self._world, self._cid = world, world.cid
        self._y0 = world.join()  # where along y this robot stands
        c = {"physicsClientId": self._cid}
        # Bind the hot-path calls to this client once, not at every substep.
        self._joint_states = partial(pb.getJointStates, **c)
        self._link_states = partial(pb.getLinkStates, **c)
        self._contacts = partial(pb.getContactPoints, **c)
        self._motor = partial(pb.setJointMotorControlArray, **c)
        self._c = c

    def _load_robot(self, friction: float, max_joint_velocity: float, rotor_inertia, mass_scale: float) -> None:
        c = self._c
        self._plane = self._world.plane
        urdf = URDF_DIR / f"ranger_max_{self.legs}leg.urdf"
        self._robot = pb.loadURDF(str(urdf), (0.0, self._y0, 0.0), useFixedBase=self.legs == 1,
                                  flags=pb.URDF_USE_INERTIA_FROM_FILE, **c)  # fmt: skip
        names = {}
        for j in range(pb.getNumJoints(self._robot, **c)):
            info = pb.getJointInfo(self._robot, j, **c)
            names[info[12].decode()] = j  # child link name -> link index
            names["joint:" + info[1].decode()] = j
            if info[2] != pb.JOINT_FIXED:  # switch the default velocity motors off
                pb.setJointMotorControl2(self._robot, j, pb.VELOCITY_CONTROL, force=0, **c)
        self._joints = [names["joint:" + n] for n in JOINTS[self.legs]]
        lower, upper = [], []
        for j in self._joints:
            info = pb.getJointInfo(self._robot, j, **c)
            lower.append(info[8])
            upper.append(info[9])
        self.joint_lower, self.joint_upper = np.array(lower), np.array(upper)
        self._pelvis = names["pelvis"] if self.legs == 1 else -1
        self._leg_links = [names[n] for n in LEG_LINKS[self.legs]]
        self._ref = names["height_ref"]
        self._feet = [names[n] for n in LEG_LINKS[self.legs] if n.endswith("foot")]
        self._knees = [names[n] for n in LEG_LINKS[self.legs] if n.endswith("shank")]
        self._planar = [names["joint:" + n] for n in PLANAR_JOINTS] if self.legs == 1 else []
        # Which slot of G each link fills; the hip link of the one-legged robot is rigid on the pelvis.
        bodies = [self._pelvis, *self._leg_links]
        self._contact_slot = {link: i for i, link in enumerate(bodies)}
        self._state_links = [*(bodies if self.legs == 1 else self._leg_links), self._ref]
        for link in [-1, *range(pb.getNumJoints(self._robot, **c))]:
            pb.changeDynamics(
                self._robot, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                maxJointVelocity=max_joint_velocity, restitution=0.0, **c,
            )  # fmt: skip
            # in a call of its own: combined with the damping arguments above PyBullet drops it
            pb.changeDynamics(self._robot, link, lateralFriction=friction, **c)
        pb.changeDynamics(self._plane, -1, lateralFriction=friction, restitution=0.0, **c)
        for link in [-1, *range(pb.getNumJoints(self._robot, **c))]:  # the ground only, never another robot
            pb.setCollisionFilterGroupMask(self._robot, link, COLLIDES_AS, COLLIDES_WITH, **c)
        if mass_scale != 1.0:  # every link heavier or lighter by the same factor, shapes unchanged
            for link in [-1, *range(pb.getNumJoints(self._robot, **c))]:
                mass, _, inertia = pb.getDynamicsInfo(self._robot, link, **c)[:3]
                if mass > 0:
                    pb.changeDynamics(self._robot, link, mass=mass * mass_scale,
                                      localInertiaDiagonal=[x * mass_scale for x in inertia], **c)  # fmt: skip
        # Reflected rotor inertia (armature) of each joint's geared motor, carried by the link the
        # joint moves, about the joint axis (the inertial frames are aligned with the joint frames).
        kinds = [1, 2, 3] if self.legs == 1 else [0, 1, 2, 3] * 2
        for j, k in zip(self._joints, kinds):
            if rotor_inertia[k] > 0:
                inertia = pb.getDynamicsInfo(self._robot, j, **c)[2]
                axis = pb.getJointInfo(self._robot, j, **c)[13]
                diag = [d + rotor_inertia[k] * abs(a) for d, a in zip(inertia, axis)]
                pb.changeDynamics(self._robot, j, localInertiaDiagonal=diag, **c)

    def _nominal_dynamics(self, friction: float) -> dict[str, Any]:
        """What randomize_dynamics scales: the ground's friction, each link's mass and inertia, the motors."""
        c = self._c
        links = []
        for link in [-1, *range(pb.getNumJoints(self._robot, **c))]:
            mass, _, inertia = pb.getDynamicsInfo(self._robot, link, **c)[:3]
            if mass > 0:
                links.append((link, mass, tuple(inertia)))
        every = [-1, *range(pb.getNumJoints(self._robot, **c))]
        return {"friction": float(friction), "links": links, "every_link": every, "motor_strength": self.motor_strength}

    def _draw_dynamics(self) -> None:
        """Scale the nominal dynamics by one factor each from U(1 - r, 1 + r), r = randomize_dynamics. The
        ground's friction is scaled on the robot's side: Bullet's friction of a contact is the product of the
        two bodies' frictions, so this is the same contact as a scaled ground, and it leaves the ground (which
        the robots of a World share) alone."""
        c, nominal = self._c, self._nominal
        friction, mass, motor = self.np_random.uniform(1.0 - self.randomize_dynamics, 1.0 + self.randomize_dynamics, 3)
        for link in nominal["every_link"]:
            pb.changeDynamics(self._robot, link, lateralFriction=nominal["friction"] * friction, **c)
        for link, m, inertia in nominal["links"]:
            pb.changeDynamics(self._robot, link, mass=m * mass, localInertiaDiagonal=[x * mass for x in inertia], **c)
        self.motor_strength = nominal["motor_strength"] * motor

    def _pose_vector(self, init_pose_deg: tuple[float, float, float]) -> np.ndarray:
        hfe, kfe, apd = np.radians(init_pose_deg)
        pose = [hfe, kfe, apd] if self.legs == 1 else [0.0, hfe, kfe, apd] * 2
        pose = np.array(pose)
        if np.any(pose < self.joint_lower) or np.any(pose > self.joint_upper):
            raise ValueError(f"init_pose_deg {init_pose_deg} lies outside the joint ranges of Table 1")
        return pose

    def _set_base(self, z: float) -> None:
        c = self._c
        if self.legs == 1:
            for j, value in zip(self._planar, (0.0, z, 0.0)):
                pb.resetJointState(self._robot, j, value, 0.0, **c)
        else:
            pb.resetBasePositionAndOrientation(self._robot, (0.0, self._y0, z), (0, 0, 0, 1), **c)
            pb.resetBaseVelocity(self._robot, (0, 0, 0), (0, 0, 0), **c)

    def _set_joints(self, q: np.ndarray) -> None:
        for j, value in zip(self._joints, q):
            pb.resetJointState(self._robot, j, float(value), 0.0, **self._c)

    def _rest_on_ground(self) -> None:
        """Move the pelvis up or down so that the lowest foot corner touches the ground (z = 0)."""
        lowest = self._foot_clearance(self._link_states(self._robot, self._feet, computeForwardKinematics=1))
        self._set_base(self._base_z() - lowest)

    def _base_z(self) -> float:
        """Height of the pelvis frame (the planar robot's z slider) [m]."""
        if self.legs == 1:
            return pb.getJointState(self._robot, self._planar[1], **self._c)[0]
        return pb.getBasePositionAndOrientation(self._robot, **self._c)[0][2]

    def _place_standing(self) -> None:
        """Put the feet flat on the ground in the standing pose; remember h's zero and the state."""
        self._set_base(1.0)
        self._set_joints(self._init_pose)
        self._rest_on_ground()
        self._ref_z0 = self._link_states(self._robot, [self._ref], computeForwardKinematics=1)[0][4][2]
        c = self._c
        every = [*self._planar, *self._joints]
        self._standing = ([(j, pb.getJointState(self._robot, j, **c)[0]) for j in every],
                          pb.getBasePositionAndOrientation(self._robot, **c))  # fmt: skip

    def _restore_standing(self) -> None:
        """Back to the state _place_standing left: this robot's joints and base, at rest (not the world's
        whole state: the other robots of a World go on)."""
        c = self._c
        joints, (pos, orn) = self._standing
        for j, q in joints:
            pb.resetJointState(self._robot, j, q, 0.0, **c)
        if self.legs == 2:
            pb.resetBasePositionAndOrientation(self._robot, pos, orn, **c)
            pb.resetBaseVelocity(self._robot, (0, 0, 0), (0, 0, 0), **c)

    # ------------------------------------------------------------------ API
    def set_torque_limit(self, torque_limit: float) -> None:
        """Change T_max of eq. (8) [N·m]; takes effect from the next physics substep."""
        t = float(torque_limit)
        if not math.isfinite(t) or t <= 0:
            raise ValueError(f"torque_limit must be a finite number > 0 N·m, got {torque_limit!r}")
        self.torque_limit = t

    def set_reward_args(self, **changes: Any) -> None:
        """Change reward constants (names in REWARD_ARGS) or the time limit from the next step on (an episode
        under way ends at the new limit, or at its next step if it is past it); None: the robot's default."""
        unknown = sorted(set(changes) - set(SWITCH_ARGS))
        if unknown:
            raise ValueError(f"set_reward_args: {unknown} cannot change mid-run; allowed: {list(SWITCH_ARGS)}")
        for name, value in changes.items():
            test, allowed = _ARG_RULES[name]
            if not test(value):
                raise ValueError(f"{name} must be {allowed}, got {value!r}")
        config = resolved_config({**self.config, **changes})
        for name in changes:
            self.config[name] = config[name]
            if name == "max_episode_seconds":
                self.max_steps = int(round(config[name] / self.control_dt))
            else:
                setattr(self, name, config[name])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._restore_standing()
        if self._nominal is not None:  # training only (no draw at 0): other dynamics each episode
            self._draw_dynamics()
        noise = self.np_random.uniform(-self.reset_noise, self.reset_noise, len(self._joints))
        self._set_joints(np.clip(self._init_pose + noise, self.joint_lower, self.joint_upper))
        self._rest_on_ground()
        if self.reset_yaw > 0:  # a turned start, about the pelvis' vertical axis (no draw when 0)
            yaw = math.radians(self.np_random.uniform(-self.reset_yaw, self.reset_yaw))
            pos = pb.getBasePositionAndOrientation(self._robot, **self._c)[0]
            pb.resetBasePositionAndOrientation(self._robot, pos, pb.getQuaternionFromEuler((0, 0, yaw)), **self._c)
        pb.performCollisionDetection(**self._c)  # contacts of the new pose, not the last step's
        self._torques = [0.0] * len(self._joints)
        self._steps = 0
        self._push, self._last_command = None, None
        self._spot = None  # _observe takes the pelvis' position as the new spot
        obs, info = self._observe()
        self._drift = [0.0, 0.0]
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        return step_robots([self], [action])[0]

    def _begin_step(self, action) -> tuple[list[float], list[float], tuple | None]:
        """The start of a step: eq. (7)'s command (target, bound), and the last step's (None at an
        episode's first step), which a delayed action keeps for a while."""
        target, bound = self._map_action(action)
        self._touched = False
        if self.push_force > 0:
            self._update_push()
        before, self._last_command = self._last_command, (target, bound)
        return target, bound, before

    def _end_step(self, torques: list[float]):
        """The end of a step, after its physics substeps: observation, fall, reward (Gymnasium's 5-tuple)."""
        self._torques = torques
        self._steps += 1
        obs, info = self._observe()
        if self.watch_substep_contacts:
            info["airborne_all_step"] = info["airborne"] and not self._touched
        fell = self._is_fall(info)
        reward, terms = self._reward(info, fell)
        info.update(terms)
        truncated = self._steps >= self.max_steps and not fell
        if self.render_mode == "human":
            self.render()
        return obs, reward, fell, truncated, info

    def _map_action(self, action) -> tuple[list[float], list[float]]:
        """eq. (7): p_target onto the joint ranges, T_lim from [-1, 1] onto a share in [0, 1] of T_max."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite (no NaN or inf), got {action!r}")
        a = np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip costs 3x more per call
        n = len(self._joints)
        target = (self.joint_lower + (a[:n] + 1.0) * 0.5 * (self.joint_upper - self.joint_lower)).tolist()
        bound = ((a[n:] + 1.0) * 0.5 * self.torque_limit * self.motor_strength).tolist()
        return target, bound

    def _update_push(self) -> None:
        """push_force: start a push every push_interval (a new direction each), end it after PUSH_SECONDS."""
        into = self._steps % self._push_every
        if self._steps > 0 and into == 0:
            if self.legs == 1:  # the planar robot moves in x-z only
                direction = (1.0 if self.np_random.random() < 0.5 else -1.0, 0.0)
            else:
                angle = self.np_random.uniform(0.0, 2.0 * math.pi)
                direction = (math.cos(angle), math.sin(angle))
            self._push = (self.push_force * direction[0], self.push_force * direction[1], 0.0)
        elif into >= self._push_steps:
            self._push = None

    def _apply_push(self) -> None:
        c = self._c
        if self.legs == 1:
            com = self._link_states(self._robot, [self._pelvis], computeForwardKinematics=1)[0][0]
        else:
            com = pb.getBasePositionAndOrientation(self._robot, **c)[0]
        pb.applyExternalForce(self._robot, self._pelvis, self._push, com, pb.WORLD_FRAME, **c)

    def action_for(self, joint_deg, share) -> np.ndarray:
        """The action that asks for joint angles `joint_deg` [deg] at torque shares `share` in [0, 1].

        The inverse of the mapping of eq. (7); one value per joint, or a scalar for all.
        One leg takes (HFE, KFE, APD) and repeats it for both legs in the two-legged robot
        (HAA 0) when given three values.
        """
        n = len(self._joints)
        q = np.radians(np.asarray(joint_deg, dtype=np.float64))
        if n == 8 and q.size == 3:
            q = np.concatenate([[0.0], q, [0.0], q])
        q = np.broadcast_to(q, (n,))
        target = 2.0 * (q - self.joint_lower) / (self.joint_upper - self.joint_lower) - 1.0
        limit = 2.0 * np.broadcast_to(np.asarray(share, dtype=np.float64), (n,)) - 1.0
        return np.clip(np.concatenate([target, limit]), -1.0, 1.0).astype(np.float32)

    # ------------------------------------------------------------------ observation
    @staticmethod
    def _foot_clearance(foot_states) -> float:
        """Lowest foot-box corner above the ground [m]."""
        (cx, cy, cz), half = FOOT_BOX["centre"], [x / 2 for x in FOOT_BOX["size"]]
        lowest = math.inf
        for s in foot_states:
            rx, ry, rz = pb.getMatrixFromQuaternion(s[5])[6:9]  # world z of the foot's axes
            # the lowest corner of a box: centre height minus the half-extents projected on z
            z = s[4][2] + cx * rx + cy * ry + cz * rz - half[0] * abs(rx) - half[1] * abs(ry) - half[2] * abs(rz)
            lowest = min(lowest, z)
        return lowest

    def _observe(self) -> tuple[np.ndarray, dict[str, Any]]:
        """eq. (2): o = [h, d, theta_d, G, p, p_dot, Theta, Theta_dot, a] (layout: `obs_layout`), and the info."""
        c = self._c
        states = self._link_states(self._robot, self._state_links, computeLinkVelocity=1, computeForwardKinematics=1)
        states = list(states)
        ref = states.pop()
        if self.legs == 2:  # the floating pelvis is the base (centre of mass at its frame origin)
            pos, orn = pb.getBasePositionAndOrientation(self._robot, **c)
            vel, ang = pb.getBaseVelocity(self._robot, **c)
            states.insert(0, (pos, orn, None, None, pos, orn, vel, ang))
        # one row per body: centre of mass (0:3), frame origin (3:6), quaternion (6:10),
        # centre-of-mass velocity (10:13), angular velocity (13:16)
        s = np.array([st[0] + st[4] + st[5] + st[6] + st[7] for st in states])
        com, pos, orn, ang = s[:, 0:3], s[:, 3:6], s[:, 6:10], s[:, 13:16]
        (wx, wy, wz), (rx, ry, rz) = ang.T, (pos - com).T  # frame origin velocity = v_com + w x r
        vel = s[:, 10:13] + np.stack([wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx], 1)
        rot = np.array(pb.getMatrixFromQuaternion(states[0][5])).reshape(3, 3)  # pelvis -> world

        h = ref[4][2] - self._ref_z0
        contact = np.zeros(len(states))
        for cp in self._contacts(self._robot, self._plane):
            contact[self._contact_slot[cp[3]]] = 1.0
        n = len(states)
        rel = np.concatenate([pos[1:] - pos[0], vel]) @ rot  # p, then p_dot, in pelvis axes
        rel[n:] -= rel[n - 1]  # leg-link velocities relative to the pelvis
        yaw = math.atan2(rot[1, 0], rot[0, 0])
        if self.heading_frame:  # Theta, Theta_dot about axes that turn with the pelvis' yaw (see the table)
            orn, ang = to_heading_frame(orn, ang, yaw)
        seen_yaw = yaw if self.theta_d_clip is None else min(max(yaw, -self.theta_d_clip), self.theta_d_clip)
        if self._spot is None:  # the first observation of an episode: here it starts
            self._spot = tuple(states[0][4][:2])
        spot = ()
        if self.observe_spot:  # the offset from the spot, in the heading frame (forward, left)
            dx, dy = states[0][4][0] - self._spot[0], states[0][4][1] - self._spot[1]
            cy, sy = math.cos(yaw), math.sin(yaw)
            spot = np.clip((cy * dx + sy * dy, -sy * dx + cy * dy), -SPOT_OBS_CLIP, SPOT_OBS_CLIP)
            spot = spot if self.legs == 2 else spot[:1]  # the planar robot: forward only
        obs = np.concatenate([
            (h, 1.0, 0.0, 0.0, seen_yaw),  # h, d, theta_d
            contact,  # G
            rel.ravel(),  # p, then p_dot
            orn.ravel(), ang.ravel(),  # Theta, Theta_dot
            self._torque_obs(),  # a_t
            spot,  # observe_spot: the offset from the start spot
        ]).astype(np.float32)  # fmt: skip
        if self.obs_noise > 0:
            obs += self.np_random.normal(0.0, self.obs_noise, obs.shape).astype(np.float32)
        slot = self._contact_slot
        info = {
            "jump_height": h,
            "foot_clearance": self._foot_clearance([states[slot[f]] for f in self._feet]),
            "airborne": not contact.any(),
            "knee_height": min(states[slot[k]][4][2] for k in self._knees),
            "pelvis_position": states[0][4],  # frame origin, world
            "pelvis_orientation": states[0][5],  # quaternion (x, y, z, w), world
            "pelvis_velocity": states[0][6],
            "pelvis_angular_velocity": states[0][7],
            "yaw": yaw,  # theta_d [rad], without obs_noise
            "torques": np.array(self._torques),
            "torque_limit": self.torque_limit,
        }
        return obs, info

    def _torque_obs(self) -> list[float]:
        """a_t of eq. (2): the applied torques, as shares of T_max (or in N·m, normalize_torque_obs=False)."""
        if not self.normalize_torque_obs:
            return self._torques
        return [t / self.torque_limit for t in self._torques]

    # ------------------------------------------------------------------ reward
    def _is_fall(self, info: dict[str, Any]) -> bool:
        """eq. (6): a fall (termination) when h < H_min or a knee is lower than H_kmin."""
        return info["jump_height"] < self.h_min or info["knee_height"] < self.h_kmin

    def _reward(self, info: dict[str, Any], fell: bool) -> tuple[float, dict[str, float]]:
        """eq. (3): r = r_height + r_angular + r_fall; the terms, named as in REWARD_TERMS, go into info."""
        v, away, drift = info["pelvis_velocity"], 0.0, 0.0
        if self.spot_radius is not None:  # only then: this runs at every step
            x, y = info["pelvis_position"][:2]
            away = math.hypot(x - self._spot[0], y - self._spot[1])
        if self.drift_max is not None:
            a, d = self.control_dt / DRIFT_SECONDS, self._drift
            d[0] += a * (v[0] - d[0])
            d[1] += a * (v[1] - d[1])
            drift = math.hypot(d[0], d[1])
        terms = {
            "reward_height": self._reward_height(info["jump_height"], v[0], v[1], info["yaw"], away, drift),
            "reward_angular": self._reward_angular(info["pelvis_angular_velocity"]),
            "reward_fall": self._reward_fall(fell),
        }
        return sum(terms.values()), terms

    def _reward_height(self, h: float, vx: float, vy: float, yaw: float = 0.0, away: float = 0.0,
                       drift: float = 0.0) -> float:  # fmt: skip
        """eqs. (4), (9): cubic reward above H_stimulus, cubic penalty below H_penalty; withheld while the
        pelvis moves horizontally faster than v_max, or (if set) faces more than yaw_max [deg] away from d,
        or is `away` spot_radius [m] or more from where the episode started, or its averaged horizontal
        velocity `drift` is drift_max [m/s] or more; with soft_gates the last two scale the reward above
        h_stimulus instead (by spot_radius / away, drift_max / drift)."""
        if abs(vx) >= self.v_max or abs(vy) >= self.v_max:
            return 0.0
        scale = 1.0
        if self.yaw_max is not None and abs(yaw) >= math.radians(self.yaw_max):
            return 0.0
        if self.spot_radius is not None and away >= self.spot_radius:
            if not self.soft_gates:
                return 0.0
            scale *= self.spot_radius / away
        if self.drift_max is not None and drift >= self.drift_max:
            if not self.soft_gates:
                return 0.0
            scale *= self.drift_max / drift
        if h > self.h_stimulus:
            return scale * self.k_h * (h - self.h_stimulus) ** 3
        if h < self.h_penalty:
            return self.k_h * (h - self.h_penalty) ** 3
        return 0.0

    def _reward_angular(self, w) -> float:
        """eq. (5): penalise pelvis rotation about every axis."""
        return -self.k_a * (abs(w[0]) + abs(w[1]) + abs(w[2]))

    def _reward_fall(self, fell: bool) -> float:
        """eq. (6): the fall penalty P_fall."""
        return -self.p_fall if fell else 0.0

    # ------------------------------------------------------------------ render
    def render(self):
        c = self._c
        pelvis = self._link_states(self._robot, [self._ref])[0][4]
        if self.render_mode == "human":
            pb.resetDebugVisualizerCamera(2.0, 0.0, -10.0, (pelvis[0], pelvis[1], 0.6), **c)
            time.sleep(self.control_dt)
            return None
        if self.render_mode != "rgb_array":
            return None
        w, h = self.render_size
        target = (pelvis[0], pelvis[1], 0.7)
        view = pb.computeViewMatrixFromYawPitchRoll(target, 2.6, self.camera_yaw_deg, -5.0, 0.0, 2, **c)
        proj = pb.computeProjectionMatrixFOV(50.0, w / h, 0.05, 20.0, **c)
        img = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER, **c)[2]
        return np.asarray(img, dtype=np.uint8).reshape(h, w, 4)[:, :, :3]

    def close(self) -> None:
        if getattr(self, "_cid", -1) >= 0 and self._owns_world:
            self._world.close()
        self._cid = -1


def step_robots(envs: list[RangerJumpEnv], actions) -> list[tuple]:
    """One control step of robots that share a World (or of one env in its own): eq. (7) maps each action,
    then every physics substep applies eq. (8), the PD torque within the motor's limits, recomputed from the
    joint states, to every robot, and steps the world once. Returns each env's (obs, reward, terminated,
    truncated, info). `RangerJumpEnv.step` is this with one env: one implementation of the equations.

    eq. (8) per joint: `T_PD = kp (q_target - q) - kd q_dot`, clipped to the torque-speed line
    `[-T_max (1 + q_dot / w0), T_max (1 - q_dot / w0)]` (motor_no_load_speed w0) and then to
    `+-T_lim_i`; T_max = torque_limit x motor_strength. With action_delay the first substeps of a step
    track the last step's command.

    The law runs in plain Python, robot by robot: with 3 to 32 joints per substep that is faster than numpy,
    whose fixed cost per operation (about 0.5 us, some 18 of them a substep) exceeds the arithmetic: a numpy
    version of this loop cost 79-208 us per env step (a group of 4 robots, one alone), this one 44-74 us,
    timers on (benchmark.py --only env shows where a step's time goes)."""
    world = envs[0]._world
    if any(env._world is not world for env in envs):
        raise ValueError("step_robots: the envs must share one World")
    commands = [env._begin_step(a) for env, a in zip(envs, actions)]
    # per robot, per joint: (kp, kd, T_max, w0, target, bound) of eq. (8)
    rows = [list(zip(env.kp, env.kd, [env.torque_limit * env.motor_strength] * len(env._joints),
                     [env.motor_no_load_speed] * len(env._joints), target, bound))
            for env, (target, bound, _) in zip(envs, commands)]  # fmt: skip
    # a delayed action: the first substeps track the last step's command (at an episode's first step, the new)
    delays = [env._delay_substeps if before is not None else 0 for env, (_, _, before) in zip(envs, commands)]
    late = max(delays)
    if late:
        rows_now = rows
        rows_before = [[(*row[:4], t, b) for row, t, b in zip(now, *before)] if before is not None else now
                       for now, (_, _, before) in zip(rows, commands)]  # fmt: skip
    pushed = [env for env in envs if env._push is not None]  # set for the whole step by _update_push
    watched = [env for env in envs if env.watch_substep_contacts]
    robots = [(env._joint_states, env._motor, env._robot, env._joints) for env in envs]
    torque_control = pb.TORQUE_CONTROL
    taus: list[list[float]] = []
    for sub in range(envs[0].substeps):
        if late and sub <= late:
            rows = [b if sub < d else a for a, b, d in zip(rows_now, rows_before, delays)]
        for env in pushed:  # external forces last one stepSimulation
            env._apply_push()
        taus = []
        for (read, motor, robot, joints), law in zip(robots, rows):
            tau = []
            for s, (kp, kd, tmax, w0, target, bound) in zip(read(robot, joints), law):
                q, qd = s[0], s[1]
                t = kp * (target - q) - kd * qd
                if w0 is not None:  # voltage limit: torque-speed line, driving falls, braking rises
                    hi, lo = tmax * (1.0 - qd / w0), -tmax * (1.0 + qd / w0)
                    t = hi if t > hi else (lo if t < lo else t)
                tau.append(bound if t > bound else (-bound if t < -bound else t))
            motor(robot, joints, torque_control, forces=tau)
            taus.append(tau)
        world.step()
        for env in watched:
            env._touched = env._touched or bool(env._contacts(env._robot, env._plane))
    return [env._end_step(tau) for env, tau in zip(envs, taus)]


def scripted_jump(env: RangerJumpEnv, t: float) -> np.ndarray:
    """A hand-written open-loop crouch-and-extend jump: the action at time t [s] of an episode.

    Crouch slowly (0-0.4 s) and hold (0.4-0.7 s) at half torque, extend knee and ankle at full
    torque for 0.2 s (hip at half, so the reaction does not spin the pelvis), then hold the
    standing pose for landing. Tests and benchmarks use it as a robot that really jumps.
    """
    stand, crouch = np.array(STANDING_POSE_DEG), np.array([40.0, -80.0, 40.0])
    if t < 0.4:
        return env.action_for(stand + (crouch - stand) * t / 0.4, 0.5)
    if t < 0.7:
        return env.action_for(crouch, 0.5)
    if t < 0.9:
        n = len(env._joints)
        share = [0.5, 1.0, 1.0] if n == 3 else [1.0, 0.5, 1.0, 1.0] * 2
        return env.action_for((0.0, 0.0, -30.0), share)
    return env.action_for(stand, 0.5)


def quick_jump(env: RangerJumpEnv, t: float) -> np.ndarray:
    """A second, different open-loop jump: a shallower and quicker crouch (0.3 s at 0.6 share), a
    0.16-s push with knee and ankle at full torque and the hip at 0.7, then a bent-knee landing pose."""
    stand, dip = np.array(STANDING_POSE_DEG), np.array([30.0, -60.0, 30.0])
    if t < 0.3:
        return env.action_for(stand + (dip - stand) * t / 0.3, 0.6)
    if t < 0.4:
        return env.action_for(dip, 0.6)
    if t < 0.56:
        n = len(env._joints)
        share = [0.7, 1.0, 1.0] if n == 3 else [1.0, 0.7, 1.0, 1.0] * 2
        return env.action_for((5.0, 0.0, -20.0), share)
    return env.action_for((20.0, -40.0, 20.0), 0.6)


SCRIPTED_JUMPS = {"crouch": scripted_jump, "quick": quick_jump}


for _legs, _id in ((1, "RangerJump1Leg-v0"), (2, "RangerJump2Leg-v0")):
    if _id not in gym.registry:
        gym.register(_id, entry_point="ranger_env:RangerJumpEnv", kwargs={"legs": _legs})
