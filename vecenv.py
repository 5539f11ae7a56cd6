"""Vectorised environments for the trainer: `VecEnv` steps num_envs RangerJumpEnvs in fixed groups, in
worker processes (or in the trainer itself), with double-buffered sampling through shared memory.

Nothing here changes a number: a group's results depend only on its own envs and actions, whichever
process steps it and whenever it comes back.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection
import os
import pickle
import signal
import time
from typing import Any, NamedTuple

import numpy as np

from ranger_env import REWARD_TERMS, RangerJumpEnv, World, step_robots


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
    """Some envs stepped together, with auto-reset, reading actions from and writing results to rows `rows`
    of the step buffers; runs in a worker process or in the trainer. With `one_world` (--one-world) the
    RangerJumpEnvs are robots of one PyBullet world, stepped by `ranger_env.step_robots` with one
    stepSimulation per substep for all, bit for bit as alone; otherwise (the default, as fast on our machines)
    and for other envs (the tests' stand-ins) each env has its own world and they step one after another."""

    def __init__(self, make_env, legs: int, torque_limit: float, env_kwargs: dict[str, Any], seeds: list[int],
                 buffers: StepBuffers, rows: slice, one_world: bool = False) -> None:  # fmt: skip
        self.world = None
        if one_world and isinstance(make_env, type) and issubclass(make_env, RangerJumpEnv):
            self.world = World.for_settings(env_kwargs)
            self.envs = [make_env(legs=legs, torque_limit=torque_limit, world=self.world, **env_kwargs) for _ in seeds]
        else:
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
        actions = b.actions[self.rows]
        if self.world is not None:
            results = step_robots(self.envs, actions)
        else:
            results = [env.step(a) for env, a in zip(self.envs, actions)]
        for i, env, (o, r, te, tr, info) in zip(range(self.rows.start, self.rows.stop), self.envs, results):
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
        if self.world is not None:
            self.world.close()


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR2)
STEP = b"s"  # "step group g" is STEP + bytes([g]); the answer: bytes([g]) + the pickled episodes, if any ended


def _worker(conn, make_env, legs: int, torque_limit: float, env_kwargs: dict[str, Any],
            groups: dict[int, tuple[list[int], slice]], buffers: StepBuffers, parent: int,
            one_world: bool = False) -> None:  # fmt: skip
    # Ctrl-C, and SIGTERM or SIGUSR2 sent to the whole process group (timeout, Slurm, kill -TERM -PGID),
    # are the trainer's to handle: it finishes the iteration with our help, checkpoints, and then closes us.
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    mine = {g: EnvGroup(make_env, legs, torque_limit, env_kwargs, seeds, buffers, rows, one_world)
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
                 seed: int, make_env=RangerJumpEnv, one_world: bool = False) -> None:  # fmt: skip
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
        self.group_limit = [torque_limit] * num_groups  # the torque limit each group's envs have now
        self.group_switched = [False] * num_groups  # whether they have had set_reward_args yet
        self.conns, self.procs, self.owner = [], [], {}
        self.in_flight: dict[Any, int] = {}  # steps sent to a worker and not yet answered
        if num_workers == 0:
            self.local = {g: EnvGroup(make_env, legs, torque_limit, env_kwargs, seeds[g], self.buf, self.rows[g],
                                      one_world) for g in range(num_groups)}  # fmt: skip
        for w in range(num_workers):  # worker w steps groups w, w + num_workers, ...
            groups = {g: (seeds[g], self.rows[g]) for g in range(w, num_groups, num_workers)}
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, make_env, legs, torque_limit, env_kwargs, groups, self.buf,
                                                     os.getpid(), one_world), daemon=True)  # fmt: skip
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

    def _queue(self, cmd: str, value: Any, groups) -> None:
        """Send `cmd` (an EnvGroup method) with `value` to the groups, queued behind their steps in flight."""
        for conn in self.conns:
            mine = [g for g in groups if self.owner[g] is conn]
            if mine:
                conn.send((cmd, (value, mine)))
        for g in groups:
            if g in self.local:
                getattr(self.local[g], cmd)(value)

    def set_torque_limit(self, t: float, groups: list[int] | None = None) -> None:
        """From its next step on, every env of the groups (default: all) has limit t."""
        groups = range(self.num_groups) if groups is None else groups
        self._queue("set_torque_limit", t, groups)
        for g in groups:
            self.group_limit[g] = t

    def set_reward_args(self, changes: dict[str, Any], groups: list[int]) -> None:
        """From its next step on, every env of the groups has these reward constants."""
        self._queue("set_reward_args", changes, groups)
        for g in groups:
            self.group_switched[g] = True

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


class Rollout:
    """One rollout's storage, steps x envs: what the policy saw and did (numpy, with torch views of the same
    memory: obs, raw_obs, actions) and what the envs answered (turned into training rewards afterwards)."""

    def __init__(self, num_steps: int, num_envs: int, obs_dim: int, act_dim: int) -> None:
        import torch

        n, E = num_steps, num_envs
        self.obs_np, self.raw_obs_np = np.zeros((n, E, obs_dim), np.float32), np.zeros((n, E, obs_dim), np.float32)
        self.actions_np = np.zeros((n, E, act_dim), np.float32)
        self.obs, self.raw_obs = torch.from_numpy(self.obs_np), torch.from_numpy(self.raw_obs_np)
        self.actions = torch.from_numpy(self.actions_np)
        self.raw_rewards, self.heights = np.zeros((n, E)), np.zeros((n, E))
        self.terminated, self.truncated = np.zeros((n, E), bool), np.zeros((n, E), bool)
        self.final_obs = np.zeros((n, E, obs_dim), np.float32)  # the last observation of an episode cut by time


def collect_rollout(envs: VecEnv, store: Rollout, act, noise: np.ndarray, step_limit: list[float],
                    step_switched: list[bool], switch: dict[str, Any], timers: dict[str, float]) -> list[dict]:
    """Step every env num_steps times, double-buffered: each group's next step is computed (`act(raw_obs) ->
    (normalised obs, mean action)`, plus `noise[t]`) and sent off as soon as its last one comes back, whichever
    group that is, so that no worker waits for another. The order of arrival changes no number: a group's
    actions depend only on its own observations and on the noise drawn for every (step, env). At step t every
    group has the torque limit step_limit[t] (the curriculum) and, once step_switched[t], the reward changes
    `switch`. Returns the summaries of the episodes that ended, in (step, group) order."""
    b, clock, n = envs.buf, time.perf_counter, len(step_limit)

    def send(t: int, g: int) -> None:
        t0 = clock()
        rows = envs.rows[g]
        store.raw_obs_np[t, rows] = b.obs[rows]
        t1 = clock()
        store.obs_np[t, rows], mean_action = act(store.raw_obs_np[t, rows])
        store.actions_np[t, rows] = mean_action + noise[t, rows]
        t2 = clock()
        b.actions[rows] = store.actions_np[t, rows]
        if envs.group_limit[g] != step_limit[t]:  # the curriculum switch, from exactly this step on
            envs.set_torque_limit(step_limit[t], [g])
        if step_switched[t] and not envs.group_switched[g]:  # --switch-env-kwargs: the same step
            envs.set_reward_args(switch, [g])
        t3 = clock()
        envs.step_async(g)
        timers["sending steps"] += clock() - t3
        timers["policy forward"] += t2 - t1
        timers["buffer copies"] += (t1 - t0) + (t3 - t2)

    ended = []  # (step, group, episode summaries)
    next_step = [1] * envs.num_groups
    for g in range(envs.num_groups):
        send(0, g)
    running = envs.num_groups
    while running:
        t1 = clock()
        g, episodes = envs.wait_any()
        t2 = clock()
        t, rows = next_step[g] - 1, envs.rows[g]  # copy the group's results out of the shared buffers
        store.raw_rewards[t, rows], store.heights[t, rows] = b.reward[rows], b.jump_height[rows]
        store.terminated[t, rows], store.truncated[t, rows] = b.terminated[rows], b.truncated[rows]
        if store.truncated[t, rows].any():
            store.final_obs[t, rows] = b.final_obs[rows]
        timers["waiting for envs"] += t2 - t1
        timers["buffer copies"] += clock() - t2
        if episodes:
            ended.append((t, g, episodes))
        if next_step[g] < n:
            send(next_step[g], g)
            next_step[g] += 1
        else:
            running -= 1
    return [e for _, _, eps in sorted(ended, key=lambda x: x[:2]) for e in eps]
