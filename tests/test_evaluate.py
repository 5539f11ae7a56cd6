"""evaluate.py: one rollout, one flight definition, the filmstrip and GIF, with a fake env and policy."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import jumptest  # noqa: E402
import ppo_jump  # noqa: E402
import ranger_env  # noqa: E402
from settings import UsageError  # noqa: E402

H, W = 24, 32


def two_jumps(n: int = 100) -> np.ndarray:
    """Jump height per step: a low hop at steps 20-29, a high jump at steps 50-64."""
    heights = np.zeros(n)
    heights[20:30] = 0.1 * np.sin(np.linspace(0.1, np.pi - 0.1, 10))
    heights[50:65] = 0.3 * np.sin(np.linspace(0.1, np.pi - 0.1, 15))
    return heights


class FakeEnv:
    """The RangerJumpEnv interface evaluate.py uses; frame k is filled with the value k."""

    control_dt = 0.02

    def __init__(self, heights: np.ndarray) -> None:
        self.heights, self.k = heights, 0
        self.max_steps = len(heights)

    def reset(self, *, seed: int | None = None) -> tuple[np.ndarray, dict[str, float]]:
        self.k = 0
        return np.zeros(3), {"foot_clearance": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, object]]:
        h = float(self.heights[self.k])
        self.k += 1
        info = {"jump_height": h, "foot_clearance": h, "airborne": h > 0}
        return np.zeros(3), 0.0, False, self.k >= len(self.heights), info

    def render(self) -> np.ndarray:
        return np.full((H, W, 3), self.k - 1, dtype=np.uint8)

    def close(self) -> None:
        pass


def fake_policy(obs: np.ndarray) -> np.ndarray:
    return np.zeros(6)


def trace_of(heights: np.ndarray, terminated: bool = False) -> jumptest.Trace:
    return jumptest.Trace(0.0, heights, heights, heights > 0, terminated)


def test_tile_frames_size() -> None:
    frames = [np.full((H, W, 3), i, dtype=np.uint8) for i in range(5)]
    strip = evaluate.tile_frames(frames, pad=4)
    assert strip.shape == (H, 5 * W + 4 * 4, 3) and strip.dtype == np.uint8
    assert strip[0, 2 * (W + 4)].tolist() == [2, 2, 2]
    grid = evaluate.tile_frames(frames, columns=3, pad=2)
    assert grid.shape == (2 * H + 2, 3 * W + 2 * 2, 3)
    assert grid[H + 2, W + 2].tolist() == [4, 4, 4] and grid[-1, -1].tolist() == [255] * 3
    with pytest.raises(ValueError, match="one size"):
        evaluate.tile_frames([frames[0], np.zeros((H, W + 1, 3), dtype=np.uint8)])


def test_flights_land_and_last_long_enough() -> None:
    heights = two_jumps()
    trace = trace_of(heights)
    assert jumptest.find_flights(trace) == [(20, 30), (50, 65)]
    assert evaluate.highest_flight(trace) == (50, 65)
    assert evaluate.jump_window(trace, margin=5) == (45, 71, 50)
    assert evaluate.highest_flight(trace_of(np.zeros(100))) is None
    np.testing.assert_array_equal(evaluate.pick_frames(45, 71, 6), [45, 50, 55, 60, 65, 70])
    short = np.zeros(20)
    short[5:7] = 0.01  # 0.04 s in the air: chatter, not a jump
    assert jumptest.find_flights(trace_of(short)) == []
    in_air = np.zeros(20)
    in_air[15:] = 0.2  # still in the air when the rollout ends: no landing, no jump
    assert jumptest.find_flights(trace_of(in_air)) == []
    fall = np.zeros(20)
    fall[10:19] = 0.2  # the step after this flight is a fall
    assert jumptest.find_flights(trace_of(fall, terminated=True)) == []


def test_record_jump_renders_the_highest_jump() -> None:
    clip = evaluate.record_jump(FakeEnv(two_jumps()), fake_policy, seconds=2.0, frames=6, margin_s=0.1, movie=True)
    shown = [int(frame[-1, -1, 0]) for frame in clip.strip]  # corner below the label
    assert shown == [45, 50, 55, 60, 65, 70]
    assert len(clip.movie) == 71 - 45
    assert clip.apex == pytest.approx(two_jumps()[50:65].max())


class CameraEnv(FakeEnv):
    """Frames show which way the camera looked: the channel 1 value is its heading [deg]."""

    camera_yaw_deg = 0.0

    def render(self) -> np.ndarray:
        frame = super().render()
        frame[..., 1] = int(self.camera_yaw_deg)
        return frame


def test_record_jump_renders_each_view_in_a_row() -> None:
    clip = evaluate.record_jump(CameraEnv(two_jumps()), fake_policy, seconds=2.0, frames=3, margin_s=0.1,
                                movie=True, views=("side", "front"))  # fmt: skip
    assert clip.per_row == 3 and len(clip.strip) == 6
    assert [int(f[-1, -1, 1]) for f in clip.strip] == [0, 0, 0, 90, 90, 90]  # side row, then front row
    assert [int(f[-1, -1, 0]) for f in clip.strip] == [45, 58, 70] * 2  # the same instants in both rows
    assert clip.movie[0].shape == (H, 2 * W, 3)  # the GIF shows both views side by side
    with pytest.raises(ValueError, match="views must be some of side, front"):
        evaluate.record_jump(CameraEnv(two_jumps()), fake_policy, seconds=2.0, views=("top",))


def test_filmstrip_command_with_a_fake_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    made: list[dict[str, object]] = []

    def make_env(**kwargs: object) -> FakeEnv:
        made.append(kwargs)
        return FakeEnv(two_jumps())

    config = {"legs": 1, "t_a": 50.0, "seed": 3, "env_config": {"control_hz": 50}}
    monkeypatch.setattr(evaluate, "_policy", lambda path: (fake_policy, config, dict(config["env_config"])))
    strip, gif = tmp_path / "strip.png", tmp_path / "jump.gif"
    args = evaluate.FilmstripArgs((tmp_path / "ckpt.pt",), out=strip, gif=gif, seconds=2.0, frames=4)
    assert evaluate.run_filmstrip_command(args, make_env=make_env) == 0
    with Image.open(strip) as image:
        assert image.size == (4 * W + 3 * 4, H)
    with Image.open(gif) as image:
        # the default 0.2 s margin around take-off (50) and landing (65); 50 Hz: none dropped
        assert image.n_frames == 76 - 40 and image.size == (W, H)
    assert made == [  # the run's own env settings, as long as the test
        {"legs": 1, "torque_limit": 50.0, "render_mode": "rgb_array", "control_hz": 50, "max_episode_seconds": 2.0}
    ]
    config["legs"] = 2  # two legs: a side row and a front row by default
    assert evaluate.run_filmstrip_command(args, make_env=make_env) == 0
    with Image.open(strip) as image:
        assert image.size == (4 * W + 3 * 4, 2 * H + 4)
    with pytest.raises(UsageError, match="--views must be some of side, front"):
        evaluate.run_filmstrip_command(evaluate.FilmstripArgs((tmp_path / "ckpt.pt",), views=("top",)), make_env)


def test_filmstrip_stacks_one_strip_per_checkpoint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Fig. 5: several checkpoints, one row each in the order given, each labelled with its torque limit."""
    limits = {"a.pt": 50.0, "b.pt": 100.0, "c.pt": 150.0}
    titles: list[str] = []

    def policy(path: Path) -> tuple[object, dict[str, object], dict[str, object]]:
        return fake_policy, {"legs": 1, "t_a": limits[path.name], "seed": 0}, {}

    def record(env: object, act: object, **kwargs: object) -> evaluate.JumpClip:
        titles.append(str(kwargs["title"]))
        return real_record(env, act, **kwargs)

    real_record = evaluate.record_jump
    monkeypatch.setattr(evaluate, "_policy", policy)
    monkeypatch.setattr(evaluate, "record_jump", record)
    out = tmp_path / "fig5.png"
    args = evaluate.FilmstripArgs(tuple(tmp_path / n for n in limits), out=out, seconds=2.0, frames=4)
    assert evaluate.run_filmstrip_command(args, make_env=lambda **kw: FakeEnv(two_jumps())) == 0
    assert titles == ["50 N·m", "100 N·m", "150 N·m"]
    with Image.open(out) as image:
        assert image.size == (4 * W + 3 * 4, 3 * H + 2 * 4)
    with pytest.raises(UsageError, match="--gif takes one CHECKPOINT, got 3"):
        evaluate.run_filmstrip_command(evaluate.FilmstripArgs(args.checkpoints, gif=tmp_path / "x.gif"), FakeEnv)
    assert evaluate.strip_title({"t_a": 50.0, "t_e": 100.0}, None) == "100 -> 50 N·m"  # a curriculum run
    assert evaluate.strip_title({"t_a": 50.0, "t_e": None}, 80.0) == "50 N·m, tested at 80"
    with pytest.raises(UsageError, match="at least one CHECKPOINT"):
        evaluate.run_filmstrip_command(evaluate.FilmstripArgs(()), FakeEnv)


def test_stack_strips_pads_narrow_strips() -> None:
    wide, narrow = np.zeros((H, 3 * W, 3), dtype=np.uint8), np.ones((H, W, 3), dtype=np.uint8)
    canvas = evaluate.stack_strips([wide, narrow], pad=2)
    assert canvas.shape == (2 * H + 2, 3 * W, 3)
    assert canvas[H + 2, 0].tolist() == [1, 1, 1] and canvas[H + 2, W].tolist() == [255] * 3
    assert canvas[H, 0].tolist() == [255] * 3  # the gap between the strips


def test_jump_tests_start_standing_whatever_the_training_start() -> None:
    def still(obs: np.ndarray) -> np.ndarray:
        return env.action_for(env.config["init_pose_deg"], 1.0)

    env = ranger_env.RangerJumpEnv(legs=1)
    standing = jumptest.jump_test(still, 1, 50.0, 0.5, {})
    randomized = jumptest.jump_test(still, 1, 50.0, 0.5, {"randomize_dynamics": 0.5})
    assert standing == randomized and standing["max_foot_clearance"] < 0.01
    env.close()
    env = ranger_env.RangerJumpEnv(legs=2)
    facing = jumptest.jump_test(still, 2, 50.0, 0.5, {"reset_yaw": 0.0})
    assert jumptest.jump_test(still, 2, 50.0, 0.5, {"reset_yaw": 40.0}) == facing  # starts facing d
    assert "start_yaw_deg" not in facing
    turned = [jumptest.jump_test(still, 2, 50.0, 0.5, {}, seed=s, start_yaw=90.0)["start_yaw_deg"] for s in range(4)]
    assert all(abs(y) <= 90.0 for y in turned) and max(abs(y) for y in turned) > 5.0 and len(set(turned)) == 4
    env.close()


def test_a_run_trained_with_sensor_noise_or_pushes_is_tested_without_unless_the_test_adds_them() -> None:
    seen: list[np.ndarray] = []

    def recording(obs: np.ndarray) -> np.ndarray:
        seen.append(obs.copy())
        return np.zeros(6, dtype=np.float32)  # one leg: 3 joint targets, 3 torque shares

    trained = {"obs_noise": 0.5, "randomize_dynamics": 0.2, "push_force": 40.0, "action_delay": 0.01}
    env = jumptest.jump_test_env(1, 50.0, 0.2, trained)
    assert env.obs_noise == 0.0 and env.config["randomize_dynamics"] == 0.0 and env.push_force == 0.0
    assert env.config["action_delay"] == 0.01  # a latency is the robot's: tested with it
    env.close()
    trained.pop("action_delay")
    exact = jumptest.jump_test(recording, 1, 50.0, 0.1, trained)
    clean, seen[:] = list(seen), []
    assert jumptest.jump_test(recording, 1, 50.0, 0.1, {}) == exact and np.array_equal(seen, clean)
    seen.clear()
    jumptest.jump_test(recording, 1, 50.0, 0.1, trained, overrides={"obs_noise": 0.02})  # the test's own noise
    assert len(seen) == len(clean) and 0.005 < np.std(np.array(seen) - np.array(clean)) < 0.05


def test_the_report_pushes_and_delays_on_top_of_the_trained_robot() -> None:
    env_config = {"physics_hz": 1000, "solver_iterations": 10, "mass_scale": 1.0, "motor_strength": 1.0,
                  "control_hz": 50}  # fmt: skip
    conds = evaluate.conditions(env_config)
    assert set(evaluate.PERTURBATIONS) <= set(conds) and set(evaluate.FINER_SOLVES) <= set(conds)
    for hz in (50, 25):  # at 25 Hz a push lasts 2 steps (0.08 s), not 0.1 s: the force keeps the impulse
        pushes = [evaluate.conditions({**env_config, "control_hz": hz})[n] for n in evaluate.PUSH_CONDITIONS]
        impulses = [p["push_force"] * ranger_env.push_steps(hz) / hz for p in pushes]
        assert impulses == pytest.approx(evaluate.PUSH_IMPULSES)
    assert conds["latency +10 ms"] == {"action_delay": pytest.approx(0.010)}
    # a robot trained with 5 ms of latency is tested with 15 ms; one with 15 ms has no room in a 20-ms period
    assert evaluate.conditions({**env_config, "action_delay": 0.005})["latency +10 ms"]["action_delay"] == \
        pytest.approx(0.015)  # fmt: skip
    assert "latency +10 ms" not in evaluate.conditions({**env_config, "action_delay": 0.015})


def test_held_inputs_are_those_that_hardly_varied_in_training(capsys: pytest.CaptureFixture[str]) -> None:
    ckpt = ROOT / "results" / "baselines" / "1leg_ta100_s1" / "checkpoints" / "ckpt_003002368.pt"
    plain, _ = ppo_jump.load_policy(ckpt)
    none, held_none = evaluate.holding_inputs(ckpt, 1e-12)
    every, held_every = evaluate.holding_inputs(ckpt, 1e9)
    rng = np.random.default_rng(0)
    a, b = (rng.normal(size=len(held_every)).astype(np.float32) for _ in range(2))
    assert held_none == [] and np.allclose(none(a), plain(a))
    assert np.array_equal(every(a), every(b)) and not np.allclose(plain(a), plain(b))  # nothing read
    _, held = evaluate.holding_inputs(ckpt, 0.003)
    assert 0 < len(held) < len(held_every) and 1 in held  # d (1, 0, 0) never varies
    for args, message in [(["--hold-inputs-below", "-1"], "--hold-inputs-below must be a finite"),
                          (["--hold-inputs-below", "0.1"], "needs a ppo_jump.py checkpoint (.pt)")]:
        jump = str(ROOT / "results" / "bounds" / "bound_1leg_100.json")
        assert evaluate.main(["jump-test", jump, "--seconds", "0.2", *args]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def test_start_yaw_is_for_two_legs_only(capsys: pytest.CaptureFixture[str]) -> None:
    jump = str(ROOT / "results" / "bounds" / "bound_1leg_100.json")
    for value in ("30", "-1", "200"):
        assert evaluate.main(["jump-test", jump, "--seconds", "0.2", "--start-yaw", value]) == 2
        err = capsys.readouterr().err
        assert "--start-yaw must be in [0, 180] degrees, and 0 for one leg" in err and err.count("\n") == 1


def test_command_line_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert evaluate.main(["nonsense"]) == 2
    assert capsys.readouterr().err.startswith("error: the first argument must be one of")
    assert evaluate.main(["jump-test", "/nonexistent.pt"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert evaluate.main(["robustness", "/nonexistent.pt", "--seconds", "nan"]) == 2
    assert "--seconds" in capsys.readouterr().err
    jump = str(ROOT / "results" / "bounds" / "bound_1leg_100.json")
    for argv, message in (
        (["jump-test", jump, "--seconds", "0.001"], "--seconds must be at least one control step (0.02 s)"),
        (["jump-test", jump, "--gui", "--gif", "x.gif"], "--gui and --gif go one at a time"),
        (["jump-test", str(ROOT / "results")], "is a folder: give a checkpoint file in it"),
        (["switch", jump, "--seeds", "0"], "--seeds must be >= 1 and --to a torque limit > 0"),
        (["switch", jump, "--to", "-5"], "--seeds must be >= 1 and --to a torque limit > 0"),
        (["filmstrip", jump, "--out", "x.png", "--torque-limit", "-5"], "--torque-limit must be > 0"),
        (["filmstrip", jump, "--out", "x.png", "--seed", "-1"], "--seed must be >= 0"),
    ):
        assert evaluate.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def test_a_gif_into_a_folder_that_does_not_exist_yet(tmp_path: Path) -> None:
    jump = str(ROOT / "results" / "bounds" / "bound_1leg_100.json")
    gif = tmp_path / "new" / "folder" / "jump.gif"
    assert evaluate.main(["jump-test", jump, "--seconds", "0.3", "--gif", str(gif)]) == 0
    assert gif.stat().st_size > 1000


def test_jump_test_env_kwargs_replace_the_trained_settings(monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    jump = str(ROOT / "results" / "bounds" / "bound_1leg_100.json")  # an open-loop jump replays like a checkpoint
    _, _, trained = evaluate._policy(Path(jump))
    seen, real = [], jumptest.jump_test_env

    def recording_env(*a, **kw):
        env = real(*a, **kw)
        seen.append({k: env.config[k] for k in trained})
        return env

    monkeypatch.setattr(jumptest, "jump_test_env", recording_env)  # where jump_test looks it up
    args = ["jump-test", jump, "--seconds", "0.2", "--env-kwargs", '{"physics_hz": 3000, "friction": 0.8}']
    assert evaluate.main(args) == 0
    test_start = {**jumptest.standing_start(trained), "max_episode_seconds": 0.2}
    assert seen == [{**trained, **test_start, "physics_hz": 3000, "friction": 0.8}]
    assert trained["physics_hz"] != 3000 and trained["friction"] != 0.8
    capsys.readouterr()
    for text, message in [('{"physics_hz": 3001}', "physics_hz (3001) must be a positive multiple of control_hz"),
                          ('{"friction": -1}', "friction must be"), ('{"legs": 2}', "unknown argument(s) ['legs']"),
                          ("[3000]", "must be a JSON object"),
                          ('{"observe_spot": true}', "observe_spot must stay False in a test of this checkpoint")]:
        assert evaluate.main(["jump-test", jump, "--env-kwargs", text]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert len(seen) == 1


def posed_trace(rpy: np.ndarray, xy: np.ndarray) -> jumptest.Trace:
    heights = two_jumps(len(rpy) - 1)
    return jumptest.Trace(0.0, heights, heights, heights > 0, False, pelvis_xy=xy, pelvis_rpy=rpy)


def test_stability_reads_the_tilt_at_each_apex_and_the_drift_over_the_test():
    n = 100
    rpy, xy = np.zeros((n + 1, 3)), np.zeros((n + 1, 2))
    apex_low, apex_high = 20 + int(np.argmax(two_jumps()[20:30])), 50 + int(np.argmax(two_jumps()[50:65]))
    rpy[apex_low + 1, 0] = np.radians(12.0)  # rolled at the low hop's apex (row 0 is the reset)
    rpy[apex_high + 1, 1] = np.radians(-25.0)  # pitched at the high jump's apex
    rpy[apex_high + 2, 1] = np.radians(80.0)  # tilted more, but after the apex: not counted
    # heading crosses +-180 degrees: 170 -> -170 is a turn of 20 degrees, not 340
    rpy[:, 2] = np.radians(np.where(np.arange(n + 1) < 60, 170.0, -170.0))
    xy[70] = (0.3, 0.4)  # 0.5 m away at one moment, back at the end
    s = jumptest.stability(posed_trace(rpy, xy))
    assert s["apex_tilt_deg"] == pytest.approx(25.0)
    assert s["yaw_drift_deg"] == pytest.approx(20.0)
    assert s["horizontal_drift_m"] == pytest.approx(0.5)
    stable = {"num_jumps": 5, "fell": 0, **s}
    assert jumptest.jumps_stably(stable)
    assert not jumptest.jumps_stably({**stable, "num_jumps": 4})
    assert not jumptest.jumps_stably({**stable, "apex_tilt_deg": 31.0})
    assert not jumptest.jumps_stably({**stable, "yaw_drift_deg": 50.0})
    assert not jumptest.jumps_stably({**stable, "horizontal_drift_m": 1.2})


def test_the_jump_test_reports_stability_for_both_robots():
    from ranger_env import STANDING_POSE_DEG, RangerJumpEnv

    for legs in (1, 2):
        env = RangerJumpEnv(legs=legs)
        hold = env.action_for(STANDING_POSE_DEG, 1.0)
        env.close()
        r = jumptest.jump_test(lambda obs, hold=hold: hold, legs, 100.0, 1.0, {})
        assert r["fell"] == 0 and r["num_jumps"] == 0
        # standing still: upright, no turn, no wander (the reset noise moves it by millimetres)
        assert r["apex_tilt_deg"] == 0.0 and r["yaw_drift_deg"] < 2.0 and r["horizontal_drift_m"] < 0.05


class DropEnv(FakeEnv):
    """A drop into the crouch (feet off the ground while the pelvis falls), then two jumps."""

    def __init__(self, **_kwargs) -> None:
        heights = two_jumps()[::-1].copy()  # the high jump first (steps 35-49), then the low hop (70-79)
        heights[0:10] = -0.01 * np.arange(1, 11)
        self.air = heights != 0
        super().__init__(heights)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, object]]:
        obs, r, term, trunc, info = super().step(action)
        return obs, r, term, trunc, {**info, "airborne": bool(self.air[self.k - 1])}


def test_jump_test_reports_the_first_jump_from_standing_not_the_drop() -> None:
    result = jumptest.jump_test(fake_policy, 1, 50.0, 2.0, {}, make_env=DropEnv)
    assert result["num_jumps"] == 3  # the drop is a flight too
    assert result["first_jump_height"] == pytest.approx(two_jumps()[50:65].max())
    assert result["max_jump_height"] == pytest.approx(result["first_jump_height"])
    standing = jumptest.jump_test(fake_policy, 1, 50.0, 2.0, {}, make_env=lambda **kw: FakeEnv(np.zeros(100)))
    assert standing["first_jump_height"] == 0.0 and standing["num_jumps"] == 0


def test_trace_rows_follow_the_pelvis_from_the_start():
    n = 100
    rpy, xy = np.zeros((n + 1, 3)), np.zeros((n + 1, 2))
    rpy[:, 2] = np.radians(np.linspace(170.0, 210.0, n + 1))  # turns by 40 degrees across +-180
    rpy[:, 2] = np.arctan2(np.sin(rpy[:, 2]), np.cos(rpy[:, 2]))
    xy[:] = (1.0, 2.0)
    xy[:, 0] += np.linspace(0.0, 0.5, n + 1)
    rows = evaluate.trace_rows(posed_trace(rpy, xy), every=0.5)  # 0.02-s steps: every 25th, and the last
    assert [round(r[0], 2) for r in rows] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert rows[0][1:4] == (0.0, 0.0, 0.0)
    assert rows[-1][1] == pytest.approx(0.5) and rows[-1][2] == 0.0 and rows[-1][3] == pytest.approx(40.0)
    assert rows[2][3] == pytest.approx(20.0)


def test_trace_command_prints_csv_and_refuses_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    jump = str(ROOT / "results" / "bounds" / "bound_1leg_100.json")  # planar: x moves, y and yaw stay 0
    assert evaluate.main(["trace", jump, "--seconds", "0.5", "--every", "0.1", "--seeds", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "seed,t,x,y,yaw_deg,roll_deg,pitch_deg,jump_height,fell"
    assert len(lines) == 1 + 2 * 6 and lines[1].startswith("0,0.00,0.000,0.000,0.000")
    for flags, message in [(["--seeds", "0"], "--seeds must be >= 1"), (["--every", "0.001"], "--every must be")]:
        assert evaluate.main(["trace", jump, *flags]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def test_one_thread_gives_the_same_jump_test():
    import torch

    before = torch.get_num_threads()
    torch.manual_seed(0)
    agent = ppo_jump.Agent(136, 16, 128, -0.5)
    with torch.no_grad():
        for p in agent.parameters():  # a policy that moves the robot, not the near-zero output of a new one
            p.normal_(0.0, 0.2)
    act = ppo_jump.policy_of(agent)
    results = []
    try:
        for threads in (2, 1):
            torch.set_num_threads(2)
            if threads == 1:
                evaluate.one_thread()
            assert torch.get_num_threads() == threads
            results.append(jumptest.jump_test(act, 2, 50.0, 2.0, {}, seed=0))
    finally:
        torch.set_num_threads(before)
    assert results[0] == results[1]
    assert results[0]["horizontal_drift_m"] > 0.0  # it moved


def test_the_report_of_a_robot_that_does_not_rise_says_so_and_compares_no_heights() -> None:
    def test(height: float, flights: int = 1) -> dict[str, float]:
        return {"max_jump_height": height, "max_foot_clearance": 0.01, "num_jumps": flights, "fell": 0,
                "apex_tilt_deg": 0.0, "yaw_drift_deg": 0.0, "horizontal_drift_m": 0.1}  # fmt: skip

    names = ("nominal", *evaluate.FINER_SOLVES)
    conditions = {name: {"overrides": {}, "tests": [test(0.0), test(0.0, 0)]} for name in names}
    report = {"checkpoint": "ckpt.pt", "torque_limit": 50.0, "seeds": [0, 1], "seconds": 30.0, "wall_seconds": 1.0,
              "conditions": conditions, "finer_solves_pass": dict.fromkeys(evaluate.FINER_SOLVES, False),
              "passes": False}  # fmt: skip
    text = evaluate.report_markdown(report, "python evaluate.py robustness ckpt.pt", "abc")
    assert "nan" not in text and "| nominal | 0.000 | - |" in text
    assert "nothing to test: no jump (a flight that rises)" in text
    assert not evaluate.rises(test(0.0)) and evaluate.rises(test(0.01)) and not evaluate.rises(test(0.01, 0))
    conditions["nominal"]["tests"] = [test(0.2), test(0.0, 0)]  # one seed jumps: its own height is compared
    text = evaluate.report_markdown(report, "python evaluate.py robustness ckpt.pt", "abc")
    assert "| nominal | 0.000 to 0.200 | +0.0 % |" in text and "nothing to test" not in text


def test_a_jump_test_is_described_in_flights():
    """The counted stretches in the air are flights (a landing ends each), one or several."""
    one = {"max_jump_height": 0.366, "num_jumps": 1, "fell": 1}
    assert jumptest.describe_jump_test(one) == "max jump height 0.366 m, 1 flight, fell"
    many = {**one, "num_jumps": 31, "fell": 0, "apex_tilt_deg": 17.0, "yaw_drift_deg": 0.0, "horizontal_drift_m": 14.8}
    assert jumptest.describe_jump_test(many).startswith("max jump height 0.366 m, 31 flights, did not fall; pelvis")
