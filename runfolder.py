"""A training run's folder and its bookkeeping: the lock, the CPU budget, config.json (with where and how it was
made), the CSV logs, atomic checkpoints, the stop signals, and what a resume repairs.

    RUN_DIR/config.json    every setting, resolved, and the command, commit, versions and machine
    RUN_DIR/train.csv      one row per PPO iteration (TRAIN_COLUMNS)
    RUN_DIR/eval.csv       one row per checkpoint: its 30-s jump test (EVAL_COLUMNS)
    RUN_DIR/checkpoints/   ckpt_<global step>.pt
"""

from __future__ import annotations

import csv
import json
import os
import platform
import shlex
import signal
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

try:
    import fcntl  # Linux and macOS: the run folder's lock
except ImportError:  # Windows: no lock
    fcntl = None

import numpy as np
import torch

from ranger_env import REWARD_TERMS
from settings import UsageError, resume_settings
from vecenv import STOP_SIGNALS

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


def cpu_setup(args: Any) -> str:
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
        unpack(path)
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


def git_commit(checkout: Path | None = None) -> str:
    """The commit of this code (or of another checkout), "-dirty" if the code differs from it."""
    where = checkout or Path(__file__).parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=where)
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                text=True, cwd=where).stdout.splitlines()  # fmt: skip
        # "-dirty": the code differs from the commit (edits of results/ and of Markdown files do not count)
        dirty = [line for line in status if not (line[3:].startswith("results/") or line.endswith(".md"))]
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except OSError:
        return "unknown"


def machine() -> dict[str, Any]:
    """Where a run's numbers come from: the CPU and the thread setup of its linear algebra. Float sums differ
    between CPUs and BLAS builds, so a rerun elsewhere differs from the first iteration on."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    blas = np.show_config(mode="dicts").get("Build Dependencies", {}).get("blas", {})
    return {
        "cpu": model,
        "cpus": os.cpu_count(),
        "arch": platform.machine(),
        "torch_parallel": torch.__config__.parallel_info().splitlines()[-1].strip(),  # "ATen parallel backend: ..."
        "torch_threads": torch.get_num_threads(),
        "mkl": torch.backends.mkl.is_available(),
        "numpy_blas": f"{blas.get('name', '?')} {blas.get('version', '')}".strip(),
        "thread_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
    }


def provenance(argv: list[str]) -> dict[str, Any]:
    """The command, commit, versions and machine of a run, for its config.json."""
    import gymnasium
    import pybullet

    return {
        "command": "python " + shlex.join(argv),
        "git_commit": git_commit(),
        "versions": {"python": platform.python_version(), "torch": str(torch.__version__), "numpy": np.__version__,
                     "gymnasium": gymnasium.__version__, "pybullet": pybullet.getAPIVersion()},  # fmt: skip
        "machine": machine(),
    }


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write atomically (config.json): a kill leaves the old file or the new one."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


def repair_logs(found: list[Path], global_step: int, batch_size: int, train_log: CsvLog, eval_log: CsvLog,
                jump_test_row: Callable[[dict[str, Any]], dict[str, Any]]) -> None:  # fmt: skip
    """On resume: say which train.csv rows the checkpoint covers but the file lost, and run the jump tests a
    kill interrupted (their checkpoints exist, their eval.csv rows do not) with `jump_test_row(checkpoint)`."""
    steps_logged = {int(float(r["global_step"])) for r in train_log.read_rows()}
    lost = [k for k in range(batch_size, global_step + 1, batch_size) if k not in steps_logged]
    if lost:  # e.g. an OS crash after the checkpoint was synced but before the CSV reached the disk
        print(f"warning: train.csv lacks {len(lost)} row(s) that the checkpoint covers (first at step "
              f"{lost[0]:,}); they cannot be recovered and stay a gap in the log", flush=True)  # fmt: skip
    tested = {r["checkpoint"] for r in eval_log.read_rows()}
    missing = []
    for path in found:
        if path.name not in tested:
            missing.append({**jump_test_row(load_checkpoint(path)), "checkpoint": path.name})
            print(f"jump test of {path.name}, missing from eval.csv: done", flush=True)
    if missing:
        eval_log.add_sorted(missing)


def mean_or_none(xs: list[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


def fmt_eta(seconds: float) -> str:
    seconds = int(max(0, seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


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


def open_run(args: Any, run_dir: Path, given_flags: frozenset[str] | None) -> tuple[dict | None, list[Path]]:
    """A new run, or the last checkpoint of the run to resume (whose settings `args` then takes); and the
    checkpoints found. A folder left by a run killed before its first checkpoint is cleared."""
    found = sorted((run_dir / "checkpoints").glob("ckpt_*.pt"))
    if args.resume and found:
        start_ckpt = load_checkpoint(found[-1])
        if start_ckpt.get("slimmed"):
            raise UsageError(f"{found[-1]} was slimmed for the repository (no optimizer state): it replays, but a "
                             "run cannot go on from it; start a new run with --run-name")  # fmt: skip
        resume_settings(args, start_ckpt["config"], start_ckpt["global_step"], given_flags)
        return start_ckpt, found
    if found:
        raise UsageError(f"{run_dir} already holds a run: pass --resume to continue it or --run-name for a new one")
    if any(p.name != ".lock" for p in run_dir.iterdir()):  # killed before its first checkpoint: nothing to keep
        print(f"{run_dir} has no checkpoint yet (a run stopped before its first one): starting it afresh", flush=True)
        for name in ("train.csv", "eval.csv", "config.json"):
            (run_dir / name).unlink(missing_ok=True)
        for events in run_dir.glob("events.out.tfevents.*"):
            events.unlink()
    return None, found


def unpack(path: Path) -> None:
    """A log packed by `pack_run` (PATH.xz) back to PATH, for a run that goes on."""
    packed = path.with_name(path.name + ".xz")
    if packed.is_file() and not path.exists():
        import lzma

        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(lzma.open(packed).read())
        os.replace(tmp, path)
        packed.unlink()


def pack_run(run_dir: Path, slim_checkpoints: bool = False) -> None:
    """Make a finished run light for the repository: train.csv -> train.csv.xz (plot_results.py and sweep.py read
    it as it is; a resume unpacks it), and with `slim_checkpoints`, its checkpoints without the optimizer state
    (they replay, but cannot be resumed)."""
    import lzma

    log = run_dir / "train.csv"
    if log.is_file():
        packed = log.with_name(log.name + ".xz")
        with lzma.open(packed.with_name(packed.name + ".tmp"), "wb", preset=9) as f:
            f.write(log.read_bytes())
        os.replace(packed.with_name(packed.name + ".tmp"), packed)
        log.unlink()
    for ckpt in sorted((run_dir / "checkpoints").glob("ckpt_*.pt")) if slim_checkpoints else []:
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
        if "optimizer" in state:
            state.pop("optimizer")
            state["slimmed"] = True
            save_checkpoint(ckpt, state)
