"""Nothing lost, nothing confusing: interruptions at awkward moments, resumes, and bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from test_ppo import CLI_RUN, rows, run_cli, run_evaluate, tiny_args, wait_for_rows  # noqa: E402

import jumptest  # noqa: E402
import ppo_jump  # noqa: E402
import runfolder  # noqa: E402
import vecenv  # noqa: E402


def start(tmp_path: Path, *extra: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "ppo_jump.py"), *CLI_RUN, "--results-dir", str(tmp_path),
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            **popen)  # fmt: skip


def children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_readme_first_command_does_not_collide_with_committed_runs():
    first = (ROOT / "README.md").read_text().split("```bash\n", 1)[1].splitlines()[0]
    flags = first.split("python ppo_jump.py", 1)[1].split("#")[0].split()
    import tyro

    args = tyro.cli(ppo_jump.Args, args=flags)
    folder = ROOT / args.results_dir / args.default_run_name()
    assert args.results_dir != "results" and not folder.exists(), folder


def test_killed_before_the_first_checkpoint_starts_afresh(tmp_path):
    run_dir = tmp_path / "1leg_ta60_s1"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "train.csv").write_text("global_step,iteration\n")
    (run_dir / "config.json").write_text("{}")
    for extra in ((), ("--resume",)):
        r = run_cli(*CLI_RUN, "--total-timesteps", "512", "--results-dir", str(tmp_path), *extra)
        assert r.returncode == 0 and "starting it afresh" in r.stdout, r.stderr
        assert [int(x["global_step"]) for x in rows(run_dir / "train.csv")] == [512]
        for p in (run_dir / "checkpoints").iterdir():
            p.unlink()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_to_the_process_group_stops_cleanly_with_a_worker(tmp_path, sig):
    run_dir = tmp_path / "1leg_ta60_s1"
    proc = start(tmp_path, "--num-workers", "1", start_new_session=True)
    wait_for_rows(run_dir / "train.csv", 1, proc)
    os.killpg(proc.pid, sig)  # what timeout, Slurm and kill -TERM -PGID do
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and "Traceback" not in err, err
    last = int(rows(run_dir / "train.csv")[-1]["global_step"])
    assert (run_dir / "checkpoints" / f"ckpt_{last:09d}.pt").exists()


def test_worker_exits_when_the_trainer_is_killed(tmp_path):
    proc = start(tmp_path, "--num-workers", "1", "--total-timesteps", "200000")
    wait_for_rows(tmp_path / "1leg_ta60_s1" / "train.csv", 1, proc)
    workers = children(proc.pid)
    assert workers, "no worker process found"
    proc.kill()
    proc.wait()
    end = time.time() + 15
    while time.time() < end and any(alive(w) for w in workers):
        time.sleep(0.2)
    assert not any(alive(w) for w in workers), "the worker outlived its trainer"


def test_resume_runs_a_jump_test_a_kill_interrupted(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, total_timesteps=1024, save_every=512))
    evals = rows(run_dir / "eval.csv")
    lines = (run_dir / "eval.csv").read_text().splitlines()
    (run_dir / "eval.csv").write_text("\n".join(lines[:2] + lines[3:]) + "\n")  # the 512-step test is lost
    ppo_jump.train(tiny_args(tmp_path, total_timesteps=1024, save_every=512, resume=True))
    again = rows(run_dir / "eval.csv")
    assert [r["checkpoint"] for r in again] == [r["checkpoint"] for r in evals]
    assert again[1]["max_jump_height"] == evals[1]["max_jump_height"]  # the same deterministic test


def test_resume_says_when_a_covered_csv_row_is_lost(tmp_path, capsys):
    run_dir = ppo_jump.train(tiny_args(tmp_path, total_timesteps=1024, save_every=1024))
    lines = (run_dir / "train.csv").read_text().splitlines()
    (run_dir / "train.csv").write_text("\n".join(lines[:1] + lines[2:]) + "\n")  # the 512-step row is lost
    capsys.readouterr()
    ppo_jump.train(tiny_args(tmp_path, total_timesteps=1024, save_every=1024, resume=True))
    assert "train.csv lacks 1 row(s)" in capsys.readouterr().out


def test_resume_takes_the_runs_settings_and_refuses_other_ones(tmp_path):
    ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512, gamma=0.9, update_epochs=3))
    for flags, name in ((["--gamma", "0.95"], "--gamma"), (["--update-epochs", "7"], "--update-epochs"),
                        (["--total-timesteps", "256"], "--total-timesteps")):  # fmt: skip
        r = run_cli("--results-dir", str(tmp_path), "--resume", *flags)
        assert r.returncode == 2 and name in r.stderr and "Traceback" not in r.stderr, r.stderr
    # no flags but --resume: the run's own settings are used (a finished run has nothing left to do)
    r = run_cli("--results-dir", str(tmp_path), "--resume", "--num-envs", "4", "--num-steps", "128")
    assert r.returncode == 0, r.stderr
    config = json.loads((tmp_path / "1leg_ta50_s1" / "config.json").read_text())
    assert config["gamma"] == 0.9 and config["update_epochs"] == 3
    # a longer run is allowed, and recorded
    r = run_cli("--results-dir", str(tmp_path), "--resume", "--total-timesteps", "1024")
    assert r.returncode == 0 and "extending the run" in r.stdout, r.stderr
    config = json.loads((tmp_path / "1leg_ta50_s1" / "config.json").read_text())
    assert config["total_timesteps"] == 1024 and config["extended"] == [{"from": 512, "to": 1024}]
    assert int(rows(tmp_path / "1leg_ta50_s1" / "train.csv")[-1]["global_step"]) == 1024


def test_resumed_env_seeds_do_not_repeat_other_runs(monkeypatch, tmp_path):
    seen = {}

    class Recorder(vecenv.VecEnv):
        def __init__(self, num_envs, num_groups, num_workers, legs, limit, env_config, seed, *rest):
            seen.setdefault(tmp_path.name, []).append(seed)
            super().__init__(num_envs, num_groups, num_workers, legs, limit, env_config, seed, *rest)

    monkeypatch.setattr(ppo_jump, "VecEnv", Recorder)  # where the trainer looks it up
    ppo_jump.train(tiny_args(tmp_path, seed=1, total_timesteps=512, save_every=512))
    ppo_jump.train(tiny_args(tmp_path, seed=1, total_timesteps=1024, save_every=512, resume=True, run_name=None))
    fresh, resumed = seen[tmp_path.name][0], seen[tmp_path.name][1]
    assert fresh == 1000
    # fresh runs of seeds s use s*1000 .. s*1000 + num_envs - 1; the resumed seeds are none of those
    assert resumed % 1000 >= 4 or resumed // 1000 > 10**5


def test_jump_test_of_a_checkpoint_that_does_not_fit_together(tmp_path):
    run_dir = ppo_jump.train(tiny_args(tmp_path, total_timesteps=512, save_every=512))
    ckpt = torch.load(run_dir / "checkpoints" / "ckpt_000000512.pt", weights_only=True)
    bad_shape = {**ckpt, "config": {**ckpt["config"], "hidden": 7}}
    torch.save(bad_shape, tmp_path / "shape.pt")
    no_key = {**ckpt, "config": {k: v for k, v in ckpt["config"].items() if k != "t_a"}}
    torch.save(no_key, tmp_path / "key.pt")
    for name in ("shape.pt", "key.pt"):
        r = run_evaluate("jump-test", str(tmp_path / name))
        assert r.returncode == 2 and "does not fit together" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = run_evaluate("jump-test", str(run_dir / "checkpoints" / "ckpt_000000512.pt"), "--seconds", "nan")
    assert r.returncode == 2 and "--seconds" in r.stderr and "Traceback" not in r.stderr


class ScriptedAirEnv:
    """Reports a fixed sequence of (airborne at the control step, airborne at every substep)."""

    PATTERN = [(False, False), (True, True), (True, True), (True, True), (False, False),  # one flight
               (True, True), (True, False), (True, True), (False, False),  # a touch-and-go between samples
               (True, True), (True, True), (True, True), (True, True)]  # in the air at the end  # fmt: skip

    def __init__(self, max_episode_seconds=1.0, **_):
        self.control_dt, self.max_steps, self.k = 0.02, len(self.PATTERN), 0
        self.watch_substep_contacts = False

    def reset(self, seed=None):
        self.k = 0
        return [0.0], {"foot_clearance": 0.0}

    def step(self, action):
        air, air_all = self.PATTERN[self.k]
        self.k += 1
        info = {"jump_height": 0.1, "foot_clearance": 0.05, "airborne": air}
        if self.watch_substep_contacts:
            info["airborne_all_step"] = air_all
        return [0.0], 0.0, False, self.k >= self.max_steps, info

    def close(self):
        pass


def test_flights_end_in_a_landing_and_see_every_substep():
    result = jumptest.jump_test(lambda obs: obs, 1, 50.0, 1.0, {}, make_env=ScriptedAirEnv)
    # the first flight (3 steps) counts; the second is split by a touch at a substep into two short
    # ones (< 0.06 s each); the last one has not landed when the test ends
    assert result["num_jumps"] == 1 and result["fell"] == 0


def test_a_second_run_takes_its_share_of_the_cores(monkeypatch, tmp_path):
    monkeypatch.setattr(runfolder, "RUNS_DIR", tmp_path)
    monkeypatch.setattr(runfolder.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.delenv("SLURM_CPUS_PER_TASK", raising=False)
    alone = ppo_jump.Args()
    assert "CPU budget 2" in runfolder.cpu_setup(alone)
    assert (alone.num_workers, alone.update_threads) == (2, 1)
    (tmp_path / f"{os.getppid()}.run").write_text("another run")  # a live process: pytest's parent
    (tmp_path / "999999999.run").write_text("a run that died without cleaning up")
    beside = ppo_jump.Args()
    assert "shared with 1 other run" in runfolder.cpu_setup(beside)
    assert (beside.cpus, beside.num_workers, beside.update_threads) == (1, 0, 1)
    assert not (tmp_path / "999999999.run").exists()
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "4")
    slurm = ppo_jump.Args()
    runfolder.cpu_setup(slurm)
    assert slurm.cpus == 2  # 4 cores given by Slurm, shared with the one live run
    given = ppo_jump.Args(cpus=1, num_workers=0, update_threads=1)
    assert "CPU budget 1 (--cpus)" in runfolder.cpu_setup(given)


def test_benchmark_refuses_flags_that_measure_nothing():
    r = subprocess.run([sys.executable, str(ROOT / "benchmark.py"), "--only", "throughput", "--iterations", "1"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)  # fmt: skip
    assert r.returncode == 2 and r.stderr.strip() == (
        "error: --iterations must be >= 2 (the first, with the start-up, is not counted), got 1")
    import benchmark

    assert "--rounds must be >= 1" in benchmark.check(benchmark.Args(rounds=0))
    assert "--seconds must be a finite number > 0" in benchmark.check(benchmark.Args(seconds=float("nan")))
    assert benchmark.check(benchmark.Args()) is None
    for bad in ("[1]", '{"bogus": 1}', '{"physics_hz": 333}', "not json"):
        assert "--env-kwargs must be a JSON object of RangerJumpEnv settings" in benchmark.check(
            benchmark.Args(env_kwargs=bad))
    assert benchmark.check(benchmark.Args(env_kwargs='{"solver_iterations": 5}')) is None
    assert "--only previous needs --previous" in benchmark.check(benchmark.Args(only="previous"))
    assert "--previous must be a checkout" in benchmark.check(benchmark.Args(previous="/nonexistent"))
    assert benchmark.check(benchmark.Args(only="previous", previous=str(ROOT))) is None
    assert benchmark.bench_env(1, "standing", 0.05, {"solver_iterations": 5})["sps"] > 0
