"""README.md and docs/ stay true: the equation table names functions that exist, every flag has one role,
the generated tables (README.md and docs/*.md) are what their commands print, and the relative links lead
to files that exist."""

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
import settings  # noqa: E402


def equation_table() -> list[str]:
    text = (ROOT / "README.md").read_text()
    table = text.split("## Where each equation of the paper lives", 1)[1].split("\n\n", 2)[1]
    return re.findall(r"`((?:ppo_jump|ranger_env|jumptest|evaluate|settings)\.[A-Za-z_.]+)`", table)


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
                  "switch_env_kwargs", "reward_switch_steps"}  # fmt: skip
    learning, run_only = set(settings.PPO_SETTINGS), set(settings.RUN_ONLY_FLAGS)
    assert not (experiment & learning or experiment & run_only or learning & run_only)
    assert {f.name for f in fields(ppo_jump.Args)} == experiment | learning | run_only


def test_generated_blocks_are_what_their_commands_print():
    """The tables of results (run table, grid status and summary, bounds; in docs/results.md) are regenerated,
    not typed: checked on the committed tree (`git archive HEAD`), so neither a run writing into results/ nor an ignored
    file (a launcher's job list, a live run's lock) changes the answer."""
    import subprocess

    sys.path.insert(0, str(ROOT / "tools"))
    import readme_blocks

    files = readme_blocks.documents(ROOT)
    names = [b[0] for f in files for b in readme_blocks.blocks(f.read_text(encoding="utf-8"), str(f))]
    assert sorted(names) == sorted({"table", "grid", "summary", "bounds"}), names  # each once, in whichever file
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


def github_anchor(heading: str) -> str:
    """The id GitHub gives a Markdown heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_relative_links_lead_to_files_and_anchors_that_exist():
    """Every relative link and image of README.md and docs/*.md names a file of the tree, and an anchor
    (`choices.md#rotor-inertia`) names a heading or an `<a id>` of that file."""
    sys.path.insert(0, str(ROOT / "tools"))
    import readme_blocks

    broken = []
    for doc in readme_blocks.documents(ROOT):
        text = re.sub(r"```.*?```", "", doc.read_text(encoding="utf-8"), flags=re.S)  # not inside code blocks
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):
                continue  # a URL
            path, _, anchor = target.partition("#")
            file = (doc.parent / path).resolve() if path else doc
            where = f"{doc.relative_to(ROOT)}: {target}"
            if not file.exists():
                broken.append(f"{where} (no such file)")
            elif anchor and file.suffix == ".md":
                body = file.read_text(encoding="utf-8")
                ids = {github_anchor(h) for h in re.findall(r"^#+ (.*)$", body, flags=re.M)}
                ids |= set(re.findall(r'<a id="([^"]+)"', body))
                if anchor not in ids:
                    broken.append(f"{where} (no such anchor)")
    assert not broken, "\n".join(broken)


def test_readme_prose_has_no_dates_or_commit_hashes():
    """Dated findings live in docs/ (results.md keeps its dates and commits); the README says what is."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    dates = re.findall(r"\b20\d\d-\d\d-\d\d\b", text)
    hashes = [w for w in re.findall(r"\b[0-9a-f]{7,40}\b", text) if re.search(r"[a-f]", w) and re.search(r"\d", w)]
    assert not dates and not hashes, (dates, hashes)


def test_blocks_of_docs_files_are_kept_too_with_links_relative_to_the_file(tmp_path):
    import shutil
    import subprocess

    (tmp_path / "tools").mkdir()
    shutil.copy(ROOT / "tools" / "readme_blocks.py", tmp_path / "tools")
    (tmp_path / "docs").mkdir()
    command = "python -c \"print('[r](results/a.md) [u](https://x.org/a) [s](#here)')\""
    (tmp_path / "README.md").write_text("no blocks here\n")
    (tmp_path / "docs" / "results.md").write_text(f"<!-- links: {command} -->\nold\n<!-- end of links -->\n")
    tool = [sys.executable, "tools/readme_blocks.py"]
    stale = subprocess.run([*tool, "--check"], cwd=tmp_path, capture_output=True, text=True)
    assert stale.returncode == 1 and "docs/results.md: links" in stale.stdout, stale.stdout + stale.stderr
    assert subprocess.run(tool, cwd=tmp_path, capture_output=True).returncode == 0
    body = (tmp_path / "docs" / "results.md").read_text().splitlines()[1]
    assert body == "[r](../results/a.md) [u](https://x.org/a) [s](#here)"
    assert subprocess.run([*tool, "--check"], cwd=tmp_path, capture_output=True).returncode == 0
