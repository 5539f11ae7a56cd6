"""Evaluation of a trained policy: the paper's jump test, robustness report, filmstrip, GIF, GUI replay.

    python evaluate.py jump-test CKPT [--seeds 10] [--gui] [--gif jump.gif]   # the 30-s jump test (Sect. 5)
    python evaluate.py jump-test CKPT --seeds 10 --env-kwargs '{"physics_hz": 3000}'  # ... in another world
    python evaluate.py jump-test CKPT --seeds 10 --start-yaw 180   # ... started turned away from d (two legs)
    python evaluate.py robustness CKPT       # finer solves and perturbed worlds, into the run folder
    python evaluate.py solves RUN_FOLDER     # the finer solves at every scheduled checkpoint of a run
    python evaluate.py filmstrip CKPT --out strip.png [--gif jump.gif]        # Fig. 5/7-style snapshots
    python evaluate.py filmstrip CKPT1 CKPT2 CKPT3 --out fig5.png            # one strip each, stacked (Fig. 5)
    python evaluate.py switch CKPT --to 50   # what a curriculum switch does to the policy's torque inputs
    python evaluate.py trace CKPT --seeds 5  # where the pelvis goes during a jump test (CSV, once a second)

Every test builds the env from the checkpoint's own config.json (`env_config`), so a checkpoint
replays in the env it was trained in. One rollout loop (`rollout`) and one definition of a
flight (`jumptest.find_flights`) serve them all, the trainer's jump tests too.

A learned jump counts only if it is not an artefact of the solver: in the robustness report,
its replays from reset seeds 0-4 at the trained settings must not fall and must make a flight
(one of them at least), and when the same physics is solved at twice the physics rate and with
five times the solver iterations, no replay may fall and each must reach within 10 % of the
max jump height of the nominal replay from its seed. The other conditions (friction, link masses, motor strength,
sensor noise) are reported, not required.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tyro

import ppo_jump
from jumptest import (
    MAX_APEX_TILT_DEG,
    MAX_HORIZONTAL_DRIFT_M,
    MAX_YAW_DRIFT_DEG,
    MIN_FLIGHTS,
    Trace,
    describe_jump_test,
    find_flights,
    jump_test,
    jump_test_env,
    jumps_stably,
    rises,
    rollout,
    save_gif,
    standing_start,
)
from ranger_env import RangerJumpEnv, delay_fits, obs_layout, push_steps
from runfolder import git_commit
from settings import UsageError, full_env_config, parse_env_kwargs, resolve_run_config

OBS_NOISE_SIGMA = 0.02  # std of the Gaussian noise added to every observation value, in its own unit
SOLVE_TOLERANCE = 0.10  # a finer solve may change the max jump height by at most this fraction
PUSH_IMPULSES = (1.0, 2.0)  # [N·s] horizontal shoves of the pelvis (ranger_env.PUSH_SECONDS long)
PUSH_INTERVAL = 3.0  # [s] one shove every this long
EXTRA_LATENCY = 0.010  # [s] added to the run's own action_delay (at most one control period in all)
# The conditions that disturb the robot rather than its solve or its build (summarised per experiment by sweep.py).
PUSH_CONDITIONS = tuple(f"pushes {j:g} N·s every {PUSH_INTERVAL:g} s" for j in PUSH_IMPULSES)
LATENCY_CONDITION = f"latency +{1000 * EXTRA_LATENCY:g} ms"
REFERENCE_SOLVE = "reference solve (4 kHz, 100 iterations)"
PERTURBATIONS = (*PUSH_CONDITIONS, LATENCY_CONDITION)


def conditions(env_config: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Name -> env settings that differ from the trained ones. Whether a report passes is decided by the
    nominal replay and the finer solves (`FINER_SOLVES`) alone; the rest say how far the jump carries beyond
    the one robot it was trained on. The latency row is left out where the run's own delay leaves no room."""
    hz = env_config["control_hz"]
    pushes = {name: {"push_force": j * hz / push_steps(hz), "push_interval": PUSH_INTERVAL}
              for name, j in zip(PUSH_CONDITIONS, PUSH_IMPULSES)}  # fmt: skip
    delay = env_config.get("action_delay", 0.0) + EXTRA_LATENCY
    latency = {LATENCY_CONDITION: {"action_delay": delay}} if delay_fits(delay, hz) else {}
    return {
        "nominal": {},
        "2x physics rate": {"physics_hz": 2 * env_config["physics_hz"]},
        "5x solver iterations": {"solver_iterations": 5 * env_config["solver_iterations"]},
        REFERENCE_SOLVE: {"physics_hz": 4000, "solver_iterations": 100},
        "friction 0.7": {"friction": 0.7},
        "friction 1.3": {"friction": 1.3},
        "masses -10 %": {"mass_scale": 0.9 * env_config["mass_scale"]},
        "masses +10 %": {"mass_scale": 1.1 * env_config["mass_scale"]},
        "motor strength -10 %": {"motor_strength": 0.9 * env_config["motor_strength"]},
        f"observation noise {OBS_NOISE_SIGMA:g}": {"obs_noise": OBS_NOISE_SIGMA},
        **pushes,
        **latency,
    }


FINER_SOLVES = ("2x physics rate", "5x solver iterations")


def one_thread() -> None:
    """Run the policy's forward passes on one thread: one observation at a time is fastest so, and the
    default thread pool spins while it waits, which beside a training run cost 24x the CPU time for the
    same test (the same numbers either way)."""
    import torch

    torch.set_num_threads(1)


def _one_test(job: tuple) -> tuple[str, int, dict[str, float]]:
    one_thread()  # a spawned worker starts with torch's default
    checkpoint, name, overrides, seed, seconds = job
    act, cfg = ppo_jump.load_policy(checkpoint)
    result = jump_test(act, cfg["legs"], cfg["t_a"], seconds, resolve_run_config(cfg)["env_config"], seed=seed,
                       overrides=overrides)
    return name, seed, result


def _progress(done: int, total: int) -> None:
    if sys.stderr.isatty():
        print(f"\r{done}/{total} jump tests", end="\n" if done == total else "", flush=True, file=sys.stderr)
    elif done == total or done % max(1, total // 10) == 0:
        print(f"{done}/{total} jump tests", flush=True, file=sys.stderr)


def robustness(checkpoint: str | Path, seeds: int = 5, seconds: float = 30.0, jobs: int = 1,
               only: Sequence[str] | None = None) -> dict[str, Any]:  # fmt: skip
    """Jump tests of `checkpoint` under every condition (or the ones named in `only`, which must hold the
    nominal one and `FINER_SOLVES`) from reset seeds 0 .. seeds-1."""
    _, cfg = ppo_jump.load_policy(checkpoint)
    env_config = resolve_run_config(cfg)["env_config"]
    conds = conditions(env_config)
    if only is not None:
        if unknown := set(only) - set(conds) or {"nominal", *FINER_SOLVES} - set(only):
            raise ValueError(f"only= needs the nominal condition and {FINER_SOLVES}, and known ones: {unknown}")
        conds = {name: conds[name] for name in only}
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
    jumps = any(rises(r) for r in nominal.values())  # standing still passes any solve: not a pass
    passes = jumps and all(verdicts.values()) and not any(r["fell"] for r in nominal.values())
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


STABILITY_FORMATS = (("apex_tilt_deg", ".0f"), ("yaw_drift_deg", ".0f"), ("horizontal_drift_m", ".2f"))


def _span(xs: list[float], fmt: str) -> str:
    lo, hi = min(xs), max(xs)
    return format(lo, fmt) if format(lo, fmt) == format(hi, fmt) else f"{format(lo, fmt)} to {format(hi, fmt)}"


def verdict_text(report: dict[str, Any]) -> str:
    if not any(rises(t) for t in report["conditions"]["nominal"]["tests"]):
        return "nothing to test: no jump (a flight that rises) in the nominal tests, so it does not pass"
    return "passes" if report["passes"] else "does not pass"


def report_markdown(report: dict[str, Any], command: str, commit: str) -> str:
    nominal = [t["max_jump_height"] for t in report["conditions"]["nominal"]["tests"]]
    lines = [
        f"# Robustness report: `{report['checkpoint']}`",
        "",
        f"Jump test of {report['seconds']:g} s at {report['torque_limit']:g} N·m from reset seeds "
        f"{report['seeds'][0]}-{report['seeds'][-1]}, per condition; everything else as the run was trained.",
        f"Command: `{command}`; commit {commit}; wall time {report['wall_seconds']:.0f} s.",
        "",
        "| condition | max jump height [m] | vs nominal | foot clearance [m] | flights | fell | apex tilt [deg] "
        "| yaw drift [deg] | horizontal drift [m] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, cond in report["conditions"].items():
        tests = cond["tests"]
        h = [t["max_jump_height"] for t in tests]
        rel = [100 * (x / n - 1) for x, n in zip(h, nominal) if n > 0]  # no height of its own to compare with
        lines.append(
            f"| {name} | {_span(h, '.3f')} | {_span(rel, '+.1f') + ' %' if rel else '-'} | "
            f"{_span([t['max_foot_clearance'] for t in tests], '.3f')} | "
            f"{_span([t['num_jumps'] for t in tests], 'd')} | {sum(t['fell'] for t in tests)} of {len(tests)} | "
            + " | ".join(_span([t.get(k, math.nan) for t in tests], fmt) for k, fmt in STABILITY_FORMATS) + " |"
        )
    verdict = verdict_text(report)
    lines += [
        "",
        f"**Finer solves: {verdict}** (no fall from any seed, and max jump height within "
        f"{100 * SOLVE_TOLERANCE:.0f} % of the nominal replay from the same seed, at "
        + " and at ".join(FINER_SOLVES) + "; " + ", ".join(
            f"{name}: {'yes' if ok else 'no'}" for name, ok in report["finer_solves_pass"].items()) + ").",
        "",
    ]  # fmt: skip
    return "\n".join(lines)


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text + "\n")
    tmp.replace(path)


def write_report(checkpoint: str | Path, seeds: int = 5, seconds: float = 30.0, jobs: int = 1,
                 out: Path | None = None) -> Path:  # fmt: skip
    """Run the report and write robustness.md and robustness.json into the checkpoint's run folder."""
    import shlex

    report = robustness(checkpoint, seeds, seconds, jobs)
    out = out or Path(checkpoint).resolve().parent.parent
    command = "python " + shlex.join(sys.argv)
    commit = git_commit()
    as_json = json.dumps({**report, "command": command, "git_commit": commit}, indent=2)
    write_atomic(out / "robustness.md", report_markdown(report, command, commit))
    write_atomic(out / "robustness.json", as_json)
    print(report_markdown(report, command, commit))
    print(f"wrote {out / 'robustness.md'} and robustness.json")
    return out / "robustness.md"


# ============================================================================ finer solves over training
SOLVE_CONDITIONS = ("nominal", *FINER_SOLVES, REFERENCE_SOLVE)


def scheduled_checkpoints(run_folder: Path) -> list[Path]:
    """The checkpoint files of a run's scheduled jump tests after step 0 (one every --save-every, and the final
    one, as `plot_results.scheduled_tests` picks them), in step order, whether or not they are still on disk."""
    from plot_results import column, load_run, scheduled_tests  # matplotlib: only for this command

    run = load_run(run_folder)
    steps = column(run.eval, "global_step")[scheduled_tests(run)]
    paths = (run_folder / "checkpoints" / f"ckpt_{int(step):09d}.pt" for step in steps if step > 0)
    return list(dict.fromkeys(paths))  # a step logged twice is one checkpoint


def solves_checkpoints(run_folder: Path) -> dict[str, bool]:
    """Checkpoint file name -> whether it passes, from the run's solves.json (empty when it has none, or it is
    unreadable)."""
    try:
        report = json.loads((run_folder / "solves.json").read_text())
        return {Path(c["checkpoint"]).name: bool(c["passes"]) for c in report["checkpoints"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def solves_markdown(run_folder: Path, reports: Sequence[dict[str, Any]], command: str, commit: str,
                    wall_seconds: float, missing: Sequence[str] = ()) -> str:  # fmt: skip
    """One row per checkpoint: the max jump height from each reset seed (lowest to highest) and how many fell,
    per solve, and the robustness report's verdict on its finer solves."""
    first = reports[0]
    lines = [
        f"# Finer solves over training: `{run_folder}`",
        "",
        f"Each scheduled checkpoint's jump test of {first['seconds']:g} s at {first['torque_limit']:g} N·m from "
        f"reset seeds {first['seeds'][0]}-{first['seeds'][-1]}, at the solve it was trained with (nominal), at "
        "finer solves and at the reference solve. A checkpoint passes as in the robustness report: no replay "
        f"falls at the nominal solve or at {' or '.join(FINER_SOLVES)}, each of those reaches within "
        f"{100 * SOLVE_TOLERANCE:.0f} % of the nominal max jump height from its seed, and one nominal replay "
        "jumps. The reference solve is reported, not required.",
        f"Command: `{command}`; commit {commit}; wall time {wall_seconds:.0f} s.",
        "",
        "| step | " + " | ".join(SOLVE_CONDITIONS) + " | finer solves |",
        "| --- | " + "--- | " * len(SOLVE_CONDITIONS) + "--- |",
    ]
    for report in reports:
        conds = report["conditions"]
        nominal = [t["max_jump_height"] for t in conds["nominal"]["tests"]]
        cells = []
        for name in SOLVE_CONDITIONS:
            tests = conds[name]["tests"]
            heights = [t["max_jump_height"] for t in tests]
            rel = [100 * (h / n - 1) for h, n in zip(heights, nominal) if n > 0]
            vs = f" ({_span(rel, '+.1f')} %)" if name != "nominal" and rel else ""
            cells.append(f"{_span(heights, '.3f')} m{vs}, {sum(t['fell'] for t in tests)} of {len(tests)} fell")
        step = int(Path(report["checkpoint"]).stem.split("_")[1])
        lines.append(f"| {step:,} | " + " | ".join(cells) + f" | {verdict_text(report)} |")
    if missing:
        lines += ["", f"Not on disk, so not replayed: {', '.join(missing)}."]
    return "\n".join(lines + [""])


def write_solves(run_folder: Path, seeds: int = 5, seconds: float = 30.0, jobs: int = 1) -> Path:
    """The finer-solve part of the robustness report for every scheduled checkpoint of a run, into its folder
    (solves.md, solves.json): does the jump hold at finer solves as training goes on?"""
    import shlex

    scheduled = scheduled_checkpoints(run_folder)
    if not scheduled:
        raise UsageError(f"{run_folder / 'eval.csv'} has no scheduled jump test after step 0 (a run logs one "
                         "every --save-every steps and at its end)")  # fmt: skip
    checkpoints = [path for path in scheduled if path.is_file()]
    missing = [path.name for path in scheduled if not path.is_file()]
    if not checkpoints:
        raise UsageError(f"none of the {len(scheduled)} checkpoints of the scheduled jump tests is in "
                         f"{run_folder / 'checkpoints'}")  # fmt: skip
    lost = sorted(set(solves_checkpoints(run_folder)) - {path.name for path in checkpoints})
    if lost:  # a packed run would overwrite its full table with one row
        raise UsageError(f"{run_folder / 'solves.json'} has {len(lost)} checkpoint(s) no longer on disk "
                         f"({', '.join(lost[:3])}); move it aside to replace it")  # fmt: skip
    if missing:
        print(f"warning: not on disk, so not replayed: {', '.join(missing)}", file=sys.stderr)
    start = time.time()
    reports = []
    for k, checkpoint in enumerate(checkpoints, 1):
        print(f"checkpoint {k} of {len(checkpoints)}: {checkpoint.name}", file=sys.stderr, flush=True)
        reports.append(robustness(checkpoint, seeds, seconds, jobs, only=SOLVE_CONDITIONS))
    wall = time.time() - start
    command, commit = "python " + shlex.join(sys.argv), git_commit()
    text = solves_markdown(run_folder, reports, command, commit, wall, missing)
    as_json = {"run_folder": str(run_folder), "command": command, "git_commit": commit,
               "wall_seconds": round(wall, 1), "checkpoints": reports, "not_on_disk": missing}  # fmt: skip
    write_atomic(run_folder / "solves.md", text)
    write_atomic(run_folder / "solves.json", json.dumps(as_json, indent=2))
    print(text)
    print(f"wrote {run_folder / 'solves.md'} and solves.json")
    return run_folder / "solves.md"


# ============================================================================ filmstrip and GIF (Fig. 5, 7)
def highest_flight(trace: Trace) -> tuple[int, int] | None:
    """The flight with the highest apex (the first one on a tie); None when there is no flight."""
    flights = find_flights(trace)
    if not flights:
        return None
    return max(flights, key=lambda f: float(np.max(trace.heights[f[0] : f[1]])))


def jump_window(trace: Trace, margin: int) -> tuple[int, int, int]:
    """(start, stop, take-off) of the highest jump: `margin` steps before take-off to `margin`
    steps after landing. Without any flight, a window around the highest point instead."""
    n = len(trace.heights)
    flight = highest_flight(trace)
    if flight is None:
        apex = int(np.argmax(trace.heights))
        half = max(margin, 1)
        return max(0, apex - half), min(n, apex + half + 1), apex
    takeoff, landing = flight
    return max(0, takeoff - margin), min(n, landing + 1 + margin), takeoff


def pick_frames(start: int, stop: int, count: int) -> np.ndarray:
    """`count` indices evenly spaced over [start, stop), first and last included; no repeats."""
    return np.unique(np.linspace(start, stop - 1, max(count, 1)).round().astype(int))


def tile_frames(frames: Sequence[np.ndarray], columns: int | None = None, pad: int = 4,
                background: int = 255) -> np.ndarray:  # fmt: skip
    """Frames (each HxWx3 or HxWx4 uint8, all one size) tiled left to right, then top to bottom,
    `pad` pixels apart: a one-row filmstrip by default, else `columns` per row."""
    if not frames:
        raise ValueError("no frames to tile")
    height, width = frames[0].shape[:2]
    if any(f.ndim != 3 or f.shape[:2] != (height, width) or f.shape[2] < 3 for f in frames):
        raise ValueError("frames must all be HxWx3 (or HxWx4) images of one size")
    cols = len(frames) if columns is None else max(1, min(columns, len(frames)))
    rows = math.ceil(len(frames) / cols)
    shape = (rows * height + (rows - 1) * pad, cols * width + (cols - 1) * pad, 3)
    canvas = np.full(shape, background, dtype=np.uint8)
    for i, frame in enumerate(frames):
        top = (i // cols) * (height + pad)
        left = (i % cols) * (width + pad)
        canvas[top : top + height, left : left + width] = frame[..., :3]
    return canvas


def stack_strips(strips: Sequence[np.ndarray], pad: int = 4, background: int = 255) -> np.ndarray:
    """Tiled strips (HxWx3 uint8, widths may differ) stacked top to bottom, `pad` pixels apart,
    left-aligned on a `background` canvas as wide as the widest."""
    width = max(s.shape[1] for s in strips)
    shape = (sum(s.shape[0] for s in strips) + pad * (len(strips) - 1), width, 3)
    canvas = np.full(shape, background, dtype=np.uint8)
    top = 0
    for strip in strips:
        canvas[top : top + strip.shape[0], : strip.shape[1]] = strip[..., :3]
        top += strip.shape[0] + pad
    return canvas


def label_frame(frame: np.ndarray, text: str) -> np.ndarray:
    """A copy of `frame` with `text` in its top-left corner on a white box."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(np.ascontiguousarray(frame[..., :3], dtype=np.uint8))
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=max(10, image.height // 16))
    box = draw.textbbox((4, 2), text, font=font)
    draw.rectangle((box[0] - 2, box[1] - 1, box[2] + 2, box[3] + 1), fill=(255, 255, 255))
    draw.text((4, 2), text, fill=(0, 0, 0), font=font)
    return np.asarray(image)


@dataclass
class JumpClip:
    """The frames of one jump, ready to tile or animate."""

    strip: list[np.ndarray]  # the evenly spaced frames, labelled: one row per view, in the order asked for
    movie: list[np.ndarray]  # every frame of the window, labelled, the views side by side (empty unless asked for)
    apex: float  # m, highest jump height in the window
    dt: float  # s between movie frames
    per_row: int = 0  # frames of one view in `strip`


# Camera headings of the filmstrip's views [deg]: the side (the planar robot's plane) and the front.
VIEWS = {"side": 0.0, "front": 90.0}


class RenderError(Exception):
    """The replay could not render the frames asked for."""


def record_jump(env: Any, act: Callable[[np.ndarray], np.ndarray], *, seconds: float = 30.0, frames: int = 8,
                margin_s: float = 0.2, seed: int = 0, movie: bool = False, views: Sequence[str] = ("side",),
                title: str = "") -> JumpClip:  # fmt: skip
    """Find the highest jump of a jump test, then replay the test to render it.

    The first pass records heights only (rendering 30 s of frames would cost time and memory);
    then one replay per view (`VIEWS`), from the same seed with the deterministic policy, renders
    just the window. `title`, when given, starts every frame's label.
    """
    unknown = [v for v in views if v not in VIEWS]
    if unknown or not views:
        raise ValueError(f"views must be some of {', '.join(VIEWS)}, got {list(views)}")
    dt = float(env.control_dt)
    steps = max(1, round(seconds / dt))
    trace = rollout(env, act, steps, seed)
    if not trace.airborne.any():
        print("note: the robot never leaves the ground; showing the highest point instead", file=sys.stderr)
    start, stop, takeoff = jump_window(trace, round(margin_s / dt))
    chosen = pick_frames(start, stop, frames)
    wanted = set(range(start, stop)) if movie else set(chosen.tolist())
    shots = []  # per view: step -> frame
    for view in views:
        if hasattr(env, "camera_yaw_deg"):
            env.camera_yaw_deg = VIEWS[view]
        replay = rollout(env, act, stop, seed, render_at=wanted)
        if len(replay.heights) < stop or not np.allclose(replay.heights, trace.heights[:stop], atol=1e-6):
            print("warning: the replay differs from the first run (non-deterministic env?): the frames may not show "
                  "the highest jump", file=sys.stderr)  # fmt: skip
        missing = wanted - replay.frames.keys()
        if missing:
            raise RenderError(f"the replay ended before step {min(missing)}; cannot render the jump")
        shots.append(replay.frames)

    def labelled(frames: dict[int, np.ndarray], k: int, view: str) -> np.ndarray:
        text = (f"{title}  " if title else "") + f"t={(k - takeoff) * dt:+.2f} s  h={trace.heights[k]:.2f} m"
        text += f"  {view}" if len(views) > 1 else ""
        return label_frame(np.asarray(frames[k]), text)

    return JumpClip(
        strip=[labelled(frames, k, view) for frames, view in zip(shots, views) for k in chosen],
        movie=[np.hstack([labelled(frames, k, view) for frames, view in zip(shots, views)])
               for k in range(start, stop)] if movie else [],  # fmt: skip
        apex=float(trace.heights[start:stop].max()),
        dt=dt,
        per_row=len(chosen),
    )


# ============================================================================ command line
def _policy(checkpoint: Path):
    """(act, config, env_config) of a checkpoint, or of an open-loop jump saved by bound.py (.json)."""
    if checkpoint.suffix == ".json":
        import bound

        data = bound.load_bound(checkpoint)
        env_config = dict(data["env_config"])
        mapping = RangerJumpEnv(legs=data["legs"], torque_limit=data["torque_limit"], **env_config)
        cfg = {"legs": data["legs"], "t_a": data["torque_limit"], "seed": 0}
        return bound.jump_policy(mapping, bound.saved_jump(data)), cfg, env_config
    act, cfg = ppo_jump.load_policy(checkpoint)
    return act, cfg, resolve_run_config(cfg)["env_config"]


def _check_seconds(seconds: float) -> None:
    if not (math.isfinite(seconds) and seconds > 0):
        raise UsageError(f"--seconds must be a finite number > 0, got {seconds}")


def _check_test_length(seconds: float, env_config: dict[str, Any]) -> None:
    control_dt = 1.0 / env_config.get("control_hz", 50)
    if seconds < control_dt:
        raise UsageError(f"--seconds must be at least one control step ({control_dt:g} s), got {seconds:g}")


@dataclass
class JumpTestArgs:
    """The paper's jump test of a checkpoint at the run's T_A, in the run's env, from the run's seed."""

    checkpoint: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="CHECKPOINT")]
    """checkpoint file written by ppo_jump.py, or an open-loop jump written by bound.py (.json)"""
    seconds: float = 30.0
    """length of the test [s]"""
    seeds: int = 0
    """repeat the test from reset seeds 0 .. N-1 and print how many fell; 0: one test from the run's seed"""
    gui: bool = False
    """watch it in the PyBullet GUI"""
    gif: Path | None = None
    """save the test as a GIF here"""
    env_kwargs: str = "{}"
    """JSON object of env settings that replace the trained ones for this test, to probe a policy in a
    world it was not trained in: e.g. '{"physics_hz": 3000}', '{"solver_iterations": 20}', '{"friction": 0.8}'"""
    start_yaw: float = 0.0
    """two legs: start turned, facing U(-this, this) degrees away from d (each reset seed draws its own), to
    probe a policy in the turned states a long test may reach; 0: facing d, the paper's test"""
    hold_inputs_below: float = 0.0
    """probe which inputs the policy reads: hold every observation value whose standard deviation in training
    (the run's normaliser) is below this, in the value's own unit, at its training mean, whatever the env
    (and --env-kwargs' obs_noise) gives; 0: none. A change of the policy, not a trained result"""


def holding_inputs(checkpoint: Path, below: float):
    """The mean-action policy of a ppo_jump.py checkpoint with its near-constant inputs held (`hold_inputs_below`),
    and the indices of the held inputs."""
    if checkpoint.suffix == ".json":
        raise UsageError("--hold-inputs-below needs a ppo_jump.py checkpoint (.pt), not an open-loop jump (.json)")
    agent, _ = ppo_jump.load_agent(checkpoint)
    plain = ppo_jump.policy_of(agent)
    mean = agent.obs_rms.mean.numpy()  # float64, as the normaliser
    held = np.sqrt(agent.obs_rms.var.numpy()) < below

    def act(obs: np.ndarray) -> np.ndarray:
        x = np.array(obs, dtype=np.float64)
        x[held] = mean[held]  # normalised to exactly 0
        return plain(x)

    return act, np.flatnonzero(held).tolist()


def env_overrides(env_config: dict[str, Any], legs: int, torque_limit: float, text: str) -> dict[str, Any]:
    """The settings of the JSON object `text`, to replace those of `env_config` in a test, each checked by the
    env's rules."""
    overrides = parse_env_kwargs(text)
    full_env_config(legs, torque_limit, {**env_config, **overrides})  # checked as a new run's
    trained = bool(env_config.get("observe_spot", False))
    if bool(overrides.get("observe_spot", trained)) != trained:
        raise UsageError(f"observe_spot must stay {trained} in a test of this checkpoint: it changes the policy's "
                         "inputs, and the policy was trained " + ("with" if trained else "without") + " them")
    return overrides


def run_jump_test_command(args: JumpTestArgs) -> int:
    _check_seconds(args.seconds)
    if args.seeds < 0 or (args.seeds and (args.gui or args.gif)):
        raise UsageError(f"--seeds must be >= 0 and goes without --gui and --gif, got {args.seeds}")
    if args.gui and args.gif:
        raise UsageError("--gui and --gif go one at a time: the GUI renders to the screen, the GIF offscreen")
    if not (math.isfinite(args.hold_inputs_below) and args.hold_inputs_below >= 0):
        raise UsageError(f"--hold-inputs-below must be a finite standard deviation >= 0, got {args.hold_inputs_below}")
    act, cfg, env_config = _policy(args.checkpoint)
    overrides = env_overrides(env_config, cfg["legs"], cfg["t_a"], args.env_kwargs)
    _check_test_length(args.seconds, {**env_config, **overrides})
    if args.gif:
        Path(args.gif).parent.mkdir(parents=True, exist_ok=True)  # before the test, not after it
    if args.hold_inputs_below > 0:
        act, held = holding_inputs(args.checkpoint, args.hold_inputs_below)
        parts = {name: sum(s.start <= i < s.stop for i in held) for name, s in
                 obs_layout(cfg["legs"], env_config.get("observe_spot", False)).items()}
        print(f"held {len(held)} inputs at their training mean (std below {args.hold_inputs_below:g}): "
              + ", ".join(f"{n} {k}" for n, k in parts.items() if k), file=sys.stderr)  # fmt: skip
    if not (math.isfinite(args.start_yaw) and 0 <= args.start_yaw <= 180) or (args.start_yaw and cfg["legs"] != 2):
        raise UsageError(f"--start-yaw must be in [0, 180] degrees, and 0 for one leg, got {args.start_yaw}")
    if args.seeds:
        results = []
        for seed in range(args.seeds):
            results.append(jump_test(act, cfg["legs"], cfg["t_a"], args.seconds, env_config, seed=seed,
                                     start_yaw=args.start_yaw, overrides=overrides))  # fmt: skip
            line = {"checkpoint": str(args.checkpoint), "torque_limit": cfg["t_a"], "seed": seed, **results[-1]}
            print(json.dumps(line), flush=True)
        fell = sum(r["fell"] for r in results)
        jumps = [r["num_jumps"] for r in results]
        heights = [r["max_jump_height"] for r in results]
        stable = sum(jumps_stably(r) for r in results)
        print(f"{len(results) - fell} of {len(results)} tests without a fall; flights {min(jumps)}-{max(jumps)}; "
              f"max jump height {min(heights):.3f}-{max(heights):.3f} m; {stable} of {len(results)} stable jumps "
              f"in place (>= {MIN_FLIGHTS} flights, no fall, apex tilt < {MAX_APEX_TILT_DEG:g} deg, yaw drift < "
              f"{MAX_YAW_DRIFT_DEG:g} deg, horizontal drift < {MAX_HORIZONTAL_DRIFT_M:g} m)")  # fmt: skip
        return 0
    frames: list | None = [] if args.gif else None
    mode = "human" if args.gui else ("rgb_array" if args.gif else None)
    try:
        result = jump_test(act, cfg["legs"], cfg["t_a"], args.seconds, env_config, seed=cfg["seed"],
                           render_mode=mode, frames=frames, start_yaw=args.start_yaw, overrides=overrides)  # fmt: skip
    except ValueError as e:  # e.g. --gui without a display
        raise UsageError(str(e)) from None
    print(json.dumps({"checkpoint": str(args.checkpoint), "torque_limit": cfg["t_a"], **result}))
    print(describe_jump_test(result))
    if args.gif and frames:
        save_gif(frames, 1.0 / {**env_config, **overrides}.get("control_hz", 50), args.gif)
        print(f"wrote {args.gif} ({len(frames)} frames)")
    return 0


@dataclass
class RobustnessArgs:
    """The robustness report of a checkpoint, written into its run folder (robustness.md, .json)."""

    checkpoint: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="CHECKPOINT")]
    """checkpoint file written by ppo_jump.py"""
    seeds: int = 5
    """reset seeds 0 .. N-1 per condition"""
    seconds: float = 30.0
    """length of each jump test [s]"""
    jobs: int = 1
    """processes to run the tests in"""


def _check_replays(args: RobustnessArgs | SolvesArgs) -> None:
    _check_seconds(args.seconds)
    if args.seeds < 1 or args.jobs < 1:
        raise UsageError(f"--seeds and --jobs must be >= 1, got {args.seeds} and {args.jobs}")


def run_robustness_command(args: RobustnessArgs) -> int:
    _check_replays(args)
    _policy(args.checkpoint)
    write_report(args.checkpoint, args.seeds, args.seconds, args.jobs)
    return 0


@dataclass
class SolvesArgs:
    """Does a jump hold at finer solves as training goes on? The robustness report's finer solves (and the
    reference solve) for every scheduled checkpoint of a run, written into its folder (solves.md, .json)."""

    run_folder: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="RUN_FOLDER")]
    """a run folder written by ppo_jump.py (config.json, eval.csv, checkpoints/)"""
    seeds: int = 5
    """reset seeds 0 .. N-1 per checkpoint and solve"""
    seconds: float = 30.0
    """length of each jump test [s]"""
    jobs: int = 1
    """processes to run the tests in"""


def run_solves_command(args: SolvesArgs) -> int:
    _check_replays(args)
    if not (args.run_folder / "config.json").is_file():
        raise UsageError(f"{args.run_folder} is not a run folder (no config.json in it)")
    write_solves(args.run_folder, args.seeds, args.seconds, args.jobs)
    return 0


@dataclass
class FilmstripArgs:
    """Render the highest jump of a checkpoint's jump test offscreen as a filmstrip (Fig. 5/7).

    Runs the deterministic policy for one jump test at the run's T_A, in the run's env and from its
    seed, as the logged jump tests do. Picks the flight with the highest apex and tiles FRAMES
    evenly spaced frames from MARGIN s before take-off to MARGIN s after landing into one PNG;
    optionally also writes that stretch as a real-time GIF. Several checkpoints give one strip
    each, stacked top to bottom in the order given, each frame labelled with its run's torque
    limit (Fig. 5: one leg at 50, 100 and 150 N·m).
    """

    checkpoints: Annotated[tuple[Path, ...], tyro.conf.Positional, tyro.conf.arg(metavar="CHECKPOINT")]
    """checkpoint files written by ppo_jump.py, or open-loop jumps written by bound.py (.json): one strip each"""
    out: Path = Path("filmstrip.png")
    """PNG to write"""
    gif: Path | None = None
    """also write the jump as an animated GIF here (one checkpoint only)"""
    frames: int = 8
    """frames in the strip"""
    columns: int | None = None
    """frames per row; None: each view's frames in one row"""
    seconds: float = 30.0
    """length of the jump test [s]"""
    margin: float = 0.2
    """seconds shown before take-off and after landing"""
    torque_limit: float | None = None
    """torque limit of the test [N·m]; None: the run's T_A"""
    seed: int | None = None
    """seed of the environment reset; None: the run's seed, as in its logged jump tests"""
    views: tuple[str, ...] | None = None
    """camera views, one row of the strip each: side, front; None: side for one leg, side and front for two"""


def strip_title(config: dict[str, Any], tested_at: float | None) -> str:
    """What tells one run's strip from the others': its torque limit(s), "100 -> 50 N·m" for a curriculum run,
    and the test's limit where --torque-limit set one."""
    t_a, t_e = float(config["t_a"]), config.get("t_e")
    title = f"{float(t_e):g} -> {t_a:g} N·m" if t_e is not None and float(t_e) != t_a else f"{t_a:g} N·m"
    return title if tested_at is None else f"{title}, tested at {tested_at:g}"


def run_filmstrip_command(args: FilmstripArgs, make_env=RangerJumpEnv) -> int:
    from PIL import Image

    if args.frames < 1 or not (math.isfinite(args.seconds) and args.seconds > 0) or args.margin < 0:
        raise UsageError("--frames must be >= 1, --seconds a finite number > 0 and --margin >= 0")
    if not args.checkpoints:
        raise UsageError("give at least one CHECKPOINT")
    if args.gif is not None and len(args.checkpoints) > 1:
        raise UsageError(f"--gif takes one CHECKPOINT, got {len(args.checkpoints)}: leave --gif out to stack strips")
    views = args.views
    if views is not None and (not views or any(v not in VIEWS for v in views)):
        raise UsageError(f"--views must be some of {', '.join(VIEWS)}, got {' '.join(views) or 'none'}")
    if args.torque_limit is not None and not (math.isfinite(args.torque_limit) and args.torque_limit > 0):
        raise UsageError(f"--torque-limit must be > 0 N·m (or left out: the run's T_A), got {args.torque_limit}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be >= 0 (or left out: the run's seed), got {args.seed}")
    strips = []
    policies = [_policy(checkpoint) for checkpoint in args.checkpoints]  # a wrong file fails before any render
    for checkpoint, (act, config, env_config) in zip(args.checkpoints, policies, strict=True):
        run_views = views if views is not None else (("side", "front") if int(config["legs"]) == 2 else ("side",))
        torque_limit = args.torque_limit if args.torque_limit is not None else float(config["t_a"])
        env = make_env(legs=int(config["legs"]), torque_limit=torque_limit, render_mode="rgb_array",
                       **{**env_config, **standing_start(env_config), "max_episode_seconds": args.seconds})  # fmt: skip
        seed = args.seed if args.seed is not None else int(config.get("seed") or 0)
        title = "" if len(args.checkpoints) == 1 else strip_title(config, args.torque_limit)
        try:
            clip = record_jump(env, act, seconds=args.seconds, frames=args.frames, margin_s=args.margin, seed=seed,
                               movie=args.gif is not None, views=run_views, title=title)  # fmt: skip
        except RenderError as e:
            raise UsageError(f"{checkpoint}: {e}") from None
        finally:
            env.close()
        columns = args.columns if args.columns is not None else (clip.per_row if len(run_views) > 1 else None)
        strips.append(tile_frames(clip.strip, columns))
        print(f"{checkpoint}: apex {clip.apex:.3f} m at {torque_limit:g} N·m, {len(clip.strip)} frames")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(stack_strips(strips)).save(args.out)
    print(f"wrote {args.out}")
    if args.gif is not None:
        args.gif.parent.mkdir(parents=True, exist_ok=True)
        save_gif(clip.movie, clip.dt, args.gif)
        print(f"wrote {args.gif}")
    return 0


@dataclass
class SwitchArgs:
    """What the curriculum switch does to a policy's torque inputs (a_t of eq. (2)).

    Replays a checkpoint trained at its T_E (a stage-1 checkpoint) at a new limit, from reset seeds
    0 .. N-1: once with the torque inputs as shares of T_max (this env's default, so they look as
    in training), once as the policy would see N·m inputs: scaled by new limit / old limit."""

    checkpoint: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="CHECKPOINT")]
    """checkpoint file written by ppo_jump.py, trained at the limit it ran with"""
    to: float = 50.0
    """the new torque limit [N·m]"""
    seeds: int = 5
    """reset seeds 0 .. N-1"""
    seconds: float = 30.0
    """length of each jump test [s]"""


def run_switch_command(args: SwitchArgs) -> int:
    from ranger_env import obs_layout

    _check_seconds(args.seconds)
    if args.seeds < 1 or not (math.isfinite(args.to) and args.to > 0):
        raise UsageError(f"--seeds must be >= 1 and --to a torque limit > 0 N·m, got {args.seeds} and {args.to}")
    act, cfg, env_config = _policy(args.checkpoint)
    trained_at = cfg["t_e"] if cfg.get("t_e") else cfg["t_a"]
    if not env_config.get("normalize_torque_obs", False):
        raise UsageError("this checkpoint was trained with torques in N·m; the comparison needs torque shares")
    part = obs_layout(cfg["legs"])["a"]

    def in_newton_metres(obs: np.ndarray) -> np.ndarray:
        seen = np.array(obs, copy=True)
        seen[part] *= args.to / trained_at  # N·m inputs shrink with the limit; the normaliser does not
        return act(seen)

    cases = [(f"at {trained_at:g} N·m (as trained)", act, trained_at),
             (f"at {args.to:g} N·m, torque inputs as shares of T_max (the default)", act, args.to),
             (f"at {args.to:g} N·m, torque inputs as N·m would be", in_newton_metres, args.to)]  # fmt: skip
    for name, policy, limit in cases:
        tests = [jump_test(policy, cfg["legs"], limit, args.seconds, env_config, seed=s) for s in range(args.seeds)]
        h = [t["max_jump_height"] for t in tests]
        n = [t["num_jumps"] for t in tests]
        print(f"{name}: max jump height {min(h):.3f}-{max(h):.3f} m, flights {min(n)}-{max(n)}, "
              f"fell {sum(t['fell'] for t in tests)} of {len(tests)}", flush=True)  # fmt: skip
    return 0


@dataclass
class TraceArgs:
    """Where the pelvis goes during a jump test: CSV rows (seed, t, x, y, yaw_deg, roll_deg, pitch_deg,
    jump_height, fell) every `--every` seconds, from reset seeds 0 .. N-1, in the run's env; x, y from the
    start, angles signed."""

    checkpoint: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="CHECKPOINT")]
    """checkpoint file written by ppo_jump.py, or an open-loop jump written by bound.py (.json)"""
    seconds: float = 30.0
    """length of the test [s]"""
    seeds: int = 1
    """reset seeds 0 .. N-1 (N >= 1)"""
    every: float = 1.0
    """seconds between two rows (>= one control step)"""


def trace_rows(trace: Trace, every: float) -> list[tuple[float, ...]]:
    """(t, x, y, yaw, roll, pitch, h) of the pelvis every `every` seconds of `trace` and at its end
    (x, y [m] from the reset, angles [deg] from the reset's yaw, unwrapped; h at the reset: 0)."""
    if trace.pelvis_rpy is None:
        raise UsageError("this env does not report the pelvis pose, so there is nothing to trace")
    n = len(trace.heights)
    step = max(1, round(every / trace.dt))
    rows = sorted({*range(0, n + 1, step), n})  # row k: the state after k steps (0: the reset)
    yaw = np.degrees(np.unwrap(trace.pelvis_rpy[:, 2]))
    xy = trace.pelvis_xy - trace.pelvis_xy[0]
    h = np.concatenate([[0.0], trace.heights])
    return [(k * trace.dt, xy[k, 0], xy[k, 1], yaw[k] - yaw[0], *np.degrees(trace.pelvis_rpy[k, :2]), h[k])
            for k in rows]  # fmt: skip


def run_trace_command(args: TraceArgs) -> int:
    _check_seconds(args.seconds)
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    act, cfg, env_config = _policy(args.checkpoint)
    control_dt = 1.0 / env_config.get("control_hz", 50)
    if not (math.isfinite(args.every) and args.every >= control_dt):
        raise UsageError(f"--every must be at least one control step ({control_dt:g} s), got {args.every}")
    print("seed,t,x,y,yaw_deg,roll_deg,pitch_deg,jump_height,fell")
    for seed in range(args.seeds):
        env = jump_test_env(cfg["legs"], cfg["t_a"], args.seconds, env_config)
        trace = rollout(env, act, env.max_steps, seed)
        env.close()
        rows = trace_rows(trace, args.every)
        for i, row in enumerate(rows):
            fell = int(trace.terminated and i == len(rows) - 1)
            print(f"{seed},{row[0]:.2f}," + ",".join(f"{v:.3f}" for v in row[1:]) + f",{fell}", flush=True)
    return 0


COMMANDS = {
    "jump-test": (JumpTestArgs, run_jump_test_command),
    "robustness": (RobustnessArgs, run_robustness_command),
    "solves": (SolvesArgs, run_solves_command),
    "filmstrip": (FilmstripArgs, run_filmstrip_command),
    "switch": (SwitchArgs, run_switch_command),
    "trace": (TraceArgs, run_trace_command),
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        if argv[:1] in (["-h"], ["--help"]):
            print(__doc__)
            return 0
        print(f"error: the first argument must be one of {', '.join(COMMANDS)} (see --help)", file=sys.stderr)
        return 2
    spec, run = COMMANDS[argv[0]]
    args = tyro.cli(spec, args=argv[1:], prog=f"evaluate.py {argv[0]}")
    one_thread()
    try:
        return run(args)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    if hasattr(signal, "SIGPIPE"):  # a reader that goes away (`| head`) ends this quietly, as any Unix tool
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    sys.exit(main())
