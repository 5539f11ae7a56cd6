"""Robustness report of a checkpoint: its jump test under finer solves and perturbed worlds.

    python evaluate.py results/RUN/checkpoints/ckpt_003002368.pt          # writes results/RUN/robustness.md
    python ppo_jump.py --jump-test CKPT --robustness                      # the same

A learned jump counts only if it is not an artefact of the solver: from reset seeds 0-4 it must
keep jumping without a fall, and within 10 % of its height at the trained settings, when the same
physics is solved at twice the physics rate and with five times the solver iterations. The other
conditions (friction, link masses, motor strength, sensor noise) are reported, not required.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

OBS_NOISE_SIGMA = 0.02  # std of the Gaussian noise added to every observation value, in its own unit
SOLVE_TOLERANCE = 0.10  # a finer solve may change the max jump height by at most this fraction


def conditions(env_config: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Name -> env settings that differ from the trained ones."""
    return {
        "nominal": {},
        "2x physics rate": {"physics_hz": 2 * env_config["physics_hz"]},
        "5x solver iterations": {"solver_iterations": 5 * env_config["solver_iterations"]},
        "friction 0.7": {"friction": 0.7},
        "friction 1.3": {"friction": 1.3},
        "masses -10 %": {"mass_scale": 0.9 * env_config["mass_scale"]},
        "masses +10 %": {"mass_scale": 1.1 * env_config["mass_scale"]},
        "motor strength -10 %": {"motor_strength": 0.9 * env_config["motor_strength"]},
        f"observation noise {OBS_NOISE_SIGMA:g}": {"obs_noise": OBS_NOISE_SIGMA},
    }


FINER_SOLVES = ("2x physics rate", "5x solver iterations")


def _one_test(job: tuple) -> tuple[str, int, dict[str, float]]:
    import ppo_jump

    checkpoint, name, overrides, seed, seconds = job
    act, cfg = ppo_jump.load_policy(checkpoint)
    env_config = {**ppo_jump.env_config_of(cfg), **overrides}
    result = ppo_jump.jump_test(act, cfg["legs"], cfg["t_a"], seconds, env_config, seed=seed)
    return name, seed, result


def _progress(done: int, total: int) -> None:
    if sys.stderr.isatty():
        print(f"\r{done}/{total} jump tests", end="\n" if done == total else "", flush=True, file=sys.stderr)
    elif done == total or done % max(1, total // 10) == 0:
        print(f"{done}/{total} jump tests", flush=True, file=sys.stderr)


def robustness(checkpoint: str | Path, seeds: int = 5, seconds: float = 30.0, jobs: int = 1) -> dict[str, Any]:
    """Jump tests of `checkpoint` under every condition from reset seeds 0 .. seeds-1."""
    import ppo_jump

    _, cfg = ppo_jump.load_policy(checkpoint)
    env_config = ppo_jump.env_config_of(cfg)
    conds = conditions(env_config)
    work = [(str(checkpoint), name, o, seed, seconds) for name, o in conds.items() for seed in range(seeds)]
    start = time.time()
    results: dict[str, dict[int, dict[str, float]]] = {name: {} for name in conds}
    if jobs > 1:
        with mp.get_context("spawn").Pool(jobs) as pool:
            for k, (name, seed, r) in enumerate(pool.imap_unordered(_one_test, work), 1):
                results[name][seed] = r
                _progress(k, len(work))
    else:
        for k, job in enumerate(work, 1):
            name, seed, r = _one_test(job)
            results[name][seed] = r
            _progress(k, len(work))
    nominal = results["nominal"]
    verdicts = {}
    for name in FINER_SOLVES:
        ok = all(
            not r["fell"]
            and nominal[s]["max_jump_height"] > 0
            and abs(r["max_jump_height"] / nominal[s]["max_jump_height"] - 1) <= SOLVE_TOLERANCE
            for s, r in results[name].items()
        )
        verdicts[name] = ok
    passes = all(verdicts.values()) and not any(r["fell"] for r in nominal.values())
    return {
        "checkpoint": str(checkpoint),
        "torque_limit": cfg["t_a"],
        "seeds": list(range(seeds)),
        "seconds": seconds,
        "conditions": {
            name: {"overrides": conds[name], "tests": [results[name][s] for s in range(seeds)]} for name in conds
        },  # fmt: skip
        "finer_solves_pass": verdicts,
        "passes": passes,
        "wall_seconds": round(time.time() - start, 1),
    }


def _span(xs: list[float], fmt: str) -> str:
    lo, hi = min(xs), max(xs)
    return format(lo, fmt) if format(lo, fmt) == format(hi, fmt) else f"{format(lo, fmt)} to {format(hi, fmt)}"


def report_markdown(report: dict[str, Any], command: str, commit: str) -> str:
    nominal = [t["max_jump_height"] for t in report["conditions"]["nominal"]["tests"]]
    lines = [
        f"# Robustness report: `{report['checkpoint']}`",
        "",
        f"Jump test of {report['seconds']:g} s at {report['torque_limit']:g} N·m from reset seeds "
        f"{report['seeds'][0]}-{report['seeds'][-1]}, per condition; everything else as the run was trained.",
        f"Command: `{command}`; commit {commit}; wall time {report['wall_seconds']:.0f} s.",
        "",
        "| condition | max jump height [m] | vs nominal | foot clearance [m] | flights | fell |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, cond in report["conditions"].items():
        tests = cond["tests"]
        h = [t["max_jump_height"] for t in tests]
        rel = [x / n - 1 if n > 0 else float("nan") for x, n in zip(h, nominal)]
        lines.append(
            f"| {name} | {_span(h, '.3f')} | {_span([100 * r for r in rel], '+.1f')} % | "
            f"{_span([t['max_foot_clearance'] for t in tests], '.3f')} | "
            f"{_span([t['num_jumps'] for t in tests], 'd')} | {sum(t['fell'] for t in tests)} of {len(tests)} |"
        )
    verdict = "passes" if report["passes"] else "does not pass"
    lines += [
        "",
        f"**Finer solves: {verdict}** (no fall from any seed, and max jump height within "
        f"{100 * SOLVE_TOLERANCE:.0f} % of the nominal replay from the same seed, at "
        + " and at ".join(FINER_SOLVES) + "; " + ", ".join(
            f"{name}: {'yes' if ok else 'no'}" for name, ok in report["finer_solves_pass"].items()) + ").",
        "",
    ]  # fmt: skip
    return "\n".join(lines)


def write_report(checkpoint: str | Path, seeds: int = 5, seconds: float = 30.0, jobs: int = 1,
                 out: Path | None = None) -> Path:  # fmt: skip
    """Run the report and write robustness.md and robustness.json into the checkpoint's run folder."""
    import shlex

    import ppo_jump

    report = robustness(checkpoint, seeds, seconds, jobs)
    out = out or Path(checkpoint).resolve().parent.parent
    command = "python " + shlex.join(sys.argv)
    commit = ppo_jump.git_commit()
    as_json = json.dumps({**report, "command": command, "git_commit": commit}, indent=2)
    for suffix, text in ((".md", report_markdown(report, command, commit)), (".json", as_json)):
        path = out / f"robustness{suffix}"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(path)
    print(report_markdown(report, command, commit))
    print(f"wrote {out / 'robustness.md'} and robustness.json")
    return out / "robustness.md"


@dataclass
class Args:
    checkpoint: tyro.conf.Positional[Path]
    """a checkpoint written by ppo_jump.py"""
    seeds: int = 5
    """reset seeds 0 .. N-1 per condition"""
    seconds: float = 30.0
    """length of each jump test [s]"""
    jobs: int = 1
    """processes to run the tests in"""


def main(argv: list[str] | None = None) -> int:
    import math

    import ppo_jump

    args = tyro.cli(Args, args=argv, description=__doc__)
    try:
        if args.seeds < 1 or args.jobs < 1 or not (math.isfinite(args.seconds) and args.seconds > 0):
            raise ppo_jump.UsageError("--seeds and --jobs must be >= 1 and --seconds a finite number > 0")
        ppo_jump.load_checkpoint(args.checkpoint)
        write_report(args.checkpoint, args.seeds, args.seconds, args.jobs)
    except ppo_jump.UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
