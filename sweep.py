"""The paper's experiment grid over seeds, on this machine or on a Slurm cluster (through submitit).

    python sweep.py launch --experiments 1leg --seeds 1 2 3 --total-timesteps 6000000
    python sweep.py launch --experiments 2leg --seeds 1 2 --total-timesteps 10000000 --curriculum-steps 3000000
    python sweep.py launch --launcher slurm --partition cpu --time-min 240 --cpus-per-job 4
    python sweep.py status runs/grid

Every run is one `ppo_jump.py` run in OUT_DIR/<experiment>_s<seed>/, with the paper's 1:2 ratio of the
curriculum's stages kept at any scale: `--total-timesteps 6000000` gives 2M steps at T_E and 4M at T_A
(`--curriculum-steps` sets stage 1 instead).

`launch` is idempotent: a finished run is skipped, an unfinished one resumes from its last
checkpoint (`--resume`), a run already queued or running is left alone. Run it again after a crash,
a reboot or a changed `--seeds` list. With `--launcher local` it runs the jobs on this machine, as
many at once as `--jobs` (default: the cores divided by `--cpus-per-job`), each told its CPU budget,
and waits for them (Ctrl-C stops them: each writes a checkpoint). With `--launcher slurm` it
submits one job array and returns; a job warned by Slurm before its time limit or a preemption
(SIGUSR2, 90 s ahead) stops its trainer, which writes a checkpoint, and requeues itself; the
requeued job resumes the run. A job that Slurm stops and requeues with SIGTERM (`scontrol requeue`,
preemption in REQUEUE mode) resumes the same way. `status` prints the grid: steps done, last jump
test, robustness report, state. `summary` aggregates the finished runs per experiment (mean +- std over
seeds of the final and best jump-test height, falls, robustness, wall time), how many steps each run
took to reach 90 % of its final jump height (its scheduled jump tests only, not those made where a run was
stopped to resume later), and a verdict on each of the paper's claims.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tyro

from settings import UsageError

REPO = Path(__file__).resolve().parent
TRAINER = REPO / "ppo_jump.py"

# The README's experiment table: name -> (legs, T_E or None, T_A). A run is named <name>_s<seed>, as
# ppo_jump.py names it by default.
EXPERIMENTS: dict[str, tuple[int, float | None, float]] = {
    "1leg_ta50": (1, None, 50.0),
    "1leg_ta100": (1, None, 100.0),
    "1leg_ta150": (1, None, 150.0),
    "1leg_te100_ta50": (1, 100.0, 50.0),
    "1leg_te150_ta50": (1, 150.0, 50.0),
    "2leg_te100_ta50": (2, 100.0, 50.0),
    "2leg_ta50": (2, None, 50.0),
    "2leg_te150_ta50": (2, 150.0, 50.0),
}
GROUPS = {"all": list(EXPERIMENTS), "1leg": [e for e in EXPERIMENTS if e.startswith("1leg")],
          "2leg": [e for e in EXPERIMENTS if e.startswith("2leg")]}  # fmt: skip
JOBS_FILE = "sweep_jobs.json"  # OUT_DIR/sweep_jobs.json: run name -> the job last submitted for it
LOCAL_TIMEOUT_MIN = 60 * 24 * 365  # submitit's local jobs time out after 5 min unless told otherwise


# ============================================================================ the grid
def repo_relative(path: str | Path) -> str:
    """A path as the commands (run in the repository) write it: relative when it lies inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(REPO)) if p.is_relative_to(REPO) else str(p)


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid: an experiment, a seed and the step budget."""

    experiment: str
    seed: int
    total_timesteps: int
    out_dir: str  # absolute
    save_every: int
    extra_args: tuple[str, ...] = ()
    robustness_seeds: int = 5  # the robustness report of the final checkpoint, from this many reset seeds; 0: none
    curriculum_steps: int = 0  # steps at T_E (two legs: the reward tightens a seventh of the rest later); 0: a third

    @property
    def name(self) -> str:
        return f"{self.experiment}_s{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir) / self.name

    def command(self, cpus: int) -> list[str]:
        """The ppo_jump.py command of this run (with --resume: it starts afresh when there is nothing to resume)."""
        legs, t_e, t_a = EXPERIMENTS[self.experiment]
        cmd = [sys.executable, TRAINER.name, "--legs", str(legs), "--t-a", f"{t_a:g}"]  # run in REPO
        if t_e is not None:  # the paper's 10M + 20M, scaled: a third of the run at T_E
            cmd += ["--t-e", f"{t_e:g}"]
        if t_e is not None or legs == 2:  # two legs without the curriculum too: their reward tightens from it on
            cmd += ["--curriculum-steps", str(self.curriculum_steps or round(self.total_timesteps / 3))]
        cmd += ["--total-timesteps", str(self.total_timesteps), "--seed", str(self.seed),
                "--results-dir", repo_relative(self.out_dir), "--run-name", self.name,
                "--save-every", str(self.save_every), "--cpus", str(cpus), *self.extra_args, "--resume"]  # fmt: skip
        return cmd

    def robustness_command(self, cpus: int) -> list[str]:
        """evaluate.py's robustness report of the final checkpoint (finer solves, perturbations, 5 reset seeds)."""
        ckpt = self.run_dir / "checkpoints" / f"ckpt_{latest_checkpoint_step(self.run_dir):09d}.pt"
        return [sys.executable, "evaluate.py", "robustness", repo_relative(ckpt), "--seeds",
                str(self.robustness_seeds), "--jobs", str(cpus)]  # fmt: skip


def grid(experiments: list[str], seeds: list[int], total_timesteps: int, out_dir: Path, save_every: int,
         extra_args: tuple[str, ...] = (), robustness_seeds: int = 5,
         curriculum_steps: int = 0) -> list[RunSpec]:  # fmt: skip
    names: list[str] = []
    for e in experiments:
        if e in GROUPS:
            names += [n for n in GROUPS[e] if n not in names]
        elif e in EXPERIMENTS:
            names += [e] if e not in names else []
        else:
            raise UsageError(f"unknown experiment {e!r}; allowed: {', '.join([*GROUPS, *EXPERIMENTS])}")
    if not names:
        raise UsageError(f"--experiments must name one or more of: {', '.join([*GROUPS, *EXPERIMENTS])}")
    if not seeds or any(s < 0 for s in seeds):
        raise UsageError(f"--seeds must be one or more integers >= 0, got {seeds}")
    if len(set(seeds)) < len(seeds):
        twice = sorted({s for s in seeds if seeds.count(s) > 1})
        raise UsageError(f"--seeds lists {', '.join(map(str, twice))} more than once: each seed is one run folder")
    if total_timesteps < 3:
        raise UsageError(f"--total-timesteps must be >= 3 (a third of it is the curriculum's first stage), "
                         f"got {total_timesteps}")  # fmt: skip
    if not 0 <= curriculum_steps < total_timesteps:
        raise UsageError(f"--curriculum-steps must be >= 0 and below --total-timesteps ({total_timesteps:,}; 0: a "
                         f"third of it), got {curriculum_steps:,}")  # fmt: skip
    if save_every <= 0:
        raise UsageError(f"--save-every must be > 0, got {save_every}")
    if robustness_seeds < 0:
        raise UsageError(f"--robustness-seeds must be >= 0 (0: no report), got {robustness_seeds}")
    out = str(out_dir.resolve())
    # seed-major: a grid stopped halfway has every experiment of the first seeds
    return [RunSpec(n, s, total_timesteps, out, save_every, tuple(extra_args), robustness_seeds, curriculum_steps)
            for s in seeds for n in names]  # fmt: skip


# ============================================================================ the state of a run
def latest_checkpoint_step(run_dir: Path) -> int | None:
    steps = [int(p.stem.split("_")[1]) for p in (run_dir / "checkpoints").glob("ckpt_*.pt")]
    return max(steps) if steps else None


def last_jump_test(run_dir: Path) -> dict[str, float] | None:
    """The last row of the run's eval.csv (the jump test of its latest checkpoint), as numbers; None if none."""
    import plot_results

    table = plot_results.read_csv_table(run_dir / "eval.csv")
    return {k: float(v[-1]) for k, v in table.items()} if plot_results.table_length(table) else None


def stable_in_place(test: dict[str, float]) -> bool | None:
    """jumptest.jumps_stably of a logged jump test; None for a log from before the stability columns."""
    import jumptest

    if not all(math.isfinite(test.get(k, math.nan)) for k in ("apex_tilt_deg", "yaw_drift_deg")):
        return None
    return jumptest.jumps_stably({**test, "fell": test["fell"] > 0})


def steps_done(run_dir: Path) -> int:
    """Steps of the latest checkpoint (what a resume continues from); 0 when there is none."""
    return latest_checkpoint_step(run_dir) or 0


def is_finished(run_dir: Path, total_timesteps: int) -> bool:
    """Trained to the end, and its last checkpoint has its jump test in eval.csv (a run killed between the
    two is not: its resume runs the missing test and stops)."""
    done = steps_done(run_dir)
    if done < total_timesteps:
        return False
    try:
        with open(run_dir / "eval.csv", newline="") as f:
            return any(row.get("checkpoint") == f"ckpt_{done:09d}.pt" for row in csv.DictReader(f))
    except OSError:
        return False


def robustness_is_current(run_dir: Path) -> bool:
    """Whether robustness.json is the report of the run's latest checkpoint."""
    try:
        report = json.loads((run_dir / "robustness.json").read_text())
        return Path(report["checkpoint"]).name == f"ckpt_{latest_checkpoint_step(run_dir):09d}.pt"
    except (OSError, ValueError, KeyError, TypeError):
        return False


def resume_problem(spec: RunSpec) -> str | None:
    """Why ppo_jump.py would refuse to resume this run with the sweep's flags (None: it would not)."""
    import contextlib
    import io

    import ppo_jump
    import settings

    if not latest_checkpoint_step(spec.run_dir):
        return None  # nothing to resume: the run starts afresh
    try:
        saved = json.loads((spec.run_dir / "config.json").read_text())
        argv = spec.command(1)[2:]
        args = tyro.cli(ppo_jump.Args, args=argv)
        with contextlib.redirect_stdout(io.StringIO()):
            settings.resume_settings(args, saved, given_flags=settings.flags_given(argv, ppo_jump.Args))
    except UsageError as e:
        return str(e)
    except (OSError, ValueError) as e:
        return f"its config.json is unreadable ({e})"
    return None


def live_trainer(run_dir: Path) -> int | None:
    """The pid of a ppo_jump.py process training `run_dir` on this machine, if any."""
    from runfolder import RUNS_DIR

    target = str(run_dir.resolve())
    for f in RUNS_DIR.glob("*.run"):
        try:
            pid = int(f.stem)
            if f.read_text().strip() == target:
                os.kill(pid, 0)
                return pid
        except (ValueError, OSError):
            continue
    return None


# ============================================================================ the job
def _die_with_parent() -> None:
    """In the trainer's process: get SIGTERM (checkpoint, exit) if the job process dies first."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def current_job_id() -> str:
    try:
        import submitit

        return str(submitit.JobEnvironment().job_id)  # "123_4" for a task of an array
    except Exception:  # not inside a submitit job
        return "-"


class TrainJob:
    """The submitit job of one run: runs ppo_jump.py (resuming what is there) and waits for it.

    Checkpointable in submitit's sense: when the job is warned (SIGUSR2) before a time limit or a
    preemption, `checkpoint` stops the trainer (it writes a checkpoint at the end of its iteration)
    and hands submitit the same job to requeue, which then resumes the run."""

    def __init__(self, spec: RunSpec, cpus: int) -> None:
        self.spec, self.cpus = spec, cpus
        self._proc: subprocess.Popen | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {"spec": self.spec, "cpus": self.cpus}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.spec, self.cpus, self._proc = state["spec"], state["cpus"], None

    def __call__(self) -> dict[str, Any]:
        spec = self.spec
        spec.run_dir.mkdir(parents=True, exist_ok=True)
        t0 = time.time()
        if not is_finished(spec.run_dir, spec.total_timesteps):
            self._run(spec.command(self.cpus))
        done = steps_done(spec.run_dir)
        if done < spec.total_timesteps:  # stopped by a signal: a requeue or the next launch resumes it
            return {"run": spec.name, "state": "stopped", "steps": done, "seconds": round(time.time() - t0, 1)}
        if spec.robustness_seeds and not robustness_is_current(spec.run_dir):
            self._run(spec.robustness_command(self.cpus))
        return {"run": spec.name, "state": "finished", "steps": done, "seconds": round(time.time() - t0, 1)}

    def _run(self, cmd: list[str]) -> None:
        spec = self.spec
        print(f"{time.strftime('%Y-%m-%d %H:%M:%S')} on {socket.gethostname()}: {' '.join(cmd)}", flush=True)
        with (spec.run_dir / "sweep.log").open("a") as log:  # one line per command the job starts (requeues too)
            log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {socket.gethostname()} job {current_job_id()}: "
                      f"{' '.join(cmd)}\n")  # fmt: skip
        self._proc = subprocess.Popen(cmd, cwd=REPO, preexec_fn=_die_with_parent)
        try:
            rc = self._proc.wait()
        except BaseException:  # Ctrl-C, a cancel: let the trainer write its checkpoint first
            self._stop_trainer()
            raise
        finally:
            self._proc = None
        if rc != 0:
            raise RuntimeError(f"{spec.name}: {Path(cmd[1]).name} exited with code {rc} at step "
                               f"{steps_done(spec.run_dir):,}; see its output above and {spec.run_dir}")  # fmt: skip

    def _stop_trainer(self) -> None:
        proc = self._proc
        if proc is None:
            return
        try:
            os.kill(proc.pid, signal.SIGTERM)  # the trainer finishes its iteration and checkpoints
            os.waitpid(proc.pid, 0)  # (not proc.wait(): this may run inside a signal handler during one)
        except (ProcessLookupError, ChildProcessError):
            pass

    def checkpoint(self, *args: Any, **kwargs: Any):
        import submitit

        self._stop_trainer()
        return submitit.helpers.DelayedSubmission(TrainJob(self.spec, self.cpus))


# ============================================================================ job records
def read_jobs(out_dir: Path) -> dict[str, dict[str, Any]]:
    try:
        return json.loads((out_dir / JOBS_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def write_jobs(out_dir: Path, jobs: dict[str, dict[str, Any]], changed: list[str]) -> None:
    """Record the jobs of the runs `changed` (from `jobs`) and keep every other record as the file has it now:
    another launcher of the same folder may have written its own since this one read the file."""
    out_dir.mkdir(parents=True, exist_ok=True)
    records = read_jobs(out_dir) | {name: jobs[name] for name in changed}
    tmp = out_dir / f".{JOBS_FILE}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(records, indent=1, sort_keys=True))
    os.replace(tmp, out_dir / JOBS_FILE)


SLURM_ACTIVE = {"PENDING", "RUNNING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED", "CONFIGURING", "COMPLETING",
                "RESIZING", "SUSPENDED", "SIGNALING", "STAGE_OUT"}  # fmt: skip


def slurm_state(out_dir: Path, job_id: str) -> str:
    """Slurm's state of a job from its accounting (sacct); without accounting, from the queue (squeue: a job
    still pending or running, which is what decides whether launch leaves it alone); "UNKNOWN" if neither
    can be read."""
    for cmd in (["sacct", "-n", "-X", "-P", "-o", "State", "-j", job_id], ["squeue", "-h", "-j", job_id, "-o", "%T"]):
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.TimeoutExpired):  # no Slurm here: say so rather than fail
            continue
        if out.returncode == 0 and out.stdout.split():
            return out.stdout.split()[0]
    return "UNKNOWN"


def job_state(out_dir: Path, record: dict[str, Any] | None) -> str | None:
    """ "queued", "running" or None (no live job) for the job last submitted for a run."""
    if not record:
        return None
    if record["launcher"] == "slurm":
        state = slurm_state(out_dir, record["job_id"]).split()[0]
        if state == "RUNNING":
            return f"running (Slurm job {record['job_id']})"
        if state in SLURM_ACTIVE:
            return f"queued (Slurm job {record['job_id']}, {state})"
        return None
    # local: queued while the launcher that holds it is alive and has not seen it end (the trainer's pid file
    # says when it trains)
    alive = record.get("host") == socket.gethostname() and launcher_alive(record.get("launcher_pid"))
    if alive and "ended" not in record:
        return f"queued (local launcher, pid {record['launcher_pid']})"
    return None


def launcher_alive(pid: Any) -> bool:
    """Whether the launcher `pid` still runs: the process exists and, where /proc says what it runs, it runs
    sweep.py (after a reboot its number may well belong to another program, and the run is not queued)."""
    try:
        os.kill(int(pid), 0)
    except (TypeError, ValueError, OSError):
        return False
    try:
        argv = Path(f"/proc/{int(pid)}/cmdline").read_bytes().split(b"\0")
    except OSError:  # no /proc (macOS): the pid alone
        return True
    return any(os.path.basename(a) == b"sweep.py" for a in argv) or b"-m\0sweep\0" in b"\0".join(argv) + b"\0"


# ============================================================================ launch
@dataclass
class LaunchArgs:
    """Run (or resume) every run of the grid that is not finished; skip the rest."""

    experiments: list[str] = field(default_factory=lambda: ["all"])
    """experiment names of the README's table (1leg_ta50 1leg_ta100 1leg_ta150 1leg_te100_ta50 1leg_te150_ta50
    2leg_te100_ta50 2leg_ta50 2leg_te150_ta50), or the groups all, 1leg, 2leg"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds of every experiment"""
    total_timesteps: int = 6_000_000
    """steps per run; a curriculum spends a third at T_E (the paper's 10M + 20M is 30000000)"""
    curriculum_steps: int = 0
    """steps at T_E of a curriculum run (two legs, with or without one: the reward tightens a seventh of the
    remaining steps after it, 4M of 10M at 3M); 0: a third of
    --total-timesteps"""
    out_dir: Path = Path("runs/grid")
    """the grid's folder: one run folder per experiment and seed, the job records, submitit's logs"""
    save_every: int = 1_000_000
    """checkpoint and 30-s jump test every this many steps (and at the end)"""
    robustness_seeds: int = 5
    """after training, the robustness report of the final checkpoint from this many reset seeds (finer solves,
    perturbations; robustness.md/.json in the run folder); 0: none"""
    ppo_args: str = ""
    """more ppo_jump.py flags for every run, as one string, written with = (--ppo-args="--num-envs 32");
    kept in each config.json"""
    launcher: str = "local"
    """local (this machine) or slurm"""
    cpus_per_job: int = 1
    """CPU cores of each job (its ppo_jump.py --cpus)"""
    jobs: int = 0
    """local: jobs at once; 0: this machine's cores // --cpus-per-job"""
    partition: str | None = None
    """slurm: the partition (default: the cluster's default)"""
    time_min: int = 240
    """slurm: each job's time limit in minutes; a run longer than that is checkpointed and requeued"""
    array_parallelism: int = 64
    """slurm: jobs of the array that run at once"""
    max_requeues: int = 20
    """slurm: how often a job may be requeued at its time limit before it gives up (resubmit with launch)"""
    dry_run: bool = False
    """print what would be run, run nothing"""


def cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def check_launch(args: LaunchArgs) -> list[RunSpec]:
    if args.launcher not in ("local", "slurm"):
        raise UsageError(f"--launcher must be local or slurm, got {args.launcher!r}")
    if args.cpus_per_job <= 0 or args.jobs < 0:
        raise UsageError(f"--cpus-per-job must be > 0 and --jobs >= 0, got {args.cpus_per_job} and {args.jobs}")
    if args.time_min <= 0 or args.array_parallelism <= 0 or args.max_requeues < 0:
        raise UsageError("--time-min and --array-parallelism must be > 0, --max-requeues >= 0")
    try:
        extra = tuple(shlex.split(args.ppo_args))
    except ValueError as e:
        raise UsageError(f"--ppo-args is not a valid command-line string: {e}") from None
    owned = {"--legs", "--t-a", "--t-e", "--curriculum-steps", "--total-timesteps", "--seed", "--results-dir",
             "--run-name", "--save-every", "--cpus", "--resume"}  # fmt: skip
    clash = sorted({a.split("=")[0] for a in extra} & owned)
    if clash:
        raise UsageError(f"--ppo-args may not set {', '.join(clash)}: the sweep sets them (use its own flags)")
    specs = grid(args.experiments, args.seeds, args.total_timesteps, args.out_dir, args.save_every, extra,
                 args.robustness_seeds, args.curriculum_steps)
    for spec in specs:  # what ppo_jump.py would refuse, refused here, not in every job (on Slurm after its wait)
        check_trainer_args(spec)
    return specs


def check_trainer_args(spec: RunSpec) -> None:
    """Parse and check the run's ppo_jump.py command as ppo_jump.py would; a one-line UsageError if it refuses."""
    import contextlib
    import dataclasses
    import io

    import ppo_jump
    import settings

    out = io.StringIO()
    with contextlib.redirect_stderr(out), contextlib.redirect_stdout(out):
        try:
            args = tyro.cli(ppo_jump.Args, args=spec.command(1)[2:])
        except SystemExit:
            lines = [line.strip() for line in out.getvalue().splitlines() if line.strip()]
            why = lines[2] if len(lines) > 2 else "see python ppo_jump.py --help"  # tyro: title, rule, message
            raise UsageError(f"--ppo-args: ppo_jump.py refuses {spec.name}'s command: {why}") from None
    try:
        settings.check_args(args)
        settings.resolve_run_config(dataclasses.asdict(args))  # the run's whole configuration, as the trainer's
    except UsageError as e:
        raise UsageError(f"--ppo-args: ppo_jump.py refuses {spec.name}'s command: {e}") from None


def run_launch(args: LaunchArgs) -> int:
    from runfolder import git_commit

    specs = check_launch(args)
    out_dir = Path(specs[0].out_dir)
    jobs = read_jobs(out_dir)
    todo: list[RunSpec] = []
    here = git_commit()
    for spec in specs:
        done = steps_done(spec.run_dir)
        live = job_state(out_dir, jobs.get(spec.name))
        pid = live_trainer(spec.run_dir)
        problem = resume_problem(spec)
        if problem:
            why = problem.split("; ")[0].removeprefix("--resume: ")
            raise UsageError(f"{spec.name} was made with other settings than this sweep's ({why}); give the sweep "
                             "the run's settings, or use another --out-dir")  # fmt: skip
        finished = is_finished(spec.run_dir, spec.total_timesteps)
        if finished and (not spec.robustness_seeds or robustness_is_current(spec.run_dir)):
            print(f"{spec.name}: finished ({done:,} steps), skipped")
        elif live or pid:
            print(f"{spec.name}: {live or f'training (pid {pid})'}, left alone")
        else:
            what = "resumes at " + f"{done:,}" if done else "starts"
            if finished:
                what = "trained; its robustness report runs"
            print(f"{spec.name}: {what} ({spec.total_timesteps:,} steps)")
            if done and not finished:
                started = json.loads((spec.run_dir / "config.json").read_text()).get("git_commit")
                if started and started != here:
                    print(f"  warning: {spec.name} was started at commit {started[:10]}, this code is "
                          f"{here[:10]}: a grid's runs, resumes included, come from one commit", file=sys.stderr)
            todo.append(spec)
    if not todo:
        print("nothing to run")
        return 0
    if args.dry_run:
        for spec in todo:
            print(" ".join(spec.command(args.cpus_per_job)))
        return 0
    folder = out_dir / ".submitit"
    if args.launcher == "slurm":
        return launch_slurm(args, todo, folder, jobs)
    return launch_local(args, todo, folder, jobs)


def launch_slurm(args: LaunchArgs, todo: list[RunSpec], folder: Path, jobs: dict[str, dict[str, Any]]) -> int:
    import submitit

    ex = submitit.SlurmExecutor(folder=folder / "%j", max_num_timeout=args.max_requeues)
    params: dict[str, Any] = dict(time=args.time_min, cpus_per_task=args.cpus_per_job, ntasks_per_node=1,
                                  array_parallelism=args.array_parallelism, job_name="ranger_sweep",
                                  signal_delay_s=90)  # fmt: skip
    if args.partition:
        params["partition"] = args.partition
    ex.update_parameters(**params)
    try:
        with ex.batch():
            submitted = [ex.submit(TrainJob(spec, args.cpus_per_job)) for spec in todo]
    except Exception as e:  # sbatch missing or refusing: one line
        raise UsageError(f"Slurm refused the job array ({type(e).__name__}: {str(e).strip().splitlines()[-1][:300]})"
                         ) from None  # fmt: skip
    for spec, job in zip(todo, submitted):
        jobs[spec.name] = {"launcher": "slurm", "job_id": job.job_id, "submitted": time.strftime("%Y-%m-%d %H:%M:%S")}
        print(f"{spec.name}: Slurm job {job.job_id}")
    write_jobs(Path(todo[0].out_dir), jobs, [spec.name for spec in todo])
    print(f"submitted {len(submitted)} job(s); `python sweep.py status {todo[0].out_dir}` shows the grid")
    return 0


def launch_local(args: LaunchArgs, todo: list[RunSpec], folder: Path, jobs: dict[str, dict[str, Any]]) -> int:
    import submitit

    at_once = args.jobs or max(1, cpu_count() // args.cpus_per_job)
    print(f"local: {len(todo)} job(s), {at_once} at a time, {args.cpus_per_job} CPU(s) each")
    ex = submitit.LocalExecutor(folder=folder / "%j")
    ex.update_parameters(timeout_min=LOCAL_TIMEOUT_MIN)
    pending, running, failed = list(todo), [], []
    out_dir = Path(todo[0].out_dir)

    def interrupt(signum, frame):  # SIGTERM (kill, timeout) stops the grid like Ctrl-C
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    signal.signal(signal.SIGINT, interrupt)  # also where it came ignored: a shell script's `launch ... &`
    stopped_outside = False  # a trainer stopped by someone else's signal: start no more runs
    for spec in todo:  # a second launch leaves them to this one
        jobs[spec.name] = {"launcher": "local", "host": socket.gethostname(), "launcher_pid": os.getpid(),
                           "submitted": time.strftime("%Y-%m-%d %H:%M:%S")}  # fmt: skip
    write_jobs(out_dir, jobs, [spec.name for spec in todo])
    try:
        while pending or running:
            while pending and len(running) < at_once:
                spec = pending.pop(0)
                job = ex.submit(TrainJob(spec, args.cpus_per_job))
                jobs[spec.name] |= {"job_id": job.job_id, "started": time.strftime("%Y-%m-%d %H:%M:%S")}
                write_jobs(out_dir, jobs, [spec.name])
                running.append((spec, job))
                print(f"{spec.name}: started (local job {job.job_id}, log {job.paths.stdout})", flush=True)
            time.sleep(2.0)
            for spec, job in [r for r in running if r[1].done()]:
                running.remove((spec, job))
                jobs[spec.name]["ended"] = time.strftime("%Y-%m-%d %H:%M:%S")  # status: no longer queued
                write_jobs(out_dir, jobs, [spec.name])
                try:
                    res = job.result()
                    print(f"{spec.name}: {res['state']} at {res['steps']:,} steps", flush=True)
                    if res["state"] == "stopped":
                        stopped_outside = True
                        if pending:
                            print(f"{spec.name} was stopped from outside: starting none of the {len(pending)} "
                                  f"waiting run(s); `launch` again resumes the grid", flush=True)  # fmt: skip
                        pending.clear()
                except Exception as e:  # the job's own error, already in its log
                    failed.append(spec.name)
                    msg = str(e).strip().splitlines()
                    print(f"{spec.name}: failed ({msg[-1][:200] if msg else type(e).__name__}); log "
                          f"{job.paths.stderr}", flush=True)  # fmt: skip
    except KeyboardInterrupt:
        print("\nstopping: every running trainer writes a checkpoint; `launch` again resumes them", flush=True)
        for spec, _job in running:  # the trainer itself: a background job may ignore the SIGINT of cancel()
            pid = live_trainer(spec.run_dir)
            if pid:
                os.kill(pid, signal.SIGTERM)
        for spec, job in running:
            while live_trainer(spec.run_dir):
                time.sleep(0.5)
            print(f"{spec.name}: stopped at {steps_done(spec.run_dir):,} steps", flush=True)
            for _ in range(20):  # the job returns by itself once its trainer is gone
                if job.done():
                    break
                time.sleep(0.5)
            else:
                job.cancel()
        return 130
    if failed:
        print(f"{len(failed)} run(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 130 if stopped_outside else 0


# ============================================================================ status
@dataclass
class StatusArgs:
    """The grid's runs: steps done, the last jump test, state."""

    out_dir: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="OUT_DIR")] = Path("runs/grid")
    """the grid's folder (launch's --out-dir)"""


def jump_test_summary(run_dir: Path) -> str:
    test = last_jump_test(run_dir)
    if test is None:
        return "-"
    flights = round(test["num_jumps"])
    text = (f"{test['max_jump_height']:.3f} m, {flights} flight{'' if flights == 1 else 's'}, "
            f"{'fell' if test['fell'] > 0 else 'no fall'}{', stable' if stable_in_place(test) else ''}")  # fmt: skip
    return f"{text} (at {test['global_step']:,.0f})"


def robustness_summary(run_dir: Path) -> str:
    import plot_results

    text = plot_results.robustness_text(run_dir).split(" (")[0]
    if text != "not tested" and not robustness_is_current(run_dir):
        text += " (an older checkpoint)"
    return text


def run_status(args: StatusArgs) -> int:
    out_dir = args.out_dir
    if not out_dir.is_dir():
        raise UsageError(f"{out_dir} is not a folder (launch writes its runs into --out-dir, default runs/grid)")
    jobs = read_jobs(out_dir)
    names = sorted({p.parent.name for p in out_dir.glob("*/config.json")} | set(jobs))
    if not names:
        print(f"{out_dir}: no runs yet")
        return 0
    rows = []
    for name in names:
        run_dir = out_dir / name
        try:
            config = json.loads((run_dir / "config.json").read_text())
            total = int(config["total_timesteps"])
        except (OSError, ValueError, KeyError):
            config, total = {}, 0
        done = steps_done(run_dir)
        pid = live_trainer(run_dir)
        live = job_state(out_dir, jobs.get(name))
        if pid:
            state = f"training (pid {pid})"
        elif total and is_finished(run_dir, total):
            state = "finished" if not live else f"finished; its job is still {live.split(' (')[0]} (the report)"
        elif live:
            state = live
        elif done:
            state = "stopped (launch resumes it)"
        else:
            state = "not started" if not config else "started, no checkpoint yet"
        progress = f"{done:,} / {total:,}" if total else f"{done:,}"
        rows.append((name, progress, jump_test_summary(run_dir), robustness_summary(run_dir), state))
    head = ("run", "steps (checkpointed)", "last jump test", "robustness", "state")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    for r in [head, tuple("-" * w for w in widths), *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return 0


# ============================================================================ summary
@dataclass
class SummaryArgs:
    """The grid's results per experiment (mean +- std over seeds) and a verdict on each of the paper's claims,
    as Markdown (README). Counts finished runs only."""

    out_dir: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="OUT_DIR")] = Path("runs/grid")
    """the grid's folder (launch's --out-dir)"""


@dataclass
class RunResult:
    name: str
    seed: int
    finished: bool
    steps: int
    final: float  # jump height of the last jump test (the final checkpoint, at T_A) [m]
    best: float  # highest jump height of the run's scheduled jump tests (plot_results.scheduled_tests) [m]
    fell: bool  # in the last jump test
    stable: bool | None  # the last jump test is a stable jump in place (None: not logged)
    robust: str  # "passes", "fails", "no jump to test", "not tested"
    minutes: float  # training wall time
    no_fall: dict[str, tuple[int, int]]  # perturbation condition -> (tests without a fall, tests), current report
    setup: tuple[int, int] = (0, 0)  # (total steps, staged_steps) of config.json
    to_90: int | None = None  # steps to the first scheduled jump test at 90 % of the final one's (steps_to_fraction)
    commits: tuple[str, ...] = ()  # the git commits that trained it: the start's, then each resume's
    solves: tuple[tuple[int, bool], ...] = ()  # (step, passes) per checkpoint of solves.json (evaluate.py solves)

    @property
    def jumps_stably(self) -> bool | None:
        """The two-legged criterion: its last jump test is a stable jump in place and its robustness
        report passes the finer-solve check (None: unknown, the test did not log stability or the last
        checkpoint has no robustness report yet)."""
        if self.stable is None or self.robust == "not tested":
            return None
        return self.stable and self.robust == "passes"


def perturbed_no_falls(run_dir: Path) -> dict[str, tuple[int, int]]:
    """(tests without a fall, tests) per perturbation condition (pushes, latency) of the run's current
    robustness report; empty for a report made before the report had them, or no current report."""
    import evaluate

    if not robustness_is_current(run_dir):
        return {}
    try:
        report = json.loads((run_dir / "robustness.json").read_text())
        return {name: (sum(not t["fell"] for t in c["tests"]), len(c["tests"]))
                for name, c in report["conditions"].items() if name in evaluate.PERTURBATIONS}  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def solves_over_training(run_dir: Path) -> tuple[tuple[int, bool], ...]:
    """(step, passes the finer-solve check) for each checkpoint of the run's solves.json (`evaluate.py solves`),
    in step order; empty when it has none or it is unreadable."""
    import evaluate

    try:
        return tuple(sorted((int(Path(name).stem.split("_")[1]), ok)
                            for name, ok in evaluate.solves_checkpoints(run_dir).items()))  # fmt: skip
    except (ValueError, IndexError):  # a checkpoint name not of the trainer's
        return ()


def solves_text(solves: tuple[tuple[int, bool], ...], steps_done: int = 0) -> str:
    """e.g. "passes at 5.0, 10.0, 15.0M, not at 20.0, 25.0, 30.0M"; "-" for none. A table that ends before
    the run's last checkpoint (`steps_done`) says so."""
    if not solves:
        return "-"

    def steps(ok: bool) -> str:
        return ", ".join(f"{step / 1e6:.1f}" for step, passes in solves if passes == ok) + "M"

    passing = sum(ok for _, ok in solves)
    if passing in (0, len(solves)):
        text = f"{'passes' if passing else 'fails'} at all {len(solves)} ({steps(bool(passing))})"
    else:
        text = f"passes at {steps(True)}, not at {steps(False)}"
    last = solves[-1][0]
    return text + (f" (an older table: to {last / 1e6:.1f}M of {steps_done / 1e6:.1f}M)" if last < steps_done else "")


def steps_to_fraction(steps: np.ndarray, heights: np.ndarray, fraction: float = 0.9) -> int | None:
    """Sample efficiency: the step of the first jump test whose height reaches `fraction` of the last test's
    (None: no test, or a last height of 0, which any test reaches)."""
    if len(heights) == 0 or not heights[-1] > 0:
        return None
    return int(steps[int(np.argmax(heights >= fraction * heights[-1]))])


def staged_steps(config: dict[str, Any]) -> int:
    """The steps before the run's second stage (its torque switch, or, for a plain run, the reward switch its
    stage-1 length sets); 0 for a plain run whose reward does not tighten (one leg), where they change nothing."""
    if config.get("t_e") is None and not config.get("switch_env_kwargs"):
        return 0
    return int(config.get("curriculum_steps") or 0)


def run_commits(config: dict) -> tuple[str, ...]:
    """The commits that trained a run, from its config.json: the start's, then each resume's."""
    found = [config.get("git_commit"), *(r.get("git_commit") for r in config.get("resumed", []))]
    return tuple(c for c in found if c)


def commits_line(results: dict[str, list[RunResult]]) -> str:
    """One line on the code the grid's runs were trained with: a comparison's runs come from one commit."""
    runs = [r for rs in results.values() for r in rs]
    used = Counter(c for r in runs for c in dict.fromkeys(r.commits))  # runs per commit
    if not used:
        return "Code: no run records its commit."
    if len(used) == 1:
        return f"Code: all {len(runs)} runs, resumes included, trained from commit {next(iter(used))}."
    counted = used.most_common()
    parts = "; ".join(f"{c[:10]}: {n} run{'s' if n > 1 else ''}" for c, n in counted[:3])
    more = f"; {len(counted) - 3} more" if len(counted) > 3 else ""
    return (f"Code: the {len(runs)} runs were trained from {len(used)} commits ({parts}{more}), not one: "
            f"each run's config.json names its own (git_commit, resumed).")


def read_results(out_dir: Path) -> dict[str, list[RunResult]]:
    """Every run of the grid folder, by experiment name."""
    import plot_results

    by_experiment: dict[str, list[RunResult]] = {}
    for run in plot_results.load_runs(out_dir):
        experiment, _, seed = run.folder.name.rpartition("_s")
        if experiment not in EXPERIMENTS or not seed.isdigit() or plot_results.table_length(run.eval) == 0:
            continue
        ev = run.eval
        last = {k: float(v[-1]) for k, v in ev.items()}
        stable = stable_in_place(last)
        total = int(run.config.get("total_timesteps", 0))
        done = steps_done(run.folder)
        robust = plot_results.robustness_text(run.folder).split(" (")[0]
        if robust != "not tested" and not robustness_is_current(run.folder):
            robust = "not tested"  # a report of an earlier checkpoint
        scheduled = plot_results.on_schedule(run).eval  # the tests at the same steps for every seed
        heights = plot_results.column(scheduled, "max_jump_height")
        by_experiment.setdefault(experiment, []).append(RunResult(
            run.folder.name, int(seed), bool(total) and is_finished(run.folder, total), done, last["max_jump_height"],
            float(np.nanmax(heights)) if len(heights) else last["max_jump_height"], last["fell"] > 0, stable, robust,
            plot_results.training_seconds(run.train) / 60, perturbed_no_falls(run.folder),
            (total, staged_steps(run.config)),
            steps_to_fraction(plot_results.column(scheduled, "global_step"), heights),
            run_commits(run.config), solves_over_training(run.folder)))  # fmt: skip
    return {e: sorted(by_experiment[e], key=lambda r: r.seed) for e in EXPERIMENTS if e in by_experiment}


def mean_std(xs: list[float], unit: str = " m", fmt: str = ".3f") -> str:
    if not xs:
        return "-"
    if len(xs) == 1:
        return f"{xs[0]:{fmt}}{unit}"
    return f"{np.mean(xs):{fmt}} ± {np.std(xs, ddof=1):{fmt}}{unit}"


def rated(verdict: str, orders: int) -> str:
    """`verdict`, said to be weak where chance alone would give the same outcome more often than once in 20
    (once in `orders`)."""
    return verdict if orders >= 20 else f"{verdict}, weakly (chance alone: 1 in {orders})"


def higher(a: list[float], b: list[float]) -> str:
    """Verdict on "a is higher than b" over seeds: every seed of a above every seed of b ("holds"), every
    one below ("does not hold"), else "unclear". Were a and b alike, chance alone would order them so once in
    C(n_a + n_b, n_a): 1 in 20 with 3 seeds each, which a plain verdict needs; with fewer (1 in 6 for 2 and
    2, 1 in 10 for 2 and 3) it is said to be weak."""
    if len(a) < 2 or len(b) < 2:
        return "unclear (fewer than 2 finished seeds)"
    if min(a) > max(b) or max(a) < min(b):
        return rated("holds" if min(a) > max(b) else "does not hold", math.comb(len(a) + len(b), len(a)))
    return "unclear (the seeds overlap)"


def claims(results: dict[str, list[RunResult]]) -> list[tuple[str, str, str]]:
    """(claim, verdict, the numbers behind it) for the paper's four comparisons (Sect. 5)."""

    def done(e: str) -> list[RunResult]:
        return [r for r in results.get(e, []) if r.finished]

    def final(e: str) -> list[float]:
        return [r.final for r in done(e)]

    def numbers(*es: str) -> str:  # the heights decide; the falls are beside them, for the reader
        return "; ".join(f"{e}: {mean_std(final(e))} (n={len(done(e))}, {sum(r.fell for r in done(e))} fell)"
                         for e in es)

    out = []
    v1, v2 = higher(final("1leg_ta100"), final("1leg_ta50")), higher(final("1leg_ta150"), final("1leg_ta100"))
    both = f"(50→100: {v1}; 100→150: {v2})"
    if v1 == v2:
        verdict = v1
    elif v1.startswith("does not hold") or v2.startswith("does not hold"):
        verdict = f"does not hold {both}"
    elif v1.startswith("holds") and v2.startswith("holds"):  # one of them weakly
        verdict = f"holds, weakly {both}"
    else:
        verdict = f"unclear {both}"
    out.append(("one leg: a higher limit jumps higher (50 < 100 < 150 N·m; paper 0.226, 0.663, 0.920 m)", verdict,
                numbers("1leg_ta50", "1leg_ta100", "1leg_ta150")))  # fmt: skip
    out.append(("one leg: 100→50 beats 50 N·m alone (paper 0.391 vs 0.236 m)",
                higher(final("1leg_te100_ta50"), final("1leg_ta50")), numbers("1leg_te100_ta50", "1leg_ta50")))
    out.append(("one leg: 150→50 gains less than 100→50 (paper: +32 % over 50 N·m alone, against 0.236 → 0.391 m, "
                "which it calls +39 %)",
                higher(final("1leg_te100_ta50"), final("1leg_te150_ta50")),
                numbers("1leg_te100_ta50", "1leg_te150_ta50")))  # fmt: skip

    def stable(e: str) -> tuple[int, int]:
        rs = [r for r in done(e) if r.jumps_stably is not None]
        return sum(bool(r.jumps_stably) for r in rs), len(rs)

    (k1, n1), others = stable("2leg_te100_ta50"), [stable("2leg_ta50"), stable("2leg_te150_ta50")]
    if n1 < 2 or any(n < 2 for _, n in others):
        v4 = "unclear (fewer than 2 finished seeds)"
    elif 2 * k1 > n1 and all(k == 0 for k, _ in others):
        # were stability alike in all three, the k1 stable runs would all fall on 100->50 once in
        # C(n, k1) / C(n1, k1) (n: the finished runs of all three)
        v4 = rated("holds", math.comb(n1 + sum(n for _, n in others), k1) // math.comb(n1, k1))
    elif k1 == 0 or any(k / n >= k1 / n1 for k, n in others):
        v4 = "does not hold"
    else:
        v4 = "unclear"
    out.append(("two legs: a stable jump in place (that passes the finer-solve check) only with 100→50 (not "
                "with 50 alone or 150→50)", v4,
                "; ".join(f"{e}: {k} of {n} stable and passing" for e, (k, n) in
                          zip(("2leg_te100_ta50", "2leg_ta50", "2leg_te150_ta50"), [(k1, n1), *others]))))  # fmt: skip
    return out


# What the paper says of how fast each experiment learns (its Fig. 6 curves give no numbers)
PAPER_EFFICIENCY = {"1leg_ta50": "stable jumping by 5M steps", "1leg_ta100": "stable jumping within 2.5M steps",
                    "1leg_ta150": "stable jumping within 2.5M steps"}


def count_of(flags: list[bool]) -> str:
    return f"{sum(flags)} of {len(flags)}" if flags else "-"


def no_fall_text(runs: list[RunResult], condition: str) -> str:
    """Jump tests that did not fall under `condition`, over the finished runs whose report has it."""
    counts = [r.no_fall[condition] for r in runs if condition in r.no_fall]
    if not counts:
        return "-"
    runs_text = f"{len(counts)} run" + ("s" if len(counts) > 1 else "")
    return f"{sum(k for k, _ in counts)} of {sum(n for _, n in counts)} ({runs_text})"


def summary_markdown(out_dir: Path) -> str:
    import evaluate
    import plot_results

    results = read_results(out_dir)
    if not results:
        raise UsageError(f"{out_dir}: no grid runs with a jump test yet (launch writes them)")
    perturbations = list(evaluate.PERTURBATIONS)
    lines = [commits_line(results), "",
             "| experiment | finished runs | final jump test | best jump test | final tests that fell | "
             "stable in place | robustness report passes | both | "
             + " | ".join(f"{p.split(' every ')[0]}: tests without a fall" for p in perturbations)
             + " | training time per run | paper, 30M steps |",
             "| --- " * (10 + len(perturbations)) + "|"]  # fmt: skip
    for e, rs in results.items():
        done = [r for r in rs if r.finished]
        setups = sorted({r.setup for r in done})
        if len(setups) > 1:  # one out-dir, two grids: their seeds are not one experiment
            print(f"warning: {e} pools finished runs of different lengths (total, stage-1 steps: "
                  f"{', '.join(f'{t:,}, {c:,}' for t, c in setups)}); give each length its own --out-dir",
                  file=sys.stderr)  # fmt: skip
        legs, t_e, t_a = EXPERIMENTS[e]
        unfinished = len(rs) - len(done)
        count = f"{len(done)}" + (f" (+{unfinished} unfinished)" if unfinished else "")
        stable = [r.stable for r in done if r.stable is not None]
        both = [bool(r.jumps_stably) for r in done if r.jumps_stably is not None]
        tested = [r for r in done if r.robust != "not tested"]
        lines.append(
            f"| {e} | {count} | {mean_std([r.final for r in done])} | {mean_std([r.best for r in done])} | "
            f"{count_of([r.fell for r in done])} | {count_of(stable)} | "
            f"{count_of([r.robust == 'passes' for r in tested])} | {count_of(both)} | "
            + "".join(f"{no_fall_text(done, p)} | " for p in perturbations)
            + f"{mean_std([r.minutes for r in done], ' min', '.0f')} | "
            f"{plot_results.PAPER_RESULTS.get((legs, t_e, t_a), '-')} |"
        )
    lines += ["", "| experiment | steps (stage 1 included) to the first scheduled jump test at 90 % of the "
              "final one's height, per finished seed | mean | the paper (Sect. 5) |",
              "| --- | --- | --- | --- |"]  # fmt: skip
    for e, rs in results.items():
        reached = [(r.seed, r.to_90) for r in rs if r.finished]
        per_seed = ", ".join(f"s{seed}: " + ("-" if n is None else f"{n / 1e6:.2f}M") for seed, n in reached)
        known = [n / 1e6 for _, n in reached if n is not None]
        lines.append(f"| {e} | {per_seed or '-'} | {mean_std(known, 'M', '.2f')} | {PAPER_EFFICIENCY.get(e, '-')} |")
    if any(r.solves for rs in results.values() for r in rs):
        lines += ["", "| experiment | the finer-solve check at each scheduled checkpoint, per finished seed "
                      f"(`evaluate.py solves`: a nominal replay jumps, none falls at the trained solve, at "
                      f"{' or '.join(evaluate.FINER_SOLVES)}, and the heights there are within "
                      f"{100 * evaluate.SOLVE_TOLERANCE:.0f} % of the nominal ones) |", "| --- | --- |"]  # fmt: skip
        lines += [f"| {e} | " + "; ".join(f"s{r.seed}: {solves_text(r.solves, r.steps)}" for r in done) + " |"
                  for e, rs in results.items() if (done := [r for r in rs if r.finished])]  # fmt: skip
    lines += ["", "| the paper's claim | verdict | final jump test, mean ± std over finished seeds "
                  "(n, how many fell) |", "| --- | --- | --- |"]  # fmt: skip
    lines += [f"| {c} | {v} | {n} |" for c, v, n in claims(results)]
    return "\n".join(lines)


def run_summary(args: SummaryArgs) -> int:
    if not args.out_dir.is_dir():
        raise UsageError(f"{args.out_dir} is not a folder (launch writes its runs into --out-dir, default runs/grid)")
    print(summary_markdown(args.out_dir))
    return 0


# ============================================================================ main
COMMANDS = {"launch": (LaunchArgs, run_launch), "status": (StatusArgs, run_status),
            "summary": (SummaryArgs, run_summary)}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in COMMANDS:
        print(__doc__)
        if argv and argv[0] not in ("-h", "--help"):
            print(f"error: the first argument must be one of {', '.join(COMMANDS)}, got {argv[0]!r}", file=sys.stderr)
            return 2
        return 0
    cls, fn = COMMANDS[argv[0]]
    args = tyro.cli(cls, args=argv[1:], prog=f"sweep.py {argv[0]}", description=cls.__doc__)
    try:
        return fn(args)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    if hasattr(signal, "SIGPIPE"):  # a reader that goes away (`| head`) ends this quietly, as any Unix tool
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    sys.exit(main())
