"""The Ranger Max models and RangerJumpEnv: Table 1, eqs. (2)-(9), seeding, speed-independent checks."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "urdf"))

import build_urdf  # noqa: E402

from jumptest import open_loop_jump  # noqa: E402
from ranger_env import (  # noqa: E402
    ENV_SETTINGS,
    SCRIPTED_JUMPS,
    STANDING_POSE_DEG,
    EnvConfig,
    RangerJumpEnv,
    World,
    mirror_maps,
    obs_layout,
    scripted_jump,
    step_robots,
)

TABLE1_MASS = {"pelvis": 2.0, "hip": 1.0, "thigh": 6.4, "shank": 1.3, "foot": 0.3}
TABLE1_RANGE_DEG = {"hfe": (-50, 50), "kfe": (-110, 10), "apd": (-50, 50), "left_haa": (-20, 0), "right_haa": (0, 20)}


@pytest.fixture(scope="module", params=[1, 2], ids=["one_leg", "two_legs"])
def env(request):
    e = RangerJumpEnv(legs=request.param, torque_limit=100.0)
    yield e
    e.close()


def links_by_name(env):
    c = {"physicsClientId": env._cid}
    out = {"pelvis": -1} if env.legs == 2 else {}
    for j in range(pb.getNumJoints(env._robot, **c)):
        info = pb.getJointInfo(env._robot, j, **c)
        out[info[12].decode()] = j
    return out


def base_name(name: str) -> str:
    return name.split("_", 1)[1] if name.startswith(("left_", "right_")) else name


# ---------------------------------------------------------------- the models (Table 1)
def test_masses_match_table1(env):
    c = {"physicsClientId": env._cid}
    total = 0.0
    for name, link in links_by_name(env).items():
        mass = pb.getDynamicsInfo(env._robot, link, **c)[0]
        total += mass
        if base_name(name) in TABLE1_MASS:
            assert mass == pytest.approx(TABLE1_MASS[base_name(name)]), name
        else:
            assert mass == 0.0, f"{name} is a dummy/marker link and must be massless"
    assert total == pytest.approx(11.0 if env.legs == 1 else 20.0)


def test_inertia_is_read_from_the_file(env):
    c = {"physicsClientId": env._cid}
    thigh = links_by_name(env)["thigh" if env.legs == 1 else "left_thigh"]
    ixx, iyy, izz = build_urdf.THIGH.inertia()
    rotor = env.config["rotor_inertia"][1]  # the HFE motor's reflected inertia, about the joint axis (y)
    assert pb.getDynamicsInfo(env._robot, thigh, **c)[2] == pytest.approx((ixx, iyy + rotor, izz), rel=1e-4)


def test_segment_lengths_match_table1(env):
    c = {"physicsClientId": env._cid}
    links = links_by_name(env)
    prefix = "" if env.legs == 1 else "left_"
    # each link frame sits at its proximal joint: consecutive frames are one segment apart
    chain = [links[prefix + n] for n in ("hip", "thigh", "shank", "foot")]
    frames = [np.array(s[4]) for s in pb.getLinkStates(env._robot, chain, computeForwardKinematics=1, **c)]
    for (name, length), a, b in zip((("hip", 0.10), ("thigh", 0.40), ("shank", 0.35)), frames, frames[1:]):
        assert np.linalg.norm(b - a) == pytest.approx(length), name
    pelvis_box = pb.getCollisionShapeData(env._robot, links["pelvis"], **c)[0][3]
    assert pelvis_box[1] == pytest.approx(0.24)  # w1


def test_joint_ranges_match_table1(env):
    c = {"physicsClientId": env._cid}
    for j in env._joints:
        info = pb.getJointInfo(env._robot, j, **c)
        name = info[1].decode()
        key = name if name in TABLE1_RANGE_DEG else base_name(name)
        lo, hi = TABLE1_RANGE_DEG[key]
        assert (math.degrees(info[8]), math.degrees(info[9])) == pytest.approx((lo, hi)), name


def test_committed_urdfs_match_their_generator():
    for fname, build in build_urdf.MODELS.items():
        assert (ROOT / "urdf" / fname).read_text() == build(), f"run python urdf/build_urdf.py ({fname} is stale)"


# ---------------------------------------------------------------- the gymnasium API
@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")
def test_check_env_passes(env):
    check_env(env, skip_render_check=True)


def test_registered_ids():
    import ranger_env  # noqa: F401  (registers the ids)

    for env_id, dim in (("RangerJump1Leg-v0", 75), ("RangerJump2Leg-v0", 136)):
        e = gym.make(env_id, torque_limit=80.0)
        assert e.observation_space.shape == (dim,)
        assert e.unwrapped.torque_limit == 80.0
        e.close()


def test_observation_layout(env):
    layout = obs_layout(env.legs)
    dim = 136 if env.legs == 2 else 75
    assert env.observation_space.shape == (dim,)
    assert layout["a"].stop == dim
    assert env.action_space.shape == ((16,) if env.legs == 2 else (6,))
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(env.action_for((10, -20, 10), 0.8))
    n_bodies = 9 if env.legs == 2 else 5
    assert obs[layout["d"]].tolist() == [1.0, 0.0, 0.0]
    assert obs[layout["G"]].shape == (n_bodies,)
    assert set(obs[layout["G"]].tolist()) <= {0.0, 1.0}
    assert obs[layout["G"]][-1] == 1.0  # the (last) foot stands on the ground
    quats = obs[layout["Theta"]].reshape(n_bodies, 4)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-5)
    p = obs[layout["p"]].reshape(n_bodies - 1, 3)  # rows: hip, thigh, shank, foot (left leg first)
    assert np.linalg.norm(p[1] - p[0]) == pytest.approx(0.10, abs=1e-4)  # l1
    assert np.linalg.norm(p[2] - p[1]) == pytest.approx(0.40, abs=1e-4)  # l2


def test_render_rgb_array_headless():
    e = RangerJumpEnv(legs=1, render_mode="rgb_array", render_size=(64, 48))
    e.reset(seed=0)
    img = e.render()
    e.close()
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 1.0  # not a blank frame


# ---------------------------------------------------------------- control, eq. (8)
def record_torques(env):
    """Wrap the env's motor call so every substep's commanded torques are kept."""
    sent = []
    motor = env._motor

    def spy(body, joints, mode, forces):
        sent.append(list(forces))
        return motor(body, joints, mode, forces=forces)

    env._motor = spy
    return sent


@pytest.mark.parametrize("legs", [1, 2])
def test_torque_never_exceeds_limit(legs):
    env = RangerJumpEnv(legs=legs, torque_limit=60.0)
    sent = record_torques(env)
    rng = np.random.default_rng(0)
    n = len(env._joints)
    env.reset(seed=0)
    hit_limit = False
    for k in range(300):
        if k % 3 == 0:
            action = rng.uniform(-1, 1, 2 * n)
        elif k % 3 == 1:
            action = rng.choice([-1.0, 1.0], 2 * n) * 5.0  # extreme, beyond the box: clipped
        else:
            action = np.ones(2 * n)
        start = len(sent)
        _, _, term, trunc, info = env.step(action)
        share = (np.clip(action[n:], -1, 1) + 1) / 2
        torques = np.array(sent[start:])
        assert torques.shape == (env.substeps, n)
        assert np.all(np.abs(torques) <= share * 60.0 + 1e-9)
        hit_limit |= bool(np.any(np.isclose(np.abs(torques), 60.0)))
        np.testing.assert_array_equal(info["torques"], torques[-1])
        if term or trunc:
            env.reset()
    assert hit_limit, "the test never drove a joint to its limit"
    env.close()


def test_limit_change_takes_effect_next_step():
    env = RangerJumpEnv(legs=1, torque_limit=100.0, motor_no_load_speed=None)
    sent = record_torques(env)
    env.reset(seed=0)
    far = env.action_for((-50, 10, -50), 1.0)  # targets far from the pose: saturates every joint
    env.step(far)
    assert np.max(np.abs(sent[0])) == pytest.approx(100.0)
    env.set_torque_limit(20.0)
    start = len(sent)
    _, _, _, _, info = env.step(far)
    after = np.abs(np.array(sent[start:]))
    assert after.max() == pytest.approx(20.0)
    assert info["torque_limit"] == 20.0
    env.close()


def test_motor_line_limits_driving_torque_not_braking():
    """A voltage-limited DC motor: driving torque falls along T_max (1 - q_dot / w0), braking torque
    may grow to T_max (1 + q_dot / w0); eq. (8)'s share x T_max caps both."""
    env = RangerJumpEnv(legs=1, torque_limit=100.0, motor_no_load_speed=20.0)
    sent = record_torques(env)
    env.reset(seed=0)
    c = {"physicsClientId": env._cid}
    saw_braking_beyond_line = False
    for k in range(60):
        start = len(sent)
        qd = np.array([pb.getJointState(env._robot, j, **c)[1] for j in env._joints])
        action = scripted_jump(env, k * env.control_dt)
        env.step(action)
        first = np.asarray(sent[start])  # the first substep sees the joint speeds read just before it
        share = (action[3:] + 1.0) / 2.0
        assert np.all(first <= np.minimum(share * 100.0, 100.0 * (1.0 - qd / 20.0)) + 1e-9)
        assert np.all(first >= np.maximum(-share * 100.0, -100.0 * (1.0 + qd / 20.0)) - 1e-9)
        braking = first * qd < 0
        saw_braking_beyond_line |= bool(np.any(np.abs(first[braking]) > 100.0 * (1.0 - np.abs(qd[braking]) / 20.0)))
    assert saw_braking_beyond_line  # the old line removed braking torque; this one does not
    slow = open_loop_jump(1, 100.0, motor_no_load_speed=20.0)["jump_height"]
    assert slow < open_loop_jump(1, 100.0, motor_no_load_speed=None)["jump_height"]
    env.close()


def test_one_metre_drop_is_caught():
    """Braking is not limited by the torque-speed line: a 1 m drop in the standing pose is caught."""
    for legs in (1, 2):
        env = RangerJumpEnv(legs=legs, torque_limit=100.0)
        env.reset(seed=0)
        c = {"physicsClientId": env._cid}
        if legs == 1:
            z = pb.getJointState(env._robot, env._planar[1], **c)[0]
        else:
            z = pb.getBasePositionAndOrientation(env._robot, **c)[0][2]
        env._set_base(z + 1.0)
        lowest, fell = 0.0, False
        for _ in range(100):
            _, _, term, _, info = env.step(env.action_for((10.0, -20.0, 10.0), 1.0))
            lowest, fell = min(lowest, info["jump_height"]), fell or term
        assert not fell and lowest > -0.3, (legs, lowest)
        env.close()


# ---------------------------------------------------------------- rewards and episode end
def test_reward_terms_in_info_sum_to_reward(env):
    env.reset(seed=1)
    for t in range(40):
        _, reward, term, _, info = env.step(scripted_jump(env, t * env.control_dt))
        parts = info["reward_height"] + info["reward_angular"] + info["reward_fall"]
        assert reward == pytest.approx(parts)
        if term:
            break


def test_height_reward_is_cubic():
    env = RangerJumpEnv(legs=1, k_h=10.0, h_stimulus=0.1, h_penalty=-0.2, v_max=1.0)
    assert env._reward_height(0.5, 0.0, 0.0) == pytest.approx(10 * 0.4**3)
    assert env._reward_height(0.0, 0.0, 0.0) == 0.0
    assert env._reward_height(-0.3, 0.0, 0.0) == pytest.approx(10 * (-0.1) ** 3)
    assert env._reward_height(0.5, 1.5, 0.0) == 0.0  # too fast horizontally: withheld
    assert env._reward_height(0.5, 0.0, -1.5) == 0.0
    assert env._reward_angular((1.0, -2.0, 0.5)) == pytest.approx(-0.05 * 3.5)
    env.close()


def test_facing_gate_withholds_the_height_reward():
    env = RangerJumpEnv(legs=1, k_h=10.0, h_stimulus=0.1)
    assert env._reward_height(0.5, 0.0, 0.0, math.radians(90)) > 0  # no gate by default: the paper's reward
    env.set_reward_args(yaw_max=20.0)
    assert env._reward_height(0.5, 0.0, 0.0, math.radians(19)) == pytest.approx(10 * 0.4**3)
    assert env._reward_height(0.5, 0.0, 0.0, math.radians(-21)) == 0.0
    assert env._reward_height(-0.5, 0.0, 0.0, math.radians(25)) == 0.0  # the squat penalty too, like v_max
    env.set_reward_args(spot_radius=0.5)
    assert env._reward_height(0.5, 0.0, 0.0, 0.0, 0.49) > 0 and env._reward_height(0.5, 0.0, 0.0, 0.0, 0.5) == 0.0
    env.close()


def test_spot_gate_measures_from_where_the_episode_started():
    env = RangerJumpEnv(legs=2, spot_radius=0.05)
    _, info = env.reset(seed=0)
    start = np.array(info["pelvis_position"][:2])
    assert np.allclose(env._spot, start)
    pos, orn = pb.getBasePositionAndOrientation(env._robot, **env._c)
    pb.resetBasePositionAndOrientation(env._robot, (pos[0] + 0.1, pos[1], pos[2] + 0.3), orn, **env._c)  # 0.1 m off
    _, _, _, _, info = env.step(env.action_for(env.config["init_pose_deg"], 0.5))
    assert info["jump_height"] > env.h_stimulus and info["reward_height"] == 0.0
    env.set_reward_args(spot_radius=None)
    assert env._reward_height(info["jump_height"], 0.0, 0.0, 0.0, 0.1) > 0
    env.close()


def test_drift_gate_withholds_a_steady_drift_not_a_sway():
    env = RangerJumpEnv(legs=2, k_h=10.0, v_max=1.0, drift_max=0.05)
    env.reset(seed=0)
    info = {"jump_height": 0.3, "yaw": 0.0, "pelvis_angular_velocity": (0.0, 0.0, 0.0)}

    def paid(vx: float) -> bool:
        return env._reward({**info, "pelvis_velocity": (vx, 0.0, 0.0)}, False)[1]["reward_height"] > 0

    # a sway of +-0.3 m/s within each 0.6-s hop averages out: paid at every step of 10 s
    sway = [0.3 * math.sin(2 * math.pi * k * env.control_dt / 0.6) for k in range(500)]
    assert all(paid(v) for v in sway)
    # a steady 0.08 m/s is paid until its 2-s average reaches 0.05 m/s (about 2 s), then never
    steady = [paid(0.08) for _ in range(500)]
    first_withheld = steady.index(False)
    assert 80 <= first_withheld <= 120 and not any(steady[first_withheld:])
    env.reset(seed=0)  # the average starts again from 0
    assert paid(0.08)
    env.close()


def test_soft_gates_scale_the_height_reward_instead_of_withholding_it():
    env = RangerJumpEnv(legs=2, k_h=10.0, h_stimulus=0.0, spot_radius=0.25, drift_max=0.03)
    full = env._reward_height(0.3, 0.0, 0.0, 0.0, 0.1, 0.01)
    assert full == pytest.approx(10 * 0.3**3) and env._reward_height(0.3, 0.0, 0.0, 0.0, 0.5, 0.01) == 0.0
    env.set_reward_args(soft_gates=True)
    assert env._reward_height(0.3, 0.0, 0.0, 0.0, 0.1, 0.01) == full  # inside both gates: as before
    assert env._reward_height(0.3, 0.0, 0.0, 0.0, 0.5, 0.01) == pytest.approx(full * 0.5)  # twice the radius
    assert env._reward_height(0.3, 0.0, 0.0, 0.0, 1.0, 0.06) == pytest.approx(full * 0.25 * 0.5)
    # less drift is paid more, however far outside the gate; the hard gates (v_max, yaw_max) still withhold
    assert env._reward_height(0.3, 0.0, 0.0, 0.0, 0.1, 0.3) < env._reward_height(0.3, 0.0, 0.0, 0.0, 0.1, 0.2)
    assert env._reward_height(0.3, 2.0, 0.0, 0.0, 0.1, 0.01) == 0.0
    assert env._reward_height(-0.5, 0.0, 0.0, 0.0, 1.0, 0.3) < 0  # the squat penalty is paid in full
    env.close()


@pytest.mark.parametrize("heading_frame, observe_spot", [(False, False), (True, False), (True, True)])
def test_the_mirror_maps_are_the_robots_mirror_image(heading_frame, observe_spot):
    op, os_, ap, as_ = mirror_maps(2, observe_spot)
    dim = 138 if observe_spot else 136
    assert sorted(op) == list(range(dim)) and sorted(ap) == list(range(16))
    assert (op[op] == np.arange(dim)).all() and (os_[op] == os_).all()  # its own inverse
    assert (ap[ap] == np.arange(16)).all() and (as_[ap] == as_).all()
    with pytest.raises(ValueError, match="legs=2"):
        mirror_maps(1)
    e1, e2 = (RangerJumpEnv(legs=2, reset_noise=0.0, heading_frame=heading_frame, observe_spot=observe_spot)
              for _ in range(2))  # fmt: skip
    for e in (e1, e2):
        o1, _ = e.reset(seed=0)
        assert np.array_equal(o1[op] * os_, o1)  # the standing start is its own mirror image
        pos, orn = pb.getBasePositionAndOrientation(e._robot, **e._c)  # lifted: no contact solver
        pb.resetBasePositionAndOrientation(e._robot, (pos[0], pos[1], pos[2] + 2.0), orn, **e._c)
    rng, a, traj1, traj2 = np.random.default_rng(1), np.zeros(16), [], []
    for _ in range(5):  # asymmetric actions, and their mirror images in the other env
        a = np.clip(0.5 * a + 0.25 * rng.normal(size=16), -1, 1)
        traj1.append(e1.step(a)[0])
        traj2.append(e2.step(a[ap] * as_)[0])
    mirrored, other = np.array(traj1)[:, op] * os_, np.array(traj2)
    assert np.abs(mirrored - np.array(traj1)).max() > 0.1  # the motion is not symmetric itself
    if observe_spot:  # the pelvis moves sideways too, and the offset mirrors with it
        assert np.abs(np.array(traj1)[:, e1.layout["spot"]][:, 1]).max() > 1e-3
    # in the air, the robot, its motors and the physics are exact mirror images (on the ground the
    # contact solver, which works through the contacts in order, is not)
    np.testing.assert_allclose(other, mirrored, rtol=0, atol=1e-5)
    e1.close()
    e2.close()


def _turned(env, yaw_deg: float, lift: float = 2.0) -> None:
    """Turn the robot about the vertical through its pelvis by `yaw_deg` (and lift it off the ground)."""
    pos, orn = pb.getBasePositionAndOrientation(env._robot, **env._c)
    _, orn = pb.multiplyTransforms((0, 0, 0), pb.getQuaternionFromEuler((0, 0, math.radians(yaw_deg))), (0, 0, 0), orn)
    pb.resetBasePositionAndOrientation(env._robot, (pos[0], pos[1], pos[2] + lift), orn, **env._c)


def test_the_heading_frame_makes_a_turned_robot_see_what_one_facing_d_sees():
    yaw = obs_layout(2)["theta_d"].start
    for heading_frame, clip in ((True, 25.0), (False, None)):
        envs = [RangerJumpEnv(legs=2, heading_frame=heading_frame, theta_d_clip=clip) for _ in range(2)]
        for e, turn in zip(envs, (0.0, 100.0)):
            e.reset(seed=3)  # the same start (joint noise), then one of them turned by 100 degrees
            _turned(e, turn)
        rng, a, diffs = np.random.default_rng(2), np.zeros(16), []
        for _ in range(5):  # the same actions in the air: the same motion, 100 degrees apart
            a = np.clip(0.5 * a + 0.25 * rng.normal(size=16), -1, 1)
            (o0, *_, i0), (o1, *_, i1) = (e.step(a) for e in envs)
            assert math.degrees(i1["yaw"] - i0["yaw"]) == pytest.approx(100.0, abs=1e-3)  # info's yaw: not clipped
            diffs.append(np.abs(np.delete(o1 - o0, yaw)))
            if heading_frame:
                assert o1[yaw] == pytest.approx(math.radians(25.0))  # seen clipped to theta_d_clip
        if heading_frame:
            assert max(d.max() for d in diffs) < 1e-4  # every other input the same
        else:  # world frame: the body quaternions and angular velocities differ
            assert min((d > 0.01).sum() for d in diffs) > 20
        for e in envs:
            e.close()
    with pytest.raises(ValueError, match="theta_d_clip must be"):
        RangerJumpEnv(legs=2, theta_d_clip=0.0)


def test_reward_constants_change_between_steps():
    env = RangerJumpEnv(legs=2)
    env.reset(seed=0)
    env.set_reward_args(v_max=0.3, p_fall=50.0, h_stimulus=None)
    assert (env.v_max, env.p_fall, env.h_stimulus) == (0.3, 50.0, -0.10)  # None: the robot's default
    assert env.config["v_max"] == 0.3 and env.config["p_fall"] == 50.0
    _, _, _, _, info = env.step(env.action_space.sample() * 0)
    assert "yaw" in info and abs(info["yaw"]) < 0.1
    with pytest.raises(ValueError, match="cannot change mid-run"):
        env.set_reward_args(physics_hz=2000)
    with pytest.raises(ValueError, match="v_max must be"):
        env.set_reward_args(v_max=-1.0)
    env.close()


def test_a_switch_may_lengthen_the_episode():
    env = RangerJumpEnv(legs=1, max_episode_seconds=0.1)
    env.reset(seed=0)
    still = np.zeros(env.action_space.shape, dtype=np.float32)
    assert [env.step(still)[3] for _ in range(5)][-1]  # truncated after 5 steps (0.1 s at 50 Hz)
    env.reset(seed=0)
    env.set_reward_args(max_episode_seconds=0.2)
    ends = [env.step(still)[3] for _ in range(10)]
    assert ends.index(True) == 9 and env.config["max_episode_seconds"] == 0.2
    with pytest.raises(ValueError, match="max_episode_seconds must be"):
        env.set_reward_args(max_episode_seconds=0.0)
    env.close()


def test_robot_defaults_are_the_documented_ones():
    """h_stimulus and p_fall default to each robot's value and are recorded resolved; a given value wins."""
    from ranger_env import ROBOT_DEFAULTS, resolved_config

    for legs, h, p in ((1, -0.10, 300.0), (2, -0.10, 1000.0)):
        assert ROBOT_DEFAULTS[legs]["h_stimulus"] == h
        assert resolved_config({"legs": legs})["h_stimulus"] == h and resolved_config({"legs": legs})["p_fall"] == p
        env = RangerJumpEnv(legs=legs)
        assert env.h_stimulus == h and env.config["h_stimulus"] == h and env.p_fall == p
        assert env._reward_height(0.0, 0.0, 0.0) == pytest.approx(100.0 * max(0.0, -h) ** 3)
        env.close()
    for legs in (1, 2):
        env = RangerJumpEnv(legs=legs, h_stimulus=0.05, p_fall=100.0)
        assert env.config["h_stimulus"] == 0.05 and env._reward_height(0.0, 0.0, 0.0) == 0.0 and env.p_fall == 100.0
        env.close()


def test_turned_start_faces_away_from_d_on_its_feet():
    env = RangerJumpEnv(legs=2, reset_yaw=30.0)
    yaws = []
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        yaws.append(math.degrees(info["yaw"]))
        assert obs[env.layout["theta_d"]][0] == pytest.approx(info["yaw"], abs=1e-6)  # observed as theta_d
        assert info["foot_clearance"] == pytest.approx(0.0, abs=1e-6)  # turned about the vertical: still standing
        assert np.abs(obs[env.layout["p_dot"]]).max() < 1e-9
    assert max(abs(y) for y in yaws) <= 30.0 and np.ptp(yaws) > 15.0
    assert [math.degrees(env.reset(seed=seed)[1]["yaw"]) for seed in range(8)] == yaws  # the env's generator
    env.close()
    plain = RangerJumpEnv(legs=2)
    assert abs(plain.reset(seed=0)[1]["yaw"]) < 1e-3  # 0: faces d, and no draw
    plain.close()


def test_limp_robot_falls_and_is_penalised():
    env = RangerJumpEnv(legs=1, p_fall=7.0)
    env.reset(seed=0)
    limp = env.action_for((10, -20, 10), 0.0)
    for _ in range(200):
        _, reward, term, trunc, info = env.step(limp)
        if term:
            break
    assert term and not trunc
    assert info["reward_fall"] == -7.0
    env.close()


def test_time_limit_truncates_not_terminates():
    env = RangerJumpEnv(legs=1, torque_limit=100.0, max_episode_seconds=0.2)
    env.reset(seed=0)
    hold = env.action_for((10, -20, 10), 1.0)
    flags = [env.step(hold)[2:4] for _ in range(10)]
    assert flags[-1] == (False, True)
    assert all(f == (False, False) for f in flags[:-1])
    env.close()


# ---------------------------------------------------------------- jumping, seeding, accuracy
def test_open_loop_jump_leaves_ground_with_100nm_not_5nm():
    assert open_loop_jump(1, 100.0)["foot_clearance"] > 0.05
    assert open_loop_jump(1, 5.0)["foot_clearance"] < 0.05


REFERENCE_SOLVE = {"physics_hz": 4000, "solver_iterations": 100}


@pytest.mark.parametrize("jump", sorted(SCRIPTED_JUMPS))
@pytest.mark.parametrize(("legs", "torque_limit"), [(1, 50.0), (1, 100.0), (1, 150.0), (2, 100.0)])
def test_defaults_are_converged(legs, torque_limit, jump):
    """At the default physics rate and solver iterations, with the default actuator, two different
    scripted jumps reach within 3 % of the height and foot clearance of a 4 kHz, 100-iteration solve."""
    default = open_loop_jump(legs, torque_limit, jump)
    reference = open_loop_jump(legs, torque_limit, jump, **REFERENCE_SOLVE)
    assert reference["jump_height"] > 0.1 and reference["foot_clearance"] > 0.1  # a real flight
    for key in ("jump_height", "foot_clearance"):
        assert default[key] == pytest.approx(reference[key], rel=0.03), key


def test_the_old_defaults_were_not_converged():
    """The check above can fail: without rotor inertia, at 500 Hz, the crouch jump at 150 N·m is off by > 3 %."""
    old = {"physics_hz": 500, "rotor_inertia": (0.0, 0.0, 0.0, 0.0), "kd": (5.0, 5.0, 5.0, 0.5)}
    coarse = open_loop_jump(1, 150.0, **old)["jump_height"]
    fine = open_loop_jump(1, 150.0, **{**old, **REFERENCE_SOLVE})["jump_height"]
    assert abs(coarse / fine - 1.0) > 0.03


@pytest.mark.parametrize("legs", [1, 2])
def test_same_seed_same_trajectory(legs):
    def rollout(seed):
        env = RangerJumpEnv(legs=legs, torque_limit=80.0)
        rng = np.random.default_rng(42)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(60):
            obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
            out.append(obs)
        env.close()
        return np.array(out)

    a, b = rollout(7), rollout(7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, rollout(8))


def test_reset_restores_the_same_start():
    env = RangerJumpEnv(legs=2)
    first, _ = env.reset(seed=5)
    for _ in range(30):
        env.step(env.action_space.sample())
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first, again)
    env.close()


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"legs": 3}, "legs must be 1 or 2"),
        ({"torque_limit": 0.0}, "torque_limit must be"),
        ({"torque_limit": -5.0}, "torque_limit must be"),
        ({"torque_limit": float("nan")}, "torque_limit must be"),
        ({"render_mode": "video"}, "render_mode must be"),
        ({"physics_hz": 500, "control_hz": 60}, "multiple of control_hz"),
        ({"init_pose_deg": (10, 30, 10)}, "outside the joint ranges"),
        ({"motor_no_load_speed": 0.0}, "motor_no_load_speed must be"),
        ({"legs": 1.0}, "legs must be 1 or 2"),
        ({"legs": True}, "legs must be 1 or 2"),
        ({"k_h": "abc"}, "k_h must be a finite number"),
        ({"max_episode_seconds": float("nan")}, "max_episode_seconds must be"),
        ({"rotor_inertia": (0.02, 0.02, -1.0, 0.02)}, "rotor_inertia must be"),
        ({"friction": 0.0}, "friction must be"),
        ({"obs_noise": -0.1}, "obs_noise must be"),
        ({"solver_iterations": 2.5}, "solver_iterations must be"),
        ({"reset_drop_height": 0.3}, r"unknown RangerJumpEnv setting\(s\) \['reset_drop_height'\]"),  # removed
        ({"soft_yaw": True, "k_hh": 1.0}, r"unknown RangerJumpEnv setting\(s\) \['k_hh', 'soft_yaw'\]"),
        ({"reset_yaw": -5.0}, r"reset_yaw must be a number in \[0, 180\]"),
        ({"reset_yaw": 10.0}, "reset_yaw .* needs legs=2"),
        ({"randomize_dynamics": 1.0}, r"randomize_dynamics must be a finite fraction in \[0, 1\)"),
        ({"h_stimulus": "high"}, "h_stimulus must be None"),
        ({"push_force": -1.0}, "push_force must be a finite force >= 0"),
        ({"push_interval": 0.0}, "push_interval must be"),
        ({"push_force": 10.0, "push_interval": 0.1}, r"push_interval \(0.1 s\) must be longer than one push"),
        ({"action_delay": 0.03}, r"action_delay \(0.03 s\) must be at most one control period"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RangerJumpEnv(**kwargs)


def test_a_config_holds_every_setting_and_keywords_override_it():
    assert set(ENV_SETTINGS) == {f.name for f in dataclasses.fields(EnvConfig)}
    config = EnvConfig(k_h=40.0, friction=0.8)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.k_h = 50.0  # frozen: one config may make many envs
    env = RangerJumpEnv(2, 60.0, config=config, friction=0.9)
    assert (env.config["k_h"], env.config["friction"], env.torque_limit) == (40.0, 0.9, 60.0)
    assert env.config["physics_hz"] == EnvConfig().physics_hz and config.friction == 0.8
    env.close()


def test_bad_actions_and_limits():
    env = RangerJumpEnv(legs=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(6,\)"):
        env.step(np.zeros(16))
    for bad in (np.nan, np.inf, -np.inf):
        a = np.zeros(6)
        a[2] = bad
        with pytest.raises(ValueError, match="action must be finite"):
            env.step(a)
    with pytest.raises(ValueError, match="torque_limit must be"):
        env.set_torque_limit(0)
    env.close()


def test_gui_without_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the DISPLAY check is for Linux")
    with pytest.raises(ValueError, match="needs a display"):
        RangerJumpEnv(render_mode="human")


def test_friction_reads_back_from_pybullet():
    env = RangerJumpEnv(legs=2, friction=0.9)
    c = {"physicsClientId": env._cid}
    for link in [-1, *range(pb.getNumJoints(env._robot, **c))]:
        assert pb.getDynamicsInfo(env._robot, link, **c)[1] == pytest.approx(0.9), link
    assert pb.getDynamicsInfo(env._plane, -1, **c)[1] == pytest.approx(0.9)
    env.close()


def test_randomize_dynamics_draws_new_dynamics_each_episode_and_nothing_at_0():
    env = RangerJumpEnv(legs=2, randomize_dynamics=0.2)
    c = {"physicsClientId": env._cid}
    thigh = links_by_name(env)["left_thigh"]
    drawn = []
    for seed in range(4):
        env.reset(seed=seed)
        friction = pb.getDynamicsInfo(env._robot, thigh, **c)[1]  # the contact's friction: robot x ground (1.0)
        assert pb.getDynamicsInfo(env._plane, -1, **c)[1] == 1.0  # the ground, which robots may share, stays
        mass = pb.getDynamicsInfo(env._robot, thigh, **c)[0] / TABLE1_MASS["thigh"]
        drawn.append((friction, mass, env.motor_strength))
    for factors in zip(*drawn):
        assert all(0.8 <= f <= 1.2 for f in factors) and len(set(factors)) == 4  # in range, new each episode
    env.reset(seed=0)
    assert (pb.getDynamicsInfo(env._robot, thigh, **c)[1], env.motor_strength) == (drawn[0][0], drawn[0][2])
    env.close()
    # at 0 (the default) nothing is drawn: the episode is the one without the argument
    plain, zero = RangerJumpEnv(legs=2), RangerJumpEnv(legs=2, randomize_dynamics=0.0)
    np.testing.assert_array_equal(plain.reset(seed=3)[0], zero.reset(seed=3)[0])
    assert zero.motor_strength == 1.0
    assert pb.getDynamicsInfo(zero._robot, thigh, physicsClientId=zero._cid)[1] == 1.0
    plain.close()
    zero.close()


def test_feet_rest_on_the_ground_after_reset_noise():
    env = RangerJumpEnv(legs=1, reset_noise=0.05)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert abs(info["foot_clearance"]) < 1e-6
    env.close()


def test_torque_observation_is_a_share_of_the_limit():
    """a_t of eq. (2) is divided by T_max, so after a curriculum switch the policy sees the same inputs."""
    values = []
    for limit in (100.0, 50.0):
        env = RangerJumpEnv(legs=1, torque_limit=limit)
        env.reset(seed=0)
        obs, *_ = env.step(env.action_for((60.0, -100.0, 40.0), 1.0))  # far from the pose: saturated
        values.append(obs[env.layout["a"]])
        assert np.allclose(obs[env.layout["a"]] * limit, env._torques, atol=1e-4)
        env.close()
    raw = RangerJumpEnv(legs=1, torque_limit=100.0, normalize_torque_obs=False)
    raw.reset(seed=0)
    obs, *_ = raw.step(raw.action_for((60.0, -100.0, 40.0), 1.0))
    assert np.allclose(obs[raw.layout["a"]], raw._torques, atol=1e-3)
    raw.close()


@pytest.mark.parametrize("legs", [1, 2])
def test_observe_spot_adds_the_offset_from_the_start_in_the_heading_frame(legs):
    plain, env = RangerJumpEnv(legs=legs), RangerJumpEnv(legs=legs, observe_spot=True)
    spot = env.layout["spot"]
    width = 2 if legs == 2 else 1  # the planar robot: forward only
    assert env.observation_space.shape == (plain.observation_space.shape[0] + width,)
    assert spot.stop == spot.start + width == env.observation_space.shape[0]
    o0, _ = plain.reset(seed=4)
    o1, info = env.reset(seed=4)
    np.testing.assert_array_equal(o1[: spot.start], o0)  # eq. (2) as before, then the offset
    assert o1[spot].tolist() == [0.0] * width  # the episode starts at its spot
    a = np.random.default_rng(0).uniform(-1, 1, env.action_space.shape).astype(np.float32)
    for _ in range(10):
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    (x, y, _), (sx, sy) = info["pelvis_position"], env._spot
    yaw = info["yaw"]
    forward = math.cos(yaw) * (x - sx) + math.sin(yaw) * (y - sy)
    left = -math.sin(yaw) * (x - sx) + math.cos(yaw) * (y - sy)
    np.testing.assert_allclose(obs[spot], [forward, left][:width], atol=1e-6)
    assert abs(forward) > 1e-3  # it moved
    if legs == 2:  # moved 3 m ahead and 0.4 m to the side of its spot, turned left by 90 degrees
        env.reset(seed=4)
        pos, orn = pb.getBasePositionAndOrientation(env._robot, **env._c)
        pb.resetBasePositionAndOrientation(env._robot, (pos[0] + 3.0, pos[1] + 0.4, pos[2] + 2.0),
                                           pb.getQuaternionFromEuler((0, 0, math.pi / 2)), **env._c)  # fmt: skip
        obs = env.step(np.zeros(env.action_space.shape, np.float32))[0]
        # the heading frame's forward is world +y (0.4 m), its left is world -x (-3 m, clipped to -1 m)
        np.testing.assert_allclose(obs[spot], [0.4, -1.0], atol=0.02)
    plain.close()
    env.close()


# ---------------------------------------------------------------- probes: pushes and latency
def pelvis_xy(env):
    c = {"physicsClientId": env._cid}
    if env.legs == 1:  # the planar robot's x slider
        return np.array([pb.getJointState(env._robot, env._planar[0], **c)[0], 0.0])
    return np.array(pb.getBasePositionAndOrientation(env._robot, **c)[0][:2])


def stand(env, seconds, seed=0):
    env.reset(seed=seed)
    hold = env.action_for(STANDING_POSE_DEG, 1.0)
    path = []
    for _ in range(round(seconds / env.control_dt)):
        env.step(hold)
        path.append(pelvis_xy(env))
    return np.array(path)


@pytest.mark.parametrize("legs", [1, 2])
def test_push_shoves_the_pelvis_sideways_on_schedule(legs):
    quiet, pushed = (RangerJumpEnv(legs=legs, torque_limit=100.0, push_force=f, push_interval=1.0) for f in (0, 300))
    a, b = stand(quiet, 1.5), stand(pushed, 1.5)
    np.testing.assert_array_equal(a[:50], b[:50])  # nothing before the first push, at 1 s
    moved = np.linalg.norm(b[-1] - b[49]) - np.linalg.norm(a[-1] - a[49])
    assert moved > 0.05, f"a 30 N·s shove moved the pelvis only {moved:.3f} m"
    again = stand(pushed, 1.5)
    np.testing.assert_array_equal(b, again)  # the push direction is drawn from the reset seed
    other = stand(pushed, 1.5, seed=1)
    assert legs == 1 or not np.allclose(np.diff(b[49:], axis=0), np.diff(other[49:], axis=0), atol=1e-4)
    quiet.close()
    pushed.close()


def test_action_delay_keeps_the_last_action_for_a_while():
    def run(delay, actions):
        env = RangerJumpEnv(legs=2, torque_limit=100.0, action_delay=delay)
        env.reset(seed=0)
        for a in actions:
            obs = env.step(a)[0]
        env.close()
        return obs

    first = RangerJumpEnv(legs=2).action_for(STANDING_POSE_DEG, 1.0)
    second = RangerJumpEnv(legs=2).action_for((40.0, -90.0, 30.0), 1.0)
    # a whole control period of delay: the second action does not act before the third step
    np.testing.assert_array_equal(run(0.02, [first, second]), run(0.0, [first, first]))
    # half a period: the second step tracks the first action, then the second
    half = run(0.01, [first, second])
    assert not np.allclose(half, run(0.0, [first, first])) and not np.allclose(half, run(0.0, [first, second]))
    # the first step of an episode has no earlier action: the new one acts at once
    np.testing.assert_array_equal(run(0.02, [second]), run(0.0, [second]))


# ---------------------------------------------------------------- many robots in one world (the trainer's groups)


def group_against_alone(legs: int, spacing: float, steps: int = 100, robots: int = 4, **settings):
    """The same actions to `robots` robots of one World and to as many envs alone, for `steps` control steps
    (100: 2 s), resetting each pair when its episode ends: the largest difference of observation and reward,
    the number of resets, and whether any two robots of the world touched."""
    world = World(spacing=spacing)
    group = [RangerJumpEnv(legs=legs, torque_limit=100.0, world=world, **settings) for _ in range(robots)]
    alone = [RangerJumpEnv(legs=legs, torque_limit=100.0, **settings) for _ in range(robots)]
    worst, resets, touched = 0.0, 0, False
    for i, (g, a) in enumerate(zip(group, alone)):
        worst = max(worst, float(np.abs(g.reset(seed=i)[0] - a.reset(seed=i)[0]).max()))
    rng = np.random.default_rng(0)
    for k in range(steps):  # scripted jumps, a quarter period apart, with noise: hops, landings and falls
        actions = [np.clip(scripted_jump(a, ((k + 20 * i) % 80) * a.control_dt)
                           + 0.3 * rng.standard_normal(a.action_space.shape), -1, 1) for i, a in enumerate(alone)]
        for g, a, (og, rg, tg, ug, _), act in zip(group, alone, step_robots(group, actions), actions):
            oa, ra, ta, ua, _ = a.step(act)
            worst = max(worst, float(np.abs(og - oa).max()), abs(rg - ra))
            assert (tg, ug) == (ta, ua)
            if ta or ua:
                resets += 1
                worst = max(worst, float(np.abs(g.reset()[0] - a.reset()[0]).max()))
        touched = touched or any(pb.getContactPoints(x._robot, y._robot, physicsClientId=world.cid)
                                 for x in group for y in group if x is not y)  # fmt: skip
    for env in group + alone:
        env.close()
    world.close()
    return worst, resets, touched


@pytest.mark.parametrize("legs", [1, 2])
def test_a_robot_moves_in_a_group_exactly_as_it_does_alone(legs):
    # on one spot (the trainer's groups), with every per-robot draw and delay: bit for bit, resets included
    worst, resets, touched = group_against_alone(legs, 0.0, randomize_dynamics=0.2, action_delay=0.01,
                                                 reset_noise=0.05)  # fmt: skip
    assert worst == 0.0 and resets > 0 and not touched


def test_robots_side_by_side_differ_from_alone_by_float_rounding_only():
    # spaced 2 m apart: the one-legged robot (planar joints) is still exact; the two-legged pelvis' coordinates
    # round differently at y = 2, 4, 6 m, which stays far below 1e-4 over 2 s
    assert group_against_alone(1, 2.0)[0] == 0.0
    worst, resets, touched = group_against_alone(2, 2.0)
    assert 0.0 < worst < 1e-4 and not touched


def test_a_world_refuses_what_it_cannot_hold(monkeypatch):
    monkeypatch.setenv("DISPLAY", ":0")  # past the display check: no window opens, the world is refused first
    world = World(physics_hz=1000, solver_iterations=10)
    with pytest.raises(ValueError, match="World of 1000 Hz"):
        RangerJumpEnv(legs=1, world=world, physics_hz=2000)
    with pytest.raises(ValueError, match="World of its own"):
        RangerJumpEnv(legs=1, world=world, render_mode="human")
    a, b = RangerJumpEnv(legs=1, world=world), RangerJumpEnv(legs=1)
    with pytest.raises(ValueError, match="share one World"):
        step_robots([a, b], [a.action_space.sample()] * 2)
    a.close()
    assert world.cid >= 0  # a robot leaves the world it joined open for the others
    b.close()
    world.close()
