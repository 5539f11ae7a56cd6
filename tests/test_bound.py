"""bound.py: the open-loop jump optimiser improves on its start, and its result replays and films."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bound  # noqa: E402
import evaluate  # noqa: E402
import jumptest  # noqa: E402
import settings  # noqa: E402
from ranger_env import RangerJumpEnv, scripted_jump  # noqa: E402


def test_the_scripted_jump_is_in_the_parameter_space_and_jumps():
    # the crouch jump of ranger_env, written in bound.py's parameters: it must score like itself
    p = bound.SCRIPTED_PARAMS
    cfg = bound.env_config_for(1, 100.0, "{}")
    env = RangerJumpEnv(legs=1, torque_limit=100.0)
    for t in (0.1, 0.5, 0.8, 1.2):
        assert np.allclose(bound.jump_action(env, p, t), scripted_jump(env, t)), t
    env.close()
    r = bound.evaluate_jump(p, 1, 100.0, cfg)
    assert r["apex"] > 0.2


def test_a_tiny_optimisation_improves_on_its_start_and_replays(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "bound.py"), "optimise", "--legs", "1", "--torque-limit", "100",
                          "--restarts", "1", "--max-evals", "36", "--popsize", "12", "--out-dir", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    path = tmp_path / "bound_1leg_100.json"
    if out.returncode == 1:  # no landing found in 36 evaluations: say so, but then the file must not exist
        assert "no restart found" in out.stderr and not path.exists()
        return
    assert out.returncode == 0, out.stderr
    data = json.loads(path.read_text())
    curve = data["restarts"][0]["curve"]
    start = bound.evaluate_jump(bound.decode(np.random.default_rng(0).uniform(0.2, 0.8, 17)), 1, 100.0,
                                data["env_config"])  # fmt: skip
    assert curve[-1]["best_score"] >= curve[0]["best_score"] >= start["score"]
    assert data["restarts"][0]["evaluations"] == 36
    # the saved jump replays to the same apex, and evaluate.py films and tests it like a checkpoint
    again = bound.evaluate_jump(data["params"], 1, 100.0, data["env_config"])
    assert again["apex"] == data["apex"] and again["landed"]
    act, cfg, env_config = evaluate._policy(path)
    r1 = jumptest.jump_test(act, cfg["legs"], cfg["t_a"], 2.0, env_config, seed=0)
    r2 = jumptest.jump_test(act, cfg["legs"], cfg["t_a"], 2.0, env_config, seed=0)  # the clock is reset
    assert r1 == r2 and r1["max_jump_height"] >= data["apex"] - 1e-9
    strip = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), "filmstrip", str(path), "--out",
                            str(tmp_path / "strip.png"), "--seconds", "2", "--frames", "4"],
                           capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    assert strip.returncode == 0, strip.stderr
    assert (tmp_path / "strip.png").stat().st_size > 1000


ONE_LEG_POLICY = ROOT / "results" / "baselines" / "1leg_ta100_s1" / "checkpoints" / "ckpt_003002368.pt"  # a trained run


def test_bad_input_is_one_line():
    assert bound.UsageError is settings.UsageError  # one error type for a user's mistake, everywhere
    for flags, text in ((["optimise", "--legs", "3"], "--legs"), (["optimise", "--max-evals", "0"], "--max-evals"),
                        (["replay", "nope.json"], "does not exist"), (["frobnicate"], "first argument"),
                        (["optimise", "--sequence-seconds", "3"], "--sequence-seconds"),
                        (["optimise", "--popsize", "1"], "--popsize must be >= 2"),
                        (["replay", str(ROOT / "README.md")], "is not a bound.py trajectory"),
                        (["summary", "/nonexistent"], "holds no bound_*leg_*.json"),
                        (["optimise", "--legs", "2", "--start-from", str(ONE_LEG_POLICY)],  # before any restart
                         "is a policy of the 1-legged robot")):  # fmt: skip
        r = subprocess.run([sys.executable, str(ROOT / "bound.py"), *flags], capture_output=True, text=True, cwd=ROOT,
                           timeout=120)  # fmt: skip
        assert r.returncode == 2 and text in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_hand_written_bound_has_a_summary_row(tmp_path):
    data = json.loads(next((ROOT / "results" / "bounds").glob("bound_1leg_*.json")).read_text())
    for key in ("restarts", "spread", "wall_seconds", "restarts_within_3_percent"):  # what only optimise writes
        data.pop(key, None)
    (tmp_path / "bound_1leg_77.json").write_text(json.dumps(data))
    row = bound.summary_lines(tmp_path)[2]
    assert row.startswith("| one leg |") and f"{data['apex']:.3f} m | - (- within 3 %) | - |" in row
    assert row.endswith("| 0 | - |")  # no evaluations, no wall time


def test_the_offsets_cover_the_stretch_asked_for_and_no_more():
    steps, dt = 125, 0.02  # the 2.5-s window at 50 Hz
    short = bound.sequence_basis(steps, dt)  # the default: 8 knots over the first 1.5 s
    assert short.shape == (steps, bound.SEQUENCE_KNOTS)
    assert short[76:].sum() == 0 and short[:76].sum(axis=1).min() > 0.99  # the last knot at 1.5 s, step 75
    whole = bound.sequence_basis(steps, dt, bound.WINDOW_SECONDS)  # the whole window, knots as far apart
    assert whole.shape[1] == 13 and whole.sum(axis=1).min() > 0.99
    assert np.allclose(whole.sum(axis=1), 1.0)  # hat functions: a constant offset is expressible everywhere


def test_more_restarts_add_to_the_file(tmp_path):
    flags = [sys.executable, str(ROOT / "bound.py"), "optimise", "--legs", "1", "--torque-limit", "150", "--restarts",
             "1", "--max-evals", "24", "--popsize", "12", "--out-dir", str(tmp_path)]  # fmt: skip
    first = subprocess.run(flags, capture_output=True, text=True, cwd=ROOT, timeout=300)
    path = tmp_path / "bound_1leg_150.json"
    if first.returncode == 1:  # nothing landed in 24 evaluations: nothing to add to
        return
    before = json.loads(path.read_text())
    again = subprocess.run([*flags, "--more"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    if again.returncode != 0:
        raise AssertionError(again.stderr)
    after = json.loads(path.read_text())
    assert [r["seed"] for r in after["restarts"]] == [0, 1] and len(after["command"]) == 2
    assert after["apex"] >= before["apex"]
    assert after["apex"] == max(r["apex"] for r in after["restarts"] if r["landed"])


def test_a_restart_from_a_policy_repeats_its_first_jump_and_improves_on_it(tmp_path):

    ckpt = ONE_LEG_POLICY
    cfg = bound.env_config_for(1, 100.0, "{}")
    actions = bound.policy_actions(ckpt, 1, 100.0, cfg)
    act, observes = bound.start_policy(ckpt, 1)
    assert observes["observe_spot"] and not cfg["observe_spot"]  # trained seeing its start spot; the bound's env not
    env = RangerJumpEnv(legs=1, torque_limit=100.0, **{**cfg, **observes})
    assert actions.shape == (bound.window_steps(env), 6) and np.abs(actions).max() <= 1.0
    # open-loop, its actions repeat the policy's closed-loop jump exactly: the simulation is deterministic
    closed = jumptest.rollout(env, act, len(actions), 0)
    opened = jumptest.rollout(env, bound.SequenceJump(actions), len(actions), 0)
    env.close()
    assert np.array_equal(closed.heights, opened.heights) and closed.heights.max() > 0.3
    start = bound.evaluate_jump(actions, 1, 100.0, cfg)
    out = subprocess.run([sys.executable, str(ROOT / "bound.py"), "optimise", "--legs", "1", "--torque-limit", "100",
                          "--restarts", "0", "--start-from", str(ckpt), "--max-evals", "24", "--popsize", "12",
                          "--out-dir", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads((tmp_path / "bound_1leg_100.json").read_text())
    restart = data["restarts"][0]
    assert restart["start"] == str(ckpt) and restart["start_apex"] == start["apex"]
    assert data["apex"] >= start["apex"] and data["params"] is None and len(data["actions"]) == len(actions)
    assert bound.evaluate_jump(data["actions"], 1, 100.0, data["env_config"])["apex"] == data["apex"]
    act, _, env_config = evaluate._policy(tmp_path / "bound_1leg_100.json")  # it films like a checkpoint
    assert jumptest.jump_test(act, 1, 100.0, 2.0, env_config)["max_jump_height"] >= data["apex"] - 1e-9
    assert "(from baselines/1leg_ta100_s1)" in "\n".join(bound.summary_lines(tmp_path))
    # a random restart added with --more keeps the policy's jump as the bound when it scores below it
    more = subprocess.run([sys.executable, str(ROOT / "bound.py"), "optimise", "--legs", "1", "--torque-limit", "100",
                           "--restarts", "1", "--max-evals", "12", "--popsize", "12", "--out-dir", str(tmp_path),
                           "--more"], capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    assert more.returncode == 0, more.stderr
    after = json.loads((tmp_path / "bound_1leg_100.json").read_text())
    assert len(after["restarts"]) == 2 and after["apex"] == max(data["apex"], after["restarts"][1]["apex"])
    if after["apex"] == data["apex"]:
        assert after["actions"] == data["actions"] and after["params"] is None and "x" not in after["restarts"][0]
