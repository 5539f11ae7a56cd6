"""README.md stays true: its equation table names functions that exist, every flag has one role, and its
generated tables are what their commands print."""

from __future__ import annotations

import importlib
import re
import sys
from dataclasses import fields
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ppo_jump  # noqa: E402


def equation_table() -> list[str]:
    text = (ROOT / "README.md").read_text()
    table = text.split("## Where each equation of the paper lives", 1)[1].split("\n\n", 2)[1]
    return re.findall(r"`((?:ppo_jump|ranger_env|evaluate)\.[A-Za-z_.]+)`", table)


def test_every_function_in_the_equation_table_exists():
    names = equation_table()
    assert len(names) >= 10
    for name in names:
        module, *path = name.split(".")
        obj = importlib.import_module(module)
        for part in path:
            assert hasattr(obj, part), f"README names {name}, which does not exist"
            obj = getattr(obj, part)
        assert callable(obj), name


def test_every_flag_is_experiment_learning_or_run_only():
    experiment = {"legs", "t_a", "t_e", "curriculum_steps", "total_timesteps", "seed", "env_kwargs", "save_every",
                  "switch_env_kwargs", "reward_switch_steps", "init_from"}  # fmt: skip
    learning, run_only = set(ppo_jump.PPO_SETTINGS), set(ppo_jump.RUN_ONLY_FLAGS)
    assert not (experiment & learning or experiment & run_only or learning & run_only)
    assert {f.name for f in fields(ppo_jump.Args)} == experiment | learning | run_only


def test_generated_blocks_are_what_their_commands_print():
    """The README's tables of results (run table, grid status and summary, bounds) are regenerated, not typed:
    checked on the committed tree (`git archive HEAD`), so neither a run writing into results/ nor an ignored
    file (a launcher's job list, a live run's lock) changes the answer."""
    import subprocess

    sys.path.insert(0, str(ROOT / "tools"))
    import readme_blocks

    names = [b[0] for b in readme_blocks.blocks((ROOT / "README.md").read_text(encoding="utf-8"))]
    assert names == ["table", "grid", "summary", "bounds"], names
    if subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True).returncode != 0:
        pytest.skip("not a git checkout: the committed tree cannot be checked")
    with readme_blocks.snapshot("HEAD") as head:
        done = subprocess.run([sys.executable, "tools/readme_blocks.py", "--check"], cwd=head, capture_output=True,
                              text=True)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr


def test_staged_blocks_are_made_from_the_index_and_unstaged_edits_are_kept(tmp_path):
    import shutil
    import subprocess

    def git(*args):
        return subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", *args], cwd=tmp_path, check=True,
                              capture_output=True, text=True)  # fmt: skip

    (tmp_path / "tools").mkdir()
    shutil.copy(ROOT / "tools" / "readme_blocks.py", tmp_path / "tools")
    (tmp_path / "n.txt").write_text("1")
    readme = "intro\n<!-- n: python -c \"print(open('n.txt').read())\" -->\nold\n<!-- end of n -->\n"
    (tmp_path / "README.md").write_text(readme)
    git("init", "-q")
    git("add", ".")
    (tmp_path / "n.txt").write_text("2")  # a run writing after the files were staged
    tool = [sys.executable, "tools/readme_blocks.py", "--staged"]
    assert subprocess.run(tool, cwd=tmp_path, capture_output=True).returncode == 0
    assert (tmp_path / "README.md").read_text() == readme.replace("old", "1")  # the staged n.txt, not the new one
    (tmp_path / "README.md").write_text("edited, not staged\n" + readme)
    refused = subprocess.run(tool, cwd=tmp_path, capture_output=True, text=True)
    assert refused.returncode == 2 and "not staged" in refused.stdout
    assert (tmp_path / "README.md").read_text().startswith("edited, not staged")
