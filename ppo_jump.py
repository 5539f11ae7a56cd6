"""PPO for the Ranger Max high jump, with the "recovery from injury" torque-limit curriculum.

CleanRL style (cleanrl/ppo_continuous_action.py), top to bottom: Args -> the curriculum -> Agent -> the loop
of rollout, GAE, clipped-surrogate epochs, logs, and a checkpoint with the paper's 30-second jump test.

    python ppo_jump.py --legs 1 --t-e 100 --t-a 50     # 10M steps at 100 N·m, then 20M at 50 N·m
    python ppo_jump.py --legs 1 --t-a 100              # plain training at 100 N·m
    python evaluate.py jump-test runs/1leg_ta100_s1/checkpoints/ckpt_030003200.pt --gui   # watch a checkpoint

What a reader need not see to follow PPO lives beside this file: the per-robot defaults and the checks of the
flags (settings.py), the vector envs and their worker processes (vecenv.py), the run folder with its logs,
checkpoints and resume (runfolder.py), and the jump test (jumptest.py). The paper is "Recovery from Injury:
Learning Bipedal Jumping Skills with a Motor Output Torque Limit Curriculum"; eq. (n) below refers to it.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import tyro

from jumptest import describe_jump_test, jump_test
from ranger_env import JOINTS, RangerJumpEnv, mirror_maps, obs_layout
from runfolder import (
    EVAL_COLUMNS,
    RUNS_DIR,
    TRAIN_COLUMNS,
    CsvLog,
    StopFlag,
    cpu_setup,
    fmt_eta,
    load_checkpoint,
    lock_run_folder,
    mean_or_none,
    open_run,
    provenance,
    repair_logs,
    save_checkpoint,
    write_json,
)
from settings import (
    UsageError,
    check_args,
    flags_given,
    resolve_args,
)
from vecenv import EpisodeStats, Rollout, VecEnv, collect_rollout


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
    """JSON object of RangerJumpEnv settings (ranger_env.EnvConfig), e.g. '{"k_h": 50}'; a new run adds the
    robot's own (settings.TRAIN_ENV_DEFAULTS) where not given"""
    switch_env_kwargs: str = "auto"
    """JSON object of reward constants (ranger_env.REWARD_ARGS) and max_episode_seconds that change at
    --reward-switch-steps, in plain training too (so that a run without the curriculum is paid as one with
    it); "auto": the robot's own (settings.SWITCH_DEFAULTS: two legs are then paid for jumps in place only)"""
    reward_switch_steps: int | None = None
    """the step from which --switch-env-kwargs hold; default: the robot's own point in stage 2
    (settings.REWARD_SWITCH_AT). --resume may move it, or change --switch-env-kwargs, while it is ahead"""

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
    one_world: bool = False
    """step each env group as robots of one PyBullet world (one stepSimulation per substep for the group); the
    same numbers bit for bit; off: no faster than one world per env on a 2-core EPYC (benchmark.py --only ceiling)"""

    # --- PPO (eq. (1)) hyperparameters
    num_steps: int = 256
    """steps per env per rollout (batch = num_envs x num_steps)"""
    learning_rate: float = 3e-4
    """Adam learning rate at the start"""
    anneal_lr: bool = True
    """anneal the learning rate linearly over the run, from --learning-rate to --anneal-lr-to times it"""
    anneal_lr_to: float | None = None
    """the fraction of --learning-rate the anneal ends at (0: at 0; 1: no anneal); default: the robot's own
    (settings.ANNEAL_LR_TO)"""
    gamma: float | None = None
    """discount factor; default: the robot's own (settings.GAMMA: 0.999 for one leg, 0.995 for two)"""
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
    """the untrained actor's mean action: "zero" (joint targets at mid-range, torque share 0.5), "standing"
    (the standing pose's targets, share 0.5) or "auto": the robot's own (settings.resolved_init_action)"""
    norm_reward: bool = True
    """scale rewards by a running std of the discounted return (kept in the checkpoint)"""
    exploration: str = "auto"
    """the policy's Gaussian noise: "independent" per action value, or (two legs) "mirror": along directions in
    which both legs act alike (as mirror images) and in which they differ (see mirror_basis). "auto": mirror
    for two legs, independent for one"""
    symmetric_policy: str = "auto"
    """"on" (two legs): actor and critic are their own mirror images (each the average of the network on the
    state and, mirrored back, on the mirrored state). "off": one network as it is. "auto": on for two legs"""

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


# ============================================================================ agent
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
    except (KeyError, RuntimeError, TypeError, AttributeError, IndexError, ValueError) as e:
        raise UsageError(f"checkpoint {path} does not fit together (its weights and config disagree, or a key "
                         f"is missing: {type(e).__name__}: {str(e).splitlines()[0][:200]})") from None  # fmt: skip
    legs, spot = cfg["legs"], bool((cfg.get("env_config") or {}).get("observe_spot", False))
    want = (max(s.stop for s in obs_layout(legs, spot).values()), 2 * len(JOINTS.get(legs, ())))
    have = (agent.obs_rms.mean.shape[0], agent.actor_logstd.shape[1])
    if have != want:
        raise UsageError(f"checkpoint {path} does not fit together: its networks take {have[0]} inputs and give "
                         f"{have[1]} actions, but its config says the {legs}-legged robot ({want[0]} and {want[1]})")
    return agent, cfg


def policy_of(agent: Agent):
    """The deterministic policy of the jump test: the mean action of the normalised observation."""

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return agent.mean_action(agent.normalize(torch.as_tensor(obs).reshape(1, -1)))[0].numpy()

    return act


# ============================================================================ training
def checkpoint_state(agent: Agent, optimizer, ret_rms: RunningMeanStd, global_step: int, iteration: int,
                     stage: int, config: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """Everything a resumed run needs, and the config a replay needs."""
    return {"agent": agent.state_dict(), "optimizer": optimizer.state_dict(), "ret_rms": ret_rms.state_dict(),
            "global_step": global_step, "iteration": iteration, "stage": stage, "config": config,
            "torch_rng": torch.get_rng_state()}  # fmt: skip


def jump_test_row(agent: Agent, global_step: int, stage: int, args: Args, env_config: dict[str, Any],
                  make_env) -> dict[str, Any]:  # fmt: skip
    """The paper's 30-second jump test of the policy at T_A: one eval.csv row (without the checkpoint's name)."""
    agent.eval()
    result = jump_test(policy_of(agent), args.legs, args.t_a, args.eval_seconds, env_config, seed=args.seed,
                       make_env=make_env)  # fmt: skip
    agent.train()
    return {"global_step": global_step, "stage": stage, "torque_limit": args.t_a, **result}


def save_and_test(state: dict[str, Any], ckpt_dir: Path, agent: Agent, args: Args, env_config: dict[str, Any],
                  eval_log: CsvLog, writer, make_env) -> None:  # fmt: skip
    """Write the checkpoint, then give it the jump test (one eval.csv row)."""
    name = f"ckpt_{state['global_step']:09d}.pt"
    save_checkpoint(ckpt_dir / name, state)
    row = jump_test_row(agent, state["global_step"], state["stage"], args, env_config, make_env)
    eval_log.write({**row, "checkpoint": name})
    if writer:
        for k, v in row.items():
            if k not in ("global_step", "stage", "torque_limit"):
                writer.add_scalar(f"eval/{k}", v, state["global_step"])
    print(f"checkpoint {name}: jump test at {args.t_a:g} N·m: {describe_jump_test(row)}", flush=True)


def scaled_rewards(raw_rewards: np.ndarray, done: np.ndarray, disc_return: np.ndarray, ret_rms: RunningMeanStd,
                   gamma: float) -> np.ndarray:  # fmt: skip
    """The rewards divided by the running std of the discounted return; ret_rms takes every step's discounted
    returns, as they come, and `disc_return` (each env's, in place) restarts at an episode's end."""
    r = raw_rewards.copy()
    m, v, c = (x.item() for x in (ret_rms.mean, ret_rms.var, ret_rms.count))
    for t in range(len(raw_rewards)):
        disc_return *= gamma
        disc_return += raw_rewards[t]
        m, v, c = combine_moments(m, v, c, disc_return.mean(), disc_return.var(), disc_return.shape[0])
        disc_return[done[t]] = 0.0
        r[t] = raw_rewards[t] / math.sqrt(v + 1e-8)
    ret_rms.mean.fill_(m)
    ret_rms.var.fill_(v)
    ret_rms.count.fill_(c)
    return r


def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, next_value: np.ndarray, next_done: np.ndarray,
        gamma: float, lam: float) -> np.ndarray:  # fmt: skip
    """Generalised advantage estimates; dones[t]: an episode ended just before step t."""
    n = len(rewards)
    advantages = np.zeros(rewards.shape, np.float32)
    lastgaelam = 0.0
    for t in reversed(range(n)):
        nextnonterminal = 1.0 - (next_done if t == n - 1 else dones[t + 1])
        nextvalues = next_value if t == n - 1 else values[t + 1]
        delta = rewards[t] + gamma * nextvalues * nextnonterminal - values[t]
        advantages[t] = lastgaelam = delta + gamma * lam * nextnonterminal * lastgaelam
    return advantages


# The trainer's seconds per phase (benchmark.py prints them). The rollout's are inside "trainer, rollout";
# with num_workers = 0 the trainer steps the envs itself, in "sending steps".
TIMED_PHASES = ("trainer, rollout", "waiting for envs", "sending steps", "policy forward", "buffer copies",
                "values and log-probs", "rewards and GAE", "PPO update", "logs and checkpoints")  # fmt: skip


def train(args: Args, make_env=RangerJumpEnv, timers: dict[str, float] | None = None,
          given_flags: frozenset[str] | None = None) -> Path:  # fmt: skip
    """Run PPO; `make_env` (RangerJumpEnv's signature) lets the tests train on a task whose answer is known.
    `timers`, if given, is filled with the trainer's seconds per phase (TIMED_PHASES) and, under "env
    stepping", each stepping process's busy seconds. `given_flags`: the flags the command line named
    (settings.flags_given), which a resume checks against the run's own."""
    check_args(args)
    args.run_name = args.run_name or args.default_run_name()
    run_dir = Path(args.results_dir) / args.run_name
    if args.resume and not (run_dir / "checkpoints").is_dir():
        print(f"--resume: {run_dir} holds no run to continue (no checkpoints/ folder): starting a new run there",
              flush=True)  # fmt: skip
    lock = lock_run_folder(run_dir)
    run_file = RUNS_DIR / f"{os.getpid()}.run"  # how many runs share the machine (runfolder.cpu_setup)
    try:
        start_ckpt, found = open_run(args, run_dir, given_flags)
        print(cpu_setup(args), flush=True)
        config = resolve_args(args, None if start_ckpt is None else start_ckpt["config"])
        env_config = config["env_config"]
        RUNS_DIR.mkdir(exist_ok=True)
        run_file.write_text(str(run_dir.resolve()))
        if start_ckpt is None:
            config.update(provenance(sys.argv))
        else:  # keep the run's own config; note the resume
            new = provenance(sys.argv)
            config = {**start_ckpt["config"], "resumed": [*start_ckpt["config"].get("resumed", []), {
                "global_step": start_ckpt["global_step"], "command": new["command"],
                "git_commit": new["git_commit"]}]}  # fmt: skip
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        write_json(run_dir / "config.json", config)
        return _train(args, run_dir, config, env_config, start_ckpt, found, make_env, timers)
    finally:
        run_file.unlink(missing_ok=True)
        lock.close()


def _train(args: Args, run_dir: Path, config: dict[str, Any], env_config: dict[str, Any], start_ckpt: dict | None,
           found: list[Path], make_env, timers: dict[str, float] | None) -> Path:  # fmt: skip
    # Reproducibility: same seed and flags, same numbers (on the same machine).
    torch.set_num_threads(1)  # during rollouts the env workers own the other cores
    torch.manual_seed(args.seed)  # the only random numbers of the trainer: sampling and minibatches
    torch.use_deterministic_algorithms(True)

    global_step, first_iteration = 0, 1
    stage, limit = torque_limit_at(0, args)
    # A resumed run reseeds its envs (their mid-episode states are not in the checkpoint), with seeds drawn
    # from (seed, iteration) so that they do not repeat another run's.
    env_seed = args.seed * 1000
    if start_ckpt is not None:
        global_step, first_iteration = start_ckpt["global_step"], start_ckpt["iteration"] + 1
        stage = start_ckpt["stage"]  # the switch happens when the next step is taken
        limit = torque_limit_at(0, args)[1] if stage == 1 else args.t_a
        env_seed = int(np.random.SeedSequence([args.seed, first_iteration]).generate_state(1)[0]) % 2**31
    standing = None  # --init-action standing: the action that holds the standing pose at half torque
    if args.init_action == "standing" and start_ckpt is None:
        probe = make_env(legs=args.legs, torque_limit=limit, **env_config)
        if not hasattr(probe, "action_for"):
            raise UsageError("--init-action standing needs an env with action_for() (RangerJumpEnv)")
        standing = probe.action_for(probe.config["init_pose_deg"], 0.5)
        probe.close()
    envs = VecEnv(args.num_envs, args.env_groups, args.num_workers, args.legs, limit, env_config, env_seed, make_env,
                  args.one_world)
    obs_dim, act_dim = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]

    basis = mirror_basis(act_dim) if args.exploration == "mirror" else None
    basis_t = None if basis is None else basis.T.astype(np.float32)  # the rollout's noise, row-wise
    agent = Agent(obs_dim, act_dim, args.hidden, args.init_log_std, basis, args.symmetric_policy)
    if standing is not None:  # the last layer's weights are ~0.01: its bias is the mean action
        with torch.no_grad():
            agent.actor_mean[-1].bias.copy_(torch.as_tensor(standing))
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5, fused=True)
    ret_rms = RunningMeanStd(())
    if start_ckpt is not None:
        agent.load_state_dict(start_ckpt["agent"])
        optimizer.load_state_dict(start_ckpt["optimizer"])
        optimizer.param_groups[0].update(fused=True, foreach=None)  # a checkpoint of an older version: unfused
        ret_rms.load_state_dict(start_ckpt["ret_rms"])
        torch.set_rng_state(start_ckpt["torch_rng"])

    keep = global_step if start_ckpt is not None else None
    train_log = CsvLog(run_dir / "train.csv", TRAIN_COLUMNS, keep)
    eval_log = CsvLog(run_dir / "eval.csv", EVAL_COLUMNS, keep)
    writer = None
    if args.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir), purge_step=keep)
    ckpt_dir = run_dir / "checkpoints"
    if start_ckpt is not None:
        repair_logs(found, global_step, args.batch_size, train_log, eval_log, lambda ckpt: jump_test_row(
            agent_from_checkpoint(ckpt), ckpt["global_step"], ckpt["stage"], args, env_config, make_env))

    store = Rollout(args.num_steps, args.num_envs, obs_dim, act_dim)
    n, E = args.num_steps, args.num_envs
    obs_buf, raw_obs_buf, actions = store.obs, store.raw_obs, store.actions
    dones = torch.zeros((n, E))  # dones[t]: an episode ended just before step t
    timers = {} if timers is None else timers
    for phase in TIMED_PHASES:
        timers.setdefault(phase, 0.0)
    clock = time.perf_counter
    switch = json.loads(args.switch_env_kwargs)

    what = f"curriculum {args.t_e:g} -> {args.t_a:g} N·m at {args.curriculum_steps:,} steps" if args.curriculum \
        else f"plain training at {args.t_a:g} N·m"  # fmt: skip
    resumed = f", resumed at step {global_step:,}" if start_ckpt else ""
    print(f"run {run_dir}: {args.legs} leg(s), {what}, {args.total_timesteps:,} steps, {args.num_envs} envs in "
          f"{args.num_workers + 1} process(es){resumed}", flush=True)  # fmt: skip
    stop = StopFlag()
    envs.reset()
    next_done = torch.zeros(args.num_envs)
    # running discounted return of each env's episode, for the reward scale; a resumed run starts new
    # episodes (its envs are reseeded), so their returns start at 0 as well
    disc_return = np.zeros(args.num_envs)
    if start_ckpt is None:
        save_and_test(checkpoint_state(agent, optimizer, ret_rms, 0, 0, stage, config), ckpt_dir, agent, args,
                      env_config, eval_log, writer, make_env)  # fmt: skip
    start_time, start_step = time.time(), global_step
    next_save = (global_step // args.save_every + 1) * args.save_every
    tty = sys.stdout.isatty()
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
                changes = ", ".join(f"{k} {env_config.get(k)} -> {v}" for k, v in switch.items())
                print(("\n" if tty else "") + f"reward from step {args.reward_switch_steps:,}: {changes}", flush=True)
            for t, (new_stage, new_limit) in enumerate(stage_at):
                if new_stage != stage:
                    print(("\n" if tty else "") + f"stage {new_stage} from step {global_step + t * E:,}: torque "
                          f"limit {limit:g} -> {new_limit:g} N·m", flush=True)  # fmt: skip
                    stage, limit = new_stage, new_limit
            global_step += n * E
            t0 = clock()
            episodes = collect_rollout(envs, store, actor, noise, step_limit, step_switched, switch, timers)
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
            # the rewards PPO learns from: scaled by the running std of the discounted return, and at a
            # time-limit truncation, which is not a terminal state, bootstrapped with the final observation's value
            t0 = clock()
            truncated = store.truncated
            done = store.terminated | truncated
            r = scaled_rewards(store.raw_rewards, done, disc_return, ret_rms, args.gamma) if args.norm_reward \
                else store.raw_rewards.copy()  # fmt: skip
            with torch.no_grad():
                if truncated.any():
                    v_final = agent.get_value(agent.normalize(torch.from_numpy(store.final_obs[truncated]))).flatten()
                    r[truncated] += args.gamma * v_final.numpy()
                next_value = agent.get_value(agent.normalize(torch.from_numpy(envs.buf.obs.copy()))).flatten().numpy()
            dones[0] = next_done
            dones[1:] = torch.from_numpy(done[:-1].astype(np.float32))
            next_done = torch.from_numpy(done[-1].astype(np.float32))
            advantages = torch.from_numpy(gae(r.astype(np.float32), values.numpy(), dones.numpy(), next_value,
                                              next_done.numpy(), args.gamma, args.gae_lambda))  # fmt: skip
            returns = advantages + values
            timers["rewards and GAE"] += clock() - t0

            update_start = time.time()
            torch.set_num_threads(args.update_threads)  # the workers are idle until the next rollout
            t0 = clock()
            b_obs, b_actions = obs_buf.reshape(-1, obs_dim), actions.reshape(-1, act_dim)
            b_logprobs, b_values = logprobs.reshape(-1), values.reshape(-1)
            b_advantages, b_returns = advantages.reshape(-1), returns.reshape(-1)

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
                        v_loss = torch.max((newvalue - b_returns[mb]) ** 2, (v_clipped - b_returns[mb]) ** 2)
                        v_loss = 0.5 * v_loss.mean()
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

            # logs: train.csv, TensorBoard, a progress line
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
                "jump_height_mean": float(store.heights.mean()), "jump_height_max": float(store.heights.max()),
                **{k: mean_or_none([e[k] for e in episodes]) for k in EpisodeStats.TERMS},
                "learning_rate": optimizer.param_groups[0]["lr"], "value_loss": v_loss.item(),
                "policy_loss": pg_loss.item(), "entropy": entropy_loss.item(), "approx_kl": approx_kl.item(),
                "clip_frac": float(np.mean(clipfracs)), "explained_variance": float(explained_var),
                "rollout_sps": round(args.batch_size / (rollout_end - rollout_start), 1),
                "update_seconds": round(update_seconds, 3),
            }  # fmt: skip
            train_log.write(row)
            if writer:
                losses = ("value_loss", "policy_loss", "entropy", "approx_kl", "clip_frac", "explained_variance")
                for k, v in row.items():
                    if v is not None and k not in ("global_step", "iteration"):
                        writer.add_scalar(f"{'losses' if k in losses else 'charts'}/{k}", v, global_step)
            eta = (min(args.total_timesteps, args.num_iterations * args.batch_size) - global_step) / max(sps, 1e-9)
            ret = row["episodic_return"]
            line = (f"iter {iteration}/{args.num_iterations} | step {global_step:,} | stage {stage} at {limit:g} N·m | "
                    f"{sps:,.0f} SPS | ETA {fmt_eta(eta)} | jump height max {row['jump_height_max']:.3f} m | "
                    f"return {'-' if ret is None else f'{ret:.2f}'}")  # fmt: skip
            print(("\r" + line + "   ") if tty else line, end="" if tty else "\n", flush=True)

            # a checkpoint and its jump test every --save-every steps, at the end, and when asked to stop
            if global_step >= next_save or iteration == args.num_iterations or stop.raised:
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
        stop.restore()
        envs.close()
        train_log.close()
        eval_log.close()
        if writer:
            writer.close()
    return run_dir


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    moved = {"--jump-test": "jump-test CKPT", "--robustness": "robustness CKPT"}
    for flag, command in moved.items():
        if any(a == flag or a.startswith(flag + "=") for a in argv):
            print(f"error: {flag} moved to evaluate.py: python evaluate.py {command} (see python evaluate.py --help)",
                  file=sys.stderr)  # fmt: skip
            return 2
    args = tyro.cli(Args, args=argv, description=__doc__)
    try:
        train(args, given_flags=flags_given(argv, Args))
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
