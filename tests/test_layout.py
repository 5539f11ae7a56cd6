"""The layout keeps its promises: the restructured trainer gives the numbers it gave before, imports point one
way (no cycles), one error type serves every user mistake, and the bad inputs a user meets get one line."""

from __future__ import annotations

import ast
import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
sys.path.insert(0, str(ROOT))

from runfolder import WALL_CLOCK_COLUMNS, machine  # noqa: E402

TINY = ["--t-e", "100", "--t-a", "50", "--total-timesteps", "4096", "--curriculum-steps", "2048", "--num-envs", "4",
        "--num-steps", "256", "--env-groups", "2", "--num-workers", "2", "--save-every", "2048", "--eval-seconds", "2",
        "--no-tensorboard"]  # fmt: skip

# Each robot's defaults when the rows were recorded (they changed after: settings.GAMMA,
# settings.TRAIN_ENV_DEFAULTS, ranger_env.ROBOT_DEFAULTS); the same settings give the same numbers.
RECORDED_DEFAULTS = {1: ["--gamma", "0.995", "--init-action", "zero", "--env-kwargs", json.dumps(
    {"h_stimulus": 0.05, "p_fall": 100.0, "observe_spot": False, "spot_radius": None, "soft_gates": False})],
    2: ["--env-kwargs", json.dumps({"p_fall": 300.0})]}


def run_cli(*args: str, script: str = "ppo_jump.py") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, script, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in csv.DictReader(f)]


@pytest.mark.parametrize("legs", [1, 2])
def test_tiny_curriculum_runs_give_the_rows_recorded_before_the_restructuring(tmp_path, legs):
    """train.csv and eval.csv of a tiny curriculum run with two workers, against rows recorded with the code before
    the trainer was split into modules (tests/data/tiny_machine.json names the commit). Float sums differ between
    CPUs and BLAS builds, so the rows are only comparable on a machine like the one that wrote them."""
    recorded = json.loads((DATA / "tiny_machine.json").read_text())
    here = machine()
    if (here["cpu"], here["numpy_blas"]) != (recorded["cpu"], recorded["numpy_blas"]):
        pytest.skip(f"rows recorded on {recorded['cpu']} ({recorded['numpy_blas']}), this is {here['cpu']} "
                    f"({here['numpy_blas']}): reruns elsewhere agree only statistically")  # fmt: skip
    done = run_cli("--legs", str(legs), *TINY, *RECORDED_DEFAULTS[legs], "--results-dir", str(tmp_path),
                   "--run-name", "tiny")  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    for kind in ("train", "eval"):
        got, want = rows(tmp_path / "tiny" / f"{kind}.csv"), rows(DATA / f"tiny_{legs}leg_{kind}.csv")
        assert len(got) == len(want)
        for a, b in zip(got, want):
            assert a == b, {k: (a[k], b.get(k)) for k in a if a[k] != b.get(k)}


def local_imports(path: Path, modules: set[str]) -> set[str]:
    """The project modules a file imports, at the top or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found & modules - {path.stem}


def test_no_import_cycles():
    files = {p.stem: p for p in ROOT.glob("*.py")}
    graph = {name: local_imports(path, set(files)) for name, path in files.items()}
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            assert state.get(nxt) != 1, "import cycle: " + " -> ".join([*path, node, nxt])
            if nxt not in state:
                visit(nxt, [*path, node])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [])
    assert "evaluate" not in graph["ppo_jump"] and "ppo_jump" not in graph["ranger_env"]


def test_one_error_type_for_user_mistakes():
    import bound
    import evaluate
    import plot_results
    import ppo_jump
    import settings
    import sweep

    for module in (bound, evaluate, plot_results, ppo_jump, sweep):
        assert module.UsageError is settings.UsageError if hasattr(module, "UsageError") else True
    assert plot_results.InputError is settings.UsageError
    defined = [p.name for p in ROOT.glob("*.py") if "class UsageError" in p.read_text() or "class InputError" in
               p.read_text()]  # fmt: skip
    assert defined == ["settings.py"]


def test_every_tool_resolves_a_run_through_one_function():
    """settings.resolve_run_config is the one place: the others call it, and none keeps a copy of its own."""
    import settings

    assert "resolve_run_config(" in settings.resolve_args.__code__.co_names or "resolve_run_config" in (
        ROOT / "settings.py").read_text().split("def resolve_args", 1)[1]  # the trainer's: through resolve_args
    assert "resolve_args(" in (ROOT / "ppo_jump.py").read_text()
    for name in ("evaluate.py", "bound.py", "plot_results.py", "sweep.py"):
        assert "resolve_run_config(" in (ROOT / name).read_text(), name
    for path in ROOT.glob("*.py"):
        text = path.read_text()
        assert "def env_config_of" not in text and "resolved_config(" not in text or path.name in ("settings.py",
                                                                                                 "ranger_env.py")


@pytest.fixture(scope="module")
def one_leg_checkpoint(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ckpt")
    done = run_cli("--legs", "1", "--t-a", "50", "--total-timesteps", "512", "--num-envs", "2", "--num-steps", "256",
                   "--env-groups", "1", "--num-workers", "0", "--eval-seconds", "0.2", "--no-tensorboard",
                   "--results-dir", str(out), "--run-name", "one")  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return out / "one"


def test_the_robot_of_a_jump_test_is_the_checkpoints_own(one_leg_checkpoint):
    """The old `ppo_jump.py --legs 2 --jump-test` of a one-legged checkpoint tested one leg without a word; now the
    jump test is evaluate.py's, which takes the robot from the checkpoint and has no --legs to contradict it."""
    ckpt = sorted((one_leg_checkpoint / "checkpoints").glob("*.pt"))[-1]
    old = run_cli("--legs", "2", "--jump-test", str(ckpt))
    assert old.returncode == 2 and "python evaluate.py jump-test" in old.stderr and "Traceback" not in old.stderr
    done = run_cli("jump-test", str(ckpt), "--seconds", "0.2", "--legs", "2", script="evaluate.py")
    assert done.returncode == 2 and "Traceback" not in done.stderr and "--legs" in done.stderr


def test_a_checkpoint_whose_config_and_weights_disagree_is_one_line(one_leg_checkpoint, tmp_path):
    import torch

    ckpt_path = sorted((one_leg_checkpoint / "checkpoints").glob("*.pt"))[-1]
    ckpt = torch.load(ckpt_path, weights_only=True)
    ckpt["config"]["legs"] = 2  # a one-legged network under a two-legged config
    bad = tmp_path / "ckpt_000000512.pt"
    torch.save(ckpt, bad)
    done = run_cli("jump-test", str(bad), "--seconds", "0.2", script="evaluate.py")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr[-1500:]
    assert done.stderr.startswith("error: ") and done.stderr.strip().count("\n") == 0, done.stderr


def test_resuming_a_run_that_does_not_exist_says_a_new_run_starts(tmp_path):
    done = run_cli("--legs", "1", "--t-a", "50", "--total-timesteps", "512", "--num-envs", "2", "--num-steps", "256",
                   "--env-groups", "1", "--num-workers", "0", "--eval-seconds", "0.2", "--no-tensorboard",
                   "--results-dir", str(tmp_path), "--run-name", "nothing_here", "--resume")  # fmt: skip
    assert done.returncode == 0, done.stderr[-1500:]
    assert "holds no run to continue" in done.stdout and "starting a new run" in done.stdout


def test_the_old_jump_test_flag_points_to_evaluate():
    done = run_cli("--jump-test", "x.pt")
    assert done.returncode == 2 and "python evaluate.py jump-test" in done.stderr and "Traceback" not in done.stderr


def test_training_refuses_probe_only_env_settings(tmp_path):
    done = run_cli("--env-kwargs", '{"obs_noise": 0.01}', "--results-dir", str(tmp_path))
    assert done.returncode == 2 and "obs_noise" in done.stderr and done.stderr.strip().count("\n") == 0
