"""A fair comparison: every arm of an experiment runs with the same settings. The resolved configuration of each
of the paper's eight experiment commands (as the README lists them and sweep.py launches them) differs from the
others of its robot only in T_E, T_A and what follows from them (the curriculum flag, the run's name)."""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
from pathlib import Path

import pytest
import tyro

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ppo_jump  # noqa: E402
import sweep  # noqa: E402
from settings import resolve_run_config  # noqa: E402

# What may differ between the arms of one robot: the torque limits, and what they name.
ARM = {"t_e", "t_a", "curriculum", "run_name"}


def resolved(argv: list[str]) -> dict:
    args = tyro.cli(ppo_jump.Args, args=argv)
    return resolve_run_config({**dataclasses.asdict(args), "curriculum": args.curriculum})


@pytest.mark.parametrize("legs", [1, 2])
@pytest.mark.parametrize("how", ["readme", "sweep"])
def test_the_arms_of_an_experiment_differ_only_in_their_torque_limits(legs, how, tmp_path):
    configs = {}
    for name, (robot, t_e, t_a) in sweep.EXPERIMENTS.items():
        if robot != legs:
            continue
        if how == "readme":  # `python ppo_jump.py --legs L [--t-e T_E] --t-a T_A`, as the README's table
            argv = ["--legs", str(legs), "--t-a", f"{t_a:g}", *(["--t-e", f"{t_e:g}"] if t_e else [])]
        else:  # the sweep's command at a smaller scale, resume and speed flags aside
            spec = sweep.RunSpec(name, 1, 6_000_000, str(tmp_path), 1_000_000)
            argv = [a for a in spec.command(1)[2:] if a != "--resume"]
        configs[name] = resolved(argv)
    assert len(configs) == (5 if legs == 1 else 3)
    first_name, first = next(iter(configs.items()))
    for name, cfg in configs.items():
        differ = {k for k in first.keys() | cfg.keys() if first.get(k) != cfg.get(k)} - ARM
        assert not differ, f"{name} and {first_name} differ in {sorted(differ)}"
    # and the resolved env is the whole env: every setting of EnvConfig, the same in every arm
    from ranger_env import ENV_SETTINGS

    assert set(first["env_config"]) == set(ENV_SETTINGS)


# The flags the committed baselines were launched with to set what are now the one-legged defaults.
SETTINGS_FLAGS = ("--env-kwargs", "--gamma", "--init-action")


@pytest.mark.parametrize("run", sorted(p.name for p in (ROOT / "results" / "baselines").glob("1leg_*")))
def test_the_one_legged_defaults_are_the_settings_the_baselines_were_trained_with(run):
    """results/baselines was trained with the settings as flags, before they became the defaults: its commands
    without those flags resolve, today, to the same PPO settings and the same env, setting for setting."""
    saved = json.loads((ROOT / "results" / "baselines" / run / "config.json").read_text())
    argv = shlex.split(saved["command"])[2:]
    kept = []
    while argv:
        flag = argv.pop(0)
        if flag in SETTINGS_FLAGS:
            argv.pop(0)
        else:
            kept.append(flag)
    cfg = resolved(kept)
    assert cfg["env_config"] == saved["env_config"]
    ppo = {k: cfg[k] for k in saved["ppo"]}
    assert ppo == saved["ppo"]
    for name in ("switch_env_kwargs", "reward_switch_steps", "curriculum_steps"):
        assert cfg[name] == saved[name], name
