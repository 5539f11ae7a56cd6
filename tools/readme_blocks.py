"""Regenerate (or check) the generated blocks of README.md and docs/*.md from the commands that make them.

A generated block in one of those Markdown files is opened by a comment that names the command, and
closed by an end comment:

    <!-- grid: python sweep.py status results/grid -->
    ...what that command prints...
    <!-- end of grid -->

If the block's old text was a fenced code block, the new text is fenced too. Every command runs in the
repository root, so the relative links it prints (`[report](results/RUN/robustness.md)`) are relative to
the root; in a file under docs/ they are rewritten to be relative to that file (`../results/...`), and
nothing else is changed. A block's name is unique across all the files. Usage, from the repository root:

    python tools/readme_blocks.py            # rewrite every block of README.md and docs/*.md from its command
    python tools/readme_blocks.py docs/results.md      # only that file's blocks
    python tools/readme_blocks.py --check    # exit 1 and name the stale blocks, change nothing
    git add results README.md docs && python tools/readme_blocks.py --staged && git add README.md docs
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
# a Markdown link or image target that is a relative path: not a URL, not an anchor, not absolute
RELATIVE_LINK = re.compile(r"\]\((?![a-z][a-z0-9+.-]*:|#|/)(?P<target>[^)\s]+)\)")


def documents(root: Path = ROOT) -> list[Path]:
    """The files whose generated blocks this tool keeps: README.md and every docs/*.md (those that exist)."""
    return [p for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))] if p.is_file()]


def blocks(text: str, where: str = "README.md") -> list[tuple[str, str, int, int]]:
    """(name, command, start, end) of each block's body: text[start:end] lies between its two comments.
    Every opening comment needs its closing one after it, names are unique, blocks do not nest. `where`
    names the file in the error messages."""
    found, last = [], 0
    for match in OPEN.finditer(text):
        name, command = match["name"], match["command"]
        close = f"<!-- end of {name} -->"
        end = text.find(close, match.end())
        if end < 0:
            raise SystemExit(f"{where}: block {name!r} has no closing '{close}' line")
        if match.start() < last or any(name == f[0] for f in found):
            raise SystemExit(f"{where}: block {name!r} is inside another block or is named twice")
        found.append((name, command, match.end() + 1, end))
        last = end + len(close)
    closes = re.findall(r"<!-- end of ([^ ]+) -->", text)
    if sorted(closes) != sorted(f[0] for f in found):
        raise SystemExit(f"{where}: closing comments {closes} do not match the blocks {[f[0] for f in found]}")
    return found


def rebase_links(text: str, prefix: str) -> str:
    """Prefix every relative link target of `text` with `prefix` ("../" for a file one folder down)."""
    if not prefix:
        return text
    return RELATIVE_LINK.sub(lambda m: f"]({prefix}{m['target']})", text)


def render(command: str, old_body: str, cwd: Path = ROOT, link_prefix: str = "") -> str:
    argv = shlex.split(command)
    argv[0] = sys.executable
    env = {**os.environ, "PYTHONIOENCODING": "utf-8"}  # the tables hold "→" and "±" on any platform
    done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, encoding="utf-8", env=env)
    if done.returncode != 0:
        raise SystemExit(f"`{command}` failed (exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    out = done.stdout.rstrip("\n") + "\n"
    return f"```\n{out}```\n" if old_body.startswith("```") else rebase_links(out, link_prefix)


@contextlib.contextmanager
def snapshot(tree_ish: str, root: Path = ROOT):
    """A temporary folder holding the files of `tree_ish` ("HEAD", or a tree id such as `git write-tree`'s)."""
    with tempfile.TemporaryDirectory() as tmp:
        tar_path = Path(tmp) / "tree.tar"
        subprocess.run(["git", "archive", "-o", str(tar_path), tree_ish], cwd=root, check=True, capture_output=True)
        with tarfile.open(tar_path) as tar:
            tar.extractall(Path(tmp) / "tree", filter="data")
        yield Path(tmp) / "tree"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="*", type=Path,
                        help="Markdown files to check or rewrite (default: README.md and every docs/*.md)")  # fmt: skip
    parser.add_argument("--check", action="store_true", help="only report stale blocks (exit 1 if any)")
    parser.add_argument("--staged", action="store_true",
                        help="run the commands on what `git add` has staged (the Markdown files included), not on the "
                             "working tree: the blocks then match the commit about to be made, whatever runs write "
                             "meanwhile")  # fmt: skip
    args = parser.parse_args(argv)
    files = [f.resolve() for f in args.files] or documents(ROOT)
    outside = [f for f in files if not f.is_relative_to(ROOT)]
    if outside:
        print(f"not in this repository: {', '.join(map(str, outside))}")
        return 2
    relative = [f.relative_to(ROOT) for f in files]
    if not args.staged:
        return update_all(relative, ROOT, args.check)
    unstaged = subprocess.run(["git", "diff", "--name-only", "--", *map(str, relative)], cwd=ROOT,
                              capture_output=True, text=True, check=True).stdout.split()  # fmt: skip
    if unstaged:
        print(f"{', '.join(unstaged)}: edits that are not staged, which --staged would overwrite: `git add` first")
        return 2
    tree = subprocess.run(["git", "write-tree"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    with snapshot(tree) as folder:
        missing = [str(f) for f in relative if not (folder / f).is_file()]
        if missing:
            print(f"{', '.join(missing)} is not staged: `git add` it first")
            return 2
        return update_all(relative, folder, args.check, write_root=ROOT)


def update_all(files: list[Path], cwd: Path, check: bool, write_root: Path | None = None) -> int:
    """Check or rewrite the blocks of `files` (relative to `cwd`, where each command runs); the results go
    to the same relative paths under `write_root` (default: `cwd`)."""
    texts = {f: (cwd / f).read_text(encoding="utf-8") for f in files}
    found = {f: blocks(texts[f], str(f)) for f in files}
    names = [name for f in files for name, *_ in found[f]]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SystemExit(f"blocks named in more than one file: {', '.join(twice)}")
    if not names:
        print(f"{', '.join(map(str, files))}: no generated blocks found ('<!-- name: python ... -->' ... "
              "'<!-- end of name -->')")  # fmt: skip
        return 1
    stale, rewritten = [], {}
    for f in files:
        text, pieces, last = texts[f], [], 0
        prefix = "../" * (len(f.parts) - 1)  # commands print links relative to the root
        for name, command, start, end in found[f]:
            new = render(command, text[start:end], cwd, prefix)
            if new != text[start:end]:
                stale.append(f"{f}: {name}")
            pieces += [text[last:start], new]
            last = end
        pieces.append(text[last:])
        rewritten[f] = "".join(pieces)
    if check:
        if stale:
            print(f"stale blocks: {'; '.join(stale)} (run `python tools/readme_blocks.py`)")
            return 1
        print(f"every block matches its command ({', '.join(map(str, files))})")
        return 0
    for f, text in rewritten.items():
        if text == texts[f]:
            continue
        target = (write_root or cwd) / f
        tmp = target.with_name(target.name + ".tmp")  # a kill mid-write leaves the file as it was
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(target)
    print(f"rewrote {len(stale)} block(s): {'; '.join(stale) or '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
