"""Regenerate (or check) the README's generated blocks from the commands that make them.

A generated block in README.md is opened by a comment that names the command, and closed by an
end comment:

    <!-- grid: python sweep.py status results/grid -->
    ...what that command prints...
    <!-- end of grid -->

If the block's old text was a fenced code block, the new text is fenced too. Usage, from the
repository root:

    python tools/readme_blocks.py            # rewrite every block from its command
    python tools/readme_blocks.py --check    # exit 1 and name the stale blocks, change nothing
    git add results README.md && python tools/readme_blocks.py --staged && git add README.md
                                             # the blocks of what is about to be committed
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shlex
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OPEN = re.compile(r"^<!-- (?P<name>[a-z][a-z0-9_-]*): (?P<command>python [^\n]*?) -->$", re.MULTILINE)


def blocks(text: str) -> list[tuple[str, str, int, int]]:
    """(name, command, start, end) of each block's body: text[start:end] lies between its two comments.
    Every opening comment needs its closing one after it, names are unique, blocks do not nest."""
    found, last = [], 0
    for match in OPEN.finditer(text):
        name, command = match["name"], match["command"]
        close = f"<!-- end of {name} -->"
        end = text.find(close, match.end())
        if end < 0:
            raise SystemExit(f"README.md: block {name!r} has no closing '{close}' line")
        if match.start() < last or any(name == f[0] for f in found):
            raise SystemExit(f"README.md: block {name!r} is inside another block or is named twice")
        found.append((name, command, match.end() + 1, end))
        last = end + len(close)
    closes = re.findall(r"<!-- end of ([^ ]+) -->", text)
    if sorted(closes) != sorted(f[0] for f in found):
        raise SystemExit(f"README.md: closing comments {closes} do not match the blocks {[f[0] for f in found]}")
    return found


def render(command: str, old_body: str, cwd: Path = ROOT) -> str:
    argv = shlex.split(command)
    argv[0] = sys.executable
    env = {**os.environ, "PYTHONIOENCODING": "utf-8"}  # the tables hold "→" and "±" on any platform
    done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, encoding="utf-8", env=env)
    if done.returncode != 0:
        raise SystemExit(f"`{command}` failed (exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    out = done.stdout.rstrip("\n") + "\n"
    return f"```\n{out}```\n" if old_body.startswith("```") else out


@contextlib.contextmanager
def snapshot(tree_ish: str):
    """A temporary folder holding the files of `tree_ish` ("HEAD", or a tree id such as `git write-tree`'s)."""
    with tempfile.TemporaryDirectory() as tmp:
        tar_path = Path(tmp) / "tree.tar"
        subprocess.run(["git", "archive", "-o", str(tar_path), tree_ish], cwd=ROOT, check=True, capture_output=True)
        with tarfile.open(tar_path) as tar:
            tar.extractall(Path(tmp) / "tree", filter="data")
        yield Path(tmp) / "tree"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only report stale blocks (exit 1 if any)")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    parser.add_argument("--staged", action="store_true",
                        help="run the commands on what `git add` has staged (README.md included), not on the working "
                             "tree: the blocks then match the commit about to be made, whatever runs write meanwhile")
    args = parser.parse_args(argv)
    if not args.staged:
        return update(args.readme, ROOT, args.check)
    if subprocess.run(["git", "diff", "--quiet", "--", str(args.readme)], cwd=ROOT).returncode != 0:
        print(f"{args.readme} has edits that are not staged, which --staged would overwrite: `git add` it first")
        return 2
    tree = subprocess.run(["git", "write-tree"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    with snapshot(tree) as folder:
        staged_readme = folder / args.readme.resolve().relative_to(ROOT)
        return update(staged_readme, folder, args.check, write_to=args.readme)


def update(readme: Path, cwd: Path, check: bool, write_to: Path | None = None) -> int:
    """Check or rewrite the blocks of `readme`, each command run in `cwd`; the result goes to `write_to`."""
    text = readme.read_text(encoding="utf-8")
    found = blocks(text)
    if not found:
        print(f"{readme}: no generated blocks found ('<!-- name: python ... -->' ... '<!-- end of name -->')")
        return 1
    stale, pieces, last = [], [], 0
    for name, command, start, end in found:
        new = render(command, text[start:end], cwd)
        if new != text[start:end]:
            stale.append(name)
        pieces += [text[last:start], new]
        last = end
    pieces.append(text[last:])
    if check:
        if stale:
            print(f"stale README blocks: {', '.join(stale)} (run `python tools/readme_blocks.py`)")
            return 1
        print("every README block matches its command")
        return 0
    target = write_to or readme
    tmp = target.with_name(target.name + ".tmp")  # a kill mid-write leaves the README as it was
    tmp.write_text("".join(pieces), encoding="utf-8")
    tmp.replace(target)
    print(f"rewrote {len(stale)} block(s): {', '.join(stale) or '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
