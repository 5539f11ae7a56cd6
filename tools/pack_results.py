"""Pack finished runs for the repository: each train.csv becomes train.csv.xz (about 1/3 of the size; every tool
reads it as it is, and a resume unpacks it), and with --slim, each checkpoint loses its optimizer state (it still
replays: jump tests, robustness reports, filmstrips; it cannot be resumed).

    python tools/pack_results.py results/grid --slim     # every run folder (with a config.json) below
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runfolder import pack_run  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path, help="a run folder, or a folder of run folders (searched below)")
    parser.add_argument("--slim", action="store_true", help="also drop the checkpoints' optimizer state")
    args = parser.parse_args(argv)
    if not args.folder.is_dir():
        print(f"error: {args.folder} is not a folder", file=sys.stderr)
        return 2
    runs = sorted(p.parent for p in args.folder.rglob("config.json"))
    for run in runs:
        pack_run(run, slim_checkpoints=args.slim)
    print(f"packed {len(runs)} run folder(s) under {args.folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
