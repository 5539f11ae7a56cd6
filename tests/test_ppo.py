"""ppo_jump.py end to end: files, curriculum switch, resume, determinism, bad input, and PPO itself."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import jumptest  # noqa: E402
import ppo_jump  # noqa: E402
import ranger_env  # noqa: E402
import runfolder  # noqa: E402
import settings  # noqa: E402
import vecenv  # noqa: E402
from ranger_env import RangerJumpEnv, mirror_maps  # noqa: E402
from settings import UsageError  # noqa: E402

TINY = dict(num_envs=4, num_steps=128, num_minibatches=2, update_epochs=2, eval_seconds=0.3, tensorboard=False)


def tiny_args(tmp_path: Path, **kw) -> ppo_jump.Args:
    # one update thread: the float summation order, and so the numbers, must not depend on the load
    return ppo_jump.Args(**{"results_dir": str(tmp_path), "num_workers": 0, "update_threads": 1, **TINY, **kw})


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run_cli(*flags: str, timeout: float = 120, script: str = "ppo_jump.py") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / script), *flags], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


def run_evaluate(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """python evaluate.py COMMAND ...: the jump tests of a checkpoint (ppo_jump.py only trains)."""
    return run_cli(*args, timeout=timeout, script="evaluate.py")


# ---------------------------------------------------------------- what a run writes
@pytest.mark.parametrize("legs, t_e", [(1, None), (1, 100.0), (2, 100.0)], ids=["plain", "curriculum", "two_legs"])
def test_tiny_run_writes_every_file(tmp_path, legs, t_e):
    args = tiny_args(tmp_path, legs=legs, t_a=50.0, t_e=t_e, curriculum_steps=1024, total_timesteps=2048,
                     save_every=1024, tensorboard=True)  # fmt: skip
    run_dir = ppo_jump.train(args)
    assert run_dir.name == (f"{legs}leg_te100_ta50_s1" if t_e else f"{legs}leg_ta50_s1")
    config = json.loads((run_dir / "config.json").read_text())
    assert config["legs"] == legs and config["t_a"] == 50.0 and config["curriculum"] == (t_e is not None)
    assert config["git_commit"] and config["versions"]["torch"].startswith("2.13")
    assert config["machine"]["cpus"] == os.cpu_count()  # where the numbers come from: the CPU and its BLAS
    assert {"cpu", "torch_threads", "numpy_blas"} <= set(config["machine"])
    train = rows(run_dir / "train.csv")
    assert list(train[0]) == runfolder.TRAIN_COLUMNS
    assert [int(r["global_step"]) for r in train] == [512, 1024, 1536, 2048]
    evals = rows(run_dir / "eval.csv")
    assert list(evals[0]) == runfolder.EVAL_COLUMNS
    assert [int(r["global_step"]) for r in evals] == [0, 1024, 2048]
    assert all(float(r["torque_limit"]) == 50.0 for r in evals)  # every jump test at T_A
    ckpts = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert ckpts == ["ckpt_000000000.pt", "ckpt_000001024.pt", "ckpt_000002048.pt"]
    assert list(run_dir.glob("events.out.tfevents.*"))
    for r in train:
        for col in ("value_loss", "policy_loss", "approx_kl", "sps", "jump_height_max"):
            assert np.isfinite(float(r[col])), col


@pytest.mark.parametrize("legs", [1, 2])
def test_standing_init_action_holds_the_standing_pose(tmp_path, legs):
    args = tiny_args(tmp_path, legs=legs, t_a=50.0, total_timesteps=512, save_every=512, init_action="standing")
    run_dir = ppo_jump.train(args)
    act, _ = ppo_jump.load_policy(run_dir / "checkpoints" / "ckpt_000000000.pt")
    observe_spot = json.loads((run_dir / "config.json").read_text())["env_config"]["observe_spot"]
    env = RangerJumpEnv(legs=legs, torque_limit=50.0, observe_spot=observe_spot)  # as it was trained
    obs, _ = env.reset(seed=0)
    standing = env.action_for(env.config["init_pose_deg"], 0.5)
    for _ in range(100):  # 2 s: the untrained policy's mean action stays near the standing pose's
        a = act(obs)
        assert np.abs(a - standing).max() < 0.1
        obs, _, terminated, _, _ = env.step(a)
        assert not terminated
    env.close()
    zero_dir = ppo_jump.train(tiny_args(tmp_path, legs=legs, t_a=50.0, total_timesteps=512, run_name="zero",
                                        init_action="zero"))  # fmt: skip
    zero = ppo_jump.load_policy(zero_dir / "checkpoints" / "ckpt_000000000.pt")[0]
    assert np.abs(zero(obs)).max() < 0.1  # every joint at mid-range
    # the default, "auto": standing for both robots, recorded as such
    auto_dir = ppo_jump.train(tiny_args(tmp_path, legs=legs, t_a=50.0, total_timesteps=512, run_name="auto"))
    assert json.loads((auto_dir / "config.json").read_text())["init_action"] == "standing"
    auto = ppo_jump.load_policy(auto_dir / "checkpoints" / "ckpt_000000000.pt")[0]
    assert np.abs(auto(obs) - standing).max() < 0.1


class RecordingEnv(RangerJumpEnv):
    """Records the value of its attribute `watch` at every step it takes, one list per env, in the
    subclass's `log` (in-process runs only)."""

    watch = ""
    log: list[list[float]] = []

    def __init__(self, **kw):
        super().__init__(**kw)
        self.seen = []
        type(self).log.append(self.seen)

    def _begin_step(self, action):  # every step, alone or stepped with its group's robots
        self.seen.append(getattr(self, self.watch))
        return super()._begin_step(action)


class LimitRecordingEnv(RecordingEnv):
    watch = "torque_limit"


def test_curriculum_switch_at_the_right_step_for_every_env(tmp_path, monkeypatch):
    monkeypatch.setattr(LimitRecordingEnv, "log", [])
    args = tiny_args(tmp_path, t_e=120.0, t_a=40.0, curriculum_steps=1000, total_timesteps=2048, save_every=10**6,
                     env_groups=2)  # fmt: skip
    run_dir = ppo_jump.train(args, make_env=LimitRecordingEnv)
    trained = [limits for limits in LimitRecordingEnv.log if len(limits) == 512]  # the 4 training envs
    assert len(trained) == 4
    for limits in trained:  # 1000 steps = 250 steps of each of the 4 envs, then every env at T_A
        assert limits == [120.0] * 250 + [40.0] * 262
    train = rows(run_dir / "train.csv")
    assert [(r["stage"], float(r["torque_limit"])) for r in train] == [("1", 120.0), ("2", 40.0), ("2", 40.0),
                                                                      ("2", 40.0)]  # fmt: skip


class RewardRecordingEnv(RecordingEnv):
    watch = "v_max"


@pytest.mark.parametrize("t_e", [None, 120.0], ids=["plain", "curriculum"])
def test_switch_env_kwargs_change_the_reward_at_the_switch_step(tmp_path, monkeypatch, t_e):
    monkeypatch.setattr(RewardRecordingEnv, "log", [])
    args = tiny_args(tmp_path, t_e=t_e, t_a=40.0, curriculum_steps=1000, total_timesteps=2048, save_every=10**6,
                     env_groups=2, switch_env_kwargs='{"v_max": 0.25}', reward_switch_steps=1000)  # fmt: skip
    run_dir = ppo_jump.train(args, make_env=RewardRecordingEnv)
    trained = [v for v in RewardRecordingEnv.log if len(v) == 512]
    assert len(trained) == 4
    for v_maxes in trained:  # in plain training as with the curriculum: the same step for every env
        assert v_maxes == [1.0] * 250 + [0.25] * 262
    config = json.loads((run_dir / "config.json").read_text())
    assert config["switch_env_kwargs"] == {"v_max": 0.25} and config["env_config"]["v_max"] == 1.0


class EpisodeLengthRecordingEnv(RecordingEnv):
    watch = "max_steps"


def test_the_switch_may_lengthen_the_training_episodes(tmp_path, monkeypatch):
    monkeypatch.setattr(EpisodeLengthRecordingEnv, "log", [])
    args = tiny_args(tmp_path, t_a=40.0, total_timesteps=2048, save_every=10**6, env_groups=2,
                     switch_env_kwargs='{"max_episode_seconds": 30}', reward_switch_steps=1000)  # fmt: skip
    ppo_jump.train(args, make_env=EpisodeLengthRecordingEnv)
    trained = [v for v in EpisodeLengthRecordingEnv.log if len(v) == 512]
    assert len(trained) == 4 and all(v == [500] * 250 + [1500] * 262 for v in trained)  # 10 s, then 30 s at 50 Hz


def test_reward_switch_defaults_into_stage_2_per_robot_and_moves_only_before_it_happens(tmp_path):
    assert settings.resolved_reward_switch_steps(ppo_jump.Args(curriculum_steps=3_000_000,
                                                               total_timesteps=10_000_000)) == 6_500_000  # halfway
    assert settings.resolved_reward_switch_steps(ppo_jump.Args(legs=2, curriculum_steps=3_000_000,
                                                               total_timesteps=10_000_000)) == 4_000_000  # a 7th
    assert settings.resolved_reward_switch_steps(ppo_jump.Args()) == 20_000_000  # the paper's 10M + 20M
    # --curriculum-steps defaults to a third of the run, plain runs placing their switch as the curriculum's
    assert settings.resolved_curriculum_steps(ppo_jump.Args(total_timesteps=6_000_000)) == 2_000_000
    assert settings.resolved_reward_switch_steps(ppo_jump.Args(total_timesteps=9_000_000)) == 6_000_000
    assert settings.resolved_reward_switch_steps(ppo_jump.Args(legs=2, total_timesteps=9_000_000)) == 3_857_142
    args = dict(legs=2, t_e=100.0, curriculum_steps=512, total_timesteps=1024, save_every=512)
    run_dir = ppo_jump.train(tiny_args(tmp_path, **args))
    assert json.loads((run_dir / "config.json").read_text())["reward_switch_steps"] == 512 + 512 // 7
    (run_dir / "checkpoints" / "ckpt_000001024.pt").unlink()  # back to the checkpoint at 512: the switch is ahead
    ppo_jump.train(tiny_args(tmp_path, **args, resume=True, reward_switch_steps=900))
    config = json.loads((run_dir / "config.json").read_text())
    assert config["reward_switch_steps"] == 900 and config["rescheduled"] == [{"at_step": 512, "from": 585, "to": 900}]
    with pytest.raises(UsageError, match="--reward-switch-steps is 600 but the run was made with 900"):
        ppo_jump.train(tiny_args(tmp_path, **{**args, "total_timesteps": 2048}, resume=True, reward_switch_steps=600))


def test_two_legged_defaults_are_resolved_and_recorded(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=512, save_every=512))
    config = json.loads((run_dir / "config.json").read_text())
    assert config["exploration"] == "mirror" and config["switch_env_kwargs"] == settings.SWITCH_DEFAULTS[2]
    assert config["env_config"]["p_fall"] == 1000.0 and config["env_config"]["h_stimulus"] == -0.10
    assert config["ppo"]["anneal_lr_to"] == settings.ANNEAL_LR_TO[2] > 0
    assert config["env_kwargs"] == settings.TRAIN_ENV_DEFAULTS[2] and config["env_config"]["randomize_dynamics"] == 0.15
    assert config["env_config"]["heading_frame"] is True and config["env_config"]["theta_d_clip"] == 25.0
    assert config["env_config"]["observe_spot"] is True
    assert config["symmetric_policy"] is True
    one = ppo_jump.train(tiny_args(tmp_path, legs=1, total_timesteps=512, save_every=512))
    config = json.loads((one / "config.json").read_text())
    assert config["exploration"] == "independent" and config["switch_env_kwargs"] == {}
    assert config["env_config"]["p_fall"] == 300.0 and config["ppo"]["anneal_lr_to"] == settings.ANNEAL_LR_TO[1]
    assert config["ppo"]["gamma"] == settings.GAMMA[1] == 0.999 and config["init_action"] == "standing"
    assert config["env_kwargs"] == settings.TRAIN_ENV_DEFAULTS[1] and config["env_config"]["randomize_dynamics"] == 0.0
    assert config["env_config"]["observe_spot"] is True and config["env_config"]["spot_radius"] == 0.25
    assert config["env_config"]["heading_frame"] is False and config["symmetric_policy"] is False
    # what is given wins over the robot's default, and the rest of the defaults stay
    given = ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=512, save_every=512, run_name="given",
                                     env_kwargs='{"randomize_dynamics": 0.05, "k_h": 40}', anneal_lr_to=1.0))
    config = json.loads((given / "config.json").read_text())
    assert config["env_kwargs"] == {**settings.TRAIN_ENV_DEFAULTS[2], "randomize_dynamics": 0.05, "k_h": 40}
    assert config["ppo"]["anneal_lr_to"] == 1.0
    # the same command resumes: --env-kwargs is the one given, before the robot's defaults were added to it
    some = dict(legs=2, total_timesteps=512, save_every=512, run_name="some", env_kwargs='{"k_h": 40}')
    ppo_jump.train(tiny_args(tmp_path, **some))
    ppo_jump.train(tiny_args(tmp_path, **{**some, "total_timesteps": 1024}, resume=True))
    config = json.loads((tmp_path / "some" / "config.json").read_text())
    assert config["env_kwargs"] == {**settings.TRAIN_ENV_DEFAULTS[2], "k_h": 40} and len(config["resumed"]) == 1
    with pytest.raises(UsageError, match=re.escape("--env-kwargs is {'k_h': 50} but the run was made with")):
        ppo_jump.train(tiny_args(tmp_path, **{**some, "total_timesteps": 1024, "env_kwargs": '{"k_h": 50}'},
                                 resume=True))  # fmt: skip


def test_a_run_saved_before_a_learning_setting_existed_is_refused_naming_its_commit(tmp_path):
    """A run made before --exploration existed does not go on under today's default for it: its resume is
    refused in one line that names the commit to continue it with."""
    run_dir = ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=512, save_every=512))
    ckpt_path = run_dir / "checkpoints" / "ckpt_000000512.pt"
    ckpt = torch.load(ckpt_path, weights_only=True)
    commit = ckpt["config"]["git_commit"]
    del ckpt["config"]["exploration"]
    torch.save(ckpt, ckpt_path)
    refusal = ("--resume: the run predates --exploration; continue it with the code that made it "
               f"(git checkout {commit})")
    with pytest.raises(UsageError, match=re.escape(refusal)):
        settings.resume_settings(tiny_args(tmp_path, legs=2, total_timesteps=1024, resume=True), dict(ckpt["config"]))
    with pytest.raises(UsageError, match=re.escape(refusal)):
        ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=1024, save_every=512, resume=True))
    assert "resumed" not in json.loads((run_dir / "config.json").read_text())
    r = run_cli("--legs", "2", "--results-dir", str(tmp_path), "--resume")
    assert r.returncode == 2 and r.stderr.strip() == f"error: {refusal}", r.stderr


def test_a_run_saved_before_an_env_setting_existed_resumes_in_its_own_env(tmp_path):
    """A run whose env config predates an env setting (soft_gates) and the two-legged TRAIN_ENV_DEFAULTS goes
    on in the env it was made in, the newer setting at its default, not with today's two-legged defaults."""
    run_dir = ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=512, save_every=512,
                                       exploration="independent", switch_env_kwargs="{}",
                                       env_kwargs='{"observe_spot": false}'))  # fmt: skip
    ckpt_path = run_dir / "checkpoints" / "ckpt_000000512.pt"
    ckpt = torch.load(ckpt_path, weights_only=True)
    ckpt["config"]["env_kwargs"] = {}  # before the two-legged TRAIN_ENV_DEFAULTS existed
    ckpt["config"]["env_config"].update(randomize_dynamics=0.0, heading_frame=False, theta_d_clip=None)
    del ckpt["config"]["env_config"]["soft_gates"]  # an env setting added since
    torch.save(ckpt, ckpt_path)
    args = tiny_args(tmp_path, legs=2, total_timesteps=1024, save_every=512, resume=True)
    settings.resume_settings(args, dict(ckpt["config"]))
    assert (args.exploration, args.switch_env_kwargs, args.env_kwargs) == ("independent", "{}", "{}")
    made = []

    def recording_env(**kw):
        made.append(kw)
        return RangerJumpEnv(**kw)

    ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=1024, save_every=512, resume=True),
                   make_env=recording_env)  # fmt: skip
    assert made and all(kw["randomize_dynamics"] == 0.0 and kw["heading_frame"] is False and kw["theta_d_clip"] is None
                        and kw.get("soft_gates", False) is False for kw in made)  # fmt: skip
    config = json.loads((run_dir / "config.json").read_text())
    assert config["exploration"] == "independent" and len(config["resumed"]) == 1
    assert config["env_kwargs"] == {} and config["env_config"]["randomize_dynamics"] == 0.0
    with pytest.raises(UsageError, match="--exploration is mirror but the run was made with independent"):
        ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=2048, resume=True, exploration="mirror"))


def test_vec_env_workers_switch_every_env():
    envs = vecenv.VecEnv(6, 3, 2, 1, 100.0, {}, seed=0)
    try:
        obs = envs.reset()
        assert obs.shape == (6, 75)
        envs.set_torque_limit(33.0)
        out = envs.step(np.zeros((6, 6), np.float32))
        assert out.obs.shape == (6, 75) and out.reward.shape == (6,) and np.isfinite(out.reward).all()
        assert envs.torque_limits() == [33.0] * 6
        envs.set_torque_limit(20.0, [1])  # group 1 only: envs 2 and 3
        assert envs.torque_limits() == [33.0, 33.0, 20.0, 20.0, 33.0, 33.0]
        assert len(envs.busy_seconds()) == 2
    finally:
        envs.close()


def test_the_rollout_actor_is_the_torch_actor():
    torch.manual_seed(0)
    agent = ppo_jump.Agent(75, 6)
    agent.obs_rms.update(torch.randn(50, 75) * 3 + 1)
    obs = (torch.randn(5, 75) * 4).numpy()
    z, mean = agent.rollout_actor()(obs)
    with torch.no_grad():
        z_torch = agent.normalize(torch.from_numpy(obs))
        mean_torch = agent.actor_mean(z_torch)
    assert np.array_equal(z, z_torch.numpy())  # the same float64 arithmetic
    np.testing.assert_allclose(mean, mean_torch.numpy(), rtol=0, atol=1e-6)


def test_mirror_exploration_is_a_correlated_gaussian(tmp_path):
    basis = ppo_jump.mirror_basis(16)
    np.testing.assert_allclose(basis.T @ basis, np.eye(16), atol=1e-12)  # orthonormal
    env = RangerJumpEnv(legs=2, torque_limit=50.0)
    # "alike": a left-leg change comes with its mirror image on the right (HAA: the opposite angle)
    for col in range(8):
        a = np.clip(0.3 * basis[:, col] * np.sqrt(2), -1, 1)
        q = np.array(env._map_action(a)[0])
        q0 = np.array(env._map_action(np.zeros(16))[0])
        np.testing.assert_allclose((q - q0)[[0, 4]] @ [1, 1], 0.0, atol=1e-9)  # HAA moves opposite
        np.testing.assert_allclose((q - q0)[1:4], (q - q0)[5:8], atol=1e-9)  # HFE, KFE, APD alike
    env.close()
    agent = ppo_jump.Agent(136, 16, 32, -0.5, basis)
    assert agent.actor_logstd[0, :8].tolist() == [-0.5] * 8 and agent.actor_logstd[0, 8:].tolist() == [-1.5] * 8
    x = torch.randn(6, 136)
    torch.manual_seed(0)
    with torch.no_grad():
        action, logprob, entropy, _ = agent.get_action_and_value(x)
        again = agent.get_action_and_value(x, action)[1]
        mean = agent.actor_mean(x)
    np.testing.assert_allclose(again, logprob, rtol=1e-5)
    std = agent.actor_logstd.detach().exp()[0].double()
    b = torch.as_tensor(basis)
    cov = b @ torch.diag(std**2) @ b.T
    dist = torch.distributions.MultivariateNormal(mean.double(), covariance_matrix=cov)
    np.testing.assert_allclose(dist.log_prob(action.double()), logprob.double(), rtol=1e-5)
    np.testing.assert_allclose(dist.entropy(), entropy.double(), rtol=1e-5)
    run_dir = ppo_jump.train(tiny_args(tmp_path, legs=2, t_a=50.0, total_timesteps=1024, save_every=512,
                                       exploration="mirror"))  # fmt: skip
    ckpt = runfolder.load_checkpoint(sorted((run_dir / "checkpoints").glob("*.pt"))[-1])
    assert ckpt["config"]["exploration"] == "mirror"
    assert ppo_jump.agent_from_checkpoint(ckpt).noise_basis is not None
    first = rows(run_dir / "train.csv")[0]
    assert float(first["entropy"]) == pytest.approx(16 * (0.5 + ppo_jump.LOG_SQRT_2PI) + 8 * -0.5 + 8 * -1.5, abs=0.2)


def test_a_symmetric_policy_acts_on_the_mirrored_state_with_the_mirrored_action(tmp_path):
    op, os_, ap, as_ = mirror_maps(2)
    torch.manual_seed(0)
    agent = ppo_jump.Agent(136, 16, 32, -0.5, ppo_jump.mirror_basis(16), symmetric=True)
    with torch.no_grad():
        for p in agent.parameters():  # weights far from the near-zero output layer of a new actor
            p.normal_(0.0, 0.3)
    raw = torch.randn(40, 136, dtype=torch.float64) * 2 + 1
    agent.update_normalizer(raw)
    m, v = agent.obs_rms.mean.numpy(), agent.obs_rms.var.numpy()
    np.testing.assert_allclose(m[op] * os_, m, atol=1e-12)  # a symmetric normaliser
    np.testing.assert_allclose(v[op], v, atol=1e-12)
    obs = (torch.randn(5, 136, dtype=torch.float64) * 3).numpy()
    mirrored = obs[:, op] * os_
    act = ppo_jump.policy_of(agent)
    a, a_m = act(obs[:1]), act(mirrored[:1])
    assert np.abs(a).max() > 0.1 and np.abs(a - a[ap] * as_).max() > 0.01  # not trivially symmetric
    np.testing.assert_allclose(a_m, a[ap] * as_, atol=1e-5)
    z, mean = agent.rollout_actor()(obs)
    _, mean_m = agent.rollout_actor()(mirrored)
    np.testing.assert_allclose(mean_m, mean[:, ap] * as_, atol=1e-5)
    with torch.no_grad():
        z_t = agent.normalize(torch.from_numpy(obs))
        np.testing.assert_allclose(mean, agent.mean_action(z_t).numpy(), atol=1e-5)  # numpy = torch
        v, v_m = agent.get_value(z_t), agent.get_value(agent.normalize(torch.from_numpy(mirrored)))
        np.testing.assert_allclose(v_m, v, atol=1e-5)
        plain = ppo_jump.Agent(136, 16, 32, -0.5)
        plain.load_state_dict(agent.state_dict())  # the same weights, without the symmetry: not symmetric
        assert (plain.get_value(z_t) - plain.get_value(agent.normalize(torch.from_numpy(mirrored)))).abs().max() > 1e-3
    run_dir = ppo_jump.train(tiny_args(tmp_path, legs=2, t_a=50.0, total_timesteps=1024, save_every=512,
                                       symmetric_policy="on"))  # fmt: skip
    ckpt = runfolder.load_checkpoint(sorted((run_dir / "checkpoints").glob("*.pt"))[-1])
    assert ckpt["config"]["symmetric_policy"] is True and ckpt["config"]["ppo"]["symmetric_policy"] is True
    loaded = ppo_jump.agent_from_checkpoint(ckpt)
    assert loaded.mirror is not None
    act, cfg = ppo_jump.load_policy(sorted((run_dir / "checkpoints").glob("*.pt"))[-1])
    op, os_, ap, as_ = mirror_maps(2, observe_spot=cfg["env_config"]["observe_spot"])  # as it was trained
    obs = np.random.default_rng(1).normal(0, 2, (1, len(op)))
    np.testing.assert_allclose(act(obs[:, op] * os_), act(obs)[ap] * as_, atol=1e-5)


def test_a_run_that_observes_its_spot_trains_symmetric_and_replays_with_it(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, legs=2, t_a=50.0, total_timesteps=512, save_every=512,
                                       env_kwargs='{"observe_spot": true}'))  # fmt: skip
    path = sorted((run_dir / "checkpoints").glob("*.pt"))[-1]
    ckpt = runfolder.load_checkpoint(path)
    assert ckpt["config"]["env_config"]["observe_spot"] is True
    loaded = ppo_jump.agent_from_checkpoint(ckpt)
    op, os_, ap, as_ = mirror_maps(2, observe_spot=True)
    assert loaded.obs_rms.mean.shape == (138,) and torch.equal(loaded.mirror[0], torch.as_tensor(op))
    obs = np.random.default_rng(0).normal(0, 1, (1, 138))
    act, cfg = ppo_jump.load_policy(path)
    np.testing.assert_allclose(act(obs[:, op] * os_), act(obs)[ap] * as_, atol=1e-5)  # the offset mirrors too
    env = jumptest.jump_test_env(2, 50.0, 1.0, cfg["env_config"])
    assert env.observation_space.shape == (138,)  # a jump test observes the spot as the run did
    env.close()
    assert jumptest.jump_test(act, 2, 50.0, 1.0, cfg["env_config"], seed=0)["airtime"] >= 0.0


def test_symmetric_policy_needs_two_legs():
    r = run_cli("--legs", "1", "--symmetric-policy", "on")
    assert r.returncode != 0 and "--symmetric-policy on needs two legs" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("--legs", "2", "--symmetric-policy", "yes")
    assert r.returncode != 0 and "--symmetric-policy must be one of auto, on, off" in r.stderr


def test_symmetric_policy_auto_is_on_for_two_legs_and_a_run_keeps_its_own(tmp_path):
    assert [settings.resolved_symmetric_policy(legs, "auto") for legs in (1, 2)] == [False, True]
    assert settings.resolved_symmetric_policy(2, "off") is False and settings.resolved_symmetric_policy(2, True)
    run_dir = ppo_jump.train(tiny_args(tmp_path, legs=2, total_timesteps=512, save_every=512, symmetric_policy="off"))
    assert json.loads((run_dir / "config.json").read_text())["symmetric_policy"] is False
    saved = dict(runfolder.load_checkpoint(run_dir / "checkpoints" / "ckpt_000000512.pt")["config"])
    for given, kept in (("auto", False), ("off", False)):  # left out, or the run's own: the run's own
        args = tiny_args(tmp_path, legs=2, total_timesteps=1024, resume=True, symmetric_policy=given)
        settings.resume_settings(args, dict(saved))
        assert args.symmetric_policy is kept
    with pytest.raises(UsageError, match="--symmetric-policy is True but the run was made with False"):
        settings.resume_settings(tiny_args(tmp_path, legs=2, resume=True, symmetric_policy="on"), dict(saved))


# ---------------------------------------------------------------- reproducibility
def test_same_seed_same_train_csv_whoever_steps_the_envs(tmp_path):
    def content(run_dir):
        return [
            {k: v for k, v in r.items() if k not in runfolder.WALL_CLOCK_COLUMNS} for r in rows(run_dir / "train.csv")
        ]

    kw = dict(t_e=100.0, curriculum_steps=1024, total_timesteps=2048, save_every=1024)
    # in the trainer, by two workers, by four: the order in which groups come back changes nothing
    dirs = [ppo_jump.train(tiny_args(tmp_path / f"w{w}", num_workers=w, **kw)) for w in (0, 2, 4)]
    for other in dirs[1:]:
        assert content(other) == content(dirs[0])
        assert rows(other / "eval.csv") == rows(dirs[0] / "eval.csv")
    again = ppo_jump.train(tiny_args(tmp_path / "again", num_workers=2, **kw))
    assert content(again) == content(dirs[0])
    other = ppo_jump.train(tiny_args(tmp_path / "c", seed=2, **kw))
    assert content(other) != content(dirs[0])
    groups = ppo_jump.train(tiny_args(tmp_path / "g", env_groups=2, **kw))  # another grouping: other numbers
    assert content(groups) != content(dirs[0])


@pytest.mark.parametrize("legs", [1, 2])
def test_one_world_per_group_gives_the_same_train_csv(tmp_path, legs):
    def content(run_dir):
        return [
            {k: v for k, v in r.items() if k not in runfolder.WALL_CLOCK_COLUMNS} for r in rows(run_dir / "train.csv")
        ]

    kw = dict(legs=legs, t_e=100.0, curriculum_steps=1024, total_timesteps=2048, save_every=1024, num_workers=2)
    alone = ppo_jump.train(tiny_args(tmp_path / "alone", **kw))
    one_world = ppo_jump.train(tiny_args(tmp_path / "one", one_world=True, **kw))
    assert content(one_world) == content(alone)
    assert rows(one_world / "eval.csv") == rows(alone / "eval.csv")


# ---------------------------------------------------------------- interruption
CLI_RUN = ["--legs", "1", "--t-a", "60", "--total-timesteps", "8192", "--save-every", "1024", "--num-envs", "4",
           "--num-steps", "128", "--num-minibatches", "2", "--update-epochs", "2", "--eval-seconds", "0.3",
           "--num-workers", "0", "--update-threads", "1", "--no-tensorboard"]  # fmt: skip


def start_cli(tmp_path: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "ppo_jump.py"), *CLI_RUN, "--results-dir", str(tmp_path),
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip


def wait_for_rows(path: Path, n: int, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    end = time.time() + timeout
    while time.time() < end:
        if path.exists() and len(rows(path)) >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"{path} never reached {n} rows")


def test_killed_run_resumes_without_duplicate_or_missing_rows(tmp_path):
    run_dir = tmp_path / "1leg_ta60_s1"
    proc = start_cli(tmp_path)
    wait_for_rows(run_dir / "eval.csv", 3, proc)  # step 0 and two checkpoints
    time.sleep(0.3)  # die somewhere in the middle of the next iterations
    proc.kill()  # kill -9: no chance to clean up
    proc.wait()
    before = [int(r["global_step"]) for r in rows(run_dir / "train.csv")]
    assert before[-1] < 8192, "the run finished before it was killed; make it longer"

    again = run_cli(*CLI_RUN, "--results-dir", str(tmp_path), "--resume")
    assert again.returncode == 0, again.stderr
    assert [int(r["global_step"]) for r in rows(run_dir / "train.csv")] == list(range(512, 8193, 512))
    eval_steps = [int(r["global_step"]) for r in rows(run_dir / "eval.csv")]
    assert eval_steps == sorted(set(eval_steps)) and eval_steps[0] == 0 and eval_steps[-1] == 8192
    assert set(range(0, 8193, 1024)) <= set(eval_steps)
    config = json.loads((run_dir / "config.json").read_text())
    assert len(config["resumed"]) == 1


def test_ctrl_c_writes_a_checkpoint_and_exits_cleanly(tmp_path):
    run_dir = tmp_path / "1leg_ta60_s1"
    proc = start_cli(tmp_path)
    wait_for_rows(run_dir / "train.csv", 1, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "stopped at step" in out and "Traceback" not in err
    last_row = int(rows(run_dir / "train.csv")[-1]["global_step"])
    assert (run_dir / "checkpoints" / f"ckpt_{last_row:09d}.pt").exists()
    assert int(rows(run_dir / "eval.csv")[-1]["global_step"]) == last_row


def test_existing_run_is_not_overwritten(tmp_path):
    ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512))
    with pytest.raises(UsageError, match="--resume"):
        ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512))


# ---------------------------------------------------------------- bad input: one line, exit 2
@pytest.mark.parametrize(
    "flags, message",
    [
        (["--legs", "3"], "--legs must be 1 or 2"),
        (["--t-a", "0"], "--t-a must be"),
        (["--t-a", "-10"], "--t-a must be"),
        (["--t-a", "50", "--t-e", "30"], "--t-e must be >= --t-a"),
        (["--t-a", "50", "--t-e", "100", "--curriculum-steps", "500", "--total-timesteps", "500"],
         "--curriculum-steps must lie between"),
        (["--env-kwargs", '{"k_hh": 1}'], "unknown argument"),
        (["--env-kwargs", "not json"], "must be a JSON object"),
        (["--jump-test", "/nonexistent/ckpt.pt"],
         "error: --jump-test moved to evaluate.py: python evaluate.py jump-test CKPT"),
        (["--robustness"], "error: --robustness moved to evaluate.py: python evaluate.py robustness CKPT"),
        (["--env-kwargs", '{"soft_yaw": true}'], "unknown argument(s) ['soft_yaw']"),  # removed
        (["--env-kwargs", '{"reset_drop_height": 0.3}'], "unknown argument(s) ['reset_drop_height']"),  # removed
        (["--env-kwargs", '{"obs_noise": 0.02}'], "--env-kwargs: obs_noise probe a trained policy"),
        (["--legs", "2", "--env-kwargs", '{"push_force": 50, "reset_yaw": 30}'],
         "--env-kwargs: push_force, reset_yaw probe a trained policy"),
        (["--reward-switch-steps", "0"], "--reward-switch-steps must be > 0"),
        (["--env-kwargs", '{"k_h": "abc"}'], "k_h must be a finite number"),
        (["--env-kwargs", '{"physics_hz": 333}'], "physics_hz (333) must be a positive multiple"),
        (["--env-kwargs", '{"legs": 2}'], "unknown argument"),
        (["--eval-seconds", "nan"], "--eval-seconds must be a finite number"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--anneal-lr-to", "1.5"], "--anneal-lr-to must be a fraction between 0 and 1"),
        (["--init-action", "crouch"], "--init-action must be one of auto, zero, standing"),
        (["--exploration", "mirror"], "--exploration mirror needs two legs"),
        (["--legs", "2", "--exploration", "wild"], "--exploration must be one of auto, independent, mirror"),
        (["--switch-env-kwargs", '{"friction": 0.5}'], "cannot change mid-run"),
        (["--switch-env-kwargs", '{"v_max": 0}'], "v_max must be a finite number > 0"),
        (["--switch-env-kwargs", "[1]"], "--switch-env-kwargs must be a JSON object"),
        (["--env-kwargs", '{"physics_hz": -5}'], "--env-kwargs: physics_hz must be"),  # not blamed on the switch
        (["--learning-rate", "-1"], "--learning-rate must be > 0"),
        (["--gamma", "1.5"], "--gamma must be in (0, 1]"),
        (["--gae-lambda", "nan"], "--gae-lambda must be in [0, 1]"),
        (["--clip-coef", "0"], "--clip-coef must be > 0"),
        (["--target-kl", "-1"], "--target-kl must be > 0"),
        (["--hidden", "0"], "--hidden must be > 0"),
        (["--t-e", "100", "--total-timesteps", "1"], "--curriculum-steps must lie between"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(tmp_path, flags, message):
    r = run_cli(*flags, "--results-dir", str(tmp_path))
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not any(tmp_path.iterdir()), "bad input left files behind"


def test_a_run_folder_in_training_is_refused_to_a_second_trainer(tmp_path, capsys):
    lock = runfolder.lock_run_folder(tmp_path / "1leg_ta50_s1")
    with pytest.raises(UsageError, match="being trained by another process right now"):
        ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512, run_name="1leg_ta50_s1"))
    assert not (tmp_path / "1leg_ta50_s1" / "checkpoints").exists()
    lock.close()  # the first trainer ends: the folder is free
    ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512, run_name="1leg_ta50_s1", resume=True))
    out = capsys.readouterr().out
    assert f"--resume: {tmp_path / '1leg_ta50_s1'} holds no run to continue" in out
    assert "starting a new run there" in out
    assert "starting it afresh" not in out  # the lock file alone is no stopped run
    ppo_jump.train(tiny_args(tmp_path, total_timesteps=1024, save_every=512, run_name="1leg_ta50_s1", resume=True))


def test_corrupt_checkpoint_is_reported(tmp_path):
    bad = tmp_path / "ckpt_000000512.pt"
    bad.write_bytes(b"not a checkpoint at all")
    r = run_evaluate("jump-test", str(bad))
    assert r.returncode == 2 and "corrupt" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    run_dir = tmp_path / "runs" / "1leg_ta60_s1"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / bad.name).write_bytes(b"\x80\x02garbage")
    r = run_cli(*CLI_RUN, "--results-dir", str(tmp_path / "runs"), "--resume")
    assert r.returncode == 2 and "corrupt" in r.stderr and "Traceback" not in r.stderr


def test_jump_test_cli_on_a_checkpoint(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512))
    gif = tmp_path / "jump.gif"
    ckpt = str(run_dir / "checkpoints" / "ckpt_000000512.pt")
    r = run_evaluate("jump-test", ckpt, "--seconds", "0.4", "--gif", str(gif))
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.splitlines()[0])
    assert set(result) >= {"max_jump_height", "max_foot_clearance", "airtime", "num_jumps", "fell"}
    assert gif.stat().st_size > 1000
    r = run_evaluate("jump-test", ckpt, "--seconds", "0.4", "--seeds", "3")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert [json.loads(line)["seed"] for line in lines[:3]] == [0, 1, 2]
    fell = sum(json.loads(line)["fell"] for line in lines[:3])
    assert lines[3].startswith(f"{3 - fell} of 3 tests without a fall")
    r = run_evaluate("jump-test", ckpt, "--seeds", "-1")
    assert r.returncode == 2 and r.stderr.startswith("error: --seeds") and "Traceback" not in r.stderr
    # the trainer's old flag points there, in one line
    r = run_cli("--jump-test", ckpt, "--eval-seconds", "0.4")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "error: --jump-test moved to evaluate.py: python evaluate.py jump-test CKPT (see python evaluate.py --help)"]


# ---------------------------------------------------------------- PPO on tasks with known answers
class CopyTargetEnv(gym.Env):
    """The best action copies the observation: reward 1 - |a - x|^2, a new random x every step."""

    def __init__(self, legs=1, torque_limit=1.0, render_mode=None, episode_seconds=0.2, **_):
        # the trainer passes every RangerJumpEnv argument (max_episode_seconds too); this task keeps its own
        max_episode_seconds = episode_seconds
        self.observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.control_dt, self.max_steps, self.torque_limit = 0.02, round(max_episode_seconds / 0.02), torque_limit

    def set_torque_limit(self, t):
        self.torque_limit = t

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self.x.copy(), {"jump_height": 0.0, "foot_clearance": 0.0, "airborne": False}

    def step(self, action):
        reward = 1.0 - float(np.sum((np.clip(action, -1, 1) - self.x) ** 2))
        self.t += 1
        self.x = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        info = {"jump_height": 0.0, "foot_clearance": 0.0, "airborne": False}
        return self.x.copy(), reward, False, self.t >= self.max_steps, info

    def render(self):
        return None


class ConstantRewardEnv(CopyTargetEnv):
    """Reward 1 every step, the same observation, and a time limit of 2 steps: the value of the
    state is 1 / (1 - gamma) only if the time limit is bootstrapped, not treated as a terminal state."""

    def step(self, action):
        self.t += 1
        info = {"jump_height": 0.0, "foot_clearance": 0.0, "airborne": False}
        return np.zeros(2, np.float32), 1.0, False, self.t >= self.max_steps, info

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed)
        return np.zeros(2, np.float32), info


def test_ppo_learns_to_copy_its_observation(tmp_path):
    args = tiny_args(tmp_path, num_envs=8, num_steps=64, num_minibatches=4, update_epochs=10, learning_rate=3e-3,
                     total_timesteps=30 * 512, save_every=10**6, init_log_std=-0.5, init_action="zero")  # fmt: skip
    run_dir = ppo_jump.train(args, make_env=CopyTargetEnv)
    # not load_policy: that checks the networks against a Ranger robot's inputs and actions, and this task has 2
    ckpt = runfolder.load_checkpoint(sorted((run_dir / "checkpoints").glob("*.pt"))[-1])
    act = ppo_jump.policy_of(ppo_jump.agent_from_checkpoint(ckpt))
    xs = np.random.default_rng(0).uniform(-1, 1, (200, 2)).astype(np.float32)
    mse = float(np.mean([(act(x) - x) ** 2 for x in xs]))
    assert mse < 0.02, f"PPO did not learn the identity (mse {mse:.3f}; doing nothing scores 0.33)"


def test_learning_rate_anneals_to_its_floor(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, total_timesteps=2048, save_every=10**6, learning_rate=1e-3,
                                       anneal_lr_to=0.5))  # fmt: skip
    lrs = [float(r["learning_rate"]) for r in rows(run_dir / "train.csv")]
    # 4 iterations of 512 steps; iteration i has 1 - (i - 1) / 4 of the run ahead of it
    assert lrs == pytest.approx([1e-3, 0.875e-3, 0.75e-3, 0.625e-3])


def test_time_limit_is_bootstrapped(tmp_path):
    gamma = 0.9
    args = tiny_args(tmp_path, num_envs=4, num_steps=32, num_minibatches=2, update_epochs=10, learning_rate=3e-3,
                     total_timesteps=60 * 128, save_every=10**6, gamma=gamma, norm_reward=False, clip_vloss=False,
                     env_kwargs=json.dumps({}), anneal_lr=False, init_action="zero")  # fmt: skip
    # episodes of 2 steps: without bootstrapping the value could not exceed 1 + gamma = 1.9
    run_dir = ppo_jump.train(args, make_env=lambda **kw: ConstantRewardEnv(**{**kw, "episode_seconds": 0.04}))
    ckpt = runfolder.load_checkpoint(sorted((run_dir / "checkpoints").glob("*.pt"))[-1])
    agent = ppo_jump.agent_from_checkpoint(ckpt)
    with torch.no_grad():
        value = agent.get_value(agent.normalize(torch.zeros(1, 2))).item()
    assert value > 5.0, f"value {value:.2f}: the time limit was treated as terminal (1/(1-gamma) = 10)"


def test_checkpoint_loads_with_weights_only(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512))
    path = run_dir / "checkpoints" / "ckpt_000000512.pt"
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["global_step"] == 512 and "obs_rms.mean" in ckpt["agent"]
    assert not list((run_dir / "checkpoints").glob("*.tmp"))
    assert os.path.getsize(path) > 10_000


# ---------------------------------------------------------------- replaying what was trained
def test_config_records_every_env_argument_and_a_changed_default_replays_the_same(tmp_path, monkeypatch):
    args = tiny_args(tmp_path, total_timesteps=512, save_every=512, env_kwargs=json.dumps({"k_h": 50.0}))
    run_dir = ppo_jump.train(args)
    config = json.loads((run_dir / "config.json").read_text())
    every = {f.name for f in dataclasses.fields(ranger_env.EnvConfig)}
    assert set(config["env_config"]) == every == set(ranger_env.ENV_SETTINGS)
    assert config["env_config"]["k_h"] == 50.0 and config["env_config"]["physics_hz"] == 1000
    ckpt = run_dir / "checkpoints" / "ckpt_000000512.pt"
    act, cfg = ppo_jump.load_policy(ckpt)
    before = jumptest.jump_test(act, 1, cfg["t_a"], 1.0, settings.resolve_run_config(cfg)["env_config"], seed=0)

    # a later version of the env changes two defaults: the checkpoint must still replay as trained
    @dataclasses.dataclass(frozen=True)
    class LaterConfig(ranger_env.EnvConfig):
        physics_hz: int = 250
        friction: float = 0.5

    monkeypatch.setattr(ranger_env, "EnvConfig", LaterConfig)
    assert ranger_env.resolved_config({})["physics_hz"] == 250  # the default really changed
    assert RangerJumpEnv().config["friction"] == 0.5
    act, cfg = ppo_jump.load_policy(ckpt)
    after = jumptest.jump_test(act, 1, cfg["t_a"], 1.0, settings.resolve_run_config(cfg)["env_config"], seed=0)
    assert after == before


def test_a_saved_env_config_with_a_removed_option_replays_only_at_its_off_value():
    """soft_yaw and reset_drop_height are gone: a saved run that had them off replays without them; one that
    used them is refused, naming the commit where they last existed."""
    saved = settings.resolve_run_config({"legs": 2, "t_a": 50.0})["env_config"]
    assert "soft_yaw" not in saved and "reset_drop_height" not in saved
    old = {**saved, "soft_yaw": False, "reset_drop_height": 0.0}
    assert settings.resolve_run_config({"legs": 2, "t_a": 50.0, "env_config": old})["env_config"] == saved
    for name, value in (("soft_yaw", True), ("reset_drop_height", 0.3)):
        with pytest.raises(UsageError, match=rf"trained with {name}, an option since removed; .*git checkout 84cfda2"):
            settings.resolve_run_config({"legs": 2, "t_a": 50.0, "env_config": {**saved, name: value}})


def test_resume_with_other_env_settings_is_refused(tmp_path):
    args = tiny_args(tmp_path, total_timesteps=1024, save_every=512)
    ppo_jump.train(args)
    r = run_cli("--results-dir", str(tmp_path), "--resume", "--env-kwargs", '{"friction": 0.8}')
    assert r.returncode == 2 and "--env-kwargs" in r.stderr and "friction" in r.stderr, r.stderr


def test_a_resume_refuses_a_flag_named_at_its_default_and_extends_to_the_default_length(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, t_a=100.0, total_timesteps=512, save_every=512))
    saved = runfolder.load_checkpoint(run_dir / "checkpoints" / "ckpt_000000512.pt")["config"]
    named = settings.flags_given(["--t-a", "50", "--resume", "--total-timesteps=30000000", "--no-anneal-lr", "--",
                                  "--seed"], ppo_jump.Args)  # fmt: skip
    assert named == {"t_a", "resume", "total_timesteps", "anneal_lr"}
    with pytest.raises(UsageError, match="--t-a is 50.0 but the run was made with 100.0"):  # 50: the default
        settings.resume_settings(tiny_args(tmp_path, t_a=50.0, resume=True), dict(saved), 512, named)
    args = tiny_args(tmp_path, resume=True, total_timesteps=30_000_000)  # the default length, named
    settings.resume_settings(args, dict(saved), 512, frozenset({"resume", "total_timesteps"}))
    assert args.t_a == 100.0 and args.total_timesteps == 30_000_000
    args = tiny_args(tmp_path, resume=True, total_timesteps=30_000_000)  # left out: the run's own length
    settings.resume_settings(args, dict(saved), 512, frozenset({"resume"}))
    assert args.total_timesteps == 512


def test_robustness_report_is_written_into_the_run_folder(tmp_path):
    args = tiny_args(tmp_path, total_timesteps=512, save_every=512)
    run_dir = ppo_jump.train(args)
    path = evaluate.write_report(run_dir / "checkpoints" / "ckpt_000000512.pt", seeds=2, seconds=0.4)
    assert path == run_dir / "robustness.md"
    report = json.loads((run_dir / "robustness.json").read_text())
    report_env = json.loads((run_dir / "config.json").read_text())["env_config"]
    assert list(report["conditions"]) == list(evaluate.conditions(report_env))
    assert report["conditions"]["2x physics rate"]["overrides"] == {"physics_hz": 2 * report_env["physics_hz"]}
    assert all(len(c["tests"]) == 2 for c in report["conditions"].values())
    # the untrained policy falls over: the finer-solve check cannot pass
    assert report["passes"] is False and "does not pass" in path.read_text()


def test_solves_replays_the_scheduled_checkpoints_only(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, total_timesteps=2048, save_every=1024))  # batch 512
    ckpts = run_dir / "checkpoints"
    # a stop test at 1536 (off the 1024-step schedule), with its checkpoint: not a row of the table
    (ckpts / "ckpt_000001536.pt").write_bytes((ckpts / "ckpt_000001024.pt").read_bytes())
    with open(run_dir / "eval.csv") as f:
        last = f.read().splitlines()[-1].split(",")
    with open(run_dir / "eval.csv", "a") as f:
        f.write(",".join(["1536", *last[1:-1], "ckpt_000001536.pt"]) + "\n")
        f.write(",".join(last) + "\n")  # the final test logged twice: still one checkpoint
    assert [p.name for p in evaluate.scheduled_checkpoints(run_dir)] == ["ckpt_000001024.pt", "ckpt_000002048.pt"]
    path = evaluate.write_solves(run_dir, seeds=2, seconds=0.4)
    report = json.loads((run_dir / "solves.json").read_text())
    assert [Path(r["checkpoint"]).name for r in report["checkpoints"]] == ["ckpt_000001024.pt", "ckpt_000002048.pt"]
    for r in report["checkpoints"]:
        assert list(r["conditions"]) == list(evaluate.SOLVE_CONDITIONS)
        assert all(len(c["tests"]) == 2 for c in r["conditions"].values())
        assert r["passes"] is False  # an untrained policy makes no jump
    rows = [line.split(" | ") for line in path.read_text().splitlines() if line.startswith("| ") and "fell" in line]
    assert [row[0] for row in rows] == ["| 1,024", "| 2,048"] and all(len(row) == 6 for row in rows)
    with pytest.raises(ValueError, match="only= needs the nominal condition"):
        evaluate.robustness(ckpts / "ckpt_000002048.pt", only=["2x physics rate"])
    # packed (the final checkpoint only): the table of both is not overwritten by a table of one
    (ckpts / "ckpt_000001024.pt").unlink()
    with pytest.raises(UsageError, match="has 1 checkpoint.* no longer on disk .*ckpt_000001024.pt"):
        evaluate.write_solves(run_dir, seeds=1, seconds=0.4)
    (run_dir / "solves.json").unlink()
    evaluate.write_solves(run_dir, seeds=1, seconds=0.4)
    report = json.loads((run_dir / "solves.json").read_text())
    assert report["not_on_disk"] == ["ckpt_000001024.pt"] and len(report["checkpoints"]) == 1
    assert "Not on disk, so not replayed: ckpt_000001024.pt." in (run_dir / "solves.md").read_text()
    for p in ckpts.glob("*.pt"):
        p.unlink()
    with pytest.raises(UsageError, match="none of the 2 checkpoints of the scheduled jump tests is in"):
        evaluate.write_solves(run_dir)
    (run_dir / "eval.csv").unlink()
    assert evaluate.main(["solves", str(run_dir)]) == 2  # no jump tests: a one-line error


def test_resume_may_change_the_switch_reward_only_while_the_switch_is_ahead(tmp_path):
    args = dict(legs=2, t_e=100.0, curriculum_steps=512, total_timesteps=1024, save_every=512)
    run_dir = ppo_jump.train(tiny_args(tmp_path, **args))  # reward switch at 768
    (run_dir / "checkpoints" / "ckpt_000001024.pt").unlink()  # back to 512: the switch is ahead
    ppo_jump.train(tiny_args(tmp_path, **args, resume=True, switch_env_kwargs='{"v_max": 0.08}'))
    config = json.loads((run_dir / "config.json").read_text())
    assert config["switch_env_kwargs"] == {"v_max": 0.08}
    assert config["switch_changed"] == [{"at_step": 512, "from": settings.SWITCH_DEFAULTS[2], "to": {"v_max": 0.08}}]
    with pytest.raises(UsageError, match="--switch-env-kwargs is .* but the run was made with"):
        ppo_jump.train(tiny_args(tmp_path, **{**args, "total_timesteps": 2048}, resume=True,
                                 switch_env_kwargs='{"v_max": 0.2}'))  # at 1024 the switch has happened
