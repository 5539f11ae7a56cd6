"""sweep.py: the experiment grid over seeds, through submitit's local launcher (always) and a real
one-node Slurm cluster (with RUN_SLURM_TESTS=1: tests/slurm_cluster.sh starts it)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sweep  # noqa: E402

TOTAL = 40960  # steps of each run of the Slurm grid
TINY = "--num-envs 4 --num-steps 128 --eval-seconds 1 --env-groups 2"  # 512 steps per iteration


def run_sweep(*args: str, env: dict[str, str] | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "sweep.py"), *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env=env)  # fmt: skip


def test_the_grid_keeps_the_papers_stage_ratio_and_names_runs_like_the_trainer(tmp_path):
    specs = sweep.grid(["1leg", "2leg_ta50"], [1, 2], 6_000_000, tmp_path, 1_000_000)
    assert [s.name for s in specs[:2]] == ["1leg_ta50_s1", "1leg_ta100_s1"]  # seed-major
    assert len(specs) == (5 + 1) * 2
    cmd = next(s for s in specs if s.experiment == "1leg_te150_ta50").command(cpus=1)
    assert cmd[cmd.index("--curriculum-steps") + 1] == "2000000"  # 2M at T_E, then 4M at T_A
    assert cmd[cmd.index("--t-e") + 1] == "150" and cmd[cmd.index("--cpus") + 1] == "1"
    no_curriculum = next(s for s in specs if s.experiment == "1leg_ta100").command(cpus=1)
    assert "--t-e" not in no_curriculum and "--curriculum-steps" not in no_curriculum
    two_legs_alone = next(s for s in specs if s.experiment == "2leg_ta50").command(cpus=1)  # its reward switch
    assert "--t-e" not in two_legs_alone and two_legs_alone[two_legs_alone.index("--curriculum-steps") + 1] == "2000000"
    own = sweep.grid(["2leg"], [1], 10_000_000, tmp_path, 1_000_000, curriculum_steps=3_000_000)  # the 10M command's
    assert {s.command(cpus=1)[s.command(cpus=1).index("--curriculum-steps") + 1] for s in own} == {"3000000"}
    for s in specs:  # the names are ppo_jump.py's own defaults for these flags
        import ppo_jump

        legs, t_e, t_a = sweep.EXPERIMENTS[s.experiment]
        assert ppo_jump.Args(legs=legs, t_e=t_e, t_a=t_a, seed=s.seed).default_run_name() == s.name


def result(name: str, seed: int, final: float, stable: bool | None = None, finished: bool = True):
    return sweep.RunResult(f"{name}_s{seed}", seed, finished, 100, final, final, False, stable, "passes", 1.0, {})


@pytest.mark.skipif(not hasattr(signal, "SIGPIPE"), reason="no SIGPIPE on this platform")
@pytest.mark.parametrize("script, args", [("sweep.py", ["summary", "results/grid"]),
                                          ("plot_results.py", ["table", "results"])])  # fmt: skip
def test_a_reader_that_goes_away_is_no_traceback(script, args):
    """`python sweep.py summary DIR | head -1`: the pipe closes before the table is written (buffered or not)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen([sys.executable, str(ROOT / script), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT, text=True, env=env)  # fmt: skip
    proc.stdout.close()  # before the child has even imported its modules
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == -signal.SIGPIPE and "Traceback" not in err and "Broken pipe" not in err, err


def test_perturbed_no_falls_are_summed_over_the_runs_whose_report_has_them():
    runs = [result("2leg_te100_ta50", s, 0.4) for s in (1, 2, 3)]
    runs[0].no_fall = {"latency +10 ms": (4, 5)}
    runs[1].no_fall = {"latency +10 ms": (1, 5)}  # run 3: a report from before it had the condition
    assert sweep.no_fall_text(runs, "latency +10 ms") == "5 of 10 (2 runs)"
    assert sweep.no_fall_text(runs[:1], "latency +10 ms") == "4 of 5 (1 run)"
    assert sweep.no_fall_text(runs, "pushes 1 N·s every 3 s") == "-"


def test_claim_verdicts_need_every_seed_on_one_side():
    assert sweep.higher([0.5, 0.6, 0.7], [0.1, 0.2, 0.3]) == "holds"
    assert sweep.higher([0.1, 0.2, 0.3], [0.5, 0.6, 0.7]) == "does not hold"
    assert sweep.higher([0.1, 0.6, 0.3], [0.5, 0.2, 0.7]).startswith("unclear")
    assert sweep.higher([0.9], [0.1, 0.2]).startswith("unclear (fewer")
    assert sweep.higher([0.5, 0.6], [0.1, 0.2]) == "holds, weakly (chance alone: 1 in 6)"  # 2 seeds each
    assert sweep.higher([0.1, 0.2], [0.5, 0.6, 0.7]) == "does not hold, weakly (chance alone: 1 in 10)"
    results = {
        "1leg_ta50": [result("1leg_ta50", s, h) for s, h in ((1, 0.20), (2, 0.25), (3, 0.22))],
        "1leg_ta100": [result("1leg_ta100", s, h) for s, h in ((1, 0.60), (2, 0.70), (3, 0.65))],
        "1leg_ta150": [result("1leg_ta150", s, h) for s, h in ((1, 0.90), (2, 0.95), (3, 0.62))],  # overlaps 100
        "1leg_te100_ta50": [result("1leg_te100_ta50", 1, 0.40), result("1leg_te100_ta50", 2, 0.35),
                            result("1leg_te100_ta50", 3, 9.9, finished=False)],  # unfinished: not counted
        "2leg_te100_ta50": [result("2leg_te100_ta50", s, 0.25, True) for s in (1, 2)],
        "2leg_ta50": [result("2leg_ta50", s, 0.1, False) for s in (1, 2)],
        "2leg_te150_ta50": [result("2leg_te150_ta50", 1, 0.1, False), result("2leg_te150_ta50", 2, 0.2, True)],
    }
    verdicts = [v for _, v, _ in sweep.claims(results)]
    assert verdicts[0].startswith("unclear") and "100→150: unclear" in verdicts[0]
    assert verdicts[1] == "holds, weakly (chance alone: 1 in 10)"  # 0.35-0.40 above 0.20-0.25, 2 seeds against 3
    results["1leg_te100_ta50"][2] = result("1leg_te100_ta50", 3, 0.38)  # the unfinished 9.9 was left out
    assert [v for _, v, _ in sweep.claims(results)][1] == "holds"
    results["1leg_ta150"][2] = result("1leg_ta150", 3, 0.92)
    assert sweep.claims(results)[0][1] == "holds"  # 3 seeds each, every one above the next limit's
    results["1leg_ta50"] = results["1leg_ta50"][:2]
    assert sweep.claims(results)[0][1] == ("holds, weakly (50→100: holds, weakly (chance alone: 1 in 10); "
                                           "100→150: holds)")  # fmt: skip
    assert verdicts[2].startswith("unclear (fewer")  # no 150→50 runs
    assert verdicts[3] == "unclear"  # 100→50 jumps stably in 2 of 2, but 150→50 too in 1 of 2
    results["2leg_te100_ta50"] = [result("2leg_te100_ta50", s, 0.25, s == 1) for s in (1, 2)]
    assert sweep.claims(results)[3][1] == "does not hold"  # 1 of 2 each: 100→50 does no better
    results["2leg_te150_ta50"] = [result("2leg_te150_ta50", s, 0.1, False) for s in (1, 2)]
    results["2leg_te100_ta50"] = [result("2leg_te100_ta50", s, 0.25, True) for s in (1, 2, 3)]
    assert sweep.claims(results)[3][1] == "holds"  # all 3 stable runs on 100->50: chance alone 1 in C(7, 3) = 35
    results["2leg_te100_ta50"][2] = result("2leg_te100_ta50", 3, 0.25, False)
    assert sweep.claims(results)[3][1] == "holds, weakly (chance alone: 1 in 7)"  # 2 of 3: C(7, 2) / C(3, 2)
    results["2leg_te100_ta50"][2] = result("2leg_te100_ta50", 3, 0.25, True)
    for r in results["2leg_te100_ta50"][:2]:
        r.robust = "fails"  # in place at the nominal solve, not at the finer ones
    assert sweep.claims(results)[3][1] == "unclear"  # 1 of 3 pass both: not most seeds
    results["2leg_te150_ta50"][1].robust = "not tested"  # its report is still to come: unknown, not a failure
    assert results["2leg_te150_ta50"][1].jumps_stably is None
    assert sweep.claims(results)[3][1] == "unclear (fewer than 2 finished seeds)"


def test_sample_efficiency_is_the_first_test_at_90_percent_of_the_last():
    import numpy as np

    steps = np.array([0, 1_000_000, 2_000_000, 3_000_000, 4_000_000])
    assert sweep.steps_to_fraction(steps, np.array([0.0, 0.2, 0.46, 0.41, 0.5])) == 2_000_000  # 0.46 >= 0.45
    assert sweep.steps_to_fraction(steps, np.array([0.0, 0.2, 0.44, 0.41, 0.5])) == 4_000_000
    assert sweep.steps_to_fraction(steps, np.array([0.3, 0.1, 0.1, 0.1, 0.1])) == 0  # a drop later: from the start
    assert sweep.steps_to_fraction(steps, np.zeros(5)) is None  # a robot that never jumped learned nothing
    assert sweep.steps_to_fraction(steps[:0], steps[:0].astype(float)) is None


def test_the_summary_says_whether_the_grids_runs_come_from_one_commit():
    """A comparison's runs come from one commit, resumes included: the summary's first line says so, or names them."""
    runs = {"1leg_ta50": [result("1leg_ta50", s, 0.4) for s in (1, 2)]}
    for r in runs["1leg_ta50"]:
        r.commits = sweep.run_commits({"git_commit": "a" * 40, "resumed": [{"git_commit": "a" * 40}]})
    assert sweep.commits_line(runs) == f"Code: all 2 runs, resumes included, trained from commit {'a' * 40}."
    runs["1leg_ta50"][1].commits = sweep.run_commits({"git_commit": "a" * 40, "resumed": [{"git_commit": "b" * 40}]})
    line = sweep.commits_line(runs)
    assert "from 2 commits" in line and "aaaaaaaaaa: 2 runs" in line and "bbbbbbbbbb: 1 run)" in line


def test_claim_numbers_say_how_many_final_tests_fell_beside_the_heights():
    """A verdict compares heights only; the falls of the seeds' final jump tests are shown beside them."""
    results = {e: [result(e, s, h) for s, h in ((1, 0.49), (2, 0.50), (3, 0.47))]
               for e in ("1leg_te100_ta50", "1leg_te150_ta50")}  # fmt: skip
    results["1leg_te150_ta50"][1].fell = results["1leg_te150_ta50"][2].fell = True
    claim, verdict, numbers = sweep.claims(results)[2]
    assert claim.startswith("one leg: 150→50 gains less") and verdict == "unclear (the seeds overlap)"
    assert numbers == "1leg_te100_ta50: 0.487 ± 0.015 m (n=3, 0 fell); 1leg_te150_ta50: 0.487 ± 0.015 m (n=3, 2 fell)"


def test_two_launchers_of_one_folder_keep_each_others_job_records(tmp_path):
    mine = sweep.read_jobs(tmp_path)  # this launcher reads the (empty) records ...
    sweep.write_jobs(tmp_path, {"1leg_ta50_s1": {"launcher": "local", "launcher_pid": 1}}, ["1leg_ta50_s1"])  # another
    mine["1leg_ta50_s2"] = {"launcher": "local", "launcher_pid": 2}
    sweep.write_jobs(tmp_path, mine, ["1leg_ta50_s2"])  # ... and writes its own later
    assert sorted(sweep.read_jobs(tmp_path)) == ["1leg_ta50_s1", "1leg_ta50_s2"]
    assert [p.name for p in tmp_path.iterdir()] == [sweep.JOBS_FILE]  # no temporary file left


def test_a_job_record_of_a_launcher_that_is_gone_is_no_live_job(tmp_path):
    host = __import__("socket").gethostname()
    me = {"launcher": "local", "host": host, "launcher_pid": os.getpid()}  # pytest: not sweep.py
    assert sweep.job_state(Path("."), me) is None  # a reused pid, as after a reboot
    (tmp_path / "sweep.py").write_text("import time\ntime.sleep(60)\n")  # a launcher that waits
    proc = subprocess.Popen([sys.executable, str(tmp_path / "sweep.py")])
    try:
        deadline = time.time() + 30  # until the child has exec'd (before, /proc shows pytest's command line)
        while not sweep.launcher_alive(proc.pid) and time.time() < deadline:
            time.sleep(0.05)
        assert sweep.launcher_alive(proc.pid)
        mine = {"launcher": "local", "host": host, "launcher_pid": proc.pid}
        assert sweep.job_state(Path("."), mine).startswith("queued")
        assert sweep.job_state(Path("."), mine | {"ended": "2026-12-22 07:56:33"}) is None  # its launcher saw it end
    finally:
        proc.kill()
        proc.wait()
    assert not sweep.launcher_alive(proc.pid)
    assert not sweep.launcher_alive(None) and not sweep.launcher_alive(2**22 + 1)


def test_without_slurm_accounting_the_queue_says_whether_a_job_lives(tmp_path, monkeypatch):
    for name, text in (("sacct", "exit 1"), ("squeue", 'echo RUNNING; [ "$3" = 42_1 ]')):  # no accounting
        (tmp_path / name).write_text(f"#!/bin/sh\n{text}\n")
        (tmp_path / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path}{os.pathsep}{os.environ['PATH']}")
    record = {"launcher": "slurm", "job_id": "42_1"}
    assert sweep.slurm_state(tmp_path, "42_1") == "RUNNING"
    assert sweep.job_state(tmp_path, record) == "running (Slurm job 42_1)"  # launch leaves it alone
    assert sweep.slurm_state(tmp_path, "43_0") == "UNKNOWN"


def test_a_run_is_finished_only_once_its_last_checkpoint_has_its_jump_test(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "ckpt_000001024.pt").write_bytes(b"")
    assert sweep.steps_done(tmp_path) == 1024 and not sweep.is_finished(tmp_path, 1024)  # killed before the test
    (tmp_path / "eval.csv").write_text("global_step,max_jump_height,checkpoint\n512,0.1,ckpt_000000512.pt\n")
    assert not sweep.is_finished(tmp_path, 1024)
    with open(tmp_path / "eval.csv", "a") as f:
        f.write("1024,0.2,ckpt_000001024.pt\n")
    assert sweep.is_finished(tmp_path, 1024) and not sweep.is_finished(tmp_path, 2048)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--experiments", "3leg"], "unknown experiment '3leg'"),
        (["--seeds", "-1"], "--seeds must be"),
        (["--experiments"], "--experiments must name one or more of: all, 1leg, 2leg"),
        (["--launcher", "pbs"], "--launcher must be local or slurm"),
        (["--ppo-args=--seed 3"], "--ppo-args may not set --seed"),
        (["--ppo-args=--num-envs '4"], "--ppo-args is not a valid"),
        (["--curriculum-steps", "6000000"], "--curriculum-steps must be >= 0 and below --total-timesteps"),
        (["--seeds", "1", "2", "1"], "--seeds lists 1 more than once"),
        (["--ppo-args=--bogus 1"], "ppo_jump.py refuses 1leg_ta50_s1's command: Unrecognized options: --bogus"),
        (["--ppo-args=--gamma 2"], "ppo_jump.py refuses 1leg_ta50_s1's command: --gamma must be in (0, 1]"),
    ],
)
def test_bad_input_gives_one_line(tmp_path, args, message):
    import settings

    assert sweep.UsageError is settings.UsageError  # one error type for a user's mistake, everywhere
    out = run_sweep("launch", "--out-dir", str(tmp_path), *args)
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_local_grid_runs_skips_what_is_finished_and_resumes_what_was_stopped(tmp_path):
    grid_args = [
        "--experiments",
        "1leg_ta100",
        "1leg_te100_ta50",
        "--seeds",
        "1",
        "--total-timesteps",
        "3072",
        "--save-every",
        "1536",
        "--out-dir",
        str(tmp_path),
        "--cpus-per-job",
        "1",
        "--robustness-seeds",
        "0",
        f"--ppo-args={TINY}",
    ]
    out = run_sweep("launch", *grid_args)
    assert out.returncode == 0, out.stdout + out.stderr
    for name in ("1leg_ta100_s1", "1leg_te100_ta50_s1"):
        assert sweep.steps_done(tmp_path / name) >= 3072, out.stdout
        config = json.loads((tmp_path / name / "config.json").read_text())
        assert config["cpus"] == 1 and config["num_envs"] == 4
    assert json.loads((tmp_path / "1leg_te100_ta50_s1" / "config.json").read_text())["curriculum_steps"] == 1024
    stage = [r.split(",")[2] for r in (tmp_path / "1leg_te100_ta50_s1" / "train.csv").read_text().splitlines()[1:]]
    assert stage[0] == "1" and stage[-1] == "2"

    # again, with one more seed: the finished runs are skipped, only the new one runs
    out = run_sweep("launch", *grid_args[:4], "1", "2", *grid_args[5:])
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1leg_ta100_s1: finished (3,072 steps), skipped" in out.stdout
    assert "1leg_ta100_s2: starts" in out.stdout and sweep.steps_done(tmp_path / "1leg_ta100_s2") >= 3072

    # the same runs with other settings: refused in one line, nothing runs
    out = run_sweep("launch", *grid_args[:-1], "--ppo-args=--num-envs 8 --num-steps 128")
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stdout + out.stderr
    assert "1leg_ta100_s1 was made with other settings" in out.stderr and "--num-envs is 8" in out.stderr

    # a finished run without its robustness report gets it (and only that)
    out = run_sweep("launch", "--experiments", "1leg_ta100", "--seeds", "1", *grid_args[5:-3], "--robustness-seeds",
                    "1", f"--ppo-args={TINY}")  # fmt: skip
    assert out.returncode == 0 and "1leg_ta100_s1: trained; its robustness report runs" in out.stdout, out.stdout
    assert sweep.robustness_is_current(tmp_path / "1leg_ta100_s1")
    assert sweep.steps_done(tmp_path / "1leg_ta100_s1") == 3072

    # a stopped run (SIGTERM to the sweep while its trainer trains) resumes from its checkpoint
    long_args = ["--experiments", "1leg_ta50", "--seeds", "1", "--total-timesteps", "40960", "--save-every", "20480",
                 "--out-dir", str(tmp_path), "--robustness-seeds", "0", f"--ppo-args={TINY}"]  # fmt: skip
    run_dir = tmp_path / "1leg_ta50_s1"
    proc = subprocess.Popen([sys.executable, str(ROOT / "sweep.py"), "launch", *long_args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    deadline = time.time() + 300
    while not (run_dir / "train.csv").exists() or len((run_dir / "train.csv").read_text().splitlines()) < 4:
        assert time.time() < deadline and proc.poll() is None, proc.communicate()[0]
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    text = proc.communicate(timeout=300)[0]
    assert proc.returncode == 130, text
    stopped_at = sweep.steps_done(run_dir)
    assert 0 < stopped_at < 40960 and sweep.live_trainer(run_dir) is None, text
    status = run_sweep("status", str(tmp_path)).stdout
    assert "stopped (launch resumes it)" in status and "1leg_ta100_s1" in status and "finished" in status
    config = json.loads((run_dir / "config.json").read_text())
    (run_dir / "config.json").write_text(json.dumps({**config, "git_commit": "0" * 40}))  # as if started elsewhere
    out = run_sweep("launch", *long_args)
    assert out.returncode == 0 and f"resumes at {stopped_at:,}" in out.stdout, out.stdout + out.stderr
    assert "warning: 1leg_ta50_s1 was started at commit 0000000000, this code is" in out.stderr, out.stderr
    assert sweep.steps_done(run_dir) >= 40960
    resumed = json.loads((run_dir / "config.json").read_text())["resumed"]
    assert [r["global_step"] for r in resumed] == [stopped_at]
    config = json.loads((run_dir / "config.json").read_text())  # the resume rewrote it from the checkpoint's
    (run_dir / "config.json").write_text(json.dumps({**config, "git_commit": "0" * 40}))

    summary = run_sweep("summary", str(tmp_path)).stdout
    assert "| 1leg_ta100 | 2 |" in summary and "| 1leg_ta50 | 1 |" in summary, summary
    assert "trained from 2 commits (" in summary.splitlines()[0] and "0000000000: 1 run" in summary, summary
    row = next(line for line in summary.splitlines() if line.startswith("| 1leg_ta100 |")).split("|")
    assert row[7].strip().endswith("of 1")  # robustness: s1's report counts, s2 has none
    assert [row[k].strip().endswith("of 1 (1 run)") for k in (9, 10, 11)] == [True] * 3, row  # pushes, latency
    assert "one leg: 100→50 beats 50 N·m alone" in summary and "unclear (fewer than 2 finished seeds)" in summary
    assert "finer-solve check at each scheduled checkpoint" not in summary  # no solves.json yet
    final = sweep.steps_done(tmp_path / "1leg_ta100_s1")
    checks = [{"checkpoint": f"ckpt_{final:09d}.pt", "passes": False}]
    (tmp_path / "1leg_ta100_s1" / "solves.json").write_text(json.dumps({"checkpoints": checks}))
    summary = run_sweep("summary", str(tmp_path)).stdout
    assert f"| 1leg_ta100 | s1: fails at all 1 ({final / 1e6:.1f}M); s2: - |" in summary, summary
    config_path = tmp_path / "1leg_ta100_s2" / "config.json"
    config = json.loads(config_path.read_text())
    config_path.write_text(json.dumps({**config, "curriculum_steps": 1234}))  # a plain one-legged run ignores it
    assert "warning" not in run_sweep("summary", str(tmp_path)).stderr
    config_path.write_text(json.dumps({**config, "total_timesteps": 2048}))  # as if made by another grid here
    assert "warning: 1leg_ta100 pools finished runs of different lengths" in run_sweep("summary", str(tmp_path)).stderr


def test_a_backgrounded_launcher_stops_on_sigint_and_a_trainer_stopped_from_outside_stops_the_grid(tmp_path):
    """Started as a script's `launch ... &` does (SIGINT ignored), two runs, one at a time."""
    args = ["launch", "--experiments", "1leg_ta50", "1leg_ta100", "--seeds", "1", "--total-timesteps", "40960",
            "--save-every", "20480", "--out-dir", str(tmp_path), "--jobs", "1", "--cpus-per-job", "1",
            "--robustness-seeds", "0", f"--ppo-args={TINY}"]  # fmt: skip
    first, second = tmp_path / "1leg_ta50_s1", tmp_path / "1leg_ta100_s1"

    def start_and_wait_for_training() -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, str(ROOT / "sweep.py"), *args], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))  # fmt: skip
        def rows() -> int:
            return len((first / "train.csv").read_text().splitlines()) if (first / "train.csv").exists() else 0

        before, deadline = rows(), time.time() + 300
        while sweep.live_trainer(first) is None or rows() < before + 2:  # training, its stop signals in place
            assert time.time() < deadline and proc.poll() is None, proc.communicate()[0]
            time.sleep(0.5)
        return proc

    # SIGINT to the trainer alone: it checkpoints, and the launcher starts no second run
    proc = start_and_wait_for_training()
    os.kill(sweep.live_trainer(first), signal.SIGINT)
    text = proc.communicate(timeout=300)[0]
    assert proc.returncode == 130, text
    assert "starting none of the 1 waiting run(s)" in text and not second.exists(), text
    assert 0 < sweep.steps_done(first) < 40960, text

    # SIGINT to the launcher, which came with SIGINT ignored: its trainer checkpoints, it exits
    proc = start_and_wait_for_training()
    before = sweep.steps_done(first)
    proc.send_signal(signal.SIGINT)
    text = proc.communicate(timeout=300)[0]
    assert proc.returncode == 130 and "stopping: every running trainer writes a checkpoint" in text, text
    assert sweep.live_trainer(first) is None and before <= sweep.steps_done(first) < 40960, text
    assert not second.exists(), text


# ---------------------------------------------------------------------------- a real Slurm
def slurm_env() -> dict[str, str]:
    """Start the one-node cluster of tests/slurm_cluster.sh (or fail saying why); its environment."""
    out = subprocess.run(["bash", str(ROOT / "tests" / "slurm_cluster.sh"), "start"], capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    if out.returncode != 0:
        pytest.fail(f"could not start the test Slurm cluster: {out.stderr.strip() or out.stdout.strip()}")
    conf = out.stdout.strip().split("SLURM_CONF=")[-1].split()[0]
    return {**os.environ, "SLURM_CONF": conf, "PATH": os.environ["PATH"] + ":/usr/sbin"}


def signal_job(env, *cmd: str) -> subprocess.Popen:
    """scontrol requeue / scancel --signal, not waited for: Slurm 22.05 answers a signal to an array task
    "can not be altered now", delivers it anyway, and scancel then retries for minutes. The test checks
    the effect."""
    return subprocess.Popen(list(cmd), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)


@pytest.mark.skipif(os.environ.get("RUN_SLURM_TESTS") != "1",
                    reason="needs a real Slurm: RUN_SLURM_TESTS=1 starts a one-node cluster (tests/slurm_cluster.sh, "
                           "root, Debian packages)")  # fmt: skip
def test_slurm_grid_completes_through_a_requeue_and_a_preemption_warning(tmp_path):
    env = slurm_env()
    grid_args = ["--launcher", "slurm", "--experiments", "1leg_ta100", "1leg_te100_ta50", "--seeds", "1", "2",
                 "--total-timesteps", str(TOTAL), "--save-every", "4096", "--out-dir", str(tmp_path),
                 "--time-min", "60", "--cpus-per-job", "1", "--robustness-seeds", "0",
                 f"--ppo-args={TINY}"]  # fmt: skip
    out = run_sweep("launch", *grid_args, env=env)
    assert out.returncode == 0 and "submitted 4 job(s)" in out.stdout, out.stdout + out.stderr
    jobs = json.loads((tmp_path / "sweep_jobs.json").read_text())
    assert "_" in jobs["1leg_ta100_s1"]["job_id"]  # one array
    try:
        check_the_grid_through_stops(env, tmp_path, jobs, grid_args)
    finally:  # leave no job of a failed test behind on the cluster
        subprocess.run(["scancel", jobs["1leg_ta100_s1"]["job_id"].split("_")[0]], env=env, timeout=60)


def check_the_grid_through_stops(env, tmp_path, jobs, grid_args) -> None:

    # once two runs have a checkpoint mid-run: one is requeued by Slurm (SIGTERM, then requeue), the
    # other gets the warning Slurm sends before a time limit or preemption (SIGUSR2: submitit checkpoints
    # and requeues it)
    victims = {"1leg_ta100_s1": ["scontrol", "requeue"], "1leg_ta100_s2": ["scancel", "--signal=USR2"]}
    stopped_at: dict[str, int] = {}
    signallers = []
    deadline = time.time() + 300
    while len(stopped_at) < len(victims):
        assert time.time() < deadline, run_sweep("status", str(tmp_path), env=env).stdout
        for name, cmd in victims.items():
            done = sweep.steps_done(tmp_path / name)
            if name not in stopped_at and 0 < done < TOTAL // 2 and sweep.live_trainer(tmp_path / name):
                signallers.append(signal_job(env, *cmd, jobs[name]["job_id"]))
                stopped_at[name] = done
        time.sleep(0.2)

    deadline = time.time() + 900  # a requeued job is held about 120 s before it runs again
    while not all(sweep.steps_done(tmp_path / n) >= TOTAL for n in jobs):
        assert time.time() < deadline, run_sweep("status", str(tmp_path), env=env).stdout
        time.sleep(2)
    for p in signallers:
        p.kill()
    status = run_sweep("status", str(tmp_path), env=env).stdout
    assert status.count("finished") + status.count("running") == 4, status
    for name in victims:
        lines = (tmp_path / name / "sweep.log").read_text().splitlines()
        assert len(lines) == 2, lines  # the job ran twice
        resumed = json.loads((tmp_path / name / "config.json").read_text()).get("resumed", [])
        assert resumed and resumed[0]["global_step"] >= stopped_at[name], (name, resumed, stopped_at)
    # run again: everything is finished, nothing is submitted
    out = run_sweep("launch", *grid_args, env=env)
    assert out.returncode == 0 and "nothing to run" in out.stdout, out.stdout


def test_sample_efficiency_and_best_count_the_scheduled_tests_only(tmp_path):
    """A test made where a run was stopped (to resume later) falls at a step that differs from seed to seed with
    the work sessions: the summary leaves it out. Here a stop test at 3.46M already reaches 90 % of the final."""
    run = tmp_path / "1leg_ta50_s1"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "ckpt_030003200.pt").write_bytes(b"")
    config = {"legs": 1, "t_a": 50.0, "total_timesteps": 30_000_000, "save_every": 5_000_000, "batch_size": 4096,
              "seed": 1, "git_commit": "abc"}  # fmt: skip
    (run / "config.json").write_text(json.dumps(config))
    rows = [(0, 0.0), (3_461_120, 0.46), (5_001_216, 0.40), (10_002_432, 0.47), (11_354_112, 0.6),
            (30_003_200, 0.5)]  # fmt: skip
    (run / "eval.csv").write_text("global_step,max_jump_height,fell,checkpoint\n" + "".join(
        f"{s},{h},0,ckpt_{s:09d}.pt\n" for s, h in rows))  # fmt: skip
    result = sweep.read_results(tmp_path)["1leg_ta50"][0]
    assert result.finished and result.final == 0.5
    assert result.to_90 == 10_002_432  # not the stop test at 3.46M
    assert result.best == 0.5  # not the stop test at 11.35M


def test_solves_over_training_reads_solves_json(tmp_path: Path) -> None:
    assert sweep.solves_over_training(tmp_path) == ()  # none yet
    checks = [("ckpt_010002432.pt", False), ("ckpt_005001216.pt", True), ("ckpt_015003648.pt", True)]
    report = {"checkpoints": [{"checkpoint": f"/x/checkpoints/{name}", "passes": ok} for name, ok in checks]}
    (tmp_path / "solves.json").write_text(json.dumps(report))
    solves = sweep.solves_over_training(tmp_path)
    assert solves == ((5_001_216, True), (10_002_432, False), (15_003_648, True))  # in step order
    assert sweep.solves_text(solves, 15_003_648) == "passes at 5.0, 15.0M, not at 10.0M"
    assert sweep.solves_text(solves[:1], 5_001_216) == "passes at all 1 (5.0M)"
    assert sweep.solves_text(solves[1:2], 30_003_200) == "fails at all 1 (10.0M) (an older table: to 10.0M of 30.0M)"
    assert sweep.solves_text(()) == "-"
    (tmp_path / "solves.json").write_text("{broken")
    assert sweep.solves_over_training(tmp_path) == ()
