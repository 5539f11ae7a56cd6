"""How high can the robot jump at all? An optimised open-loop jump per torque limit (CMA-ES).

    python bound.py optimise --legs 1 --torque-limit 100            # 3 restarts -> runs/bounds/
    python bound.py optimise --legs 2 --torque-limit 50 --restarts 3 --max-evals 1500
    python bound.py optimise --legs 1 --torque-limit 100 --restarts 0 --start-from A.pt B.pt C.pt --more
    python bound.py replay results/bounds/bound_1leg_100.json [--gif jump.gif]
    python bound.py summary results/bounds                           # the table of every limit

A jump is a crouch, a push and a landing, written as joint targets and torque shares through the
env's own action interface (eq. (7)), so eq. (8), the motor model and every other setting of
RangerJumpEnv hold exactly as for a policy. CMA-ES searches the 17 numbers of `JUMP_PARAMETERS`
(in [0, 1], mapped onto the ranges there) for the highest apex of the first flight that lands
without a fall within `WINDOW_SECONDS`, from reset seed 0.

That crouch cannot express the jump PPO finds, a drop jump: the knee goes limp for a fifth of a
second of free fall, then the leg pushes at full extension. So a restart may also start from a
trained policy (`--start-from CKPT`): the actions its first jump takes from reset seed 0, replayed
open-loop (the simulation is deterministic, so they repeat that jump exactly), which CMA-ES then
changes by piecewise-linear offsets per action over the first `SEQUENCE_SECONDS` (`--sequence-seconds`).
Such a restart never scores below the policy's own first jump (its first evaluation). Several
restarts that agree (from random starts, or from the policies of different training seeds) say
that the optimum is not a lucky one; the best of them is "the bound": not a physical upper limit,
but the highest open-loop jump we can find, the yardstick of a learned one.

The best trajectory of each limit is saved as JSON (with its env settings, the optimiser's
budget and its convergence curve) and replays, and films, like a checkpoint: evaluate.py's
filmstrip and jump-test commands take it in place of a checkpoint.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import shlex
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tyro

from jumptest import find_flights, rollout, save_gif
from ranger_env import STANDING_POSE_DEG, RangerJumpEnv
from runfolder import git_commit
from settings import UsageError, parse_env_kwargs, resolve_run_config

# name -> (low, high) of each parameter; angles in degrees of (HFE, KFE, APD), inside the joint
# limits (HFE and APD +-50, KFE -110..10), shares of T_max, times in seconds. Both legs of the
# two-legged robot do the same (HAA held at 0).
JUMP_PARAMETERS: dict[str, tuple[float, float]] = {
    "crouch_seconds": (0.1, 0.6),  # standing -> crouch pose, linearly
    "hold_seconds": (0.0, 0.3),  # crouch pose held
    "push_seconds": (0.05, 0.3),  # push pose, at the push shares
    "crouch_hfe": (0.0, 50.0), "crouch_kfe": (-110.0, -10.0), "crouch_apd": (0.0, 50.0),
    "crouch_share": (0.2, 1.0),
    "push_hfe": (-30.0, 40.0), "push_kfe": (-30.0, 0.0), "push_apd": (-50.0, 20.0),
    "push_share_hfe": (0.2, 1.0), "push_share_kfe": (0.2, 1.0), "push_share_apd": (0.2, 1.0),
    "land_hfe": (0.0, 50.0), "land_kfe": (-100.0, -10.0), "land_apd": (0.0, 50.0),
    "land_share": (0.2, 1.0),
}  # fmt: skip
# ranger_env.scripted_jump, the hand-written crouch jump, in these parameters: what the bound must beat
SCRIPTED_PARAMS = {
    "crouch_seconds": 0.4, "hold_seconds": 0.3, "push_seconds": 0.2,
    "crouch_hfe": 40.0, "crouch_kfe": -80.0, "crouch_apd": 40.0, "crouch_share": 0.5,
    "push_hfe": 0.0, "push_kfe": 0.0, "push_apd": -30.0,
    "push_share_hfe": 0.5, "push_share_kfe": 1.0, "push_share_apd": 1.0,
    "land_hfe": 10.0, "land_kfe": -20.0, "land_apd": 10.0, "land_share": 0.5,
}  # fmt: skip
WINDOW_SECONDS = 2.5  # the jump must have landed, and not fallen, by then
AGREEMENT = 0.03  # a good bound: at least 3 restarts within this fraction of the best
FALL_PENALTY = 1.0  # m: a jump that falls, or has not landed, scores its apex minus this
# A restart from a policy: CMA-ES offsets its actions by hat functions, one per action every
# SEQUENCE_SPACING seconds over the first SEQUENCE_SECONDS (the jump and its landing; afterwards the
# policy's actions stay as they were), starting from steps of SEQUENCE_SIGMA (actions are in [-1, 1]).
# --sequence-seconds changes the stretch (the knots keep their spacing): a jump near 1 m lands after
# about 1.2 s, and then its recovery until the end of the window needs offsets too.
SEQUENCE_SECONDS = 1.5
SEQUENCE_KNOTS = 8  # over SEQUENCE_SECONDS
SEQUENCE_SPACING = SEQUENCE_SECONDS / (SEQUENCE_KNOTS - 1)
SEQUENCE_SIGMA = 0.1


def decode(x: np.ndarray) -> dict[str, float]:
    """Parameters in [0, 1] -> named physical values."""
    return {name: lo + float(np.clip(v, 0.0, 1.0)) * (hi - lo) for (name, (lo, hi)), v in
            zip(JUMP_PARAMETERS.items(), x)}  # fmt: skip


def jump_action(env: RangerJumpEnv, p: dict[str, float], t: float) -> np.ndarray:
    """The action of the open-loop jump `p` at time t [s] after the reset."""
    stand = np.array(STANDING_POSE_DEG)
    crouch = np.array([p["crouch_hfe"], p["crouch_kfe"], p["crouch_apd"]])
    t1 = p["crouch_seconds"]
    t2 = t1 + p["hold_seconds"]
    t3 = t2 + p["push_seconds"]
    if t < t1:
        return env.action_for(stand + (crouch - stand) * t / t1, p["crouch_share"])
    if t < t2:
        return env.action_for(crouch, p["crouch_share"])
    if t < t3:
        share = [p["push_share_hfe"], p["push_share_kfe"], p["push_share_apd"]]
        if len(env._joints) == 8:  # two legs: (HAA, HFE, KFE, APD) per leg, HAA held firmly at 0
            share = [1.0, *share] * 2
        return env.action_for((p["push_hfe"], p["push_kfe"], p["push_apd"]), share)
    return env.action_for((p["land_hfe"], p["land_kfe"], p["land_apd"]), p["land_share"])


class OpenLoopJump:
    """The jump as a policy for jumptest.rollout: act(obs) ignores obs and keeps its own clock (one
    call per control step); rollout calls reset() at the start of every rollout."""

    def __init__(self, env: RangerJumpEnv, p: dict[str, float]) -> None:
        self.env, self.p, self.k = env, p, 0

    def reset(self) -> None:
        self.k = 0

    def __call__(self, _obs: np.ndarray) -> np.ndarray:
        a = jump_action(self.env, self.p, self.k * self.env.control_dt)
        self.k += 1
        return a


class SequenceJump:
    """A jump as a list of actions, one per control step (the last one held), as a policy for
    jumptest.rollout."""

    def __init__(self, actions: Any) -> None:
        self.actions, self.k = np.asarray(actions, dtype=np.float64), 0

    def reset(self) -> None:
        self.k = 0

    def __call__(self, _obs: np.ndarray) -> np.ndarray:
        a = self.actions[min(self.k, len(self.actions) - 1)]
        self.k += 1
        return a


def jump_policy(env: RangerJumpEnv, jump: dict[str, float] | Any) -> OpenLoopJump | SequenceJump:
    """The open-loop policy of a jump: named crouch parameters (a dict) or a sequence of actions."""
    return OpenLoopJump(env, jump) if isinstance(jump, dict) else SequenceJump(jump)


def saved_jump(data: dict[str, Any]) -> dict[str, float] | list:
    """The jump of a bound file: its crouch parameters, or its actions (a restart from a policy)."""
    return data["actions"] if data.get("actions") is not None else data["params"]


def window_steps(env: RangerJumpEnv) -> int:
    return int(round(WINDOW_SECONDS / env.control_dt))


def evaluate_jump(jump: dict[str, float] | Any, legs: int, torque_limit: float, env_config: dict[str, Any],
                  seed: int = 0) -> dict[str, float]:  # fmt: skip
    """Apex of the first flight that rises above the start [m] (a drop into a crouch with the feet off
    the ground is not a jump), whether it landed without a fall within the window, and the score."""

    env = RangerJumpEnv(legs=legs, torque_limit=torque_limit, **env_config)
    trace = rollout(env, jump_policy(env, jump), window_steps(env), seed)
    env.close()
    flights = [(a, b) for a, b in find_flights(trace) if trace.heights[a:b].max() > 0]
    if flights:
        takeoff, landing = flights[0]
        apex = float(trace.heights[takeoff:landing].max())
    else:
        apex = max(0.0, float(trace.heights.max(initial=0.0)))
    landed = bool(flights) and not trace.terminated
    return {"apex": apex, "landed": landed, "score": apex - (0.0 if landed else FALL_PENALTY)}


def optimise(legs: int, torque_limit: float, env_config: dict[str, Any], seed: int, max_evals: int,
             popsize: int | None = None, log=None) -> dict[str, Any]:  # fmt: skip
    """One CMA-ES run from a random start; returns its best jump and its convergence curve."""
    x0 = np.random.default_rng(seed).uniform(0.2, 0.8, len(JUMP_PARAMETERS))
    return _search(x0, 0.25, [0.0, 1.0], lambda x: decode(np.array(x)), lambda x, _jump: {"x": [float(v) for v in x]},
                   legs, torque_limit, env_config, seed, max_evals, popsize, log)  # fmt: skip


def start_policy(checkpoint: str | Path, legs: int):
    """(policy, what it observes) of a --start-from checkpoint, once it is known to be one of this robot (else
    UsageError): the settings of its training env that shape the observation (ranger_env.OBS_ARGS)."""
    import ppo_jump  # here: torch loads only for --start-from, not in every optimiser process
    from ranger_env import OBS_ARGS

    act, cfg = ppo_jump.load_policy(Path(checkpoint))
    if cfg["legs"] != legs:
        raise UsageError(f"--start-from {checkpoint} is a policy of the {cfg['legs']}-legged robot, "
                         f"not of {legs} leg(s)")
    trained_in = resolve_run_config(cfg)["env_config"]
    return act, {k: trained_in[k] for k in OBS_ARGS}


def policy_actions(checkpoint: str | Path, legs: int, torque_limit: float, env_config: dict[str, Any]) -> np.ndarray:
    """The actions a trained policy takes from reset seed 0 in this env (its physics; the observation as the
    policy was trained to see it), one per control step of the window (clipped to the action space, as the env
    clips them; after a fall, its last action held)."""

    act, observes = start_policy(checkpoint, legs)
    env = RangerJumpEnv(legs=legs, torque_limit=torque_limit, **{**env_config, **observes})
    taken: list[np.ndarray] = []

    def recorded(obs: np.ndarray) -> np.ndarray:
        taken.append(np.clip(np.asarray(act(obs), dtype=np.float64), -1.0, 1.0))  # as the env clips them
        return taken[-1]

    steps = window_steps(env)
    rollout(env, recorded, steps, 0)
    env.close()
    return np.array(taken + [taken[-1]] * (steps - len(taken)))


def sequence_knots(seconds: float) -> int:
    """How many knots cover the first `seconds` at SEQUENCE_SPACING (SEQUENCE_KNOTS for SEQUENCE_SECONDS)."""
    return max(2, int(round(seconds / SEQUENCE_SPACING)) + 1)


def sequence_basis(steps: int, control_dt: float, seconds: float = SEQUENCE_SECONDS) -> np.ndarray:
    """(steps, knots): hat functions of the knots evenly spaced over the first `seconds`."""
    last = min(steps - 1, int(round(seconds / control_dt)))
    knots = np.linspace(0.0, last, sequence_knots(seconds))
    k = np.arange(steps)[:, None]
    return np.clip(1.0 - np.abs(k - knots[None, :]) / (knots[1] - knots[0]), 0.0, None) * (k <= last)


def optimise_from(start: np.ndarray, start_result: dict[str, float], legs: int, torque_limit: float,
                  env_config: dict[str, Any], seed: int, max_evals: int, popsize: int | None = None,
                  log=None, seconds: float = SEQUENCE_SECONDS) -> dict[str, Any]:  # fmt: skip
    """One CMA-ES run from a sequence of actions (a policy's), whose evaluate_jump is `start_result`, offset over
    its first `seconds`: its best jump and convergence curve."""
    env = RangerJumpEnv(legs=legs, torque_limit=torque_limit, **env_config)
    basis = sequence_basis(len(start), env.control_dt, seconds)
    env.close()

    def actions(x: Any) -> np.ndarray:
        return np.clip(start + basis @ np.asarray(x).reshape(basis.shape[1], start.shape[1]), -1.0, 1.0)

    return _search(np.zeros(basis.shape[1] * start.shape[1]), SEQUENCE_SIGMA, None, actions,
                   lambda _x, jump: {"actions": jump.tolist()}, legs, torque_limit, env_config, seed, max_evals,
                   popsize, log, start_result)  # fmt: skip


def _search(x0: np.ndarray, sigma: float, bounds: list[float] | None, jump_of, keep, legs: int, torque_limit: float,
            env_config: dict[str, Any], seed: int, max_evals: int, popsize: int | None, log,
            start_result: dict[str, float] | None = None) -> dict[str, Any]:  # fmt: skip
    """CMA-ES from x0; `jump_of(x)` is the jump (for evaluate_jump), `keep(x, jump)` what the best one saves.
    `start_result`, x0's own evaluation, counts as the first one, so the result is never below the start."""
    import cma

    opts = {"seed": seed + 1, "maxfevals": max_evals - (start_result is not None), "verbose": -9}
    if bounds:
        opts["bounds"] = bounds
    if popsize:
        opts["popsize"] = popsize
    es = cma.CMAEvolutionStrategy(x0.tolist(), sigma, opts)
    best: dict[str, Any] = {"score": -math.inf}
    curve, evals, start = [], 0, time.time()
    if start_result is not None:
        best = {**start_result, **keep(x0, jump_of(x0))}
        evals = 1
        curve.append({"evaluations": 1, "best_apex": best["apex"] if best["landed"] else None,
                      "best_score": best["score"]})  # fmt: skip
    while not es.stop():
        xs = es.ask()
        jumps = [jump_of(x) for x in xs]
        results = [evaluate_jump(j, legs, torque_limit, env_config) for j in jumps]
        es.tell(xs, [-r["score"] for r in results])  # CMA-ES minimises
        evals += len(xs)
        for x, j, r in zip(xs, jumps, results):
            if r["score"] > best["score"]:
                best = {**r, **keep(x, j)}
        curve.append({"evaluations": evals, "best_apex": best["apex"] if best["landed"] else None,
                      "best_score": best["score"]})  # fmt: skip
        if log:
            log(f"restart {seed}: {evals} evaluations, best {best['apex']:.3f} m "
                f"({'landed' if best['landed'] else 'not landed'})")  # fmt: skip
    return {"seed": seed, "best": best, "evaluations": evals, "wall_seconds": round(time.time() - start, 1),
            "curve": curve}  # fmt: skip


def _restart(job: tuple) -> dict[str, Any]:
    legs, torque_limit, env_config, seed, max_evals, popsize, start, seconds = job
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if start is None:
        return {**optimise(legs, torque_limit, env_config, seed, max_evals, popsize, log), "start": "random"}
    actions = policy_actions(start, legs, torque_limit, env_config)
    first = evaluate_jump(actions, legs, torque_limit, env_config)
    log(f"restart {seed}: the first jump of {start}, replayed open-loop: {first['apex']:.3f} m "
        f"({'landed' if first['landed'] else 'not landed'})")  # fmt: skip
    run = optimise_from(actions, first, legs, torque_limit, env_config, seed, max_evals, popsize, log, seconds)
    return {**run, "start": str(start), "start_apex": first["apex"], "start_landed": first["landed"],
            "sequence_seconds": seconds}  # fmt: skip


# ============================================================================ files
def bound_path(out_dir: Path, legs: int, torque_limit: float) -> Path:
    return Path(out_dir) / f"bound_{legs}leg_{torque_limit:g}.json"


def load_bound(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"bound file {path} does not exist")
    try:
        data = json.loads(path.read_text())
        _ = data["legs"], data["torque_limit"], data["env_config"], saved_jump(data)
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as e:
        raise UsageError(f"{path} is not a bound.py trajectory (.json) ({type(e).__name__})") from None
    # the env it was optimised in, with the settings it predates at their defaults (as a run's config.json)
    data["env_config"] = resolve_run_config({"legs": data["legs"], "t_a": data["torque_limit"],
                                             "env_config": data["env_config"]})["env_config"]  # fmt: skip
    return data


# ============================================================================ command line
@dataclass
class OptimiseArgs:
    """Find the bound of one robot and torque limit: CMA-ES restarts, best one saved as JSON."""

    legs: int = 1
    """1 or 2"""
    torque_limit: float = 100.0
    """T_max [N·m]"""
    restarts: int = 3
    """independent CMA-ES runs from random starts of the crouch jump (seeds 0 .. N-1, or after the file's with
    --more)"""
    start_from: tuple[Path, ...] = ()
    """checkpoints of trained policies of this robot: one more restart from each, from the actions of its
    first jump (reset seed 0, at this torque limit), offset by CMA-ES over the first --sequence-seconds"""
    sequence_seconds: float = SEQUENCE_SECONDS
    """restarts from a policy: the stretch of its actions CMA-ES offsets [s], knots every SEQUENCE_SPACING
    (0.21 s); up to the whole window, WINDOW_SECONDS (2.5 s), so that the landing's recovery can change too"""
    max_evals: int = 1200
    """evaluations (simulated jumps) per restart"""
    popsize: int | None = None
    """CMA-ES population; default: CMA-ES's own, 4 + 3 ln(n) for n parameters (12 for the crouch jump's 17)"""
    jobs: int = 1
    """restarts run in parallel processes"""
    env_kwargs: str = "{}"
    """JSON object of RangerJumpEnv settings (ranger_env.EnvConfig fields) that differ from the defaults"""
    out_dir: Path = Path("runs/bounds")
    """where bound_<legs>leg_<limit>.json is written (results/bounds holds the project's own; plot_results.py
    reads FOLDER/bounds)"""
    more: bool = False
    """add these restarts to those the file already holds (seeds after theirs); the bound is the best of all"""


@dataclass
class ReplayArgs:
    """Replay a saved jump: its apex from reset seeds 0-4 and at finer solves; optionally a GIF."""

    path: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="BOUND_JSON")]
    """a file written by `bound.py optimise`"""
    gif: Path | None = None
    """save the jump as a GIF here"""


@dataclass
class SummaryArgs:
    """The bounds of a folder as a table."""

    folder: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="FOLDER")] = Path("results/bounds")
    """a folder of bound files (default: the project's own)"""


def env_config_for(legs: int, torque_limit: float, env_kwargs: str) -> dict[str, Any]:
    """Every RangerJumpEnv setting, resolved (settings.resolve_run_config): the defaults with `env_kwargs` on top
    (no per-robot training options: an open-loop jump is not trained)."""
    return resolve_run_config({"legs": legs, "t_a": torque_limit, "env_config": parse_env_kwargs(env_kwargs)})[
        "env_config"
    ]


def physics_of(env_config: dict[str, Any]) -> dict[str, Any]:
    """The settings that move the robot (of a resolved env config: load_bound's, env_config_for's): a jump's apex
    does not depend on the reward's constants."""
    from ranger_env import REWARD_ARGS

    return {k: v for k, v in env_config.items() if k not in REWARD_ARGS}


def run_optimise(args: OptimiseArgs) -> int:
    if args.legs not in (1, 2):
        raise UsageError(f"--legs must be 1 or 2, got {args.legs}")
    if not (math.isfinite(args.torque_limit) and args.torque_limit > 0):
        raise UsageError(f"--torque-limit must be > 0 N·m, got {args.torque_limit}")
    for name in ("max_evals", "jobs"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.restarts < 0 or args.restarts + len(args.start_from) < 1:
        raise UsageError(f"--restarts must be >= 0, and >= 1 without --start-from, got {args.restarts}")
    if not (math.isfinite(args.sequence_seconds) and SEQUENCE_SPACING <= args.sequence_seconds <= WINDOW_SECONDS):
        raise UsageError(f"--sequence-seconds must be in [{SEQUENCE_SPACING:.2f}, {WINDOW_SECONDS}] s (the window), "
                         f"got {args.sequence_seconds}")  # fmt: skip
    if args.popsize is not None and args.popsize < 2:
        raise UsageError(f"--popsize must be >= 2 (or left out: CMA-ES's own), got {args.popsize}")
    for ckpt in args.start_from:
        if not Path(ckpt).is_file():
            raise UsageError(f"--start-from: checkpoint {ckpt} does not exist")
        start_policy(ckpt, args.legs)  # before any restart runs: a wrong file costs seconds, not the restarts
    env_config = env_config_for(args.legs, args.torque_limit, args.env_kwargs)
    commit = git_commit()  # the code that runs, not the one there at the end
    path = bound_path(args.out_dir, args.legs, args.torque_limit)
    previous: dict[str, Any] = {"restarts": [], "command": [], "wall_seconds": 0.0}
    if args.more and path.exists():
        previous = load_bound(path)
        if physics_of(previous["env_config"]) != physics_of(env_config):
            raise UsageError(f"--more: {path} was optimised in another env; leave --more out to start afresh")
        for r in previous["restarts"]:  # files before per-restart x: the best restart's x is the file's
            if "x" not in r and "actions" not in r and r["apex"] == previous["apex"]:  # not a policy restart
                r["x"] = previous["x"]
        if isinstance(previous["command"], str):
            previous["command"] = [previous["command"]]
    first = max((r["seed"] for r in previous["restarts"]), default=-1) + 1
    start = time.time()
    starts = [None] * args.restarts + [str(c) for c in args.start_from]
    jobs = [(args.legs, args.torque_limit, env_config, first + i, args.max_evals, args.popsize, start,
             args.sequence_seconds) for i, start in enumerate(starts)]  # fmt: skip
    if args.jobs > 1:
        with mp.get_context("spawn").Pool(min(args.jobs, len(jobs))) as pool:
            runs = pool.map(_restart, jobs)
    else:
        runs = [_restart(job) for job in jobs]
    records = previous["restarts"] + [
        {"seed": r["seed"], "start": r["start"], "apex": r["best"]["apex"], "landed": r["best"]["landed"],
         **{k: r["best"][k] for k in ("x", "actions") if k in r["best"]},
         **{k: r[k] for k in ("start_apex", "start_landed", "sequence_seconds") if k in r},
         "evaluations": r["evaluations"], "wall_seconds": r["wall_seconds"], "curve": r["curve"]}
        for r in runs
    ]  # fmt: skip
    landed = [r for r in records if r["landed"]]
    if not landed:
        print(f"no restart found a jump that lands without a fall ({len(records)} restarts)", file=sys.stderr)
        return 1
    best = max((r for r in landed if "x" in r or "actions" in r), key=lambda r: r["apex"])
    apexes = [r["apex"] for r in landed]
    spread = (max(apexes) - min(apexes)) / max(apexes)
    agree = sum(agrees(a, max(apexes)) for a in apexes)  # restarts within 3 % of the best
    p = decode(np.array(best["x"])) if "x" in best else None
    jump = {"params": p, "x": best.get("x"), "actions": best.get("actions"), "start": best.get("start", "random")}
    scripted = evaluate_jump(SCRIPTED_PARAMS, args.legs, args.torque_limit, env_config)
    again = replay({"legs": args.legs, "torque_limit": args.torque_limit, "env_config": env_config, **jump})
    data = {
        "legs": args.legs, "torque_limit": args.torque_limit, "apex": best["apex"], **jump,
        "scripted_jump": scripted, "replay": again,
        "env_config": env_config, "window_seconds": WINDOW_SECONDS, "restarts": records,
        "spread": spread, "restarts_within_3_percent": agree,
        "wall_seconds": round(previous["wall_seconds"] + time.time() - start, 1),
        "command": [*previous["command"], "python " + shlex.join(sys.argv)],
        "git_commit": commit if not previous.get("git_commit") or previous["git_commit"] == commit
        else f"{previous['git_commit']}, then {commit}",
    }  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)
    print(f"{args.legs} leg(s) at {args.torque_limit:g} N·m: bound {data['apex']:.3f} m (the scripted crouch jump: "
          f"{scripted['apex']:.3f} m, {'landed' if scripted['landed'] else 'fell'}); restarts "
          f"{', '.join(f'{a:.3f}' for a in apexes)} m ({len(landed)} of {len(records)} landed), {agree} within "
          f"{AGREEMENT:.0%} of the best, spread {spread:.1%}; {sum(r['evaluations'] for r in records)} "
          f"evaluations, {data['wall_seconds']:.0f} s; wrote {path}")  # fmt: skip
    return 0


def replay(data: dict[str, Any], seeds: range = range(5)) -> dict[str, Any]:
    """The saved jump again: apex and landing from reset seeds `seeds`, and at finer solves from seed 0."""
    legs, limit, cfg, p = data["legs"], data["torque_limit"], data["env_config"], saved_jump(data)
    out = {"seeds": {str(s): evaluate_jump(p, legs, limit, cfg, seed=s) for s in seeds}}
    finer = {"2x physics rate": {"physics_hz": 2 * cfg["physics_hz"]},
             "5x solver iterations": {"solver_iterations": 5 * cfg["solver_iterations"]}}  # fmt: skip
    out["finer"] = {name: evaluate_jump(p, legs, limit, {**cfg, **o}) for name, o in finer.items()}
    return out


def run_replay(args: ReplayArgs) -> int:
    data = load_bound(args.path)
    if args.gif:
        Path(args.gif).parent.mkdir(parents=True, exist_ok=True)
    r = replay(data)
    for s, res in r["seeds"].items():
        print(f"reset seed {s}: apex {res['apex']:.3f} m, {'landed' if res['landed'] else 'did NOT land'}")
    for name, res in r["finer"].items():
        rel = res["apex"] / data["apex"] - 1 if data["apex"] > 0 else math.nan
        print(f"{name}: apex {res['apex']:.3f} m ({rel:+.1%}), {'landed' if res['landed'] else 'did NOT land'}")
    if args.gif:

        env = RangerJumpEnv(legs=data["legs"], torque_limit=data["torque_limit"], render_mode="rgb_array",
                            **data["env_config"])  # fmt: skip
        trace = rollout(env, jump_policy(env, saved_jump(data)), window_steps(env), 0, render_all=True)
        env.close()
        save_gif([trace.frames[k] for k in sorted(trace.frames)], trace.dt, args.gif)
        print(f"wrote {args.gif}")
    return 0


def start_run(start: str | Path) -> str:
    """The run a policy restart started from: PARENT/RUN of its checkpoint's path (or the path itself)."""
    return "/".join(Path(start).parts[-4:-2]) or str(start)


def agrees(apex: float, best: float) -> bool:
    """Whether a restart's apex is within AGREEMENT of the best one's."""
    return apex >= (1 - AGREEMENT) * best


def _start_label(restart: dict[str, Any]) -> str:
    """" (from PARENT/RUN)" for a restart from a policy (the run folder of its checkpoint, and the folder that
    holds that), with ", offsets over N s" where that was not SEQUENCE_SECONDS; "" for a random one."""
    start = restart.get("start", "random")
    if start == "random":
        return ""
    seconds = restart.get("sequence_seconds", SEQUENCE_SECONDS)
    longer = "" if seconds == SEQUENCE_SECONDS else f", offsets over {seconds:g} s"
    return f" (from {start_run(start)}{longer})"


def summary_lines(folder: Path) -> list[str]:
    lines = ["| robot | torque limit | bound (apex) | restarts | spread | reset seeds 0-4; finer solves | scripted "
             "crouch jump | evaluations | wall time |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for path in sorted(Path(folder).glob("bound_*leg_*.json"), key=lambda p: (p.name.split("leg")[0], len(p.name),
                                                                              p.name)):  # fmt: skip
        d = load_bound(path)
        runs = d.get("restarts") or []  # a hand-written bound has none
        restarts = ", ".join(f"{r['apex']:.3f}" + ("" if r["landed"] else " (fell)") + _start_label(r)
                             for r in runs) or "-"  # fmt: skip
        evals = sum(r.get("evaluations", 0) for r in runs)
        robot = "one leg" if d["legs"] == 1 else "two legs"
        rep = d.get("replay") or {}
        seeds = [r["apex"] for r in rep.get("seeds", {}).values()]
        falls = sum(not r["landed"] for r in rep.get("seeds", {}).values())
        finer = [r["apex"] / d["apex"] - 1 for r in rep.get("finer", {}).values()]
        replays = (f"{min(seeds):.3f}-{max(seeds):.3f} m, {falls} of {len(seeds)} fell; finer solves "
                   f"{min(finer):+.1%} to {max(finer):+.1%}") if seeds and finer else "-"  # fmt: skip
        s = d.get("scripted_jump") or {}
        scripted = f"{s['apex']:.3f} m" + ("" if s.get("landed") else " (fell)") if s else "-"
        agree = d.get("restarts_within_3_percent", "-")
        spread = f"{d['spread']:.1%}" if "spread" in d else "-"
        wall = f"{d['wall_seconds'] / 60:.0f} min" if "wall_seconds" in d else "-"
        lines.append(f"| {robot} | {d['torque_limit']:g} N·m | {d['apex']:.3f} m | {restarts} ({agree} within 3 %) | "
                     f"{spread} | {replays} | {scripted} | {evals:,} | {wall} |")  # fmt: skip
    return lines


def run_summary(args: SummaryArgs) -> int:
    if not Path(args.folder).is_dir() or not any(Path(args.folder).glob("bound_*leg_*.json")):
        raise UsageError(f"{args.folder} holds no bound_*leg_*.json written by bound.py optimise")
    print("\n".join(summary_lines(args.folder)))
    return 0


COMMANDS = {"optimise": (OptimiseArgs, run_optimise), "replay": (ReplayArgs, run_replay),
            "summary": (SummaryArgs, run_summary)}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in COMMANDS:
        print(__doc__)
        if argv and argv[0] not in ("-h", "--help"):
            print(f"error: the first argument must be one of {', '.join(COMMANDS)}, got {argv[0]!r}", file=sys.stderr)
            return 2
        return 0
    cls, fn = COMMANDS[argv[0]]
    args = tyro.cli(cls, args=argv[1:], prog=f"bound.py {argv[0]}", description=cls.__doc__)
    try:
        return fn(args)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    if hasattr(signal, "SIGPIPE"):  # a reader that goes away (`| head`) ends this quietly, as any Unix tool
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    sys.exit(main())
