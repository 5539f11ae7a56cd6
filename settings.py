"""A run's settings: the per-robot defaults (and why), the checks of the flags, and the one function
that resolves a run's whole configuration (`resolve_run_config`), which the trainer, the jump tests,
the bound, the sweep and the plots all call. `UsageError` is the one error type for a user's mistake.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, fields
from types import SimpleNamespace
from typing import Any

from ranger_env import ENV_ARGS, NOT_ENV_KWARGS, SWITCH_ARGS, check_env_args, resolved_config


class UsageError(Exception):
    """A mistake of the user's (a flag, a file, a setting): printed as one line, exit code 2."""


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

# --gamma default per robot. One leg: 0.999, a horizon of about 1,000 control steps (20 s), longer than a
# 10-s episode: with 0.995 (200 steps, 4 s) "jump once as high as possible, then fall" paid more than hopping
# on, and the 150 N·m robot jumped once and fell in every test; at 0.999 (with the fall penalty and the
# in-place options below) it hops on, and lands in about half of its tests (8 of 15 over 3 seeds at 3M steps).
# Two legs: 0.995, the discount its settings were tuned at.
GAMMA = {1: 0.999, 2: 0.995}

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
# One leg, tuned on the baselines (50 N·m alone, 150 N·m) rather than on a curriculum:
# - observe_spot, spot_radius 0.25, soft_gates: a jump in place. The planar robot sees its offset from the
#   start spot, and the height reward is scaled by 0.25 m / distance beyond 0.25 m from it. Without them the
#   one-legged hoppers travelled 6-15 m in a 30-s test; with them, the 50 N·m robot stays within 0.35 m.
TRAIN_ENV_DEFAULTS: dict[int, dict[str, Any]] = {
    1: {"observe_spot": True, "spot_radius": 0.25, "soft_gates": True},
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


def resolved_gamma(legs: int, gamma: float | None) -> float:
    return GAMMA.get(legs, 0.995) if gamma is None else gamma


def resolved_env_kwargs(legs: int, text: str) -> str:
    """--env-kwargs of a new run with the robot's TRAIN_ENV_DEFAULTS added where not given (as JSON text)."""
    defaults = TRAIN_ENV_DEFAULTS.get(legs, {})
    return json.dumps({**defaults, **parse_env_kwargs(text)}) if defaults else text


def resolved_switch_env_kwargs(legs: int, text: str) -> str:
    return json.dumps(SWITCH_DEFAULTS.get(legs, {})) if text == "auto" else text


def resolved_curriculum_steps(args: Any) -> int:
    """--curriculum-steps default: a third of the run (the paper's 10M of 30M)."""
    return max(1, args.total_timesteps // 3) if args.curriculum_steps is None else args.curriculum_steps


def resolved_reward_switch_steps(args: Any) -> int:
    if args.reward_switch_steps is not None:
        return args.reward_switch_steps
    curriculum_steps = resolved_curriculum_steps(args)
    return curriculum_steps + max(0, args.total_timesteps - curriculum_steps) // REWARD_SWITCH_AT.get(args.legs, 2)


EXPLORATIONS = ("auto", "independent", "mirror")
SYMMETRIC_POLICIES = ("auto", "on", "off")


def resolved_symmetric_policy(legs: int, symmetric_policy: str | bool) -> bool:
    """--symmetric-policy auto: on for the 3-D robot (without it, each seed's policy turns to a side of its
    own, and one seed without it jumped 0.22 m where with it 0.38 m), off for the planar one, which has no
    mirror image. A bool is a run's own, from its config.json."""
    if isinstance(symmetric_policy, bool):
        return symmetric_policy
    return legs == 2 if symmetric_policy == "auto" else symmetric_policy == "on"


def resolved_init_action(legs: int, init_action: str) -> str:
    """--init-action auto: both robots start from a standing policy. The 3-D robot at mid-range falls within
    a third of a second and learns to crouch, not to jump; the planar one, started from zero, learned to stand
    still at 50 N·m before a hop paid (with the lower H_stimulus of ranger_env.ROBOT_DEFAULTS it hops)."""
    return "standing" if init_action == "auto" else init_action


def check_args(args: Any) -> dict[str, Any]:
    """Validate the trainer's flags (an `Args`); return the parsed env kwargs."""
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
    if args.reward_switch_steps is not None and args.reward_switch_steps <= 0:
        raise UsageError(f"--reward-switch-steps must be > 0 (a reward from step 0 on belongs in --env-kwargs), "
                         f"got {args.reward_switch_steps}")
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
    if args.gamma is not None and not (math.isfinite(args.gamma) and 0 < args.gamma <= 1):
        raise UsageError(f"--gamma must be in (0, 1] (or left out: the robot's own), got {args.gamma}")
    for name, ok, allowed in (
        ("learning_rate", args.learning_rate > 0, "> 0"),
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
    if (args.num_envs * args.num_steps) % args.num_minibatches:
        raise UsageError(
            f"--num-minibatches ({args.num_minibatches}) must divide num_envs x num_steps "
            f"({args.num_envs * args.num_steps})"
        )
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    probes = sorted(k for k in PROBE_ONLY if env_kwargs.get(k))
    if probes:
        raise UsageError(f"--env-kwargs: {', '.join(probes)} probe a trained policy (evaluate.py jump-test "
                         "--env-kwargs or --start-yaw, the robustness report); training with them is not supported")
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
# change the float rounding, and so the numbers, but not the algorithm; --cpus, --num-workers and --one-world
# change nothing but the speed.)
RUN_ONLY_FLAGS = (
    "results_dir",
    "run_name",
    "resume",
    "cpus",
    "env_groups",
    "num_workers",
    "update_threads",
    "one_world",
    "tensorboard",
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
# Env settings that probe a trained policy (sensor noise, shoves, a turned start) and that training does not take.
PROBE_ONLY = ("obs_noise", "push_force", "reset_yaw")


def flags_given(argv: Sequence[str], args_type: type) -> frozenset[str]:
    """The fields of the dataclass `args_type` (the trainer's Args) that a command line names (`--t-a 50`,
    `--t-a=50`, `--no-anneal-lr`): a resume refuses a flag given with another value than the run's even where
    that value is the default."""
    names = {f.name for f in fields(args_type)}
    given = set()
    for token in argv:
        if token == "--":
            break
        name = token[2:].split("=", 1)[0].replace("-", "_") if token.startswith("--") else ""
        name = name[3:] if name not in names and name.startswith("no_") else name
        if name in names:
            given.add(name)
    return frozenset(given)


def resume_settings(args: Any, saved: dict[str, Any], global_step: int | None = None,
                    given_flags: frozenset[str] | None = None) -> None:  # fmt: skip
    """Set every training setting of `args` to the saved run's; refuse a flag given with another value (but a
    longer run, and a reward switch moved or changed before it has happened, at `global_step`). `given_flags`:
    the flags the command line named (`flags_given`); None: those whose value is not the default. A run
    made before a setting existed is refused: resume it with the code that made it (its git_commit)."""
    defaults = type(args)()
    # the reward switch may move, or its reward change, while neither its old step nor a new one is reached
    steps = [s for s in (saved.get("reward_switch_steps"), args.reward_switch_steps) if s is not None]
    switch_ahead = global_step is not None and bool(steps) and global_step < min(steps)
    for f in fields(args):
        if f.name in RUN_ONLY_FLAGS:
            continue
        if f.name not in saved:
            raise UsageError(f"--resume: the run predates --{f.name.replace('_', '-')}; continue it with the code "
                             f"that made it (git checkout {saved.get('git_commit', 'its commit')})")
        given, old = getattr(args, f.name), saved[f.name]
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
    """Every RangerJumpEnv setting but legs, torque_limit and render_mode, defaults resolved and checked: what
    config.json keeps, so that a checkpoint replays in the env it was trained in even after a default changes."""
    args = resolved_config({**env_kwargs, "legs": legs, "torque_limit": torque_limit})
    try:
        check_env_args(args)
    except ValueError as e:
        raise UsageError(f"--env-kwargs: {e}") from None
    return {k: v for k, v in args.items() if k not in NOT_ENV_KWARGS}


# Env options that only exploration runs used, removed since; a run that used one replays with the code of
# this commit (`git checkout 84cfda2`), where they last existed. At these values they changed nothing.
REMOVED_ENV_OPTIONS = {"soft_yaw": False, "reset_drop_height": 0.0}


def _saved_env_config(legs: int, torque_limit: float, saved: dict[str, Any]) -> dict[str, Any]:
    """A saved run's env config with the settings it predates at their defaults (each was added with a default
    that leaves the env as it was)."""
    used = sorted(k for k, off in REMOVED_ENV_OPTIONS.items() if saved.get(k, off) != off)
    if used:
        raise UsageError(f"this run was trained with {', '.join(used)}, an option since removed; replay it with "
                         "the code of commit 84cfda2 (git checkout 84cfda2)")  # fmt: skip
    kept = {k: v for k, v in saved.items() if k not in REMOVED_ENV_OPTIONS}
    unknown = sorted(set(kept) - set(ENV_ARGS))
    if unknown:
        raise UsageError(f"this run's env_config names {', '.join(unknown)}, which this code does not know: replay "
                         f"it with the code that made it (its git_commit)")  # fmt: skip
    return full_env_config(legs, torque_limit, kept)


def resolve_run_config(config: dict[str, Any]) -> dict[str, Any]:
    """A run's whole configuration, every default resolved: the one place where settings become the run they
    describe. `config` is a new run's flags (`dataclasses.asdict(Args(...))`), a run's config.json, a
    checkpoint's config, or as little as {"legs": 2, "t_a": 50, "env_kwargs": {...}}. What it names wins;
    "auto" and None become the robot's defaults; the JSON flags become dicts; "env_config" becomes every
    RangerJumpEnv setting: a saved run's own (with the settings it predates at their defaults), or, for a new
    run, its env_kwargs on top of the robot's TRAIN_ENV_DEFAULTS. Raises UsageError for what is not allowed."""
    cfg = dict(config)
    legs = cfg.setdefault("legs", 1)
    if legs not in (1, 2) or isinstance(legs, bool):
        raise UsageError(f"legs must be 1 or 2, got {legs!r}")
    for name, resolve in (("init_action", resolved_init_action), ("exploration", resolved_exploration),
                          ("symmetric_policy", resolved_symmetric_policy), ("anneal_lr_to", resolved_anneal_lr_to),
                          ("gamma", resolved_gamma), ("switch_env_kwargs", resolved_switch_env_kwargs)):  # fmt: skip
        if name in cfg:
            cfg[name] = resolve(legs, cfg[name])
    if isinstance(cfg.get("switch_env_kwargs"), str):
        cfg["switch_env_kwargs"] = parse_switch_env_kwargs(cfg["switch_env_kwargs"])
    if "total_timesteps" in cfg:
        steps = SimpleNamespace(total_timesteps=cfg["total_timesteps"], curriculum_steps=cfg.get("curriculum_steps"),
                                reward_switch_steps=cfg.get("reward_switch_steps"), legs=legs)
        cfg["reward_switch_steps"] = resolved_reward_switch_steps(steps)
        cfg["curriculum_steps"] = resolved_curriculum_steps(steps)
    torque_limit = cfg.get("t_a", 50.0)
    if "env_config" in cfg:  # a saved run: the env it was trained in
        cfg["env_config"] = _saved_env_config(legs, torque_limit, cfg["env_config"])
        return cfg
    kwargs = cfg.get("env_kwargs") or {}
    kwargs = parse_env_kwargs(kwargs) if isinstance(kwargs, str) else dict(kwargs)
    if "git_commit" in cfg:  # a saved run from before env configs were recorded: today's defaults
        print("warning: this run predates resolved env configs (config.json has only 'env_kwargs'); it is "
              "replayed under today's defaults, which may differ from those it was trained with", file=sys.stderr)
    else:  # a new run
        kwargs = {**TRAIN_ENV_DEFAULTS.get(legs, {}), **kwargs}
    cfg["env_kwargs"] = kwargs
    cfg["env_config"] = full_env_config(legs, torque_limit, kwargs)
    return cfg


def resolve_args(args: Any, saved: dict[str, Any] | None) -> dict[str, Any]:
    """Fill in every "auto" flag of the trainer's `args` (resolve_run_config; `saved`: the config of the run it
    resumes, whose env it keeps) and the derived batch sizes; return the run's config.json, without provenance."""
    flags = asdict(args)
    cfg = resolve_run_config(flags if saved is None else {**flags, "env_config": saved["env_config"]})
    for name in ("init_action", "exploration", "symmetric_policy", "anneal_lr_to", "gamma", "curriculum_steps",
                 "reward_switch_steps"):  # fmt: skip
        setattr(args, name, cfg[name])
    args.switch_env_kwargs = json.dumps(cfg["switch_env_kwargs"])
    if saved is None:  # a resumed run keeps the env kwargs it was made with
        args.env_kwargs = json.dumps(cfg["env_kwargs"])
    check_args(args)
    args.batch_size = args.num_envs * args.num_steps
    args.minibatch_size = args.batch_size // args.num_minibatches
    args.num_iterations = math.ceil(args.total_timesteps / args.batch_size)
    if cfg["switch_env_kwargs"] and args.reward_switch_steps >= args.total_timesteps:
        print(f"note: the reward switch at step {args.reward_switch_steps:,} lies beyond this "
              f"{args.total_timesteps:,}-step run, so {json.dumps(cfg['switch_env_kwargs'])} never holds "
              "(--reward-switch-steps moves it)", flush=True)  # fmt: skip
    return {**asdict(args), "ppo": {k: getattr(args, k) for k in PPO_SETTINGS},
            "env_kwargs": cfg["env_kwargs"], "env_config": cfg["env_config"], "curriculum": args.curriculum,
            "switch_env_kwargs": cfg["switch_env_kwargs"]}  # fmt: skip
