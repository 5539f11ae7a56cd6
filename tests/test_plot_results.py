"""Tests of plot_results.py on small logs written here: reading, seed aggregation, figures,
and CLI errors."""

from __future__ import annotations

import contextlib
import csv
import importlib
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "plot_results.py"
sys.path.insert(0, str(ROOT))
pr = importlib.import_module("plot_results")

# The formats the trainer writes, spelled out here so that a drift in plot_results.py shows.
TRAIN_HEADER = [
    *("global_step", "iteration", "stage", "torque_limit", "wall_time", "sps"),
    *("episodic_return", "episodic_length", "jump_height_mean", "jump_height_max"),
    *("reward_height", "reward_angular", "reward_fall", "learning_rate", "value_loss"),
    *("policy_loss", "entropy", "approx_kl", "clip_frac", "explained_variance"),
]
EVAL_HEADER = [
    *("global_step", "stage", "torque_limit", "max_jump_height", "max_foot_clearance"),
    *("airtime", "num_jumps", "fell", "checkpoint"),
]
M = 1_000_000


# ---------------------------------------------------------------------------------------------
# Writing fake runs
# ---------------------------------------------------------------------------------------------


def write_csv(path: Path, header: list[str], rows: list[dict[str, object]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)


def learning_curve(steps: np.ndarray, final: float, rate: float = 0.25) -> np.ndarray:
    """Jump height rising fast, then slowly (the shape of paper Fig. 6)."""
    return final * (1.0 - np.exp(-rate * steps / M))


def write_run(
    folder: Path,
    *,
    legs: int = 1,
    t_a: float = 50.0,
    t_e: float | None = None,
    curriculum_steps: int = 0,
    seed: int = 0,
    final_height: float = 0.3,
    total: int = 30 * M,
    iterations: int = 40,
    eval_every: int = 5 * M,
    with_eval: bool = True,
) -> Path:
    folder.mkdir(parents=True)
    config = {
        "legs": legs,
        "t_e": t_e,
        "t_a": t_a,
        "curriculum_steps": curriculum_steps,
        "total_timesteps": total,
        "seed": seed,
        "run_name": folder.name,
        "git_commit": f"abc{seed}def0123456789",
    }
    (folder / "config.json").write_text(json.dumps(config))
    rng = np.random.default_rng(seed)
    steps = np.linspace(total / iterations, total, iterations).astype(int)
    height = learning_curve(steps, final_height) + 0.02 * rng.standard_normal(iterations)
    train = []
    for i, (step, h) in enumerate(zip(steps, height, strict=True)):
        stage = 1 if curriculum_steps == 0 or step <= curriculum_steps else 2
        finished = i % 7 != 3  # some iterations finish no episode: empty cells
        train.append(
            {
                "global_step": step,
                "iteration": i + 1,
                "stage": stage,
                "torque_limit": t_e if stage == 1 and t_e is not None else t_a,
                "wall_time": 10.0 * i,
                "sps": 3000,
                "episodic_return": 100 * h if finished else "",
                "episodic_length": 500 if finished else "",
                "jump_height_mean": 0.6 * h if finished else "",
                "jump_height_max": h if finished else "",
                "reward_height": 120 * h if finished else "",
                "reward_angular": -5.0 if finished else "",
                "reward_fall": -10.0 * (i % 2) if finished else "",
                "learning_rate": 3e-4,
                "value_loss": 1.0,
                "policy_loss": -0.01,
                "entropy": 4.0,
                "approx_kl": 0.01,
                "clip_frac": 0.1,
                "explained_variance": 0.9,
            }
        )
    write_csv(folder / "train.csv", TRAIN_HEADER, train)
    evals = []
    for step in range(eval_every, total + 1, eval_every) if with_eval else []:
        evals.append(
            {
                "global_step": step,
                "stage": 1 if curriculum_steps == 0 or step <= curriculum_steps else 2,
                "torque_limit": t_a,
                "max_jump_height": float(learning_curve(np.array(step), final_height)),
                "max_foot_clearance": 0.1,
                "airtime": 0.3,
                "num_jumps": 40,
                "fell": 0,
                "checkpoint": f"step_{step}.pt",
            }
        )
    write_csv(folder / "eval.csv", EVAL_HEADER, evals)
    return folder


def run_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = pr.main(argv)
    return code, out.getvalue(), err.getvalue()


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture(scope="module")
def plotted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str, str]:
    """A results folder like a real one, plotted once: (root, exit code, stdout, stderr)."""
    root = tmp_path_factory.mktemp("results")
    for seed in (0, 1):  # two seeds of one experiment, two levels down
        write_run(root / "one_leg_50" / f"s{seed}", seed=seed, final_height=0.23 + 0.02 * seed)
    write_run(root / "one_leg_100_s0", t_a=100.0, final_height=0.66)
    write_run(root / "one_leg_150_s0", t_a=150.0, final_height=0.92, with_eval=False)
    write_run(root / "one_leg_100to50_s0", t_e=100.0, curriculum_steps=10 * M, final_height=0.39)
    write_run(root / "two_leg_100to50_s0", legs=2, t_e=100.0, curriculum_steps=10 * M)
    write_run(root / "two_leg_50_s0", legs=2, final_height=0.05)
    # A run still writing: both logs end in the middle of a row.
    with (root / "one_leg_100_s0" / "train.csv").open("a") as f:
        f.write("31000000,41,1,100.0,40")
    with (root / "one_leg_100_s0" / "eval.csv").open("a") as f:
        f.write("35000000,1,100.0,0.7")
    (root / "notes").mkdir()
    (root / "notes" / "README.txt").write_text("not a run")
    code, out, err = run_main([str(root)])
    return root, code, out, err


# ---------------------------------------------------------------------------------------------
# Figures from a folder of runs
# ---------------------------------------------------------------------------------------------

FIG6 = ["fig6a_one_leg_torque_limits", "fig6b_one_leg_curriculum", "fig6c_two_leg_curriculum"]
TRAIN = [
    "train_s0",
    "train_s1",
    "train_one_leg_100_s0",
    "train_one_leg_150_s0",
    "train_one_leg_100to50_s0",
    "train_two_leg_100to50_s0",
    "train_two_leg_50_s0",
]


def test_every_figure_is_written(plotted: tuple[Path, int, str, str]) -> None:
    root, code, _, err = plotted
    assert code == 0, err
    written = sorted(p.name for p in (root / "figures").iterdir())
    assert written == sorted(f"{stem}.{ext}" for stem in FIG6 + TRAIN for ext in ("png", "pdf"))


def test_pngs_are_images_of_the_chosen_size(plotted: tuple[Path, int, str, str]) -> None:
    figures = plotted[0] / "figures"
    for stem in FIG6 + TRAIN:
        with Image.open(figures / f"{stem}.png") as image:
            assert image.format == "PNG"
            assert image.size == (pr.FIG6_PIXELS if stem in FIG6 else pr.TRAIN_PIXELS)
            pixels = np.asarray(image.convert("L"))
        assert pixels.min() < 100 < pixels.max(), f"{stem}.png looks blank"


def test_pdfs_are_pdfs(plotted: tuple[Path, int, str, str]) -> None:
    for stem in FIG6 + TRAIN:
        assert (plotted[0] / "figures" / f"{stem}.pdf").read_bytes().startswith(b"%PDF")


def test_non_run_folder_is_reported_and_skipped(plotted: tuple[Path, int, str, str]) -> None:
    err = plotted[3]
    assert "notes: not a run folder" in err
    assert "Traceback" not in err


def test_run_without_eval_rows_keeps_its_training_figure(tmp_path: Path) -> None:
    write_run(tmp_path / "early", with_eval=False)
    code, out, _ = run_main([str(tmp_path)])
    assert code == 0
    assert (tmp_path / "figures" / "train_early.png").is_file()
    assert "skipping fig6a_one_leg_torque_limits" in out
    assert not (tmp_path / "figures" / "fig6a_one_leg_torque_limits.png").exists()


def test_out_flag_and_single_run_folder(tmp_path: Path) -> None:
    run = write_run(tmp_path / "run", iterations=5)
    code, _, _ = run_main([str(run), "--out", str(tmp_path / "figs"), "--no-training-figures"])
    assert code == 0
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "fig6a_one_leg_torque_limits.pdf",
        "fig6a_one_leg_torque_limits.png",
    ]


def test_corrupt_config_is_skipped(tmp_path: Path) -> None:
    write_run(tmp_path / "good", iterations=5)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "config.json").write_text('{"legs": 1, "t_a": ')
    code, _, err = run_main([str(tmp_path), "--no-training-figures"])
    assert code == 0
    assert "bad: unreadable config.json" in err


# ---------------------------------------------------------------------------------------------
# Command line errors: one line, exit code 2, never a traceback
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["empty", "missing", "corrupt"])
def test_nothing_to_plot_exits_2(tmp_path: Path, case: str) -> None:
    folder = tmp_path / "results"
    if case != "missing":
        folder.mkdir()
    if case == "corrupt":
        (folder / "run").mkdir()
        (folder / "run" / "config.json").write_text("not json")
    result = run_cli(str(folder))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ")
    assert len(lines) == (2 if case == "corrupt" else 1)  # the skipped run, then the error


def test_help_says_that_replays_are_evaluate_pys_job() -> None:
    result = run_cli("--help")
    assert result.returncode == 0
    assert "evaluate.py" in result.stdout


def test_filmstrip_points_to_evaluate_py(tmp_path: Path) -> None:
    code, _, err = run_main(["filmstrip", str(tmp_path / "nope.pt")])
    assert code == 2
    assert err.startswith("error: ") and "evaluate.py filmstrip" in err and err.count("\n") == 1


# ---------------------------------------------------------------------------------------------
# Reading logs and grouping runs
# ---------------------------------------------------------------------------------------------


def test_partial_last_row_and_empty_cells(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_text("global_step,x,y\n20,2,\n10,1,0.5\n30,3,0.12")  # last row lacks its newline
    table = pr.read_csv_table(path)
    np.testing.assert_array_equal(table["global_step"], [10, 20])  # sorted by step
    np.testing.assert_array_equal(table["y"], [0.5, np.nan])
    path.write_text("global_step,x,y\n10,1,0.5\n20,2\n")  # a short row is dropped too
    assert pr.table_length(pr.read_csv_table(path)) == 1


@pytest.mark.parametrize("text", ["", "global_step,x\n", "global_st"])
def test_empty_logs_read_as_no_rows(tmp_path: Path, text: str) -> None:
    path = tmp_path / "log.csv"
    path.write_text(text)
    assert pr.table_length(pr.read_csv_table(path)) == 0
    assert pr.table_length(pr.read_csv_table(tmp_path / "missing.csv")) == 0


def test_plain_training_however_spelled(tmp_path: Path) -> None:
    plain = [
        write_run(tmp_path / "a", t_e=None, curriculum_steps=0, iterations=2),
        write_run(tmp_path / "b", t_e=50.0, curriculum_steps=10 * M, iterations=2),
        write_run(tmp_path / "c", t_e=100.0, curriculum_steps=0, iterations=2),
    ]
    curriculum = write_run(tmp_path / "d", t_e=100.0, curriculum_steps=10 * M, iterations=2)
    groups = pr.group_runs(pr.load_run(f) for f in [*plain, curriculum])
    assert {e.label: len(runs) for e, runs in groups.items()} == {
        "50 Nm": 3,
        "100→50 Nm (curriculum)": 1,
    }


# ---------------------------------------------------------------------------------------------
# Seed aggregation
# ---------------------------------------------------------------------------------------------


def test_aggregate_on_shared_steps() -> None:
    steps = np.array([5, 10, 15]) * M
    band = pr.aggregate_seeds([(steps, [1.0, 2.0, 3.0]), (steps, [3.0, 4.0, 8.0])])
    np.testing.assert_array_equal(band.steps, steps)
    np.testing.assert_allclose(band.mean, [2.0, 3.0, 5.5])
    np.testing.assert_allclose(band.low, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(band.high, [3.0, 4.0, 8.0])
    assert band.n == 2 and band.cut_at is None
    std = pr.aggregate_seeds([(steps, [1.0, 2.0, 3.0]), (steps, [3.0, 4.0, 8.0])], band="std")
    np.testing.assert_allclose(std.high - std.mean, np.std([[1, 2, 3], [3, 4, 8]], 0, ddof=1))


def test_aggregate_interpolates_onto_the_common_range() -> None:
    a = (np.array([0, 10, 20, 30]), np.array([0.0, 1.0, 2.0, 3.0]))
    b = (np.array([0, 15, 25]), np.array([0.0, 3.0, 5.0]))
    band = pr.aggregate_seeds([a, b])
    np.testing.assert_array_equal(band.steps, [0, 10, 15, 20, 25])  # union, up to b's end
    np.testing.assert_allclose(band.mean, [0.0, 1.5, 2.25, 3.0, 3.75])
    np.testing.assert_allclose(band.low, [0.0, 1.0, 1.5, 2.0, 2.5])
    np.testing.assert_allclose(band.high, [0.0, 2.0, 3.0, 4.0, 5.0])
    assert band.cut_at == 25


def test_aggregate_skips_nan_and_repeated_steps() -> None:
    a = (np.array([0, 10, 10, 20]), np.array([0.0, 9.0, 1.0, 2.0]))  # resumed at 10: last wins
    b = (np.array([0, 10, 20]), np.array([2.0, np.nan, 4.0]))
    band = pr.aggregate_seeds([a, b, (np.array([5]), np.array([np.nan]))])
    assert band.n == 2
    np.testing.assert_allclose(band.mean, [1.0, 2.0, 3.0])
    assert pr.aggregate_seeds([]) is None
    assert pr.aggregate_seeds([([0, 1], [1.0, 2.0]), ([5, 6], [1.0, 2.0])]) is None


def test_seeds_past_the_shortest_go_on_alone() -> None:
    a = (np.array([0, 10, 20, 30]), np.array([0.0, 1.0, np.nan, 3.0]))
    b = (np.array([0, 15, 25]), np.array([0.0, 3.0, 5.0]))
    band = pr.aggregate_seeds([a, b])
    parts = pr.seeds_beyond([a, b], band.cut_at)
    assert len(parts) == 1  # b ends at the cut
    steps, values = parts[0]
    np.testing.assert_array_equal(steps, [10, 30])  # from a's last point before 25 (20 is NaN)
    np.testing.assert_array_equal(values, [1.0, 3.0])
    assert pr.seeds_beyond([a, b], 30) == []


def test_fig6_draws_the_longer_seed_past_the_shortest(tmp_path: Path) -> None:
    write_run(tmp_path / "s1", t_a=100.0, seed=1)
    write_run(tmp_path / "s2", t_a=100.0, seed=2, total=15 * M, iterations=20)  # stopped halfway
    runs = pr.load_runs(tmp_path)
    ((experiment, group),) = pr.group_runs(runs).items()
    fig, ax = pr.new_figure((400, 300), 100)
    assert pr.draw_experiment(ax, experiment, group, "C0", "minmax")
    dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 1 and dashed[0].get_label() == "one seed, past the shortest"
    longest = max(run.eval["global_step"][-1] for run in group)
    assert dashed[0].get_xdata()[-1] == longest / 1e6


def test_moving_average_skips_nan() -> None:
    smooth = pr.moving_average(np.array([1.0, np.nan, 3.0, 5.0]), 3)
    np.testing.assert_allclose(smooth, [1.0, 2.0, 4.0, 4.0])


# ---------------------------------------------------------------------------------------------
# Runs and experiments
# ---------------------------------------------------------------------------------------------


def test_rows_cut_off_mid_write_are_dropped(plotted: tuple[Path, int, str, str]) -> None:
    run = pr.load_run(plotted[0] / "one_leg_100_s0")
    assert pr.table_length(run.train) == 40 and run.train["global_step"][-1] == 30 * M
    np.testing.assert_array_equal(run.eval["global_step"], np.arange(5, 31, 5) * M)


def test_training_figure_names_stay_unique(tmp_path: Path) -> None:
    runs = [pr.load_run(write_run(tmp_path / g / "s0", iterations=2)) for g in ("a", "b/c")]
    runs.append(pr.load_run(write_run(tmp_path / "x y", iterations=2)))
    assert pr.training_stems(runs, tmp_path) == ["train_a_s0", "train_b_c_s0", "train_x_y"]


def test_runs_with_other_settings_are_other_experiments(tmp_path: Path) -> None:
    for name, seed, extra in (("a", 1, {}), ("b", 2, {}), ("c", 1, {"gamma": 0.995, "env_kwargs": {"p_fall": 200}})):
        folder = write_run(tmp_path / name, t_a=100.0, seed=seed)
        config = json.loads((folder / "config.json").read_text())
        # flags that only change speed or the command-line jump test do not make another experiment
        config.update({"gamma": 0.99, "env_kwargs": {}, "command": f"run {name}", "machine": name,
                       "update_threads": seed, "test_seeds": seed - 1, **extra})  # fmt: skip
        (folder / "config.json").write_text(json.dumps(config))
    groups = pr.group_runs(pr.load_runs(tmp_path))
    sizes = sorted((e.label, len(runs)) for e, runs in groups.items())
    assert sizes == [("100 Nm [gamma=0.99, p_fall=-]", 2), ("100 Nm [gamma=0.995, p_fall=200]", 1)]


def test_a_setting_written_as_20_and_as_20_0_is_one_experiment(tmp_path: Path) -> None:
    for name, seed, yaw in (("a", 1, 20), ("b", 2, 20.0), ("c", 3, 25)):
        folder = write_run(tmp_path / name, t_a=100.0, seed=seed)
        config = json.loads((folder / "config.json").read_text())
        config["env_kwargs"] = {"yaw_max": yaw, "soft_gates": True}
        (folder / "config.json").write_text(json.dumps(config))
    groups = pr.group_runs(pr.load_runs(tmp_path))
    assert sorted(len(runs) for runs in groups.values()) == [1, 2]
    assert ("soft_gates", "true") in pr.run_settings(json.loads((tmp_path / "a" / "config.json").read_text()))


def test_an_env_argument_a_run_predates_counts_at_its_default(tmp_path: Path) -> None:
    for name, seed, env in (("old", 1, {"k_h": 100.0}), ("new", 2, {"k_h": 100.0, "reset_yaw": 0.0}),
                            ("turned", 3, {"k_h": 100.0, "reset_yaw": 30.0})):  # fmt: skip
        folder = write_run(tmp_path / name, legs=2, t_a=100.0, seed=seed)
        config = json.loads((folder / "config.json").read_text())
        config.update(ppo={"learning_rate": 3e-4}, env_config=env)
        (folder / "config.json").write_text(json.dumps(config))
    groups = pr.group_runs(pr.load_runs(tmp_path))
    assert sorted(sorted(r.name for r in runs) for runs in groups.values()) == [["new", "old"], ["turned"]]
    assert {e.variant for e in groups} == {"reset_yaw=0", "reset_yaw=30"}


def test_a_learning_setting_a_run_predates_counts_at_what_it_ran_with(tmp_path: Path) -> None:
    # made before --exploration and --anneal-lr-to existed, a run ran with independent noise and no floor
    for name, seed, ppo in (("old", 1, {}), ("new", 2, {"exploration": "independent", "anneal_lr_to": 0.0}),
                            ("mirror", 3, {"exploration": "mirror", "anneal_lr_to": 0.0})):  # fmt: skip
        folder = write_run(tmp_path / name, t_a=100.0, seed=seed)
        config = json.loads((folder / "config.json").read_text())
        config.update(ppo={"learning_rate": 3e-4, **ppo}, env_config={"k_h": 100.0})
        (folder / "config.json").write_text(json.dumps(config))
    groups = pr.group_runs(pr.load_runs(tmp_path))
    assert sorted(sorted(r.name for r in runs) for runs in groups.values()) == [["mirror"], ["new", "old"]]
    assert {e.variant for e in groups} == {'exploration="independent"', 'exploration="mirror"'}


def test_same_limits_with_another_stage_length_get_their_own_label(tmp_path: Path) -> None:
    for name, steps in (("a", 3 * M), ("b", 3 * M), ("c", 10 * M)):
        write_run(tmp_path / name, t_e=100.0, t_a=50.0, curriculum_steps=steps, seed=ord(name))
    groups = pr.group_runs(pr.load_runs(tmp_path))
    labels = sorted((e.label, len(runs)) for e, runs in groups.items())
    assert labels == [("100→50 Nm (curriculum) [stage 1 10M]", 1), ("100→50 Nm (curriculum) [stage 1 3M]", 2)]
    assert len(set(pr.experiment_colors(groups).values())) == 2


# ---------------------------------------------------------------------------------------------
# The Markdown table
# ---------------------------------------------------------------------------------------------


def test_training_seconds_add_up_over_resumed_sessions() -> None:
    wall = np.array([10.0, 20.0, 30.0, 5.0, 15.0, np.nan, 25.0])  # resumed after the third row
    assert pr.training_seconds({"global_step": np.arange(7.0), "wall_time": wall}) == 55.0


def test_table_has_a_row_per_run_with_the_papers_number(tmp_path: Path) -> None:
    write_run(tmp_path / "a_100", t_a=100.0, final_height=0.5, seed=3)
    write_run(tmp_path / "b_100to50", t_e=100.0, t_a=50.0, curriculum_steps=10 * M)
    code, out, err = run_main(["table", str(tmp_path)])
    assert code == 0, err
    rows = [line for line in out.splitlines() if line.startswith("| ")]
    assert len(rows) == 4  # header, rule, two runs
    a, b = rows[2].split(" | "), rows[3].split(" | ")
    assert a[0] == "| a_100" and a[1] == "one leg, 100 N·m" and a[2] == "3" and a[3] == "30,000,000"
    assert a[4] == "6 min"  # wall_time 0 ... 390 s
    assert a[7] == "not tested" and a[8] == "-" and a[9] == "0.663 m (Fig. 6a)"  # no bound yet
    assert b[1] == "one leg, 100 → 50 N·m (switch at 10M)" and b[9] == "0.391 m (Fig. 6b)"


def test_bounds_give_a_learned_over_bound_column_and_dashed_lines(tmp_path: Path) -> None:
    write_run(tmp_path / "a_100", t_a=100.0, final_height=0.5)
    (tmp_path / "bounds").mkdir()
    (tmp_path / "bounds" / "bound_1leg_100.json").write_text(json.dumps({"legs": 1, "torque_limit": 100.0,
                                                                          "apex": 0.4}))  # fmt: skip
    (tmp_path / "bounds" / "bound_1leg_7.json").write_text("{broken")
    assert pr.read_bounds(tmp_path / "bounds") == {(1, 100.0): 0.4}
    code, out, err = run_main(["table", str(tmp_path)])
    assert code == 0, err
    row = [line for line in out.splitlines() if line.startswith("| a_100")][0].split(" | ")
    last = float(row[5].split(" m")[0])
    assert row[8] == f"{last / 0.4:.2f} (bound 0.40 m)"
    import matplotlib.pyplot as plt

    lines = []
    original = plt.Axes.axhline

    def recording_axhline(self, y=0, *a, **kw):
        lines.append((y, kw.get("linestyle")))
        return original(self, y, *a, **kw)

    plt.Axes.axhline = recording_axhline
    try:
        assert run_main([str(tmp_path), "--no-training-figures"])[0] == 0
    finally:
        plt.Axes.axhline = original
    assert (0.4, "--") in lines


def test_bound_files_give_a_convergence_figure_of_every_restart(tmp_path: Path) -> None:
    write_run(tmp_path / "a_100", t_a=100.0, final_height=0.5)
    (tmp_path / "bounds").mkdir()
    restarts = [{"seed": 0, "start": "random", "curve": [{"evaluations": 12, "best_apex": None},
                                                         {"evaluations": 24, "best_apex": 0.3}]},
                {"seed": 1, "start": "results/x_s1/checkpoints/ckpt_1.pt", "apex": 0.55, "landed": True,
                 "curve": [{"evaluations": 1, "best_apex": 0.5}, {"evaluations": 13, "best_apex": 0.55}]},
                {"seed": 2, "start": "results/x_s1/checkpoints/ckpt_2.pt", "apex": 0.54, "landed": True,
                 "curve": [{"evaluations": 1, "best_apex": 0.52}, {"evaluations": 14, "best_apex": 0.54}]},
                {"seed": 3, "start": "results/y_s1/checkpoints/ckpt_1.pt", "apex": 0.4, "landed": True,
                 "curve": [{"evaluations": 1, "best_apex": 0.3}, {"evaluations": 15, "best_apex": 0.4}]}]  # fmt: skip
    for legs in (1, 2):
        (tmp_path / "bounds" / f"bound_{legs}leg_100.json").write_text(json.dumps(
            {"legs": legs, "torque_limit": 100.0, "apex": 0.55, "restarts": restarts, "restarts_within_3_percent": 1}))
    (tmp_path / "bounds" / "bound_1leg_7.json").write_text("{broken")
    files = pr.read_bound_files(tmp_path / "bounds")
    assert [(d["legs"], d["torque_limit"]) for d in files] == [(1, 100.0), (2, 100.0)]
    import matplotlib.pyplot as plt

    drawn = []
    original = plt.Axes.plot

    def recording_plot(self, x, y, *a, **kw):
        drawn.append((list(x), list(y), kw.get("label")))
        return original(self, x, y, *a, **kw)

    plt.Axes.plot = recording_plot
    try:
        assert run_main([str(tmp_path), "--no-training-figures"])[0] == 0
    finally:
        plt.Axes.plot = original
    assert (tmp_path / "figures" / "bound_convergence.png").is_file()
    curves = [d for d in drawn if d[0] in ([12.0, 24.0], [1.0, 13.0], [1.0, 14.0], [1.0, 15.0])]
    assert len(curves) == 8  # four restarts in each of two panels
    assert curves[1][1] == [0.5, 0.55] and curves[1][2] == "from results/x_s1"  # within 3 % of the bound: named
    assert curves[2][2] == "_nolegend_"  # the same start run again: one legend entry
    assert curves[3][2] == "from other policies (not within 3 %)"  # 0.40 m of 0.55: not named
    assert math.isnan(curves[0][1][0]) and curves[0][1][1] == 0.3  # nothing landed yet: a gap


def test_table_shows_whether_the_robustness_report_passes(tmp_path: Path) -> None:
    for name, passes in (("a", True), ("b", False)):
        folder = write_run(tmp_path / name, t_a=100.0)
        report = {"passes": passes, "checkpoint": str(folder / "checkpoints" / "ckpt_030000000.pt")}
        (folder / "robustness.json").write_text(json.dumps(report))
    write_run(tmp_path / "c", t_a=100.0)
    (tmp_path / "c" / "robustness.json").write_text("{broken")
    still = write_run(tmp_path / "d", t_a=100.0)  # stands still: "passes" any solve, which says nothing
    report = {"passes": True, "checkpoint": "ckpt_030000000.pt", "conditions": {"nominal": {"tests": [
        {"num_jumps": 0, "fell": 0, "max_jump_height": 0.001}]}}}  # fmt: skip
    (still / "robustness.json").write_text(json.dumps(report))
    shuffles = write_run(tmp_path / "e", t_a=100.0)  # flights of the feet, no rise of the pelvis: no jump either
    report["conditions"]["nominal"]["tests"] = [{"num_jumps": 1, "fell": 0, "max_jump_height": 0.0}]
    (shuffles / "robustness.json").write_text(json.dumps(report))
    code, out, err = run_main(["table", str(tmp_path)])
    assert code == 0, err
    cells = [line.split(" | ")[7] for line in out.splitlines() if line.startswith("| ")][2:]
    assert cells[0].startswith("passes ([report](") and "ckpt_030000000.pt" in cells[0]
    assert cells[1].startswith("fails") and cells[2] == "unreadable report"
    assert cells[3].startswith("no jump to test") and cells[4].startswith("no jump to test")


def test_table_marks_unfinished_runs(tmp_path: Path) -> None:
    write_run(tmp_path / "a", total=30 * M)
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    (tmp_path / "a" / "config.json").write_text(json.dumps({**config, "total_timesteps": 40 * M}))
    code, out, err = run_main(["table", str(tmp_path)])
    assert code == 0, err
    assert "| 30,000,000 of 40,000,000 (unfinished) |" in out


def test_table_names_resumes_that_changed_what_the_run_learns(tmp_path: Path) -> None:
    write_run(tmp_path / "a")
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    base = "python ppo_jump.py --legs 2 --t-a 50 --cpus 2"
    resumed = [
        {"global_step": 1 * M, "command": "python ppo_jump.py --legs 2 --t-a 50 --cpus 1 --resume"},  # place only
        {"global_step": 2 * M, "command": "python ppo_jump.py --legs 2 --t-a 50 --resume --ent-coef 0.01"},
        {"global_step": 3 * M, "command": "python ppo_jump.py --legs 2 --t-a 50 --resume --ent-coef 0.01 --cpus=2"},
    ]
    (tmp_path / "a" / "config.json").write_text(json.dumps({**config, "command": base, "resumed": resumed}))
    code, out, err = run_main(["table", str(tmp_path)])
    assert code == 0, err
    row = [line for line in out.splitlines() if line.startswith("| a ")][0]
    assert row.endswith(f"`{base}`, resumed at 2.00M as `{resumed[1]['command']}` |")


def test_table_of_a_missing_folder_exits_2(tmp_path: Path) -> None:
    code, _, err = run_main(["table", str(tmp_path / "nope")])
    assert code == 2 and err.startswith("error: ")


def test_exclude_leaves_subfolders_out(tmp_path: Path) -> None:
    write_run(tmp_path / "a_100", t_a=100.0)
    write_run(tmp_path / "extras" / "e1", t_a=100.0)
    write_run(tmp_path / "grid" / "extra_g2", t_a=100.0)
    code, out, err = run_main(["table", str(tmp_path), "--exclude", "extr*"])
    assert code == 0, err
    assert "a_100" in out and "e1" not in out and "extra_g2" not in out  # grandchildren too
    code, out, _ = run_main(["table", str(tmp_path)])
    assert "extras/e1" in out and "grid/extra_g2" in out


@pytest.mark.parametrize("name", pr.NOT_REFERENCE_RUNS)
def test_archived_runs_stay_out_unless_asked_for(tmp_path: Path, name: str) -> None:
    """results/ draws the seed grid only: archive/, exploration/, probes/ and bounds/ are skipped by default."""
    write_run(tmp_path / "grid" / "g_100_s1", t_a=100.0)
    write_run(tmp_path / name / "old_100", t_a=100.0)
    write_run(tmp_path / "grid" / name / "old_150", t_a=150.0)  # one level further down: skipped too
    code, out, err = run_main(["table", str(tmp_path)])
    assert code == 0, err
    assert "grid/g_100_s1" in out and "old_100" not in out
    code, out, _ = run_main(["table", str(tmp_path), "--include-archived"])
    assert f"{name}/old_100" in out
    code, out, _ = run_main(["table", str(tmp_path / name)])  # asked for by name: read whole
    assert code == 0 and "old_100" in out


def test_a_run_under_archive_is_not_drawn_by_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`python plot_results.py results/` draws results/grid only: the footer counts the grid's runs."""
    write_run(tmp_path / "grid" / "1leg_ta100_s1", t_a=100.0, final_height=0.66)
    write_run(tmp_path / "grid" / "1leg_ta100_s2", t_a=100.0, seed=2, final_height=0.64)
    write_run(tmp_path / "archive" / "3m_runs" / "1leg_ta50_s1", t_a=50.0, final_height=0.2)
    write_run(tmp_path / "archive" / "1leg_ta150_s1", t_a=150.0, final_height=0.9)
    texts: list[str] = []
    real_text = pr.Figure.text

    def spy(self, x, y, s, *args, **kwargs):
        texts.append(s)
        return real_text(self, x, y, s, *args, **kwargs)

    monkeypatch.setattr(pr.Figure, "text", spy)
    code, out, err = run_main([str(tmp_path), "--no-training-figures"])
    assert code == 0, err
    assert "fig6a_one_leg_torque_limits.png" in out
    footers = [t for t in texts if " · " in t]
    assert footers and all(t.startswith("2 runs · commit abc0def, abc2def · ") for t in footers), texts
    groups = pr.group_runs(pr.load_runs(tmp_path, exclude=pr.skipped_folders(tmp_path)))
    assert [(e.t_a, len(runs)) for e, runs in groups.items()] == [(100.0, 2)]
    groups = pr.group_runs(pr.load_runs(tmp_path, exclude=pr.skipped_folders(tmp_path, include_archived=True)))
    assert sorted(e.t_a for e in groups) == [100.0, 150.0]  # archive/3m_runs/* is three levels down
    archive = tmp_path / "archive"
    groups = pr.group_runs(pr.load_runs(archive, exclude=pr.skipped_folders(archive)))
    assert sorted(e.t_a for e in groups) == [50.0, 150.0]


def test_missing_jump_heights_are_said_to_be_missing(tmp_path: Path) -> None:
    folder = write_run(tmp_path / "a", t_a=100.0)
    lines = (folder / "eval.csv").read_text().splitlines()
    header = lines[0].split(",")
    broken = []
    for line in lines[1:]:
        cells = line.split(",")
        cells[header.index("max_jump_height")] = "nan"
        broken.append(",".join(cells))
    (folder / "eval.csv").write_text("\n".join([lines[0], *broken]) + "\n")
    code, out, err = run_main(["table", str(tmp_path)])
    assert code == 0, err
    row = [line for line in out.splitlines() if line.startswith("| a ")][0]
    assert "values missing" in row and "nan" not in row and "inf" not in row


def test_experiments_and_labels_come_from_the_resolved_configuration(tmp_path: Path) -> None:
    env = {"physics_hz": 1000, "motor_no_load_speed": 30.0, "friction": 1.0}
    for name, seed, extra_env in (("a", 1, {}), ("b", 2, {}), ("c", 1, {"friction": 0.8})):
        folder = write_run(tmp_path / name, t_a=100.0, seed=seed)
        config = json.loads((folder / "config.json").read_text())
        config.update({"ppo": {"gamma": 0.995}, "env_config": {**env, **extra_env}, "env_kwargs": extra_env,
                       "command": f"run {name}", "update_threads": seed})  # fmt: skip
        (folder / "config.json").write_text(json.dumps(config))
    groups = pr.group_runs(pr.load_runs(tmp_path))
    labels = sorted((e.label, len(runs)) for e, runs in groups.items())
    # runs at the defaults are one experiment, labelled by the setting that differs, with its value
    assert labels == [("100 Nm [friction=0.8]", 1), ("100 Nm [friction=1]", 2)]


def test_jump_test_text_shows_tilt_and_drift_when_logged() -> None:
    base = {"max_jump_height": np.array([0.3]), "max_foot_clearance": np.array([0.2]), "num_jumps": np.array([6.0]),
            "fell": np.array([0.0])}  # fmt: skip
    assert pr.jump_test_text(base, 0) == "0.30 m, clearance 0.20 m, 6 flights, no fall"
    logged = {**base, "apex_tilt_deg": np.array([12.4]), "yaw_drift_deg": np.array([50.0]),
              "horizontal_drift_m": np.array([0.34])}  # fmt: skip
    assert pr.jump_test_text(logged, 0).endswith(", apex tilt 12°, yaw drift 50°, drift 0.3 m")


def test_a_smoothing_window_below_one_iteration_is_refused(tmp_path: Path) -> None:
    result = run_cli(str(tmp_path), "--smooth", "0")
    assert result.returncode == 2 and "--smooth must be >= 1" in result.stderr and "Traceback" not in result.stderr


def test_the_footer_names_up_to_four_commits_and_counts_more(tmp_path: Path) -> None:
    runs = []
    for i in range(6):
        folder = write_run(tmp_path / f"s{i}", seed=i, iterations=2)
        config = json.loads((folder / "config.json").read_text())
        config["git_commit"] = f"{i:07d}" + "f" * 33
        (folder / "config.json").write_text(json.dumps(config))
        runs.append(pr.load_run(folder))
    for n, expected in ((3, "3 runs · commit 0000000, 0000001, 0000002"), (6, "6 runs · 6 commits (config.json)")):
        fig, _ = pr.new_figure((400, 300), 100)
        pr.add_footer(fig, runs[:n])
        assert fig.texts[-1].get_text() == expected


# The steps of a 30M run's jump tests that was stopped and resumed at 3.46M, 4.78M and 11.35M: the tests at
# 5.0M and 10.0M are the first checkpoints past each 5M (PPO batches of 4,096 steps), 30.0M is the final one.
STOPPED_STEPS = [0, 3_461_120, 4_780_032, 5_001_216, 10_002_432, 11_354_112, 30_003_200]


def test_scheduled_tests_leave_out_those_made_where_a_run_was_stopped() -> None:
    ev = {"global_step": np.array(STOPPED_STEPS, dtype=float), "max_jump_height": np.arange(7.0)}
    config = {"legs": 1, "t_a": 50.0, "save_every": 5 * M, "batch_size": 4096, "total_timesteps": 30 * M}
    run = pr.Run(Path("r"), 1, 50.0, None, 0, 1, "r", "abc", {}, ev, config=config)
    assert pr.scheduled_tests(run).tolist() == [True, False, False, True, True, False, True]
    assert pr.on_schedule(run).eval["max_jump_height"].tolist() == [0.0, 3.0, 4.0, 6.0]
    assert run.eval["max_jump_height"].tolist() == list(range(7))  # the run itself is left as it was
    extended = pr.Run(Path("r"), 1, 50.0, None, 0, 1, "r", "abc", {}, ev,
                      config={**config, "extended": [{"from": 11_352_000, "to": 30 * M}]})  # fmt: skip
    assert pr.scheduled_tests(extended).tolist() == [True, False, False, True, True, True, True]  # its old final test
    old = pr.Run(Path("r"), 1, 50.0, None, 0, 1, "r", "abc", {}, ev, config={"legs": 1, "t_a": 50.0})
    assert pr.scheduled_tests(old).all()  # a config without the schedule: every test counts


def test_the_figure_draws_the_scheduled_tests_unless_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = write_run(tmp_path / "runs" / "r_s1", t_a=100.0)
    config = json.loads((folder / "config.json").read_text())
    (folder / "config.json").write_text(json.dumps({**config, "save_every": 5 * M, "batch_size": 4096}))
    rows = [{"global_step": s, "stage": 1, "torque_limit": 100.0, "max_jump_height": 0.1 * i,
             "max_foot_clearance": 0.0, "airtime": 0.0, "num_jumps": 0, "fell": 0, "checkpoint": ""}
            for i, s in enumerate(STOPPED_STEPS)]  # fmt: skip
    write_csv(folder / "eval.csv", EVAL_HEADER, rows)
    drawn: list[list[float]] = []
    monkeypatch.setattr(pr, "aggregate_seeds", lambda curves, band: drawn.append(list(curves[0][0])))
    for flags in ([], ["--stop-tests"]):
        run_main([str(tmp_path / "runs"), "--no-training-figures", "--out", str(tmp_path / "figs"), *flags])
    assert drawn == [[0, 5_001_216, 10_002_432, 30_003_200], STOPPED_STEPS]
