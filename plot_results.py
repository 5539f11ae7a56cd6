"""Plot the jump-height curves of paper Fig. 6 and per-run training curves from the CSV logs.

    python plot_results.py results/                    # every figure, into results/figures/
    python plot_results.py results/ --out paper_figs   # somewhere else
    python plot_results.py table results/              # a Markdown table of the runs, for README

Input: `FOLDER` is one run folder, or a folder whose children (or grandchildren) are run folders.
Folders named archive, exploration, probes, bounds or baselines below `FOLDER` are skipped (superseded runs,
searches for defaults, diagnostics, open-loop bounds, candidate baselines: not the reference runs), so that
`python plot_results.py results/` draws the seed grid in results/grid alone; `--include-archived`
reads them too, and a `FOLDER` that is itself one of them (`results/exploration`) is read whole.
A run folder holds `config.json` (at least "legs" and "t_a"; also "t_e", "curriculum_steps",
"seed", "run_name", "git_commit"), `train.csv` (one row per PPO iteration) and `eval.csv` (one row
per checkpoint's 30-second jump test at T_A). Either CSV may be missing, header-only, or still
being written: a last line without its newline is a partial row and is dropped, as is any row
with the wrong number of fields; empty cells (no episode finished that iteration) read as NaN.

Output, PNG and PDF each:
- `fig6a_one_leg_torque_limits`: max jump height vs steps, one leg, one line per torque limit.
- `fig6b_one_leg_curriculum`: one leg, curriculum runs vs plain training at the same T_A.
- `fig6c_two_leg_curriculum`: the same for two legs.
- `train_<run folder>`: training curves of one run (return, jump height, reward terms, T_max).
- `bound_convergence` (if `FOLDER/bounds` holds bound.py files): each CMA-ES restart's best landed
  apex over its evaluations, per robot and torque limit, with the bound.

Seeds: runs sharing (legs, T_E, T_A, stage-1 steps) form one experiment, drawn as the mean over
seeds with a shaded band (min-max by default, `--band std` for mean +- 1 sample std). Seeds whose
checkpoint steps differ are linearly interpolated onto the union of their steps, restricted to the
range every seed covers, so each point averages all n seeds and nothing is extrapolated; a seed
that goes on past the shortest one is drawn on alone there, dashed.

The table subcommand prints one row per run: its command (and each resume that changed a flag
other than where or how fast it runs), seed, steps, training wall time, the
last jump test (max jump height, foot clearance, flights, fall), the best jump test, and the
paper's number for that experiment.

This script only reads logs and draws; replaying checkpoints (jump tests, filmstrips, GIFs) is
evaluate.py's job.
"""

from __future__ import annotations

import csv
import fnmatch
import json
import math
import re
import shlex
import signal
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal, NamedTuple

import matplotlib
import numpy as np
import tyro
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from settings import PPO_SETTINGS, REMOVED_ENV_OPTIONS, UsageError, resolve_run_config

CONFIG_FILE, TRAIN_FILE, EVAL_FILE = "config.json", "train.csv", "eval.csv"
FIGURE_FORMATS = ("png", "pdf")
# Folders below FOLDER that do not hold the reference runs (results/grid): skipped unless --include-archived,
# or unless FOLDER itself is one of them. bounds/ is still read for the open-loop bounds, just not as runs;
# baselines/ holds the fair-settings candidate's runs, under other settings than the grid's.
NOT_REFERENCE_RUNS = ("archive", "exploration", "probes", "bounds", "baselines")
# Pixel sizes of the saved PNGs (width, height) and their dpi; the PDFs have the same inch size.
FIG6_PIXELS, FIG6_DPI = (960, 660), 150
TRAIN_PIXELS, TRAIN_DPI = (1500, 840), 100
FOOTER_HEIGHT = 0.045  # fraction of the figure kept free at the bottom for the footer text
STYLE = {
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.labelsize": 11,
    "legend.fontsize": 9.5,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.8,
}
STEPS_LABEL = "training steps [million]"
BAND_TEXT = {"minmax": "shaded: min–max over seeds", "std": "shaded: mean ± 1 std over seeds"}

Table = dict[str, np.ndarray]


InputError = UsageError  # bad input the user can fix: one line, exit code 2 (the project's one error type)


def note(message: str) -> None:
    """One line about input that was skipped, on stderr."""
    print(message, file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# Reading the logs
# ---------------------------------------------------------------------------------------------


def _to_float(cell: str) -> float:
    try:
        return float(cell)
    except ValueError:  # "" when no episode finished; anything unreadable is missing too
        return math.nan


def read_csv_table(path: Path) -> Table:
    """Read a numeric CSV log into float arrays by column name, rows sorted by global_step.

    A missing file gives an empty table. Non-numeric cells become NaN, rows without a
    global_step are dropped, and so is a partial last row of a file that is still being written.
    """
    packed = path.with_name(path.name + ".xz")  # a finished run's train.csv, packed for the repository
    if not path.is_file() and packed.is_file():
        import lzma

        text = lzma.open(packed, "rt", encoding="utf-8", errors="replace").read()
    elif path.is_file():
        text = path.read_text(encoding="utf-8", errors="replace")
    else:
        return {}
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith(("\n", "\r")):
        lines.pop()  # csv.writer ends every row with a newline: this one is cut off mid-write
    try:
        rows = list(csv.reader(lines))
    except csv.Error as error:
        note(f"skipping {path}: not a CSV file ({error})")
        return {}
    if not rows:
        return {}
    header = [name.strip() for name in rows[0]]
    body = [row for row in rows[1:] if len(row) == len(header)]
    table = {name: np.array([_to_float(row[j]) for row in body], dtype=float) for j, name in enumerate(header)}
    if "global_step" not in table:
        note(f"skipping {path}: no global_step column")
        return {}
    steps = table["global_step"]
    keep = np.flatnonzero(np.isfinite(steps))
    order = keep[np.argsort(steps[keep], kind="stable")]
    return {name: values[order] for name, values in table.items()}


def table_length(table: Table) -> int:
    return len(table["global_step"]) if "global_step" in table else 0


def column(table: Table, name: str) -> np.ndarray:
    """A column, or all-NaN when the log lacks it."""
    return table.get(name, np.full(table_length(table), math.nan))


@dataclass
class Run:
    """One training run: its settings from config.json and its two logs."""

    folder: Path
    legs: int
    t_a: float  # N·m, the final limit (and the only one in plain training)
    t_e: float | None  # N·m, stage-1 limit; None for plain training
    curriculum_steps: int  # steps of stage 1; 0 for plain training
    seed: int | None
    name: str
    commit: str
    train: Table = field(repr=False)
    eval: Table = field(repr=False)
    settings: tuple[tuple[str, str], ...] = ()  # every other setting that makes runs different experiments
    config: dict[str, Any] = field(default_factory=dict, repr=False)  # config.json as read

    @property
    def experiment(self) -> Experiment:
        return Experiment(self.legs, self.t_e, self.t_a, self.curriculum_steps)


def scheduled_tests(run: Run) -> np.ndarray:
    """Which of a run's eval rows are its scheduled jump tests (a bool per row): the one at step 0, the first
    checkpoint past each multiple of --save-every (within one PPO batch of it), the final one (and the final one
    of a run before it was extended to more steps). The others are the tests a run makes when it is stopped, at
    whatever step that happened: they differ from seed to seed with the work sessions, not with the learning.
    A config without save_every or batch_size: every row."""
    steps = column(run.eval, "global_step")
    every, batch = run.config.get("save_every"), run.config.get("batch_size")
    if not every or not batch:
        return np.ones(len(steps), dtype=bool)
    total = run.config.get("total_timesteps") or math.inf
    scheduled = (steps == 0) | (steps % every < batch) | (steps >= total)
    for old in run.config.get("extended", []):  # {"from": the old total, "to": the new}: the old final test too
        if isinstance(old, dict) and isinstance(old.get("from"), int):
            scheduled |= (steps >= old["from"]) & (steps < old["from"] + batch)
    return scheduled


def on_schedule(run: Run) -> Run:
    """The run with its scheduled jump tests only (scheduled_tests)."""
    keep = scheduled_tests(run)
    return replace(run, eval={name: values[keep] for name, values in run.eval.items()})


# config.json keys that do not change what a run learns (or that `Run` holds already): runs that
# differ only in these are seeds of one experiment.
NOT_SETTINGS = {
    "legs", "t_a", "t_e", "curriculum_steps", "curriculum", "seed", "run_name", "results_dir", "resume",
    "tensorboard", "git_commit", "command", "versions", "machine", "resumed", "jump_test", "gui", "gif",
    "cpus", "env_groups", "num_workers", "update_threads", "save_every", "batch_size", "minibatch_size",
    "num_iterations", "test_seeds",
    "robustness", "total_timesteps",  # a longer run of the same settings is the same experiment, drawn further
}  # fmt: skip


def _canonical(value: Any) -> Any:
    """`value` with every whole float an int (20.0 -> 20), so that a setting given as 20 and as 20.0 compares
    (and reads) alike."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_canonical(v) for v in value]
    return value


def run_settings(config: dict[str, Any]) -> tuple[tuple[str, str], ...]:
    """The other settings of a run as sorted (name, value) pairs; env_kwargs are spread out. Numbers
    compare by value: 20 and 20.0 are one setting."""
    if isinstance(config.get("ppo"), dict) and isinstance(config.get("env_config"), dict):
        # the trainer wrote its learning settings and the resolved env apart: compare exactly those, with
        # the settings and env arguments a run predates at what it ran with (as a resumed run keeps them)
        out = {**_full_ppo_config(config), **{k: v for k, v in _full_env_config(config).items() if k != "render_size"}}
        out["switch_env_kwargs"] = config.get("switch_env_kwargs", {})  # the reward from the switch on
        return tuple(sorted((k, json.dumps(_canonical(v), sort_keys=True)) for k, v in out.items()))
    # older configs: every flag but those that only say where or how fast a run went
    out = {k: v for k, v in config.items() if k not in NOT_SETTINGS and k not in ("env_kwargs", "env_config")}
    env_kwargs = config.get("env_kwargs")
    if isinstance(env_kwargs, str):
        try:
            env_kwargs = json.loads(env_kwargs)
        except json.JSONDecodeError:
            env_kwargs = {"env_kwargs": env_kwargs}
    if isinstance(env_kwargs, dict):
        out.update(env_kwargs)
    return tuple(sorted((k, json.dumps(_canonical(v), sort_keys=True)) for k, v in out.items()))


def _full_ppo_config(config: dict[str, Any]) -> dict[str, Any]:
    """config.json's ppo settings with every one added since the run was made at what it ran with then."""
    before = {k: v for k, v in PREDATED_PPO.items() if k in PPO_SETTINGS}
    return {**before, **config["ppo"]}


# What runs made before a learning setting existed ran with (archived runs): they count as that, not today's default.
PREDATED_PPO = {"anneal_lr_to": 0.0, "exploration": "independent", "symmetric_policy": False}


def _full_env_config(config: dict[str, Any]) -> dict[str, Any]:
    """config.json's env_config with every env argument added since the run was made at its default; an option
    since removed (which a replay refuses) stays a setting of its run where it was on, so that such a run is its
    own experiment."""
    env = config["env_config"]
    removed = {k: env[k] for k, off in REMOVED_ENV_OPTIONS.items() if env.get(k, off) != off}
    kept = {k: v for k, v in env.items() if k not in REMOVED_ENV_OPTIONS}
    return {**resolve_run_config({"legs": config.get("legs", 1), "env_config": kept})["env_config"], **removed}


def _number(config: dict[str, Any], key: str) -> float:
    value = config.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{key} must be a number, got {value!r}")
    return float(value)


def load_run(folder: Path) -> Run:
    """Read one run folder; raises InputError when its config.json is unusable."""
    try:
        config = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"unreadable {CONFIG_FILE} ({error})") from None
    if not isinstance(config, dict):
        raise InputError(f"{CONFIG_FILE} is not a JSON object")
    legs = config.get("legs")
    if legs not in (1, 2) or isinstance(legs, bool):
        raise InputError(f"legs must be 1 or 2, got {legs!r}")
    t_a = _number(config, "t_a")
    t_e = None if config.get("t_e") is None else _number(config, "t_e")
    steps = int(_number(config, "curriculum_steps")) if config.get("curriculum_steps") else 0
    if t_e is None or t_e == t_a or steps <= 0:  # plain training, however the config spells it
        t_e, steps = None, 0
    seed = config.get("seed")
    return Run(
        folder=folder,
        legs=int(legs),
        t_a=t_a,
        t_e=t_e,
        curriculum_steps=steps,
        seed=seed if isinstance(seed, int) else None,
        name=folder.name,  # a moved run keeps its old run_name in config.json; the folder is what a reader sees
        commit=str(config.get("git_commit") or "unknown"),
        train=read_csv_table(folder / TRAIN_FILE),
        eval=read_csv_table(folder / EVAL_FILE),
        settings=run_settings(config),
        config=config,
    )


def _subfolders(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))


def skipped_folders(root: Path, exclude: Sequence[str] = (), include_archived: bool = False) -> tuple[str, ...]:
    """Names or glob patterns of the folders below `root` to leave out: `exclude`, and the folders that do
    not hold reference runs (NOT_REFERENCE_RUNS) unless `include_archived` or `root` is itself one of them."""
    if include_archived or root.resolve().name in NOT_REFERENCE_RUNS:
        return tuple(exclude)
    return (*NOT_REFERENCE_RUNS, *exclude)


def find_run_folders(root: Path, skip: Path | None = None, exclude: Sequence[str] = ()) -> list[Path]:
    """`root` itself if it is a run, else run folders one or two levels below it.

    `exclude`: names or glob patterns of folders below `root` (children or grandchildren) to leave out.
    """
    if (root / CONFIG_FILE).exists():
        return [root]
    skip = skip.resolve() if skip is not None else None

    def left_out(folder: Path) -> bool:
        return folder.resolve() == skip or any(fnmatch.fnmatchcase(folder.name, pattern) for pattern in exclude)

    found = []
    for child in _subfolders(root):
        if left_out(child):
            continue
        if (child / CONFIG_FILE).exists():
            found.append(child)
            continue
        nested = [g for g in _subfolders(child) if (g / CONFIG_FILE).exists() and not left_out(g)]
        if not nested:
            note(f"skipping {child}: not a run folder (no {CONFIG_FILE})")
        found.extend(nested)
    return found


def load_runs(root: Path, skip: Path | None = None, exclude: Sequence[str] = ()) -> list[Run]:
    """Every readable run under `root`; unreadable ones are reported and skipped."""
    runs = []
    for folder in find_run_folders(root, skip, exclude):
        try:
            runs.append(load_run(folder))
        except (InputError, OSError) as error:
            note(f"skipping {folder}: {error}")
    return runs


# ---------------------------------------------------------------------------------------------
# Experiments and seed aggregation
# ---------------------------------------------------------------------------------------------


class Experiment(NamedTuple):
    """What the runs of one experiment share; they differ only by seed."""

    legs: int
    t_e: float | None  # None for plain training
    t_a: float
    curriculum_steps: int
    variant: str = ""  # the settings that set it apart from experiments of the same limits, if any

    @property
    def is_curriculum(self) -> bool:
        return self.t_e is not None

    @property
    def label(self) -> str:
        """The paper's names: "50 Nm", "100→50 Nm (curriculum)", plus the variant if there is one."""
        name = f"{self.t_a:g} Nm" if self.t_e is None else f"{self.t_e:g}→{self.t_a:g} Nm (curriculum)"
        return f"{name} [{self.variant}]" if self.variant else name

    def sort_key(self) -> tuple[bool, float, float, int, str]:
        return (self.is_curriculum, self.t_a, self.t_e or 0.0, self.curriculum_steps, self.variant)


def group_runs(runs: Iterable[Run]) -> dict[Experiment, list[Run]]:
    """Runs that differ only by seed form one experiment. Experiments with the same limits but other
    settings (reward constants, PPO hyperparameters) are kept apart and named by what differs."""
    by_settings: dict[tuple[Experiment, tuple], list[Run]] = {}
    for run in runs:
        by_settings.setdefault((run.experiment, run.settings), []).append(run)
    # the stage-1 lengths run with the same limits (e.g. the paper's 10M + 20M beside a 3M + 7M run)
    stage_lengths: dict[Experiment, set[int]] = {}
    for base, _ in by_settings:
        stage_lengths.setdefault(base._replace(curriculum_steps=0), set()).add(base.curriculum_steps)
    groups: dict[Experiment, list[Run]] = {}
    for (base, settings), members in by_settings.items():
        rivals = [dict(st) for (b, st) in by_settings if b == base]
        mine = dict(settings)
        differ = sorted(k for k in set().union(*rivals) if len({r.get(k) for r in rivals}) > 1)
        parts = [f"{k}={mine.get(k, '-')}" for k in differ]
        if base.is_curriculum and len(stage_lengths[base._replace(curriculum_steps=0)]) > 1:
            parts.insert(0, f"stage 1 {base.curriculum_steps / 1e6:g}M")
        groups[base._replace(variant=", ".join(parts))] = members
    return dict(sorted(groups.items(), key=lambda item: (item[0].legs, item[0].sort_key())))


Curve = tuple[np.ndarray, np.ndarray]  # (steps, values)


@dataclass
class SeedBand:
    """Mean over seeds with a band, on a step grid every seed covers."""

    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: int  # seeds in every point
    cut_at: float | None  # last common step when some seed goes on beyond it, else None


def aggregate_seeds(curves: Sequence[Curve], band: Literal["minmax", "std"] = "minmax") -> SeedBand | None:
    """Mean and band of several (steps, values) curves; None when they share no step range.

    NaN points are dropped; a repeated step (a resumed run) keeps its last value. Each curve is
    linearly interpolated onto the union of all steps inside [latest first step, earliest last
    step], so every point averages all curves. `band` is "minmax" or "std" (sample std, ddof=1).
    """
    cleaned = [c for c in map(clean_curve, curves) if len(c[0])]
    if not cleaned:
        return None
    start = max(steps[0] for steps, _ in cleaned)
    stop = min(steps[-1] for steps, _ in cleaned)
    if start > stop:
        return None
    grid = np.unique(np.concatenate([steps for steps, _ in cleaned]))
    grid = grid[(grid >= start) & (grid <= stop)]
    matrix = np.stack([np.interp(grid, steps, values) for steps, values in cleaned])
    mean = matrix.mean(axis=0)
    if band == "minmax":
        low, high = matrix.min(axis=0), matrix.max(axis=0)
    else:
        std = matrix.std(axis=0, ddof=1) if len(cleaned) > 1 else np.zeros_like(mean)
        low, high = mean - std, mean + std
    longest = max(steps[-1] for steps, _ in cleaned)
    return SeedBand(grid, mean, low, high, len(cleaned), stop if longest > stop else None)


def clean_curve(curve: Curve) -> Curve:
    """A (steps, values) curve without NaN points, sorted by step; a repeated step (a resumed run) keeps its
    last value."""
    steps, values = np.asarray(curve[0], dtype=float), np.asarray(curve[1], dtype=float)
    ok = np.isfinite(steps) & np.isfinite(values)
    unique, last = np.unique(steps[ok][::-1], return_index=True)
    return unique, values[ok][::-1][last]


def seeds_beyond(curves: Sequence[Curve], cut_at: float) -> list[Curve]:
    """The part of each (steps, values) curve past `cut_at`, where the mean of all seeds ends, from its last
    point at or before `cut_at` so that the line starts on the band; NaN points dropped, curves that end
    by `cut_at` left out."""
    parts = []
    for steps, values in map(clean_curve, curves):
        if len(steps) and steps[-1] > cut_at:
            first = max(int(np.searchsorted(steps, cut_at, side="right")) - 1, 0)
            parts.append((steps[first:], values[first:]))
    return parts


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average that skips NaNs; a window of 1 or less returns a copy."""
    values = np.asarray(values, dtype=float)
    if window <= 1 or len(values) == 0:
        return values.copy()
    finite = np.isfinite(values)
    kernel = np.ones(min(window, len(values)))
    sums = np.convolve(np.where(finite, values, 0.0), kernel, mode="same")
    counts = np.convolve(finite.astype(float), kernel, mode="same")
    return np.divide(sums, counts, out=np.full(len(values), math.nan), where=counts > 0)


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def new_figure(pixels: tuple[int, int], dpi: int, nrows: int = 1, ncols: int = 1,
               sharex: bool = True) -> tuple[Figure, Any]:  # fmt: skip
    """An Agg figure of exactly `pixels` at `dpi`, with constrained layout and room for a footer."""
    fig = Figure(figsize=(pixels[0] / dpi, pixels[1] / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    fig.get_layout_engine().set(rect=(0, FOOTER_HEIGHT, 1, 1 - FOOTER_HEIGHT))
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=nrows * ncols == 1)
    return fig, axes


def add_footer(fig: Figure, runs: Sequence[Run], extra: str = "") -> None:
    commits = sorted({run.commit[:7] for run in runs})
    # a long list would run off the figure: past four, the count (each run's config.json has its own)
    made = f"commit {', '.join(commits)}" if len(commits) <= 4 else f"{len(commits)} commits (config.json)"
    text = f"{len(runs)} run{'s' if len(runs) != 1 else ''} · {made}"
    fig.text(0.005, 0.008, f"{text} · {extra}" if extra else text, fontsize=8, color="0.35")


def save_figure(fig: Figure, out_dir: Path, stem: str) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in FIGURE_FORMATS:
        path = out_dir / f"{stem}.{fmt}"
        # No creation date in the PDF, so rerunning on the same logs gives the same file.
        fig.savefig(path, format=fmt, metadata={"CreationDate": None} if fmt == "pdf" else None)
        paths.append(path)
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return paths


def experiment_colors(experiments: Iterable[Experiment]) -> dict[str, str]:
    """One colour per label, the same in every figure (plain runs first, by torque limit)."""
    labels = dict.fromkeys(e.label for e in sorted(experiments, key=Experiment.sort_key))
    return {label: f"C{i % 10}" for i, label in enumerate(labels)}


def labelled_n(label: str, n: int) -> str:
    """Legend label with the number of seeds: "50 Nm (n=3)", "100→50 Nm (curriculum, n=3)"."""
    return f"{label[:-1]}, n={n})" if label.endswith(")") else f"{label} (n={n})"


def draw_experiment(
    ax: Axes, experiment: Experiment, runs: Sequence[Run], color: str, band: Literal["minmax", "std"]
) -> bool:
    """Mean max-jump-height curve of one experiment with its seed band; False if no eval data."""
    curves = [(r.eval["global_step"], column(r.eval, "max_jump_height")) for r in runs if r.eval]
    agg = aggregate_seeds(curves, band)
    if agg is None:
        if sum(np.isfinite(heights).any() for _, heights in curves) > 1:
            note(f"skipping {experiment.label}, {experiment.legs} leg(s): its seeds' eval steps do not overlap")
        return False
    x = agg.steps / 1e6
    ax.plot(x, agg.mean, marker="o", markersize=4, color=color, label=labelled_n(experiment.label, agg.n))
    if agg.n > 1:
        ax.fill_between(x, agg.low, agg.high, color=color, alpha=0.2, linewidth=0)
    if agg.cut_at is not None:  # the longer seeds go on alone, thin and dashed, not averaged
        note(
            f"note: {experiment.label}, {experiment.legs} leg(s): mean and band end at {agg.cut_at / 1e6:.3g}M "
            "steps, where its shortest seed ends; the longer seeds go on alone (dashed)"
        )
        for steps, heights in seeds_beyond(curves, agg.cut_at):
            first = not getattr(ax, "_beyond_legend", False)
            ax.plot(steps / 1e6, heights, "--", color=color, linewidth=1.2, alpha=0.8,
                    label="one seed, past the shortest" if first else "_nolegend_")  # fmt: skip
            ax._beyond_legend = True
    for run in runs:  # a height is not a jump that lands: mark each test that ended in a fall
        if run.eval and "fell" in run.eval:
            fell = column(run.eval, "fell") > 0
            steps, heights = column(run.eval, "global_step")[fell], column(run.eval, "max_jump_height")[fell]
            if len(steps):  # one legend entry per axes
                first = not getattr(ax, "_fall_legend", False)
                ax.plot(steps / 1e6, heights, "x", color=color, markersize=7, markeredgewidth=1.5,
                        label="a seed's jump test fell" if first else "_nolegend_")  # fmt: skip
                ax._fall_legend = True
    return True


BOUNDS_FOLDER = "bounds"  # <results>/bounds/bound_<legs>leg_<limit>.json, written by bound.py


def read_bound_files(folder: Path) -> list[dict[str, Any]]:
    """Every readable bound.py file in `folder` (one with legs, torque_limit and apex), one leg before two,
    by torque limit; says which it skips."""
    out = []
    for path in sorted(Path(folder).glob("bound_*leg_*.json")):
        try:
            data = json.loads(path.read_text())
            _ = int(data["legs"]), float(data["torque_limit"]), float(data["apex"])
        except (OSError, ValueError, KeyError, TypeError):
            note(f"skipping {path}: not a bound.py file")
            continue
        out.append(data)
    return sorted(out, key=lambda d: (int(d["legs"]), float(d["torque_limit"])))


def bounds_of(bound_files: Iterable[dict[str, Any]]) -> dict[tuple[int, float], float]:
    """(legs, torque limit) -> the open-loop bound's apex [m]."""
    return {(int(d["legs"]), float(d["torque_limit"])): float(d["apex"]) for d in bound_files}


def read_bounds(folder: Path) -> dict[tuple[int, float], float]:
    """(legs, torque limit) -> the open-loop bound's apex [m] (bound.py), for every bound file in `folder`."""
    return bounds_of(read_bound_files(folder))


def draw_bounds(ax: Axes, legs: int, limits: Iterable[float], bounds: dict[tuple[int, float], float],
                colors: dict[float, str]) -> None:  # fmt: skip
    """A dashed line per torque limit at its open-loop bound, in the colour of that limit's runs."""
    for t in sorted(set(limits)):
        if (legs, t) in bounds:
            ax.axhline(bounds[(legs, t)], color=colors.get(t, "0.3"), linestyle="--", linewidth=1.2,
                       label=f"open-loop bound, {t:g} Nm")  # fmt: skip


def plot_bound_convergence(bound_files: Sequence[dict[str, Any]], out_dir: Path) -> list[Path]:
    """`bound_convergence`: per robot and torque limit, the best landed apex of each CMA-ES restart over
    its evaluations and the bound. Restarts from a trained policy that end within 3 % of the bound are in
    colour, one per start (named in the legend); the other restarts from policies are thin and blue, those from
    random starts grey. Files without restarts (hand-written bounds) are left out."""
    bound_files = [d for d in bound_files if d.get("restarts")]
    if not bound_files:
        return []
    from bound import AGREEMENT, agrees, start_run  # here: only a folder with bound files needs bound.py

    ncols = min(3, len(bound_files))
    nrows = math.ceil(len(bound_files) / ncols)
    fig, axes = new_figure((630 * ncols, 480 * nrows + 45), FIG6_DPI, nrows, ncols, sharex=False)
    axes = np.atleast_1d(axes).ravel()
    for ax, d in zip(axes, bound_files):
        colours: dict[str, str] = {}  # start run -> its colour
        labelled = set()
        for r in d["restarts"]:
            curve = r.get("curve") or []
            evals = np.array([c["evaluations"] for c in curve], dtype=float)
            apex = np.array([np.nan if c.get("best_apex") is None else c["best_apex"] for c in curve], dtype=float)
            if r.get("start", "random") == "random":
                style = {"color": "0.6", "linewidth": 0.9, "label": "from random crouch jumps"}
            elif r.get("landed") and agrees(float(r["apex"]), float(d["apex"])):
                run = start_run(r["start"])
                colour = colours.setdefault(run, f"C{len(colours) % 10}")
                style = {"color": colour, "linewidth": 1.6, "label": f"from {run}"}
            else:
                style = {"color": "tab:blue", "linewidth": 0.7, "alpha": 0.45,
                         "label": f"from other policies (not within {AGREEMENT * 100:g} %)"}  # fmt: skip
            if style["label"] in labelled:
                style["label"] = "_nolegend_"
            labelled.add(style["label"])
            ax.plot(evals, apex, **style)
        within = d.get("restarts_within_3_percent", "-")
        ax.axhline(float(d["apex"]), color="k", linestyle="--", linewidth=1.0,
                   label=f"bound {float(d['apex']):.3f} m")  # fmt: skip
        robot = "one leg" if int(d["legs"]) == 1 else "two legs"
        ax.set_title(f"{robot}, {float(d['torque_limit']):g} Nm: {within} of {len(d['restarts'])} within 3 %",
                     fontsize=9)  # fmt: skip
        ax.set_xlabel("evaluations (simulated jumps)")
        ax.set_ylabel("best landed apex [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="lower right")
    for ax in axes[len(bound_files):]:
        ax.set_visible(False)
    commits = sorted({c.strip()[:7] for d in bound_files  # a file added to with --more: "A, then B"
                      for c in str(d.get("git_commit", "?")).replace(", then ", ",").split(",")})
    shown = f"commit {', '.join(commits)}" if len(commits) <= 6 else f"{len(commits)} commits (each file's git_commit)"
    fig.text(0.005, 0.008, f"{len(bound_files)} bound files · {shown} · a gap: nothing landed yet", fontsize=8,
             color="0.35")  # fmt: skip
    return save_figure(fig, out_dir, "bound_convergence")


def finish_height_axes(ax: Axes, title: str) -> None:
    ax.set_title(title)
    ax.set_xlabel(STEPS_LABEL)
    ax.set_ylabel("max jump height [m]")
    ax.set_xlim(left=0)
    if ax.dataLim.y0 >= 0:  # heights start from the ground unless some run went below it
        ax.set_ylim(bottom=0)
    labels = ax.get_legend_handles_labels()[1]
    if max((len(label) for label in labels), default=0) > 40:  # variants: small print, under the axes
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=6, ncol=1, frameon=False)
    else:
        ax.legend(loc="best")


def plot_torque_limits(
    groups: dict[Experiment, list[Run]], out_dir: Path, band: Literal["minmax", "std"],
    bounds: dict[tuple[int, float], float] | None = None,
) -> list[Path]:
    """Fig. 6a: one leg, plain training, one line per torque limit."""
    stem = "fig6a_one_leg_torque_limits"
    chosen = {e: runs for e, runs in groups.items() if e.legs == 1 and not e.is_curriculum}
    colors = experiment_colors(groups)
    fig, ax = new_figure(FIG6_PIXELS, FIG6_DPI)
    drawn = [runs for e, runs in chosen.items() if draw_experiment(ax, e, runs, colors[e.label], band)]
    if not drawn:
        print(f"skipping {stem}: no one-legged plain-training runs with eval rows")
        return []
    draw_bounds(ax, 1, [e.t_a for e in chosen], bounds or {}, {e.t_a: colors[e.label] for e in chosen})
    finish_height_axes(ax, "(a) One leg: motor output torque limits")
    add_footer(fig, [r for runs in drawn for r in runs], f"{BAND_TEXT[band]} · 30 s jump test at T_A")
    return save_figure(fig, out_dir, stem)


def plot_curriculum(
    groups: dict[Experiment, list[Run]], legs: int, out_dir: Path, band: Literal["minmax", "std"],
    bounds: dict[tuple[int, float], float] | None = None,
) -> list[Path]:
    """Fig. 6b (one leg) / 6c (two legs): curriculum runs vs plain training at the same T_A."""
    stem = "fig6b_one_leg_curriculum" if legs == 1 else "fig6c_two_leg_curriculum"
    legs_text = "one-legged" if legs == 1 else "two-legged"
    curricula = [e for e in groups if e.legs == legs and e.is_curriculum]
    final_limits = {e.t_a for e in curricula}
    plain = [e for e in groups if e.legs == legs and not e.is_curriculum and e.t_a in final_limits]
    colors = experiment_colors(groups)
    fig, ax = new_figure(FIG6_PIXELS, FIG6_DPI)
    drawn_runs: list[Run] = []
    switches: set[int] = set()
    for e in plain + curricula:
        if draw_experiment(ax, e, groups[e], colors[e.label], band):
            drawn_runs += groups[e]
            if e.is_curriculum:
                switches.add(e.curriculum_steps)
    if not switches:
        print(f"skipping {stem}: no {legs_text} curriculum runs with eval rows")
        return []
    for i, steps in enumerate(sorted(switches)):
        label = r"stage switch $T_E \to T_A$" if i == 0 else None
        ax.axvline(steps / 1e6, color="0.3", linestyle="--", linewidth=1.2, label=label)
    draw_bounds(ax, legs, final_limits, bounds or {}, {t: "0.3" for t in final_limits})
    letter, robot = ("b", "One leg") if legs == 1 else ("c", "Two legs")
    limits = ", ".join(f"{t:g} Nm" for t in sorted(final_limits))
    finish_height_axes(ax, f"({letter}) {robot}: curriculum vs plain training at {limits}")
    add_footer(fig, drawn_runs, f"{BAND_TEXT[band]} · 30 s jump test at T_A")
    return save_figure(fig, out_dir, stem)


def _plot_series(
    ax: Axes, steps: np.ndarray, values: np.ndarray, smooth: int, color: str, label: str | None = None
) -> None:
    """Raw per-iteration values thin, their moving average on top; NaN gaps are bridged."""
    ok = np.isfinite(values)
    if not ok.any():
        return
    x = steps[ok] / 1e6
    if smooth > 1:
        ax.plot(x, values[ok], color=color, alpha=0.25, linewidth=0.8)
    ax.plot(x, moving_average(values[ok], smooth), color=color, label=label)


def plot_training(run: Run, out_dir: Path, stem: str, smooth: int) -> list[Path]:
    """Training curves of one run: return, jump height, torque limit and each reward term."""
    train = run.train
    steps = train["global_step"]
    fig, axes = new_figure(TRAIN_PIXELS, TRAIN_DPI, nrows=2, ncols=3)
    (ax_ret, ax_height, ax_torque), (ax_rh, ax_ra, ax_rf) = axes

    _plot_series(ax_ret, steps, column(train, "episodic_return"), smooth, "C0")
    ax_ret.set(title="episodic return", ylabel="return per episode [-]")

    _plot_series(ax_height, steps, column(train, "jump_height_max"), smooth, "C3", "max in iteration")
    _plot_series(ax_height, steps, column(train, "jump_height_mean"), smooth, "C0", "mean over all steps")
    if table_length(run.eval):
        eval_steps, eval_heights = run.eval["global_step"] / 1e6, column(run.eval, "max_jump_height")
        ax_height.plot(eval_steps, eval_heights, "ks", markersize=5, label="eval: max in 30 s test at T_A")
    ax_height.set(title="jump height h", ylabel="jump height [m]")

    ax_torque.step(steps / 1e6, column(train, "torque_limit"), where="post", color="C2")
    ax_torque.set(title=r"torque limit $T_\mathrm{max}$ (stage 1 → 2)", ylabel="torque limit [N·m]")
    ax_torque.set_ylim(bottom=0, top=1.15 * max(run.t_a, run.t_e or 0.0))

    for ax, name, title, color in (
        (ax_rh, "reward_height", r"height reward $r_\mathrm{height}$, eq. (4)", "C1"),
        (ax_ra, "reward_angular", r"angular-velocity penalty $r_\mathrm{angular}$, eq. (5)", "C4"),
        (ax_rf, "reward_fall", r"fall penalty $r_\mathrm{fall}$, eq. (6)", "C5"),
    ):
        _plot_series(ax, steps, column(train, name), smooth, color)
        ax.set(title=title, ylabel="reward per episode [-]", xlabel=STEPS_LABEL)

    for ax in axes.flat:
        ax.set_xlim(left=0)
        if run.curriculum_steps:
            label = "stage switch" if ax is ax_torque else None
            ax.axvline(run.curriculum_steps / 1e6, color="0.3", linestyle="--", linewidth=1.2, label=label)
        if not ax.has_data():
            ax.text(0.5, 0.5, "no data yet", transform=ax.transAxes, ha="center", va="center", color="0.5")
    for ax in (ax_height, ax_torque):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best")

    robot = "one leg" if run.legs == 1 else "two legs"
    seed = f", seed {run.seed}" if run.seed is not None else ""
    fig.suptitle(f"{run.name}: {robot}, {run.experiment.label}{seed}")
    smoothing = f"thin: per iteration, thick: moving average over {smooth} iterations" if smooth > 1 else ""
    add_footer(fig, [run], f"{run.folder} · {smoothing}" if smoothing else str(run.folder))
    return save_figure(fig, out_dir, stem)


def training_stems(runs: Sequence[Run], root: Path) -> list[str]:
    """`train_<run folder>` in file-name-safe characters; where run names repeat, the run's
    folder below `root` stands in for its name."""

    def safe(text: str) -> str:
        return "train_" + re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_")

    stems = [safe(run.name) for run in runs]
    return [
        safe(str(run.folder.relative_to(root)) or run.name) if stems.count(stem) > 1 else stem
        for run, stem in zip(runs, stems, strict=True)
    ]


@dataclass
class PlotArgs:
    """Plot paper Fig. 6 (jump height vs steps) and per-run training curves from CSV logs.

    FOLDER is a run folder or a folder with run folders one or two levels down; folders named archive,
    exploration, probes or bounds below it are skipped (see --include-archived), so `results/` draws the
    seed grid in results/grid alone. Writes
    fig6a_one_leg_torque_limits, fig6b_one_leg_curriculum, fig6c_two_leg_curriculum and
    train_<run folder>, as PNG and PDF. For a Markdown table of the runs, see
    `python plot_results.py table --help`; for a filmstrip of one jump from a checkpoint,
    `python evaluate.py filmstrip --help`.
    """

    folder: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="FOLDER")]
    """results folder to scan (one run, or run folders up to two levels below it)"""
    out: Path | None = None
    """where to write the figures; None: FOLDER/figures"""
    band: Literal["minmax", "std"] = "minmax"
    """band around the mean over seeds: min-max, or mean +- 1 sample std"""
    smooth: int = 10
    """moving-average window for training curves, in PPO iterations (1: no smoothing)"""
    training_figures: bool = True
    """also draw one training-curve figure per run"""
    exclude: tuple[str, ...] = ()
    """more folders below FOLDER to leave out, by name or glob pattern (e.g. --exclude 'extra*')"""
    include_archived: bool = False
    """also read the runs in folders named archive, exploration, probes, bounds or baselines below FOLDER, which are
    skipped by default (superseded runs and searches, not the reference runs in results/grid); a FOLDER
    that is itself one of them is read whole anyway"""
    stop_tests: bool = False
    """also draw the jump tests a run made when it was stopped (to resume later), off its --save-every schedule;
    by default the curves have the scheduled tests only, at the same steps for every seed"""


def plot_folder(args: PlotArgs) -> int:
    """Draw every figure the logs in `args.folder` allow; InputError when there is none."""
    root = args.folder
    if not root.exists():
        raise InputError(f"{root} does not exist")
    if not root.is_dir():
        raise InputError(f"{root} is not a folder")
    if args.smooth < 1:
        raise InputError(f"--smooth must be >= 1 PPO iteration (1: no smoothing), got {args.smooth}")
    out_dir = args.out if args.out is not None else root / "figures"
    runs = load_runs(root, skip=out_dir, exclude=skipped_folders(root, args.exclude, args.include_archived))
    if not runs:
        raise InputError(f"nothing to plot: no run folders (with a readable {CONFIG_FILE}) in {root}")
    groups = group_runs(runs if args.stop_tests else [on_schedule(r) for r in runs])
    bound_files = read_bound_files(root / BOUNDS_FOLDER)
    bounds = bounds_of(bound_files)
    written: list[Path] = []
    with matplotlib.rc_context(STYLE):
        written += plot_torque_limits(groups, out_dir, args.band, bounds)
        written += plot_curriculum(groups, 1, out_dir, args.band, bounds)
        written += plot_curriculum(groups, 2, out_dir, args.band, bounds)
        written += plot_bound_convergence(bound_files, out_dir)
        if args.training_figures:
            for run, stem in zip(runs, training_stems(runs, root), strict=True):
                if table_length(run.train) == 0:
                    print(f"skipping {stem}: {run.folder / TRAIN_FILE} has no rows yet")
                else:
                    written += plot_training(run, out_dir, stem, args.smooth)
    if not written:
        raise InputError(f"nothing to plot: {len(runs)} run(s) in {root}, none with log rows yet")
    return 0


# ---------------------------------------------------------------------------------------------
# A Markdown table of the runs (for README)
# ---------------------------------------------------------------------------------------------

# The paper's max jump height after 30M steps (Sect. 5, Fig. 6) by (legs, T_E, T_A).
PAPER_RESULTS = {
    (1, None, 50.0): "0.226 m (Fig. 6a)",
    (1, None, 100.0): "0.663 m (Fig. 6a)",
    (1, None, 150.0): "0.920 m (Fig. 6a)",
    (1, 100.0, 50.0): "0.391 m (Fig. 6b)",
    (1, 150.0, 50.0): "+32 % over 50 N·m (Fig. 6b)",
    (2, 100.0, 50.0): "0.254 m (Fig. 6c)",
    (2, None, 50.0): "no stable jumping (Fig. 6c)",
    (2, 150.0, 50.0): "no stable jumping (Fig. 6c)",
}


def training_seconds(train: Table) -> float:
    """Training wall time over all sessions: wall_time restarts at 0 when a run resumes."""
    wall = column(train, "wall_time")
    wall = wall[np.isfinite(wall)]
    if len(wall) == 0:
        return math.nan
    ends = np.flatnonzero(np.diff(wall) < 0)  # the last row of each session but the final one
    return float(wall[ends].sum() + wall[-1])


def describe_experiment(run: Run) -> str:
    legs = "one leg" if run.legs == 1 else "two legs"
    if run.t_e is None:
        return f"{legs}, {run.t_a:g} N·m"
    return f"{legs}, {run.t_e:g} → {run.t_a:g} N·m (switch at {run.curriculum_steps / 1e6:g}M)"


def jump_test_text(eval_table: Table, row: int) -> str:
    def cell(name: str) -> float:
        return float(column(eval_table, name)[row])

    if not all(math.isfinite(cell(k)) for k in ("max_jump_height", "max_foot_clearance", "num_jumps", "fell")):
        return "values missing"
    fell = "fell" if cell("fell") > 0 else "no fall"
    text = (f"{cell('max_jump_height'):.2f} m, clearance {cell('max_foot_clearance'):.2f} m, "
            f"{cell('num_jumps'):.0f} flights, {fell}")  # fmt: skip
    if "apex_tilt_deg" in eval_table and math.isfinite(cell("apex_tilt_deg")):  # logged since the stability check
        text += (f", apex tilt {cell('apex_tilt_deg'):.0f}°, yaw drift {cell('yaw_drift_deg'):.0f}°, "
                 f"drift {cell('horizontal_drift_m'):.1f} m")  # fmt: skip
    return text


def robustness_text(folder: Path) -> str:
    """Whether the run's robustness report (evaluate.py) passes its finer-solve check, and for which checkpoint."""
    path = folder / "robustness.json"
    if not path.is_file():
        return "not tested"
    try:
        report = json.loads(path.read_text())
        verdict = "passes" if report["passes"] else "fails"
        checkpoint = Path(report["checkpoint"]).name
        nominal = report.get("conditions", {}).get("nominal", {}).get("tests")
        from jumptest import rises  # the definition of a test that jumps

        if nominal and not any(rises(t) for t in nominal):
            verdict = "no jump to test"  # it stands still, or shuffles its feet; say what it is
    except (OSError, ValueError, KeyError, TypeError):
        return "unreadable report"
    return f"{verdict} ([report]({(folder / 'robustness.md').as_posix()}), {checkpoint})"


def bound_text(height: float, legs: int, t_a: float, bounds: dict[tuple[int, float], float]) -> str:
    """The last jump test's height over the open-loop bound at T_A."""
    if (legs, t_a) not in bounds or not math.isfinite(height):
        return "-"
    return f"{height / bounds[(legs, t_a)]:.2f} (bound {bounds[(legs, t_a)]:.2f} m)"


# Flags that say where or how fast a run ran, not what it learned: a resume that changes only these
# (or adds --resume) is the same experiment. Each takes one value: the value-taking ones of
# settings.RUN_ONLY_FLAGS, and --save-every.
PLACE_FLAGS = ("--cpus", "--env-groups", "--num-workers", "--update-threads", "--results-dir", "--run-name",
               "--save-every")  # fmt: skip


def learning_flags(command: str) -> list[str]:
    """The tokens of a ppo_jump.py command that set what the run learns (PLACE_FLAGS and --resume dropped)."""
    try:
        tokens = shlex.split(command)
    except ValueError:
        return command.split()
    kept, skip = [], False
    for token in tokens:
        name = token.split("=", 1)[0]
        if skip:
            skip = False
        elif name in PLACE_FLAGS:
            skip = "=" not in token
        elif token != "--resume":
            kept.append(token)
    return kept


def changed_resumes(config: dict[str, Any]) -> list[tuple[int, str]]:
    """(step, command) of each resume whose learning flags differ from those the run had until then."""
    current = learning_flags(str(config.get("command", "")))
    out = []
    for entry in config.get("resumed", []) or []:
        command = str(entry.get("command", ""))
        flags = learning_flags(command)
        if flags != current:
            out.append((int(entry.get("global_step", 0)), command))
            current = flags
    return out


def run_table(runs: Sequence[Run], root: Path) -> str:
    """One Markdown row per run, in the order of `runs`."""
    bounds = read_bounds(root / BOUNDS_FOLDER)
    lines = [
        "| run | experiment | seed | steps | wall time | last jump test | best jump test (steps) | finer solves |"
        " learned / bound | paper, 30M steps | command |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for run in runs:
        steps = column(run.train, "global_step")
        seconds = training_seconds(run.train)
        wall = "-" if math.isnan(seconds) else f"{seconds / 60:.0f} min"
        n_eval = table_length(run.eval)
        last = jump_test_text(run.eval, n_eval - 1) if n_eval else "-"
        best = "-"
        scheduled = on_schedule(run).eval  # as Fig. 6 and sweep.py summary: not the tests made where it stopped
        heights = column(scheduled, "max_jump_height") if n_eval else np.array([])
        if np.isfinite(heights).any():
            i = int(np.nanargmax(heights))
            best = f"{heights[i]:.2f} m ({column(scheduled, 'global_step')[i] / 1e6:.2f}M)"
        elif n_eval:
            best = "values missing"
        paper = PAPER_RESULTS.get((run.legs, run.t_e, run.t_a), "-")
        config = run.config
        command = f"`{config.get('command', '-')}`" + "".join(
            f", resumed at {step / 1e6:.2f}M as `{text}`" for step, text in changed_resumes(config))
        command = command.replace("|", "\\|")
        name = str(run.folder.relative_to(root)) if run.folder != root else run.name
        done = int(steps[-1]) if len(steps) else 0
        total = config.get("total_timesteps")
        unfinished = isinstance(total, int) and done < total - config.get("batch_size", 0)
        steps_text = f"{done:,} of {total:,} (unfinished)" if unfinished else f"{done:,}"
        last_height = heights[-1] if len(heights) else math.nan
        ratio = bound_text(last_height, run.legs, run.t_a, bounds)
        lines.append(
            f"| {name} | {describe_experiment(run)} | {run.seed if run.seed is not None else '-'} | "
            f"{steps_text} | {wall} | {last} | {best} | {robustness_text(run.folder)} | {ratio} | {paper} | "
            f"{command} |"
        )
    return "\n".join(lines)


@dataclass
class TableArgs:
    """Print a Markdown table of the runs in FOLDER: command, seed, steps, wall time, jump tests.

    Folders named archive, exploration, probes, bounds or baselines below FOLDER are skipped (see
    --include-archived)."""

    folder: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="FOLDER")]
    """results folder to scan (one run, or run folders up to two levels below it)"""
    exclude: tuple[str, ...] = ()
    """more folders below FOLDER to leave out, by name or glob pattern (e.g. --exclude 'extra*')"""
    include_archived: bool = False
    """also read the runs in folders named archive, exploration, probes, bounds or baselines below FOLDER, which are
    skipped by default (superseded runs and searches, not the reference runs in results/grid); a FOLDER
    that is itself one of them is read whole anyway"""


def print_table(args: TableArgs) -> int:
    if not args.folder.is_dir():
        raise InputError(f"{args.folder} is not a folder")
    runs = load_runs(args.folder, exclude=skipped_folders(args.folder, args.exclude, args.include_archived))
    if not runs:
        raise InputError(f"no run folders (with a readable {CONFIG_FILE}) in {args.folder}")
    print(run_table(sorted(runs, key=lambda r: str(r.folder)), args.folder))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ["table"]:
            return print_table(tyro.cli(TableArgs, args=argv[1:], prog="plot_results.py table"))
        if argv[:1] == ["filmstrip"]:
            raise InputError("the filmstrip is in evaluate.py: python evaluate.py filmstrip CHECKPOINT --out strip.png")
        return plot_folder(tyro.cli(PlotArgs, args=argv, prog="plot_results.py"))
    except (InputError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    if hasattr(signal, "SIGPIPE"):  # a reader that goes away (`| head`) ends this quietly, as any Unix tool
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    sys.exit(main())
