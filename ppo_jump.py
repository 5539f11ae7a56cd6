"""PPO for the Ranger Max high jump, with the "recovery from injury" torque-limit curriculum.

One file, CleanRL style (cleanrl/ppo_continuous_action.py): Args -> envs -> Agent -> loop of
rollout, GAE, clipped-surrogate epochs, logs, checkpoints and the paper's 30-second jump test.

    python ppo_jump.py --legs 1 --t-e 100 --t-a 50     # 10M steps at 100 N·m, then 20M at 50 N·m
    python ppo_jump.py --legs 1 --t-a 100              # plain training at 100 N·m
    python ppo_jump.py --jump-test runs/RUN/checkpoints/ckpt_030003200.pt --gui

The paper is "Recovery from Injury: Learning Bipedal Jumping Skills with a Motor Output Torque
Limit Curriculum"; eq. (n) below refers to it.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing as mp
import multiprocessing.connection
import os
import pickle
import platform
import shlex
import signal
import subprocess
import sys
import tempfile
import time

try:
    import fcntl  # Linux and macOS: the run folder's lock
except ImportError:  # Windows: no lock
    fcntl = None
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import tyro

from evaluate import describe_jump_test, jump_test
from ranger_env import (
    ENV_ARGS,
    NOT_ENV_KWARGS,
    REWARD_TERMS,
    SWITCH_ARGS,
    RangerJumpEnv,
    check_env_args,
    mirror_maps,
    obs_layout,
    resolved_config,
)


@dataclass
class Args:
    # --- experiment (paper Sect. 5)
    legs: int = 1
    """1: the planar one-legged robot; 2: the 3-D two-legged robot"""
    t_a: float = 50.0
    """T_A, the actual motor torque limit [N·m]: stage 2, plain training and every jump test"""
    t_e: float | None = None
    """T_E, the enlarged torque limit of curriculum stage 1 [N·m]; unset or equal to --t-a: plain training"""
    curriculum_steps: int | None = None
    """steps of stage 1 (at T_E) before every env switches to T_A; default: a third of --total-timesteps
    (the paper's 10M of 30M). Plain training has no stage 1, but its reward switch is placed from it as in
    the curriculum run of the same length (see --reward-switch-steps)"""
    total_timesteps: int = 30_000_000
    """total environment steps, both stages together"""
    seed: int = 1
    """seed of torch, numpy and the environments"""
    env_kwargs: str = "{}"
    """JSON object of extra RangerJumpEnv keyword arguments (reward constants, gains, rates), e.g. '{"k_h": 50}';
    a new two-legged run adds {"randomize_dynamics": 0.15, "heading_frame": true, "theta_d_clip": 25,
    "observe_spot": true} where not given (see TRAIN_ENV_DEFAULTS)"""
    switch_env_kwargs: str = "auto"
    """JSON object of reward constants (k_h, h_stimulus, h_penalty, v_max, yaw_max, spot_radius, drift_max,
    soft_gates, soft_yaw, k_a, p_fall) and the training episode's length (max_episode_seconds) that change at
    --reward-switch-steps, in plain training too (so that a run
    without the curriculum is paid as one with it); "auto": the robot's own (two legs: {"v_max": 0.3,
    "yaw_max": 20, "spot_radius": 0.25, "drift_max": 0.03, "soft_gates": true}, see SWITCH_DEFAULTS; one leg: none)"""
    reward_switch_steps: int | None = None
    """the step from which --switch-env-kwargs hold; default: --curriculum-steps plus a seventh of the rest
    for two legs (4M of 10M with --curriculum-steps 3000000, 1M steps after the torque switch), so that the
    robot has learned to jump with the real motors before it is paid only for jumps in place, and then has
    most of stage 2 to learn to stay in place; halfway through stage 2 for one leg (see REWARD_SWITCH_AT).
    --resume may move it while neither the old step nor the new one has been reached, and change
    --switch-env-kwargs while the switch is ahead (both recorded in config.json)"""

    # --- run folder, logs, checkpoints
    results_dir: str = "runs"
    """where the run folder is made (results/ holds the project's committed reference runs)"""
    run_name: str | None = None
    """run folder name; default: from legs, limits and seed, e.g. 1leg_te100_ta50_s1"""
    save_every: int = 5_000_000
    """steps between checkpoints (each gets a jump test); one is also written at the end"""
    eval_seconds: float = 30.0
    """length of the jump test at T_A [s]"""
    resume: bool = False
    """continue the run in the run folder from its last checkpoint"""
    init_from: str | None = None
    """start this new run from a checkpoint's policy, value network and reward scale (fine-tuning, e.g. onto
    other motors or another reward); its steps, learning-rate schedule and optimizer start afresh. The
    checkpoint must be of the same robot, network size and --exploration"""
    tensorboard: bool = True
    """also write TensorBoard events into the run folder"""

    # --- vectorised environments
    num_envs: int = 16
    """parallel environments"""
    env_groups: int = 4
    """the envs are stepped in this many groups; while one group steps, the policy acts for another
    (double-buffered sampling). The numbers depend on it, never on --cpus or --num-workers"""
    cpus: int = 0
    """cores this run may use; 0: the cores this process may run on (Slurm: SLURM_CPUS_PER_TASK), shared
    equally with the other ppo_jump.py runs already going on this machine"""
    num_workers: int | None = None
    """processes that step the env groups while the trainer computes actions; 0: the trainer steps them
    itself; default: one per core (0 with one core), at most one per group"""
    update_threads: int = 1
    """torch threads of the PPO update (the rollout uses one); the float sums, and so the numbers, depend on it"""

    # --- PPO (eq. (1)) hyperparameters
    num_steps: int = 256
    """steps per env per rollout (batch = num_envs x num_steps)"""
    learning_rate: float = 3e-4
    """Adam learning rate at the start"""
    anneal_lr: bool = True
    """anneal the learning rate linearly over the run, from --learning-rate to --anneal-lr-to times it"""
    anneal_lr_to: float | None = None
    """the fraction of --learning-rate the anneal ends at (0: at 0; 1: no anneal); default: the robot's own,
    0 for one leg, 0.333 for two (see ANNEAL_LR_TO)"""
    gamma: float = 0.995
    """discount factor"""
    gae_lambda: float = 0.95
    """lambda of generalised advantage estimation"""
    num_minibatches: int = 4
    """minibatches per epoch"""
    update_epochs: int = 10
    """epochs over each rollout"""
    norm_adv: bool = True
    """normalise advantages per minibatch"""
    clip_coef: float = 0.2
    """epsilon of the clipped surrogate objective, eq. (1)"""
    clip_vloss: bool = True
    """clip the value loss like the policy"""
    ent_coef: float = 0.0
    """entropy bonus coefficient"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 0.5
    """gradient clipping norm"""
    target_kl: float | None = None
    """stop an update's epochs early when the approximate KL exceeds this"""
    hidden: int = 128
    """units of each of the two hidden layers of actor and critic (ML-Agents' default)"""
    init_log_std: float = -0.5
    """initial log standard deviation of the Gaussian policy"""
    init_action: str = "auto"
    """the untrained actor's mean action: "zero" (every joint target at mid-range, torque share 0.5),
    "standing" (the joint targets of the standing pose, torque share 0.5: exploration then starts from
    a robot that stands instead of one that falls at once) or "auto": standing for two legs, zero for one"""
    norm_reward: bool = True
    """scale rewards by a running std of the discounted return (kept in the checkpoint)"""
    exploration: str = "auto"
    """the policy's Gaussian noise: "independent" per action value, or (two legs) "mirror": along directions in
    which both legs do alike (as mirror images) and in which they differ, the latter starting with e^-1 of the
    former's std; the mean action is the same network either way. "auto": mirror for two legs, independent
    for one"""
    symmetric_policy: str = "auto"
    """"on" (two legs): a policy that is its own mirror image, so that it acts on the mirrored state (left
    and right legs swapped) with the mirrored action, and a critic that values both alike: each network is
    the average of itself on the state and, mirrored back, on the mirrored state. "off": one network as it
    is. "auto": on for two legs, off for one (which has no mirror image)"""

    # --- jump test of a checkpoint from the command line
    jump_test: str | None = None
    """path of a checkpoint: run only its jump test at T_A and exit"""
    gui: bool = False
    """with --jump-test: watch it in the PyBullet GUI"""
    gif: str | None = None
    """with --jump-test: save the test as a GIF at this path"""
    robustness: bool = False
    """with --jump-test: the robustness report (finer solves, friction, masses, motor strength, sensor noise,
    pushes, latency; reset seeds 0-4) written into the checkpoint's run folder as robustness.md and .json"""
    test_seeds: int = 0
    """with --jump-test: repeat the test from reset seeds 0 .. N-1 and print how many fell (how
    reliable the policy is); 0: one test from the run's seed, as in eval.csv"""

    # --- derived at run time
    batch_size: int = field(default=0, init=False)
    minibatch_size: int = field(default=0, init=False)
    num_iterations: int = field(default=0, init=False)

    @property
    def curriculum(self) -> bool:
        return self.t_e is not None and self.t_e != self.t_a

    def default_run_name(self) -> str:
        limits = f"te{self.t_e:g}_ta{self.t_a:g}" if self.curriculum else f"ta{self.t_a:g}"
        return f"{self.legs}leg_{limits}_s{self.seed}"


class UsageError(Exception):
    """A mistake of the user's: printed as one line, exit code 2."""


RUNS_DIR = Path(tempfile.gettempdir()) / "ppo_jump_runs"  # one file per live run: how many share the machine


def lock_run_folder(run_dir: Path):
    """Make the run folder and lock it for this process (released when it ends, however it ends): a second
    trainer started on the same folder, by hand or by a sweep, gets a one-line error instead of writing into
    the same logs and checkpoints. Returns the open lock file (keep it)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    handle = open(run_dir / ".lock", "w")  # noqa: SIM115 (held open for the whole run)
    if fcntl is not None:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise UsageError(f"{run_dir} is being trained by another process right now: let it finish (or stop "
                             "it), or give this run another --run-name") from None  # fmt: skip
        except OSError:  # a file system without locks (some network mounts): train unlocked
            pass
    return handle


def other_live_runs() -> int:
    """How many other ppo_jump.py trainings are running on this machine (from their registry files)."""
    count = 0
    for path in RUNS_DIR.glob("*.run"):
        try:
            pid = int(path.stem)
            os.kill(pid, 0)
        except (ValueError, ProcessLookupError):
            path.unlink(missing_ok=True)  # a run that ended without cleaning up
            continue
        except PermissionError:
            pass  # alive, another user's
        count += pid != os.getpid()
    return count


def cpu_setup(args: Args) -> str:
    """Fill in --cpus, --num-workers and --update-threads that were left to detect; say what was chosen."""
    why = "--cpus"
    if args.cpus == 0:
        affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()  # Linux: ours
        cores = int(os.environ.get("SLURM_CPUS_PER_TASK", 0)) or affinity or 1
        others = other_live_runs()
        args.cpus = max(1, cores // (others + 1))
        why = f"{cores} core(s)" + (f" shared with {others} other run(s)" if others else "")
    if args.num_workers is None:
        args.num_workers = 0 if args.cpus == 1 else min(args.cpus, args.env_groups)
    where = f"{args.num_workers} env worker process(es)" if args.num_workers else "the trainer process"
    return (
        f"CPU budget {args.cpus} ({why}): {args.num_envs} envs in {args.env_groups} groups stepped by {where}, "
        f"{args.update_threads} PPO-update thread(s)"
    )


def torque_limit_at(global_step: int, args: Args) -> tuple[int, float]:
    """The "recovery from injury" curriculum (Sect. 4.3): (stage, T_max) for an env step.

    Stage 1 trains with the enlarged limit T_E for the first `curriculum_steps` steps; from then on,
    stage 2, the same policy runs on the real motors' T_A: its torque-limit outputs, shares of T_max
    by eq. (7), now bound each torque to +-share x T_A (eq. (8)). Plain training is stage 1 at T_A
    throughout.
    """
    if args.curriculum and global_step >= args.curriculum_steps:
        return 2, args.t_a
    return 1, args.t_e if args.curriculum else args.t_a


INIT_ACTIONS = ("auto", "zero", "standing")

# --switch-env-kwargs auto: the reward each robot gets from --reward-switch-steps on. Two legs: once it has
# learned to jump at T_A, the 3-D robot is paid only for jumps in place and facing ahead: a pelvis speed
# under 0.3 m/s, within 20 degrees of d, within 0.25 m of its start, and a pelvis velocity averaged over
# 2 s (ranger_env.DRIFT_SECONDS) under 0.03 m/s. Without gates its jumps drifted 2-10 m and turned by
# about 50 degrees in 30 s. The speed gate alone cannot stop a drift: the pelvis sways faster than any
# speed that still pays a hop (in 86 % of its steps faster than 0.08 m/s) while it drifts by only
# 0.02-0.04 m/s; the averaged gate sees the drift and not the sway. From the start, a speed gate made it
# timid (it learned to stand still before it jumped); at the torque switch itself the gates withheld almost
# all of its height reward (the jumps learned at T_E do not pass them), so they come later (REWARD_SWITCH_AT).
# Even there its jumps drifted about 7x drift_max, and gates that withhold the reward left it almost no
# signal of which jumps drifted less; gates that scale the reward (soft_gates) did (from the same 6.0M
# checkpoint: 5 of 5 jump tests landed, 0.22 m high, against 4 of 5 and 0.18 m).
SWITCH_DEFAULTS: dict[int, dict[str, Any]] = {
    1: {},
    2: {"v_max": 0.3, "yaw_max": 20.0, "spot_radius": 0.25, "drift_max": 0.03, "soft_gates": True},
}

# --reward-switch-steps default per robot: the switch comes 1/N of the way into stage 2 (plain runs: into
# the last two thirds, as a curriculum's). Two legs: a seventh (4M of 10M). Halfway (6.5M), 3.5M steps were
# left to learn to stay in place and face ahead, and the 10M runs ended still learning it: fine-tuned 1M
# more steps under the same gates, one turned half as much (median yaw drift 24-30 degrees instead of 49
# over 30 s). At a third (5.33M), 0 of 2 seeds ended in place. At the torque switch itself the gates
# withheld nearly all of the height reward while the robot relearned to jump at T_A. One leg: halfway.
REWARD_SWITCH_AT = {1: 2, 2: 7}

# --anneal-lr-to default per robot. Two legs: the 3-D robot still has to learn to land its jumps after the
# reward switch. With the rate annealed to 0 (and the earlier,
# looser gates), 34 % of its training episodes still ended in a fall at 10M steps; ending at a third of
# the start rate (with a tighter speed gate), 7 %.
ANNEAL_LR_TO = {1: 0.0, 2: 0.333}

# What a new run adds to --env-kwargs (where not given) per robot: options of training and of what the
# policy observes, not of the robot (config.json records them, and every jump test replays them). Two legs:
# - randomize_dynamics 0.15: every episode scales the ground's friction, the links' masses and the motors'
#   strength by up to 15 % (jump tests never do), so that its landings cannot rest on one exact set of
#   dynamics. Fine-tuning the same policy for 1M steps at T_A without it, 4 of 5 jump tests landed; with
#   it, 5 of 5.
# - heading_frame, theta_d_clip 25: link orientations and angular velocities about axes that turn with the
#   robot, and the heading error seen no larger than 25 degrees. In the paper's world frame, a robot turned
#   by 80 degrees or more (which a 30-s test sometimes reaches, and a 10-s training episode facing d seldom
#   does) sees inputs it was never trained on: a symmetric policy started turned by 81-134 degrees fell
#   within 2 flights in 3 of 3 tests; given these inputs instead, it turned back and landed 31-35 flights.
# - observe_spot: the pelvis' horizontal offset from where the episode started, in the heading frame (2
#   more inputs, clipped to +-1 m). The paper's observation has velocities only, so a policy paid for
#   jumping in place cannot see how far it has drifted: without it, 2 of 3 seeds drifted 1.0-3.2 m in 30 s;
#   with it (and the same reward), 0.25-0.98 m.
TRAIN_ENV_DEFAULTS: dict[int, dict[str, Any]] = {
    1: {},
    2: {"randomize_dynamics": 0.15, "heading_frame": True, "theta_d_clip": 25.0, "observe_spot": True},
}


def resolved_exploration(legs: int, exploration: str) -> str:
    """--exploration auto: mirror-image noise for the 3-D robot (independent noise knocks it sideways, and its
    jump tests never landed), independent for the planar one, as it always has."""
    if exploration != "auto":
        return exploration
    return "mirror" if legs == 2 else "independent"


def resolved_anneal_lr_to(legs: int, anneal_lr_to: float | None) -> float:
    return ANNEAL_LR_TO.get(legs, 0.0) if anneal_lr_to is None else anneal_lr_to


def resolved_env_kwargs(legs: int, text: str) -> str:
    """--env-kwargs of a new run with the robot's TRAIN_ENV_DEFAULTS added where not given (as JSON text)."""
    defaults = TRAIN_ENV_DEFAULTS.get(legs, {})
    return json.dumps({**defaults, **parse_env_kwargs(text)}) if defaults else text


def resolved_switch_env_kwargs(legs: int, text: str) -> str:
    return json.dumps(SWITCH_DEFAULTS.get(legs, {})) if text == "auto" else text


def resolved_curriculum_steps(args: Args) -> int:
    return max(1, args.total_timesteps // 3) if args.curriculum_steps is None else args.curriculum_steps


def resolved_reward_switch_steps(args: Args) -> int:
    if args.reward_switch_steps is not None:
        return args.reward_switch_steps
    curriculum_steps = resolved_curriculum_steps(args)
    return curriculum_steps + max(0, args.total_timesteps - curriculum_steps) // REWARD_SWITCH_AT.get(args.legs, 2)


EXPLORATIONS = ("auto", "independent", "mirror")
MIRROR_DIFF_LOG_STD = -1.0  # --exploration mirror: the "legs differ" noise starts at e^-1 of the "alike" noise


def mirror_basis(act_dim: int) -> np.ndarray:
    """Orthonormal directions of the two-legged action (columns): first how both legs act alike, as
    mirror images (4 joint targets, 4 torque shares), then how they differ (the same 8). HAA targets
    mirror with a sign (left (-20, 0) and right (0, 20) degrees map -1..1 onto mirror-image angles
    when negated); every other target and share maps onto itself."""
    per_leg = act_dim // 4  # joints per leg: targets of both legs, then shares of both legs
    basis = np.zeros((act_dim, act_dim))
    col = 0
    for alike in (1.0, -1.0):
        for block in (0, 2 * per_leg):  # joint targets, torque shares
            for j in range(per_leg):
                mirror = -1.0 if (block == 0 and j == 0) else 1.0
                basis[block + j, col] = 1.0 / math.sqrt(2.0)
                basis[block + per_leg + j, col] = alike * mirror / math.sqrt(2.0)
                col += 1
    return basis


SYMMETRIC_POLICIES = ("auto", "on", "off")


def resolved_symmetric_policy(legs: int, symmetric_policy: str | bool) -> bool:
    """--symmetric-policy auto: on for the 3-D robot (without it, each seed's policy turns to a side of its
    own, and one seed without it jumped 0.22 m where with it 0.38 m), off for the planar one, which has no
    mirror image. A bool is a run's own, from its config.json."""
    if isinstance(symmetric_policy, bool):
        return symmetric_policy
    return legs == 2 if symmetric_policy == "auto" else symmetric_policy == "on"


def resolved_init_action(legs: int, init_action: str) -> str:
    """--init-action auto: the 3-D robot starts from a standing policy (at mid-range it falls within a
    third of a second and learns to crouch, not to jump); the planar one from zero, as it always has."""
    if init_action != "auto":
        return init_action
    return "standing" if legs == 2 else "zero"


def check_args(args: Args) -> dict[str, Any]:
    """Validate the flags; return the parsed env kwargs."""
    if args.legs not in (1, 2):
        raise UsageError(f"--legs must be 1 or 2, got {args.legs}")
    if not (math.isfinite(args.t_a) and args.t_a > 0):
        raise UsageError(f"--t-a must be a torque limit > 0 N·m, got {args.t_a}")
    if args.t_e is not None and not (math.isfinite(args.t_e) and args.t_e >= args.t_a):
        raise UsageError(f"--t-e must be >= --t-a ({args.t_a} N·m): the curriculum starts stronger, got {args.t_e}")
    if args.total_timesteps <= 0:
        raise UsageError(f"--total-timesteps must be > 0, got {args.total_timesteps}")
    curriculum_steps = resolved_curriculum_steps(args)
    if curriculum_steps <= 0:
        raise UsageError(f"--curriculum-steps must be > 0, got {curriculum_steps}")
    if args.reward_switch_steps is not None and args.reward_switch_steps < 0:
        raise UsageError(f"--reward-switch-steps must be >= 0, got {args.reward_switch_steps}")
    if args.curriculum and not 0 < curriculum_steps < args.total_timesteps:
        raise UsageError(
            f"--curriculum-steps must lie between 0 and --total-timesteps ({args.total_timesteps}), "
            f"got {curriculum_steps}"
        )
    for name in ("num_envs", "num_steps", "num_minibatches", "update_epochs", "save_every"):
        if getattr(args, name) <= 0:
            raise UsageError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    if args.anneal_lr_to is not None and not (math.isfinite(args.anneal_lr_to) and 0.0 <= args.anneal_lr_to <= 1.0):
        raise UsageError(f"--anneal-lr-to must be a fraction between 0 and 1, got {args.anneal_lr_to}")
    for name, ok, allowed in (
        ("learning_rate", args.learning_rate > 0, "> 0"),
        ("gamma", 0 < args.gamma <= 1, "in (0, 1]"),
        ("gae_lambda", 0 <= args.gae_lambda <= 1, "in [0, 1]"),
        ("clip_coef", args.clip_coef > 0, "> 0"),
        ("ent_coef", args.ent_coef >= 0, ">= 0"),
        ("vf_coef", args.vf_coef > 0, "> 0"),
        ("max_grad_norm", args.max_grad_norm > 0, "> 0"),
        ("init_log_std", True, "a finite number"),
    ):
        if not (math.isfinite(getattr(args, name)) and ok):
            raise UsageError(f"--{name.replace('_', '-')} must be {allowed}, got {getattr(args, name)}")
    if args.target_kl is not None and not (math.isfinite(args.target_kl) and args.target_kl > 0):
        raise UsageError(f"--target-kl must be > 0 (or left out: no early stop), got {args.target_kl}")
    if args.hidden <= 0:
        raise UsageError(f"--hidden must be > 0 units, got {args.hidden}")
    if args.cpus < 0:
        raise UsageError(f"--cpus must be >= 0 (0: detect), got {args.cpus}")
    if args.update_threads <= 0:
        raise UsageError(f"--update-threads must be > 0, got {args.update_threads}")
    if not 1 <= args.env_groups <= min(args.num_envs, 255):
        raise UsageError(f"--env-groups must be between 1 and --num-envs ({args.num_envs}, at most 255), "
                         f"got {args.env_groups}")  # fmt: skip
    if args.num_workers is not None and not 0 <= args.num_workers <= args.env_groups:
        raise UsageError(
            f"--num-workers must be between 0 and --env-groups ({args.env_groups}), got {args.num_workers}"
        )
    if not (math.isfinite(args.eval_seconds) and args.eval_seconds > 0):
        raise UsageError(f"--eval-seconds must be a finite number > 0, got {args.eval_seconds}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.init_action not in INIT_ACTIONS:
        raise UsageError(f"--init-action must be one of {', '.join(INIT_ACTIONS)}, got {args.init_action!r}")
    if args.exploration not in EXPLORATIONS:
        raise UsageError(f"--exploration must be one of {', '.join(EXPLORATIONS)}, got {args.exploration!r}")
    if args.exploration == "mirror" and args.legs != 2:
        raise UsageError("--exploration mirror needs two legs (--legs 2): the one-legged robot has no mirror image")
    if not isinstance(args.symmetric_policy, bool) and args.symmetric_policy not in SYMMETRIC_POLICIES:
        raise UsageError(f"--symmetric-policy must be one of {', '.join(SYMMETRIC_POLICIES)}, "
                         f"got {args.symmetric_policy!r}")  # fmt: skip
    if args.symmetric_policy in ("on", True) and args.legs != 2:
        raise UsageError("--symmetric-policy on needs two legs (--legs 2): the one-legged robot has no mirror image")
    if args.init_from is not None and not args.resume and not Path(args.init_from).is_file():  # a resume never reads it
        raise UsageError(f"--init-from: checkpoint {args.init_from} does not exist")
    if (args.num_envs * args.num_steps) % args.num_minibatches:
        raise UsageError(
            f"--num-minibatches ({args.num_minibatches}) must divide num_envs x num_steps "
            f"({args.num_envs * args.num_steps})"
        )
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    full_env_config(args.legs, args.t_a, env_kwargs)  # a bad value is --env-kwargs' fault, not the switch's
    if args.switch_env_kwargs != "auto":
        switch = parse_switch_env_kwargs(args.switch_env_kwargs)
        try:
            check_env_args({**resolved_config({**env_kwargs, "legs": args.legs}), **switch})
        except ValueError as e:
            raise UsageError(f"--switch-env-kwargs: {e}") from None
    return env_kwargs


def _json_object(text: str, flag: str, example: str) -> dict[str, Any]:
    """A flag's JSON object, or a one-line UsageError saying what is wrong."""
    try:
        kwargs = json.loads(text)
    except json.JSONDecodeError as e:
        raise UsageError(f"{flag} must be a JSON object, e.g. '{example}': {e}") from None
    if not isinstance(kwargs, dict):
        raise UsageError(f"{flag} must be a JSON object, got {text!r}")
    return kwargs


def parse_switch_env_kwargs(text: str) -> dict[str, Any]:
    kwargs = _json_object(text, "--switch-env-kwargs", '{"v_max": 0.3}')
    unknown = sorted(set(kwargs) - set(SWITCH_ARGS))
    if unknown:
        raise UsageError(f"--switch-env-kwargs: {unknown} cannot change mid-run; allowed: {list(SWITCH_ARGS)}")
    return kwargs


def parse_env_kwargs(text: str) -> dict[str, Any]:
    kwargs = _json_object(text, "--env-kwargs", '{"k_h": 50}')
    allowed = set(ENV_ARGS) - set(NOT_ENV_KWARGS)
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise UsageError(f"--env-kwargs: unknown argument(s) {unknown}; allowed: {sorted(allowed)}")
    return kwargs


JSON_FLAGS = {"env_kwargs": parse_env_kwargs, "switch_env_kwargs": parse_switch_env_kwargs}  # text flag -> parser


# Flags that say where and how fast a run goes, not what it learns: a resumed run takes these from
# the command line and every other setting from its config.json. (--env-groups and --update-threads
# change the float rounding, and so the numbers, but not the algorithm; --cpus and --num-workers change
# nothing but the speed.)
RUN_ONLY_FLAGS = (
    "results_dir",
    "run_name",
    "resume",
    "cpus",
    "env_groups",
    "num_workers",
    "update_threads",
    "tensorboard",
    "jump_test",
    "gui",
    "gif",
    "test_seeds",
    "robustness",
    "batch_size",
    "minibatch_size",
    "num_iterations",
)


# The learning settings (what the policy learns with, beside the experiment and the env): config.json
# keeps them under "ppo" too, so that tools compare runs without a hand-kept list of flags.
PPO_SETTINGS = ("num_envs", "num_steps", "learning_rate", "anneal_lr", "anneal_lr_to", "gamma", "gae_lambda",
                "num_minibatches", "update_epochs", "norm_adv", "clip_coef", "clip_vloss", "ent_coef", "vf_coef",
                "max_grad_norm", "target_kl", "hidden", "init_log_std", "init_action", "norm_reward", "exploration",
                "symmetric_policy", "eval_seconds")  # fmt: skip
# What a run saved before a setting existed ran with: a resumed old run keeps it (not today's default).
SETTINGS_BEFORE_THEY_EXISTED = {"anneal_lr_to": 0.0, "exploration": "independent", "switch_env_kwargs": "{}",
                                "init_from": None, "symmetric_policy": False}


def flags_given(argv: Sequence[str]) -> frozenset[str]:
    """The Args fields a command line names (`--t-a 50`, `--t-a=50`, `--no-anneal-lr`): a resume refuses a flag
    given with another value than the run's even where that value is the default."""
    names = {f.name for f in fields(Args)}
    given = set()
    for token in argv:
        if token == "--":
            break
        name = token[2:].split("=", 1)[0].replace("-", "_") if token.startswith("--") else ""
        name = name[3:] if name not in names and name.startswith("no_") else name
        if name in names:
            given.add(name)
    return frozenset(given)


def resume_settings(args: Args, saved: dict[str, Any], global_step: int | None = None,
                    given_flags: frozenset[str] | None = None) -> None:  # fmt: skip
    """Set every training setting of `args` to the saved run's; refuse a flag given with another value (but a
    longer run, and a reward switch moved or changed before it has happened, at `global_step`). `given_flags`:
    the flags the command line named (`flags_given`); None: those whose value is not the default."""
    defaults = Args()
    if "reward_switch_steps" not in saved and "curriculum_steps" in saved:  # made before the flag: it switched
        saved["reward_switch_steps"] = saved["curriculum_steps"]  # the reward with the torque limit
    # the reward switch may move, or its reward change, while neither its old step nor a new one is reached
    steps = [s for s in (saved.get("reward_switch_steps"), args.reward_switch_steps) if s is not None]
    switch_ahead = global_step is not None and bool(steps) and global_step < min(steps)
    for f in fields(Args):
        if f.name in RUN_ONLY_FLAGS or (f.name not in saved and f.name not in SETTINGS_BEFORE_THEY_EXISTED):
            continue
        given, old = getattr(args, f.name), saved.get(f.name, SETTINGS_BEFORE_THEY_EXISTED.get(f.name))
        if f.name in JSON_FLAGS:  # saved parsed, given as JSON text
            parse, text = JSON_FLAGS[f.name], given
            old = old if isinstance(old, dict) else parse(old)
            given = old if given == "auto" else parse(given)
            if f.name == "env_kwargs" and given != old and parse(resolved_env_kwargs(saved["legs"], text)) == old:
                given = old  # the run's own flag, to which its first start added the robot's TRAIN_ENV_DEFAULTS
            default = {}
        else:
            default = getattr(defaults, f.name)
        if f.name == "symmetric_policy" and given in ("on", "off"):  # saved as a bool
            given = given == "on"
        if given_flags is None or (given == default and default in (None, "auto", {})):  # "resolve it": the run's
            named = given != default
        else:
            named = f.name in given_flags
        if f.name == "total_timesteps" and named and given > old:  # a longer run: allowed, recorded
            print(f"extending the run from {old:,} to {given:,} steps; the learning-rate schedule is stretched over "
                  "the new length from here on (recorded in config.json)", flush=True)  # fmt: skip
            saved.setdefault("extended", []).append({"from": old, "to": given})
            saved["total_timesteps"] = given
            continue
        if f.name == "switch_env_kwargs" and given != old and switch_ahead:  # not paid yet: may change
            print(f"changing the reward from step {saved['reward_switch_steps']:,} from {old} to {given} (not reached "
                  "yet; recorded in config.json)", flush=True)  # fmt: skip
            saved.setdefault("switch_changed", []).append({"at_step": global_step, "from": old, "to": given})
            saved["switch_env_kwargs"] = given
            setattr(args, f.name, json.dumps(given))
            continue
        if f.name == "reward_switch_steps" and given is not None and given != old and switch_ahead:
            print(f"moving the reward switch from step {old:,} to {given:,} (neither reached yet; recorded in "
                  "config.json)", flush=True)  # fmt: skip
            saved.setdefault("rescheduled", []).append({"at_step": global_step, "from": old, "to": given})
            saved["reward_switch_steps"] = given
            continue
        if named and given != old:
            flag = "--" + f.name.replace("_", "-")
            raise UsageError(f"--resume: {flag} is {given} but the run was made with {old}; a run continues with "
                             "its own settings (leave the flag out, or start a new run with --run-name)")  # fmt: skip
        setattr(args, f.name, json.dumps(old) if f.name in JSON_FLAGS else old)


def full_env_config(legs: int, torque_limit: float, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Every RangerJumpEnv argument but legs, torque_limit and render_mode, defaults resolved: what
    config.json keeps, so a checkpoint replays in the env it was trained in even after a default changes."""
    args = resolved_config({**env_kwargs, "legs": legs, "torque_limit": torque_limit})
    try:
        check_env_args(args)
    except ValueError as e:
        raise UsageError(f"--env-kwargs: {e}") from None
    cfg = resolved_config(args)
    return {k: v for k, v in cfg.items() if k not in NOT_ENV_KWARGS}


def env_config_of(config: dict[str, Any]) -> dict[str, Any]:
    """The env a run was trained in, from its config.json (or checkpoint config)."""
    if "env_config" in config:
        return dict(config["env_config"])
    print(
        "warning: this run predates resolved env configs (config.json has only 'env_kwargs'); it is "
        "replayed under today's defaults, which may differ from those it was trained with",
        file=sys.stderr,
    )
    return dict(config.get("env_kwargs") or {})


# ============================================================================ vectorised envs
class EpisodeStats:
    """Running sums of one env's episode, reported when it ends."""

    TERMS = REWARD_TERMS

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.ret, self.length = 0.0, 0
        self.terms = dict.fromkeys(self.TERMS, 0.0)

    def add(self, reward: float, info: dict[str, Any]) -> None:
        self.ret += reward
        self.length += 1
        for k in self.terms:
            self.terms[k] += info.get(k, 0.0)

    def summary(self) -> dict[str, float]:
        return {"return": self.ret, "length": self.length, **self.terms}


class StepResult(NamedTuple):
    """One step of the envs (auto-reset: obs is the new episode's first after an episode end)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray  # a fall
    truncated: np.ndarray  # the time limit
    final_obs: np.ndarray  # the last observation of an episode that ended this step (else zeros)
    jump_height: np.ndarray
    episodes: list[dict[str, float]]  # summaries of the episodes that ended


class StepBuffers:
    """What the envs and the trainer exchange, one row per env, in shared memory: the trainer writes a
    group's actions, the process that steps the group writes its results, and only a one-byte message
    goes through a pipe (no pickling of arrays)."""

    FIELDS = {"actions": ("act", np.float32), "obs": ("obs", np.float32), "final_obs": ("obs", np.float32),
              "reward": (None, np.float64), "terminated": (None, np.bool_), "truncated": (None, np.bool_),
              "jump_height": (None, np.float64)}  # fmt: skip

    def __init__(self, num_envs: int, obs_dim: int, act_dim: int, ctx) -> None:
        self.shapes = {name: (num_envs, *({"act": (act_dim,), "obs": (obs_dim,), None: ()}[kind]))
                       for name, (kind, _) in self.FIELDS.items()}  # fmt: skip
        self.raw = {name: ctx.RawArray("b", int(np.prod(self.shapes[name])) * np.dtype(dtype).itemsize)
                    for name, (_, dtype) in self.FIELDS.items()}  # fmt: skip
        self.attach()

    def attach(self) -> None:
        for name, (_, dtype) in self.FIELDS.items():
            setattr(self, name, np.frombuffer(self.raw[name], dtype).reshape(self.shapes[name]))

    def __getstate__(self) -> dict:  # to a spawned worker: the shared memory, not copies of the views
        return {"shapes": self.shapes, "raw": self.raw}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.attach()


class EnvGroup:
    """Some envs stepped one after another, with auto-reset, reading actions from and writing results
    to rows `rows` of the step buffers; runs in a worker process or in the trainer."""

    def __init__(self, make_env, legs: int, torque_limit: float, env_kwargs: dict[str, Any], seeds: list[int],
                 buffers: StepBuffers, rows: slice) -> None:  # fmt: skip
        self.envs = [make_env(legs=legs, torque_limit=torque_limit, **env_kwargs) for _ in seeds]
        self.seeds, self.buf, self.rows = seeds, buffers, rows
        self.stats = [EpisodeStats() for _ in seeds]

    def reset(self) -> None:
        for s in self.stats:
            s.clear()
        for i, (env, seed) in enumerate(zip(self.envs, self.seeds)):
            self.buf.obs[self.rows.start + i] = env.reset(seed=seed)[0]

    def step(self) -> list[dict[str, float]]:
        """Step every env with its row of buffers.actions; returns the summaries of episodes that ended."""
        b, episodes = self.buf, []
        for i, env in enumerate(self.envs, start=self.rows.start):
            o, r, te, tr, info = env.step(b.actions[i])
            b.reward[i], b.terminated[i], b.truncated[i], b.jump_height[i] = r, te, tr, info["jump_height"]
            stats = self.stats[i - self.rows.start]
            stats.add(r, info)
            if te or tr:
                b.final_obs[i] = o
                episodes.append(stats.summary())
                stats.clear()
                o, _ = env.reset()
            b.obs[i] = o
        return episodes

    def set_torque_limit(self, t: float) -> None:
        for env in self.envs:
            env.set_torque_limit(t)

    def set_reward_args(self, changes: dict[str, Any]) -> None:
        for env in self.envs:
            env.set_reward_args(**changes)

    def torque_limits(self) -> list[float]:
        return [env.torque_limit for env in self.envs]

    def close(self) -> None:
        for env in self.envs:
            env.close()


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR2)
STEP = b"s"  # "step group g" is STEP + bytes([g]); the answer: bytes([g]) + the pickled episodes, if any ended


def _worker(conn, make_env, legs: int, torque_limit: float, env_kwargs: dict[str, Any],
            groups: dict[int, tuple[list[int], slice]], buffers: StepBuffers, parent: int) -> None:  # fmt: skip
    # Ctrl-C, and SIGTERM or SIGUSR2 sent to the whole process group (timeout, Slurm, kill -TERM -PGID),
    # are the trainer's to handle: it finishes the iteration with our help, checkpoints, and then closes us.
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    mine = {g: EnvGroup(make_env, legs, torque_limit, env_kwargs, seeds, buffers, rows)
            for g, (seeds, rows) in groups.items()}  # fmt: skip
    busy = 0.0  # seconds spent stepping envs
    try:
        while True:
            while not conn.poll(1.0):
                if os.getppid() != parent:  # the trainer was killed (kill -9): nobody will close us
                    return
            msg = conn.recv_bytes()
            if msg[:1] == STEP:
                t = time.perf_counter()
                episodes = mine[msg[1]].step()
                busy += time.perf_counter() - t
                conn.send_bytes(msg[1:2] + (pickle.dumps(episodes) if episodes else b""))
                continue
            cmd, data = pickle.loads(msg)
            if cmd == "close":
                break
            if cmd == "busy_seconds":
                conn.send(busy)
            elif cmd == "set_torque_limit":  # no answer: it is queued between steps; see VecEnv.torque_limits
                limit, groups = data
                for g in groups:
                    mine[g].set_torque_limit(limit)
            elif cmd == "set_reward_args":  # no answer either
                changes, groups = data
                for g in groups:
                    mine[g].set_reward_args(changes)
            else:
                conn.send({g: getattr(group, cmd)() for g, group in mine.items()})
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        for group in mine.values():
            group.close()


class VecEnv:
    """num_envs envs in `num_groups` fixed groups, stepped by `num_workers` worker processes (0: by the
    trainer itself, one group after another).

    Double-buffered sampling: each worker owns several groups, so while the trainer computes the
    actions of one group from its new observations, the worker is already stepping its next group,
    and it never waits for the policy. Actions and results travel through shared memory
    (StepBuffers); a pipe carries one byte per step.
    """

    def __init__(self, num_envs: int, num_groups: int, num_workers: int, legs: int, torque_limit: float, env_kwargs,
                 seed: int, make_env=RangerJumpEnv) -> None:  # fmt: skip
        probe = make_env(legs=legs, torque_limit=torque_limit, **env_kwargs)
        self.single_observation_space, self.single_action_space = probe.observation_space, probe.action_space
        probe.close()
        self.num_envs, self.num_groups, self.num_workers = num_envs, num_groups, num_workers
        bounds = np.cumsum([0] + [len(c) for c in np.array_split(np.arange(num_envs), num_groups)])
        self.rows = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        seeds = [list(range(seed + r.start, seed + r.stop)) for r in self.rows]
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        self.buf = StepBuffers(num_envs, self.single_observation_space.shape[0], self.single_action_space.shape[0],
                               ctx)  # fmt: skip
        self.local: dict[int, EnvGroup] = {}
        self.local_busy = 0.0
        self.local_done: list[tuple[int, list[dict[str, float]]]] = []  # stepped in-process, not yet waited for
        self.conns, self.procs, self.owner = [], [], {}
        self.in_flight: dict[Any, int] = {}  # steps sent to a worker and not yet answered
        if num_workers == 0:
            self.local = {g: EnvGroup(make_env, legs, torque_limit, env_kwargs, seeds[g], self.buf, self.rows[g])
                          for g in range(num_groups)}  # fmt: skip
        for w in range(num_workers):  # worker w steps groups w, w + num_workers, ...
            groups = {g: (seeds[g], self.rows[g]) for g in range(w, num_groups, num_workers)}
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, make_env, legs, torque_limit, env_kwargs, groups, self.buf,
                                                     os.getpid()), daemon=True)  # fmt: skip
            proc.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(proc)
            self.owner.update(dict.fromkeys(groups, parent))
            self.in_flight[parent] = 0

    # --- double-buffered stepping: write buf.actions[rows[g]], step_async(g); wait_any() -> a group done
    def step_async(self, g: int) -> None:
        """Step group g with its rows of buf.actions (in-process: right now)."""
        if g in self.local:
            t = time.perf_counter()
            self.local_done.append((g, self.local[g].step()))
            self.local_busy += time.perf_counter() - t
        else:
            self.owner[g].send_bytes(STEP + bytes([g]))
            self.in_flight[self.owner[g]] += 1

    def wait_any(self) -> tuple[int, list[dict[str, float]]]:
        """Wait until a group sent off by step_async has stepped, whichever comes first; its results are
        then in its rows of the buffers. Returns (group, summaries of the episodes that ended)."""
        if self.local_done:
            return self.local_done.pop(0)
        busy = [conn for conn, k in self.in_flight.items() if k]
        if not busy:
            raise RuntimeError("wait_any: no group is being stepped")
        conn = busy[0] if len(busy) == 1 else multiprocessing.connection.wait(busy)[0]
        msg = conn.recv_bytes()
        self.in_flight[conn] -= 1
        return msg[0], pickle.loads(msg[1:]) if len(msg) > 1 else []

    # --- all groups at once
    def _call_all(self, cmd: str, data=None) -> None:
        for conn in self.conns:
            conn.send((cmd, data))

    def reset(self) -> np.ndarray:
        self._call_all("reset")
        for group in self.local.values():
            group.reset()
        for conn in self.conns:
            conn.recv()
        return self.buf.obs.copy()

    def step(self, actions: np.ndarray) -> StepResult:
        """Step every env once, all groups at a time: for tools and tests (the trainer overlaps groups)."""
        self.buf.actions[:] = actions
        self.buf.final_obs[:] = 0.0
        for g in range(self.num_groups):
            self.step_async(g)
        done = dict(self.wait_any() for _ in range(self.num_groups))
        episodes = [e for g in range(self.num_groups) for e in done[g]]
        b = self.buf
        return StepResult(b.obs.copy(), b.reward.copy(), b.terminated.copy(), b.truncated.copy(), b.final_obs.copy(),
                          b.jump_height.copy(), episodes)  # fmt: skip

    def set_torque_limit(self, t: float, groups: list[int] | None = None) -> None:
        """From its next step on, every env of the groups (default: all) has limit t: the change is
        queued behind the steps in flight."""
        groups = range(self.num_groups) if groups is None else groups
        for conn in self.conns:
            mine = [g for g in groups if self.owner[g] is conn]
            if mine:
                conn.send(("set_torque_limit", (t, mine)))
        for g in groups:
            if g in self.local:
                self.local[g].set_torque_limit(t)

    def set_reward_args(self, changes: dict[str, Any], groups: list[int]) -> None:
        """From its next step on, every env of the groups has these reward constants (queued like a limit)."""
        for conn in self.conns:
            mine = [g for g in groups if self.owner[g] is conn]
            if mine:
                conn.send(("set_reward_args", (changes, mine)))
        for g in groups:
            if g in self.local:
                self.local[g].set_reward_args(changes)

    def torque_limits(self) -> list[float]:
        """Every env's limit, in env order; call it with no step in flight."""
        self._call_all("torque_limits")
        limits = {g: group.torque_limits() for g, group in self.local.items()}
        for conn in self.conns:
            limits.update(conn.recv())
        return [x for g in range(self.num_groups) for x in limits[g]]

    def busy_seconds(self) -> list[float]:
        """Seconds each stepping process (the trainer itself when num_workers = 0) spent stepping envs."""
        self._call_all("busy_seconds")
        return [conn.recv() for conn in self.conns] if self.conns else [self.local_busy]

    def close(self) -> None:
        for group in self.local.values():
            group.close()
        for conn in self.conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self.procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()


# ============================================================================ agent
class RunningMeanStd(nn.Module):
    """Running mean and variance (parallel algorithm); buffers, so they are saved with the model."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    def update(self, x: torch.Tensor) -> None:
        x = x.double().reshape(-1, *self.mean.shape)
        mean, var, count = combine_moments(self.mean, self.var, self.count, x.mean(0), x.var(0, unbiased=False),
                                           x.shape[0])  # fmt: skip
        self.mean.copy_(mean)
        self.var.copy_(var)
        self.count.copy_(count)


def combine_moments(mean, var, count, batch_mean, batch_var, n):
    """Mean, variance and count of two samples together (Chan et al.'s parallel algorithm); works on
    tensors, arrays and floats alike."""
    delta, total = batch_mean - mean, count + n
    return mean + delta * n / total, (var * count + batch_var * n + delta**2 * count * n / total) / total, total


def layer_init(layer: nn.Linear, std: float = math.sqrt(2), bias: float = 0.0) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


class Agent(nn.Module):
    """Gaussian actor and value critic, two tanh layers each; the observation normaliser is part
    of the model, so a checkpoint evaluates exactly as it was trained."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 128, init_log_std: float = 0.0,
                 noise_basis: np.ndarray | None = None, symmetric: bool = False) -> None:  # fmt: skip
        super().__init__()
        self.obs_rms = RunningMeanStd((obs_dim,))
        # --symmetric-policy: the mirror image of an observation and of an action (ranger_env.mirror_maps), as
        # signed permutations; None: no symmetry. The normaliser then learns from every observation and its
        # mirror image, so that it is symmetric too and the mirror of a normalised observation is the
        # normalised mirror observation.
        self.mirror = None
        if symmetric:
            # an observation longer than eq. (2)'s ends with the offset from the start spot (observe_spot)
            op, os_, ap, as_ = mirror_maps(2, observe_spot=obs_dim > obs_layout(2)["a"].stop)
            if len(op) != obs_dim or len(ap) != act_dim:
                raise ValueError(f"no mirror image of a {obs_dim}-input, {act_dim}-action two-legged policy")
            self.mirror = (torch.as_tensor(op), torch.as_tensor(os_, dtype=torch.float32), torch.as_tensor(ap),
                           torch.as_tensor(as_, dtype=torch.float32))  # fmt: skip
        # --exploration mirror: the noise is Gaussian along these orthonormal columns (None: along the action's
        # own axes); not in the state dict, the config says which
        self.noise_basis = None if noise_basis is None else torch.as_tensor(noise_basis, dtype=torch.float32)

        def mlp(out: int, std: float) -> nn.Sequential:
            return nn.Sequential(
                layer_init(nn.Linear(obs_dim, hidden)), nn.Tanh(),
                layer_init(nn.Linear(hidden, hidden)), nn.Tanh(),
                layer_init(nn.Linear(hidden, out), std=std),
            )  # fmt: skip

        self.critic = mlp(1, 1.0)
        self.actor_mean = mlp(act_dim, 0.01)
        log_std = torch.full((1, act_dim), float(init_log_std))
        if noise_basis is not None:
            log_std[0, act_dim // 2 :] += MIRROR_DIFF_LOG_STD
        self.actor_logstd = nn.Parameter(log_std)

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        z = (obs.double() - self.obs_rms.mean) / torch.sqrt(self.obs_rms.var + 1e-8)
        return z.clamp(-10.0, 10.0).float()

    def update_normalizer(self, raw_obs: torch.Tensor) -> None:
        if self.mirror is not None:  # the state and its mirror image, alike
            op, os_ = self.mirror[0], self.mirror[1].to(raw_obs.dtype)
            raw_obs = torch.cat([raw_obs, raw_obs[:, op] * os_])
        self.obs_rms.update(raw_obs)

    def mirrored(self, x: torch.Tensor) -> torch.Tensor:
        """The mirror images of normalised observations (rows); only with symmetry."""
        return x[:, self.mirror[0]] * self.mirror[1]

    def _symmetrized(self, net: nn.Module, x: torch.Tensor, x_mirrored: torch.Tensor | None,
                     action: bool) -> torch.Tensor:  # fmt: skip
        """The average of `net` on `x` and, mirrored back (an action) or as it is (a value), on its mirror."""
        both = net(torch.cat([x, self.mirrored(x) if x_mirrored is None else x_mirrored]))
        back = both[len(x) :, self.mirror[2]] * self.mirror[3] if action else both[len(x) :]
        return 0.5 * (both[: len(x)] + back)

    def mean_action(self, x: torch.Tensor, x_mirrored: torch.Tensor | None = None) -> torch.Tensor:
        """The actor's mean action of normalised observations (rows); with symmetry, the average of the
        network's action and the mirror image of its action on the mirrored observation (`x_mirrored`,
        if the caller has it already)."""
        if self.mirror is None:
            return self.actor_mean(x)
        return self._symmetrized(self.actor_mean, x, x_mirrored, action=True)

    def rollout_actor(self):
        """The deterministic part of the actor, normalisation included, as numpy arrays: the rollout
        calls it for every env group at every step, and on a few rows torch spends about 6 us per
        operation against numpy's 1. Same float32 weights: torch's means to within rounding (tested).
        Returns act(raw_obs) -> (normalised obs, mean action)."""
        mean = self.obs_rms.mean.numpy().copy()
        std = np.sqrt(self.obs_rms.var.numpy() + 1e-8)
        layers = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
                  for m in self.actor_mean if isinstance(m, nn.Linear)]  # fmt: skip
        mirror = None if self.mirror is None else tuple(m.numpy() for m in self.mirror)

        def act(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            z = ((obs - mean) / std).clip(-10.0, 10.0).astype(np.float32)  # as normalize(): in float64
            h = z if mirror is None else np.concatenate([z, z[:, mirror[0]] * mirror[1]])
            for i, (w, b) in enumerate(layers):
                h = h @ w + b
                if i < len(layers) - 1:
                    h = np.tanh(h)
            if mirror is not None:  # as mean_action()
                h = 0.5 * (h[: len(z)] + h[len(z) :, mirror[2]] * mirror[3])
            return z, h

        return act

    def get_value(self, x: torch.Tensor, x_mirrored: torch.Tensor | None = None) -> torch.Tensor:
        if self.mirror is None:
            return self.critic(x)
        return self._symmetrized(self.critic, x, x_mirrored, action=False)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        """(action, log-probability, entropy, value); samples an action when none is given. The
        Gaussian's formulas written out: a torch Normal object costs more than the network here."""
        x_mirrored = None if self.mirror is None else self.mirrored(x)  # once, for the actor and the critic
        mean = self.mean_action(x, x_mirrored)
        log_std = self.actor_logstd.expand_as(mean)
        std = log_std.exp()
        basis = self.noise_basis
        if action is None:
            noise = std * torch.randn_like(mean)
            action = mean + (noise if basis is None else noise @ basis.T)
        z = action - mean if basis is None else (action - mean) @ basis  # the noise in its own coordinates
        logprob = (-0.5 * (z / std) ** 2 - log_std - LOG_SQRT_2PI).sum(1)  # an orthonormal basis: no Jacobian
        entropy = (0.5 + LOG_SQRT_2PI + log_std).sum(1)
        return action, logprob, entropy, self.get_value(x, x_mirrored)


# ============================================================================ checkpoints
def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write atomically: a kill at any moment leaves either the old file or the new one."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"checkpoint {path} " + ("is a folder: give a checkpoint file in it, e.g. its last "
                                                  "checkpoints/ckpt_*.pt" if path.is_dir() else "does not exist"))
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a truncated or foreign file: say so in one line
        raise UsageError(f"checkpoint {path} is unreadable or corrupt ({type(e).__name__})") from None
    if not isinstance(ckpt, dict) or not {"agent", "config", "global_step"} <= set(ckpt):
        raise UsageError(f"checkpoint {path} is not a ppo_jump.py checkpoint")
    return ckpt


def agent_from_checkpoint(ckpt: dict[str, Any]) -> Agent:
    cfg = ckpt["config"]
    obs_dim, act_dim = ckpt["agent"]["obs_rms.mean"].shape[0], ckpt["agent"]["actor_logstd"].shape[1]
    basis = mirror_basis(act_dim) if cfg.get("exploration") == "mirror" else None
    agent = Agent(obs_dim, act_dim, cfg["hidden"], noise_basis=basis, symmetric=bool(cfg.get("symmetric_policy")))
    agent.load_state_dict(ckpt["agent"])
    agent.eval()
    return agent


def load_policy(path: str | Path):
    """(act, config) of a checkpoint: act(obs) gives the mean action, normalisation included."""
    agent, cfg = load_agent(path)
    return policy_of(agent), cfg


def load_agent(path: str | Path) -> tuple[Agent, dict[str, Any]]:
    """(agent, config) of a checkpoint, checked to fit together."""
    ckpt = load_checkpoint(path)
    try:
        agent = agent_from_checkpoint(ckpt)
        cfg = ckpt["config"]
        _ = cfg["legs"], cfg["t_a"], cfg["seed"]
    except (KeyError, RuntimeError, TypeError, AttributeError, IndexError) as e:
        raise UsageError(f"checkpoint {path} does not fit together (its weights and config disagree, or a key "
                         f"is missing: {type(e).__name__}: {str(e).splitlines()[0][:200]})") from None  # fmt: skip
    return agent, cfg


def init_checkpoint(args: Args) -> dict[str, Any]:
    """--init-from: the checkpoint, once it is known to fit this run (before any env is made)."""
    ckpt = load_checkpoint(args.init_from)
    cfg = ckpt["config"]
    for name in ("legs", "hidden", "exploration", "symmetric_policy"):
        theirs = cfg.get(name, SETTINGS_BEFORE_THEY_EXISTED.get(name))
        if theirs != getattr(args, name):
            flag = "--" + name.replace("_", "-")
            raise UsageError(f"--init-from: the checkpoint was trained with {flag} {theirs}, this run has "
                             f"{getattr(args, name)}; give the same {flag}")  # fmt: skip
    return ckpt


def init_from_checkpoint(agent: Agent, ret_rms: RunningMeanStd, ckpt: dict[str, Any]) -> None:
    """--init-from: the new run's networks and reward scale are the checkpoint's (nothing else is)."""
    try:
        agent.load_state_dict(ckpt["agent"])
    except RuntimeError as e:
        first = str(e).splitlines()[0]
        raise UsageError(f"--init-from: the checkpoint's networks do not fit this run: {first}") from None
    ret_rms.load_state_dict(ckpt["ret_rms"])


def policy_of(agent: Agent):
    """The deterministic policy of the jump test: the mean action of the normalised observation."""

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return agent.mean_action(agent.normalize(torch.as_tensor(obs).reshape(1, -1)))[0].numpy()

    return act


# ============================================================================ logging
TRAIN_COLUMNS = [
    "global_step", "iteration", "stage", "torque_limit", "wall_time", "sps", "episodic_return", "episodic_length",
    "jump_height_mean", "jump_height_max", *REWARD_TERMS, "learning_rate",
    "value_loss", "policy_loss", "entropy", "approx_kl", "clip_frac", "explained_variance", "rollout_sps",
    "update_seconds",
]  # fmt: skip
EVAL_COLUMNS = ["global_step", "stage", "torque_limit", "max_jump_height", "first_jump_height", "max_foot_clearance",
                "airtime", "num_jumps", "fell", "apex_tilt_deg", "yaw_drift_deg", "horizontal_drift_m",
                "checkpoint"]  # fmt: skip
WALL_CLOCK_COLUMNS = {"wall_time", "sps", "rollout_sps", "update_seconds"}


class CsvLog:
    """A CSV file a row at a time, flushed as written; on resume, rows past the checkpoint are cut."""

    def __init__(self, path: Path, columns: list[str], keep_until_step: int | None = None) -> None:
        self.path, self.columns = path, columns
        if keep_until_step is not None and path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if r.get("global_step") and self._complete(r)]
            rows = [r for r in rows if int(float(r["global_step"])) <= keep_until_step]
            self._rewrite(rows)
        elif not path.exists():
            self._rewrite([])
        self.file = open(path, "a", newline="")
        self.writer = csv.DictWriter(self.file, columns)

    @staticmethod
    def _complete(row: dict[str | None, str | None]) -> bool:
        """False for a line cut short (a kill mid-write) or with extra fields; columns an older
        version of this file did not have are fine and are left empty."""
        return None not in row and all(v is not None for v in row.values())

    def _rewrite(self, rows: list[dict[str, str]]) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, self.columns, restval="", extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)

    def write(self, row: dict[str, Any]) -> None:
        self.writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
        self.file.flush()

    def read_rows(self) -> list[dict[str, str]]:
        with open(self.path, newline="") as f:
            return [r for r in csv.DictReader(f) if r.get("global_step") and self._complete(r)]

    def add_sorted(self, new_rows: list[dict[str, Any]]) -> None:
        """Add rows that belong before the end (a jump test a kill interrupted), keeping steps in order."""
        rows = self.read_rows() + [{k: ("" if v is None else v) for k, v in r.items()} for r in new_rows]
        self.file.close()
        self._rewrite(sorted(rows, key=lambda r: int(float(r["global_step"]))))
        self.file = open(self.path, "a", newline="")
        self.writer = csv.DictWriter(self.file, self.columns)

    def close(self) -> None:
        self.file.close()


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent)
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                text=True, cwd=Path(__file__).parent).stdout.splitlines()  # fmt: skip
        # "-dirty": the code differs from the commit (edits of results/ and of Markdown files do not count)
        dirty = [line for line in status if not (line[3:].startswith("results/") or line.endswith(".md"))]
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except OSError:
        return "unknown"


def run_config(args: Args, env_kwargs: dict[str, Any], env_config: dict[str, Any]) -> dict[str, Any]:
    import pybullet

    cfg = asdict(args)
    cfg["ppo"] = {name: cfg[name] for name in PPO_SETTINGS}  # what PPO learns with, under a key of its own
    cfg.update(
        run_name=args.run_name, env_kwargs=env_kwargs, env_config=env_config, curriculum=args.curriculum,
        switch_env_kwargs=parse_switch_env_kwargs(args.switch_env_kwargs),
        command="python " + shlex.join(sys.argv), git_commit=git_commit(),
        versions={"python": platform.python_version(), "torch": str(torch.__version__), "numpy": np.__version__,
                  "gymnasium": gym.__version__, "pybullet": pybullet.getAPIVersion()},
        machine=f"{platform.machine()} {os.cpu_count()} cpus",
    )  # fmt: skip
    return cfg


def mean_or_none(xs: list[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


def fmt_eta(seconds: float) -> str:
    seconds = int(max(0, seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


# ============================================================================ training
class StopFlag:
    """Ctrl-C (SIGINT), SIGTERM or SIGUSR2 (the warning Slurm sends before a time limit or a preemption, when
    asked to) asks the loop to checkpoint and stop at the end of the iteration."""

    def __init__(self) -> None:
        self.raised = False
        self._previous = {sig: signal.signal(sig, self._handler) for sig in STOP_SIGNALS}

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handler(self, signum, frame) -> None:
        if self.raised and signum == signal.SIGINT:  # a second Ctrl-C: stop now (a cluster's repeats: no)
            raise KeyboardInterrupt
        if self.raised:
            return
        self.raised = True
        print("\nstopping: finishing this iteration, then writing a checkpoint (Ctrl-C again to abort)", flush=True)


def checkpoint_state(agent: Agent, optimizer, ret_rms: RunningMeanStd, global_step: int, iteration: int,
                     stage: int, config: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """Everything a resumed run needs, and the config a replay needs."""
    return {
        "agent": agent.state_dict(),
        "optimizer": optimizer.state_dict(),
        "ret_rms": ret_rms.state_dict(),
        "global_step": global_step,
        "iteration": iteration,
        "stage": stage,
        "config": config,
        "torch_rng": torch.get_rng_state(),
    }


def save_and_test(state: dict[str, Any], ckpt_dir: Path, agent: Agent, args: Args, env_config: dict[str, Any],
                  eval_log: CsvLog, writer, make_env) -> None:  # fmt: skip
    """Write the checkpoint, then give it the paper's jump test at T_A (one eval.csv row)."""
    name = f"ckpt_{state['global_step']:09d}.pt"
    save_checkpoint(ckpt_dir / name, state)
    agent.eval()
    result = jump_test(policy_of(agent), args.legs, args.t_a, args.eval_seconds, env_config, seed=args.seed,
                       make_env=make_env)  # fmt: skip
    agent.train()
    row = {"global_step": state["global_step"], "stage": state["stage"], "torque_limit": args.t_a, **result}
    eval_log.write({**row, "checkpoint": name})
    if writer:
        for k, v in result.items():
            writer.add_scalar(f"eval/{k}", v, state["global_step"])
    print(f"checkpoint {name}: jump test at {args.t_a:g} N·m: {describe_jump_test(result)}", flush=True)


def repair_logs(found: list[Path], global_step: int, args: Args, env_config: dict[str, Any], train_log: CsvLog,
                eval_log: CsvLog, make_env) -> None:  # fmt: skip
    """On resume: say which train.csv rows the checkpoint covers but the file lost, and run the jump
    tests a kill interrupted (their checkpoints exist, their eval.csv rows do not)."""
    steps_logged = {int(float(r["global_step"])) for r in train_log.read_rows()}
    lost = [k for k in range(args.batch_size, global_step + 1, args.batch_size) if k not in steps_logged]
    if lost:  # e.g. an OS crash after the checkpoint was synced but before the CSV reached the disk
        print(f"warning: train.csv lacks {len(lost)} row(s) that the checkpoint covers (first at step "
              f"{lost[0]:,}); they cannot be recovered and stay a gap in the log", flush=True)  # fmt: skip
    tested = {r["checkpoint"] for r in eval_log.read_rows()}
    missing = []
    for path in found:
        if path.name in tested:
            continue
        ckpt = load_checkpoint(path)
        result = jump_test(policy_of(agent_from_checkpoint(ckpt)), args.legs, args.t_a, args.eval_seconds,
                           env_config, seed=args.seed, make_env=make_env)  # fmt: skip
        row = {"global_step": ckpt["global_step"], "stage": ckpt["stage"], "torque_limit": args.t_a, **result}
        missing.append({**row, "checkpoint": path.name})
        print(f"jump test of {path.name}, missing from eval.csv: done", flush=True)
    if missing:
        eval_log.add_sorted(missing)


# The trainer's seconds per phase. The rollout's are inside "trainer, rollout"; with num_workers = 0 the
# trainer steps the envs itself, in "sending steps".
TIMED_PHASES = ("trainer, rollout", "waiting for envs", "sending steps", "policy forward", "buffer copies",
                "values and log-probs", "rewards and GAE", "PPO update", "logs and checkpoints")  # fmt: skip


def train(args: Args, make_env=RangerJumpEnv, timers: dict[str, float] | None = None,
          given_flags: frozenset[str] | None = None) -> Path:  # fmt: skip
    """Run PPO; `make_env` (RangerJumpEnv's signature) lets the tests train on a task whose answer is known.
    `timers`, if given, is filled with the trainer's seconds per phase (TIMED_PHASES) and, under
    "env stepping", each stepping process's busy seconds (benchmark.py prints them). `given_flags`: the
    flags the command line named (`flags_given`), which a resume checks against the run's own."""
    check_args(args)
    args.run_name = args.run_name or args.default_run_name()
    run_dir = Path(args.results_dir) / args.run_name
    lock = lock_run_folder(run_dir)
    try:
        return _train_locked(args, run_dir, make_env, timers, given_flags)
    finally:
        lock.close()


def _train_locked(args: Args, run_dir: Path, make_env, timers: dict[str, float] | None,
                  given_flags: frozenset[str] | None) -> Path:  # fmt: skip
    ckpt_dir = run_dir / "checkpoints"
    found = sorted(ckpt_dir.glob("ckpt_*.pt"))
    start_ckpt = None
    if args.resume and found:
        start_ckpt = load_checkpoint(found[-1])
        resume_settings(args, start_ckpt["config"], start_ckpt["global_step"], given_flags)
    elif found:
        raise UsageError(f"{run_dir} already holds a run: pass --resume to continue it or --run-name for a new one")
    elif any(p.name != ".lock" for p in run_dir.iterdir()):  # killed before its first checkpoint: nothing to keep
        print(f"{run_dir} has no checkpoint yet (a run stopped before its first one): starting it afresh", flush=True)
        for name in ("train.csv", "eval.csv", "config.json"):
            (run_dir / name).unlink(missing_ok=True)
        for events in run_dir.glob("events.out.tfevents.*"):
            events.unlink()
    elif args.resume:
        print(f"--resume: {run_dir} holds no checkpoint yet, so there is nothing to continue: starting a new run",
              flush=True)  # fmt: skip
    args.init_action = resolved_init_action(args.legs, args.init_action)
    args.exploration = resolved_exploration(args.legs, args.exploration)
    args.symmetric_policy = resolved_symmetric_policy(args.legs, args.symmetric_policy)
    args.switch_env_kwargs = resolved_switch_env_kwargs(args.legs, args.switch_env_kwargs)
    args.reward_switch_steps = resolved_reward_switch_steps(args)
    args.curriculum_steps = resolved_curriculum_steps(args)
    args.anneal_lr_to = resolved_anneal_lr_to(args.legs, args.anneal_lr_to)
    if start_ckpt is None:  # a resumed run keeps the env kwargs it was made with
        args.env_kwargs = resolved_env_kwargs(args.legs, args.env_kwargs)
    env_kwargs = check_args(args)
    switch = parse_switch_env_kwargs(args.switch_env_kwargs)
    if switch and args.reward_switch_steps >= args.total_timesteps:
        print(f"note: the reward switch at step {args.reward_switch_steps:,} lies beyond this "
              f"{args.total_timesteps:,}-step run, so {json.dumps(switch)} never holds (--reward-switch-steps "
              "moves it)", flush=True)  # fmt: skip
    init_ckpt = init_checkpoint(args) if start_ckpt is None and args.init_from is not None else None
    env_config = full_env_config(args.legs, args.t_a, env_kwargs)
    if start_ckpt is not None and "env_config" in start_ckpt["config"]:
        saved_env = start_ckpt["config"]["env_config"]
        changed = sorted(k for k in saved_env if saved_env[k] != env_config.get(k))
        newer = sorted(set(env_config) - set(saved_env))  # added to the env since: the run has them at their defaults
        if changed:  # the same kwargs under other defaults: the run continues in the env it was trained in
            print(f"note: today's env defaults differ from the run's in {', '.join(changed)}; the run keeps its own",
                  flush=True)  # fmt: skip
        if newer:
            print(f"note: the run predates env argument(s) {', '.join(newer)}; it keeps them at their defaults",
                  flush=True)  # fmt: skip
        if changed or newer:
            env_config = dict(saved_env)
    args.batch_size = args.num_envs * args.num_steps
    args.minibatch_size = args.batch_size // args.num_minibatches
    args.num_iterations = math.ceil(args.total_timesteps / args.batch_size)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    print(cpu_setup(args), flush=True)
    RUNS_DIR.mkdir(exist_ok=True)
    run_file = RUNS_DIR / f"{os.getpid()}.run"
    run_file.write_text(str(run_dir.resolve()))

    # Reproducibility: same seed and flags, same numbers (on the same machine).
    torch.set_num_threads(1)  # during rollouts the env workers own the other cores
    torch.manual_seed(args.seed)  # the only random numbers of the trainer: sampling and minibatches
    torch.use_deterministic_algorithms(True)

    global_step = 0
    first_iteration = 1
    stage, limit = torque_limit_at(0, args)
    if start_ckpt is not None:
        global_step = start_ckpt["global_step"]
        first_iteration = start_ckpt["iteration"] + 1
        stage = start_ckpt["stage"]  # the switch happens when the next step is taken
        limit = torque_limit_at(0, args)[1] if stage == 1 else args.t_a
    # A resumed run reseeds its envs (their mid-episode states are not in the checkpoint), with seeds
    # drawn from (seed, iteration) so that they do not repeat another run's.
    env_seed = args.seed * 1000
    if start_ckpt is not None:
        env_seed = int(np.random.SeedSequence([args.seed, first_iteration]).generate_state(1)[0]) % 2**31
    standing = None  # --init-action standing: the action that holds the standing pose at half torque
    if args.init_action == "standing" and start_ckpt is None and args.init_from is None:
        probe = make_env(legs=args.legs, torque_limit=limit, **env_config)
        if not hasattr(probe, "action_for"):
            raise UsageError("--init-action standing needs an env with action_for() (RangerJumpEnv)")
        standing = probe.action_for(probe.config["init_pose_deg"], 0.5)
        probe.close()
    envs = VecEnv(args.num_envs, args.env_groups, args.num_workers, args.legs, limit, env_config, env_seed, make_env)
    obs_dim, act_dim = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]

    basis = mirror_basis(act_dim) if args.exploration == "mirror" else None
    basis_t = None if basis is None else basis.T.astype(np.float32)  # the rollout's noise, row-wise
    agent = Agent(obs_dim, act_dim, args.hidden, args.init_log_std, basis, args.symmetric_policy)
    if standing is not None:  # the last layer's weights are ~0.01: its bias is the mean action
        with torch.no_grad():
            agent.actor_mean[-1].bias.copy_(torch.as_tensor(standing))
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5, fused=True)
    ret_rms = RunningMeanStd(())
    if init_ckpt is not None:
        init_from_checkpoint(agent, ret_rms, init_ckpt)
    if start_ckpt is not None:
        agent.load_state_dict(start_ckpt["agent"])
        optimizer.load_state_dict(start_ckpt["optimizer"])
        optimizer.param_groups[0].update(fused=True, foreach=None)  # a checkpoint of an older version: unfused
        ret_rms.load_state_dict(start_ckpt["ret_rms"])
        torch.set_rng_state(start_ckpt["torch_rng"])

    config = run_config(args, env_kwargs, env_config)
    if start_ckpt is not None:  # keep the run's own config; note the resume
        config = {
            **start_ckpt["config"],
            "resumed": [
                *start_ckpt["config"].get("resumed", []),
                {"global_step": global_step, "command": config["command"], "git_commit": config["git_commit"]},
            ],
        }
    with open(run_dir / "config.json.tmp", "w") as f:
        json.dump(config, f, indent=2)
    os.replace(run_dir / "config.json.tmp", run_dir / "config.json")
    keep = global_step if start_ckpt is not None else None
    train_log = CsvLog(run_dir / "train.csv", TRAIN_COLUMNS, keep)
    eval_log = CsvLog(run_dir / "eval.csv", EVAL_COLUMNS, keep)
    writer = None
    if args.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir), purge_step=global_step if start_ckpt is not None else None)

    if start_ckpt is not None:
        repair_logs(found, global_step, args, env_config, train_log, eval_log, make_env)

    # storage for one rollout: what the policy saw and did (numpy; torch views of the same memory) ...
    n, E = args.num_steps, args.num_envs
    obs_np, raw_obs_np = np.zeros((n, E, obs_dim), np.float32), np.zeros((n, E, obs_dim), np.float32)
    actions_np = np.zeros((n, E, act_dim), np.float32)
    obs_buf, raw_obs_buf, actions = torch.from_numpy(obs_np), torch.from_numpy(raw_obs_np), torch.from_numpy(actions_np)
    dones = torch.zeros((n, E))  # dones[t]: an episode ended just before step t
    # ... and what the envs answered: turned into the training rewards once the rollout is complete
    raw_rewards, heights = np.zeros((n, E)), np.zeros((n, E))
    terminated, truncated = np.zeros((n, E), bool), np.zeros((n, E), bool)
    final_obs = np.zeros((n, E, obs_dim), np.float32)
    timers = {} if timers is None else timers
    for phase in TIMED_PHASES:
        timers.setdefault(phase, 0.0)

    if args.curriculum:
        what = f"curriculum {args.t_e:g} -> {args.t_a:g} N·m at {args.curriculum_steps:,} steps"
    else:
        what = f"plain training at {args.t_a:g} N·m"
    resumed = f", resumed at step {global_step:,}" if start_ckpt else ""
    print(
        f"run {run_dir}: {args.legs} leg(s), {what}, {args.total_timesteps:,} steps, "
        f"{args.num_envs} envs in {args.num_workers + 1} process(es){resumed}",
        flush=True,
    )
    stop = StopFlag()
    envs.reset()
    next_done = torch.zeros(args.num_envs)
    # running discounted return of each env's episode, for the reward scale; a resumed run starts new
    # episodes (its envs are reseeded), so their returns start at 0 as well
    disc_return = np.zeros(args.num_envs)
    if start_ckpt is None:
        state = checkpoint_state(agent, optimizer, ret_rms, global_step, 0, stage, config)
        save_and_test(state, ckpt_dir, agent, args, env_config, eval_log, writer, make_env)
    start_time = time.time()
    start_step = global_step
    next_save = (global_step // args.save_every + 1) * args.save_every
    tty = sys.stdout.isatty()
    clock = time.perf_counter
    b = envs.buf

    def collect(t: int, g: int) -> None:
        """Copy the results of group g's step t out of the shared buffers."""
        t0 = clock()
        rows = envs.rows[g]
        raw_rewards[t, rows], heights[t, rows] = b.reward[rows], b.jump_height[rows]
        terminated[t, rows], truncated[t, rows] = b.terminated[rows], b.truncated[rows]
        if truncated[t, rows].any():
            final_obs[t, rows] = b.final_obs[rows]
        timers["buffer copies"] += clock() - t0

    def send(t: int, g: int) -> None:
        """Compute group g's actions for step t from its observations, and send the group off to step."""
        t0 = clock()
        rows = envs.rows[g]
        raw_obs_np[t, rows] = b.obs[rows]
        t1 = clock()
        obs_np[t, rows], mean_action = actor(raw_obs_np[t, rows])
        actions_np[t, rows] = mean_action + noise[t, rows]
        t2 = clock()
        b.actions[rows] = actions_np[t, rows]
        if group_limit[g] != step_limit[t]:  # the curriculum switch, from exactly this step on
            envs.set_torque_limit(step_limit[t], [g])
            group_limit[g] = step_limit[t]
        if step_switched[t] and not group_switched[g]:  # --switch-env-kwargs: the same step
            envs.set_reward_args(switch, [g])
            group_switched[g] = True
        t3 = clock()
        envs.step_async(g)
        timers["sending steps"] += clock() - t3
        timers["policy forward"] += t2 - t1
        timers["buffer copies"] += (t1 - t0) + (t3 - t2)

    group_limit = [limit] * args.env_groups  # the torque limit each group's envs have now
    group_switched = [False] * args.env_groups  # whether they have the reward of --switch-env-kwargs yet
    announced = False
    try:
        for iteration in range(first_iteration, args.num_iterations + 1):
            if args.anneal_lr:
                left = 1.0 - (iteration - 1) / args.num_iterations  # the share of the run still ahead
                share = args.anneal_lr_to + (1.0 - args.anneal_lr_to) * left
                optimizer.param_groups[0]["lr"] = share * args.learning_rate
            rollout_start = time.time()
            actor = agent.rollout_actor()  # the policy of this rollout: a = mean + noise
            noise = agent.actor_logstd.detach().exp().numpy()[0] * torch.randn((n, E, act_dim)).numpy()
            if basis_t is not None:  # --exploration mirror: along the basis, for the whole rollout at once
                noise = noise @ basis_t
            # the stage and torque limit of each step: the curriculum switches when global_step reaches
            # curriculum_steps, for every env at the same step
            stage_at = [torque_limit_at(global_step + t * E, args) for t in range(n)]
            step_limit = [lim for _, lim in stage_at]
            step_switched = [bool(switch) and global_step + t * E >= args.reward_switch_steps for t in range(n)]
            if step_switched[-1] and not announced:
                announced = True
                was = {**full_env_config(args.legs, args.t_a, {}), **env_config}  # a run predating an arg: its default
                changes = ", ".join(f"{k} {was.get(k)} -> {v}" for k, v in switch.items())
                print(("\n" if tty else "") + f"reward from step {args.reward_switch_steps:,}: {changes}", flush=True)
            for t, (new_stage, new_limit) in enumerate(stage_at):
                if new_stage != stage:
                    print(("\n" if tty else "") + f"stage {new_stage} from step {global_step + t * E:,}: torque "
                          f"limit {limit:g} -> {new_limit:g} N·m", flush=True)  # fmt: skip
                    stage, limit = new_stage, new_limit
            global_step += n * E
            # The rollout, double-buffered: each group's next step is computed and sent off as soon as
            # its last one comes back, whichever group that is, so that no worker waits for another.
            # The order of arrival changes no number: a group's actions depend only on its own
            # observations and on the noise drawn above for every (step, env).
            t0 = clock()
            ended = []  # (step, group, episode summaries)
            next_step = [1] * args.env_groups
            for g in range(args.env_groups):
                send(0, g)
            running = args.env_groups
            while running:
                t1 = clock()
                g, episodes_g = envs.wait_any()
                timers["waiting for envs"] += clock() - t1
                t = next_step[g] - 1
                collect(t, g)
                if episodes_g:
                    ended.append((t, g, episodes_g))
                if next_step[g] < n:
                    send(next_step[g], g)
                    next_step[g] += 1
                else:
                    running -= 1
            episodes = [e for _, _, eps in sorted(ended, key=lambda x: x[:2]) for e in eps]
            if stage_at[0] != stage_at[-1] and set(envs.torque_limits()) != {limit}:
                raise RuntimeError("an env did not take the new torque limit")
            rollout_end = time.time()
            timers["trainer, rollout"] += clock() - t0

            # log-probabilities and values of the rollout, in one batch: nothing above needed them
            t0 = clock()
            with torch.no_grad():
                _, logprobs, _, values = agent.get_action_and_value(obs_buf.reshape(-1, obs_dim),
                                                                    actions.reshape(-1, act_dim))  # fmt: skip
            logprobs, values = logprobs.reshape(n, E), values.reshape(n, E)
            timers["values and log-probs"] += clock() - t0
            # the rewards PPO learns from: scaled by the running std of the discounted return, and
            # at a time-limit truncation, which is not a terminal state, bootstrapped with the value
            # of the final observation
            t0 = clock()
            done = terminated | truncated
            r = raw_rewards.copy()
            if args.norm_reward:  # ret_rms takes every step's discounted returns, as they come
                m, v, c = (x.item() for x in (ret_rms.mean, ret_rms.var, ret_rms.count))
                for t in range(n):
                    disc_return = disc_return * args.gamma + raw_rewards[t]
                    m, v, c = combine_moments(m, v, c, disc_return.mean(), disc_return.var(), E)
                    disc_return[done[t]] = 0.0
                    r[t] = raw_rewards[t] / math.sqrt(v + 1e-8)
                ret_rms.mean.fill_(m)
                ret_rms.var.fill_(v)
                ret_rms.count.fill_(c)
            next_obs_raw = torch.from_numpy(b.obs.copy())
            with torch.no_grad():
                if truncated.any():
                    v_final = agent.get_value(agent.normalize(torch.from_numpy(final_obs[truncated]))).flatten()
                    r[truncated] += args.gamma * v_final.numpy()
                next_value = agent.get_value(agent.normalize(next_obs_raw)).flatten().numpy()
            rewards = r.astype(np.float32)
            dones[0] = next_done
            dones[1:] = torch.from_numpy(done[:-1].astype(np.float32))
            next_done = torch.from_numpy(done[-1].astype(np.float32))
            # GAE
            dones_np, values_np = dones.numpy(), values.numpy()
            advantages = np.zeros((n, E), np.float32)
            lastgaelam = 0.0
            for t in reversed(range(n)):
                nextnonterminal = 1.0 - (next_done.numpy() if t == n - 1 else dones_np[t + 1])
                nextvalues = next_value if t == n - 1 else values_np[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values_np[t]
                advantages[t] = lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
            advantages = torch.from_numpy(advantages)
            returns = advantages + values
            timers["rewards and GAE"] += clock() - t0

            update_start = time.time()
            torch.set_num_threads(args.update_threads)  # the workers are idle until the next rollout
            t0 = clock()

            b_obs = obs_buf.reshape(-1, obs_dim)
            b_logprobs = logprobs.reshape(-1)
            b_actions = actions.reshape(-1, act_dim)
            b_advantages = advantages.reshape(-1)
            b_returns = returns.reshape(-1)
            b_values = values.reshape(-1)

            # PPO update, eq. (1)
            clipfracs = []
            for _ in range(args.update_epochs):
                b_inds = torch.randperm(args.batch_size)
                for start in range(0, args.batch_size, args.minibatch_size):
                    mb = b_inds[start : start + args.minibatch_size]
                    _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_actions[mb])
                    logratio = newlogprob - b_logprobs[mb]
                    ratio = logratio.exp()
                    with torch.no_grad():
                        approx_kl = ((ratio - 1) - logratio).mean()
                        clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean().item())
                    mb_adv = b_advantages[mb]
                    if args.norm_adv:
                        mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                    pg_loss = torch.max(-mb_adv * ratio, -mb_adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef))
                    pg_loss = pg_loss.mean()
                    newvalue = newvalue.view(-1)
                    if args.clip_vloss:
                        v_clipped = b_values[mb] + (newvalue - b_values[mb]).clamp(-args.clip_coef, args.clip_coef)
                        v_loss = (
                            0.5 * torch.max((newvalue - b_returns[mb]) ** 2, (v_clipped - b_returns[mb]) ** 2).mean()
                        )
                    else:
                        v_loss = 0.5 * ((newvalue - b_returns[mb]) ** 2).mean()
                    entropy_loss = entropy.mean()
                    loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef
                    optimizer.zero_grad()
                    loss.backward()
                    nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                    optimizer.step()
                if args.target_kl is not None and approx_kl > args.target_kl:
                    break
            # the normaliser moves after the update, so rollout and update saw the same inputs
            agent.update_normalizer(raw_obs_buf.reshape(-1, obs_dim))

            torch.set_num_threads(1)
            timers["PPO update"] += clock() - t0
            update_seconds = time.time() - update_start
            t_logs = clock()
            y_pred, y_true = b_values.numpy(), b_returns.numpy()
            var_y = np.var(y_true)
            explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y
            elapsed = time.time() - start_time
            sps = (global_step - start_step) / max(elapsed, 1e-9)
            row = {
                "global_step": global_step, "iteration": iteration, "stage": stage, "torque_limit": limit,
                "wall_time": round(elapsed, 2), "sps": round(sps, 1),
                "episodic_return": mean_or_none([e["return"] for e in episodes]),
                "episodic_length": mean_or_none([e["length"] for e in episodes]),
                "jump_height_mean": float(heights.mean()), "jump_height_max": float(heights.max()),
                **{k: mean_or_none([e[k] for e in episodes]) for k in EpisodeStats.TERMS},
                "learning_rate": optimizer.param_groups[0]["lr"], "value_loss": v_loss.item(),
                "policy_loss": pg_loss.item(), "entropy": entropy_loss.item(), "approx_kl": approx_kl.item(),
                "clip_frac": float(np.mean(clipfracs)), "explained_variance": float(explained_var),
                "rollout_sps": round(args.batch_size / (rollout_end - rollout_start), 1),
                "update_seconds": round(update_seconds, 3),
            }  # fmt: skip
            train_log.write(row)
            if writer:
                for k, v in row.items():
                    if v is not None and k not in ("global_step", "iteration"):
                        group = "losses" if k in ("value_loss", "policy_loss", "entropy", "approx_kl", "clip_frac",
                                                  "explained_variance") else "charts"  # fmt: skip
                        writer.add_scalar(f"{group}/{k}", v, global_step)
            eta = (min(args.total_timesteps, args.num_iterations * args.batch_size) - global_step) / max(sps, 1e-9)
            ret = row["episodic_return"]
            line = (f"iter {iteration}/{args.num_iterations} | step {global_step:,} | stage {stage} at {limit:g} N·m | "
                    f"{sps:,.0f} SPS | ETA {fmt_eta(eta)} | jump height max {row['jump_height_max']:.3f} m | "
                    f"return {'-' if ret is None else f'{ret:.2f}'}")  # fmt: skip
            print(("\r" + line + "   ") if tty else line, end="" if tty else "\n", flush=True)

            final = iteration == args.num_iterations
            if global_step >= next_save or final or stop.raised:
                if tty:
                    print()
                state = checkpoint_state(agent, optimizer, ret_rms, global_step, iteration, stage, config)
                save_and_test(state, ckpt_dir, agent, args, env_config, eval_log, writer, make_env)
                next_save = (global_step // args.save_every + 1) * args.save_every
            timers["logs and checkpoints"] += clock() - t_logs
            if stop.raised:
                print(f"stopped at step {global_step:,}; continue with the same flags and --resume", flush=True)
                break
        timers["env stepping"] = envs.busy_seconds()
    finally:
        run_file.unlink(missing_ok=True)
        stop.restore()
        envs.close()
        train_log.close()
        eval_log.close()
        if writer:
            writer.close()
    return run_dir


def jump_test_cli(args: Args) -> None:
    """--jump-test CKPT [--gui | --gif PATH | --test-seeds N | --robustness]: evaluate.py's tests of a checkpoint."""
    import evaluate

    if not (math.isfinite(args.eval_seconds) and args.eval_seconds > 0):
        raise UsageError(f"--eval-seconds must be a finite number > 0, got {args.eval_seconds}")
    evaluate.one_thread()
    if args.robustness:
        if args.gui or args.gif or args.test_seeds:
            raise UsageError("--robustness goes without --gui, --gif and --test-seeds (it tests reset seeds 0-4)")
        try:
            evaluate.run_robustness_command(evaluate.RobustnessArgs(Path(args.jump_test), seconds=args.eval_seconds))
        except evaluate.UsageError as e:
            raise UsageError(str(e)) from None
        return
    if args.test_seeds < 0 or (args.test_seeds and (args.gui or args.gif)):
        raise UsageError(f"--test-seeds must be >= 0 and goes without --gui and --gif, got {args.test_seeds}")
    test = evaluate.JumpTestArgs(Path(args.jump_test), args.eval_seconds, args.test_seeds, args.gui,
                                 Path(args.gif) if args.gif else None)  # fmt: skip
    try:
        evaluate.run_jump_test_command(test)
    except evaluate.UsageError as e:
        raise UsageError(str(e)) from None


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, description=__doc__)
    try:
        if args.jump_test:
            jump_test_cli(args)
        else:
            train(args, given_flags=flags_given(sys.argv[1:] if argv is None else argv))
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
