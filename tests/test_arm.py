"""The MJX arm against the C MuJoCo simulator on the same model (float64)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jcps.envs import arm

RNG = np.random.default_rng(0)
WEIGHTS = np.concatenate([arm.initial_weights()[None], RNG.normal(0, 100, (3, 60))])


@pytest.fixture(scope="module")
def model():
    return arm.load_model()


@pytest.fixture(scope="module")
def mjx_throws():
    """The whole 200 ms movement of every weight vector in WEIGHTS, one compile."""
    return jax.jit(lambda W: jax.lax.map(arm.throw, W))(jnp.asarray(WEIGHTS))


def test_model_is_a_six_dof_arm_of_about_a_metre(model):
    assert model.nq == model.nv == model.nu == 6
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(6)]
    assert tuple(names) == arm.JOINTS
    assert np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    assert np.all(model.jnt_limited) and np.all(model.jnt_range[:, 1] > model.jnt_range[:, 0])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # the straight-up pose: the hand's distance from the shoulder
    shoulder = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "upper_arm")]
    reach = np.linalg.norm(data.site_xpos[0] - shoulder)
    assert 0.9 < reach < 1.2
    assert 5 < np.sum(model.body_mass) < 20  # kg, arm and base


def test_mjx_rollout_equals_c_mujoco(model, mjx_throws):
    q_mjx, pos_mjx, vel_mjx, _ = mjx_throws
    for i, w in enumerate(WEIGHTS):
        _, _, q = arm.release_state_c(model, w, arm.DMP.n_steps)
        np.testing.assert_allclose(np.asarray(q_mjx[i]), q, atol=1e-9)
        pos_r, vel_r, _ = arm.release_state_c(model, w)
        np.testing.assert_allclose(np.asarray(pos_mjx[i]), pos_r, atol=1e-9)
        np.testing.assert_allclose(np.asarray(vel_mjx[i]), vel_r, atol=1e-8)


def test_actuators_track_the_dmp(model, mjx_throws):
    """The servos lag the fast throw by under a radian and settle at its end."""
    q_mjx = np.asarray(mjx_throws[0][0])
    targets = np.asarray(arm.joint_targets(jnp.asarray(WEIGHTS[0])))
    assert np.max(np.abs(q_mjx - targets)) < 1.0
    assert np.max(np.abs(q_mjx[-1] - targets[-1])) < 0.1


def test_landing_point_against_fine_ballistic_steps():
    for _ in range(20):
        pos = np.array([*RNG.uniform(-1, 1, 2), RNG.uniform(0.5, 2.5)])
        vel = RNG.uniform(-5, 8, 3)
        p, v, dt = pos.copy(), vel.copy(), 1e-5
        while p[2] > 0:
            p_prev = p.copy()
            v[2] -= arm.GRAVITY * dt
            p += v * dt
        frac = p_prev[2] / (p_prev[2] - p[2])  # the crossing between the last two steps
        ref = p_prev[:2] + frac * (p[:2] - p_prev[:2])
        got = np.asarray(arm.landing_point(jnp.asarray(pos), jnp.asarray(vel)))
        np.testing.assert_allclose(got, ref, atol=1e-3)
        np.testing.assert_allclose(arm.landing_point_np(pos, vel), got, atol=1e-12)


def test_initial_throw_lands_in_the_middle_of_the_target_area(model, mjx_throws):
    landing = np.asarray(mjx_throws[3][0])
    centre = 0.5 * (arm.CONTEXT_LOW + arm.CONTEXT_HIGH)
    assert np.linalg.norm(landing - centre) < 0.02
    pos, vel, _ = arm.release_state_c(model, WEIGHTS[0])
    assert np.linalg.norm(arm.landing_point_np(pos, vel) - centre) < 0.02


def test_env_contract_and_penalty():
    env = arm.make(test_grid=3)
    assert env.n_context_dims == 2 and env.n_action_dims == 60
    assert env.test_contexts.shape == (9, 2) and np.all(env.test_optimum == 0)
    np.testing.assert_allclose(env.initial_mean, arm.initial_weights())
    bad = jnp.asarray(WEIGHTS[0]).at[5].set(jnp.nan)
    r = jax.jit(env.reward_fn)(jnp.array([0.0, 4.5]), bad)
    assert float(r) == arm.PENALTY
    with pytest.raises(ValueError, match="outside the box"):
        env.check_contexts([[0.0, 7.0]])
    with pytest.raises(ValueError, match="test_grid"):
        arm.make(test_grid=1)


def test_host_callback_path_equals_mjx(mjx_throws):
    """The CPU fast path (C MuJoCo on all cores, through pure_callback) under vmap."""
    pos, vel = jax.jit(jax.vmap(arm.release_state_host))(jnp.asarray(WEIGHTS))
    np.testing.assert_allclose(np.asarray(pos), np.asarray(mjx_throws[1]), atol=1e-9)
    np.testing.assert_allclose(np.asarray(vel), np.asarray(mjx_throws[2]), atol=1e-8)
    r_c = jax.vmap(arm.make_reward("c"))(jnp.zeros((4, 2)) + jnp.array([1.0, 4.0]), WEIGHTS)
    r_mjx = -np.linalg.norm(np.asarray(mjx_throws[3]) - np.array([1.0, 4.0]), axis=1)
    np.testing.assert_allclose(np.asarray(r_c), r_mjx, atol=1e-8)
    with pytest.raises(ValueError, match="simulator"):
        arm.make(simulator="bullet")


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_vmap_over_throws_equals_a_loop(mjx_throws):
    """The vmapped MJX rollout (the sweeps' path) equals the sequential lax.map."""
    pos, vel = jax.jit(jax.vmap(arm.release_state))(jnp.asarray(WEIGHTS))
    np.testing.assert_allclose(np.asarray(pos), np.asarray(mjx_throws[1]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(vel), np.asarray(mjx_throws[2]), rtol=1e-12, atol=1e-11)


def test_throw_record_replays_the_c_simulator(model):
    """Fig. 4(a)'s record: the 200 ms of joint positions of ``release_state_c``,
    the flight from the release state to the ground, and its landing point."""
    w = WEIGHTS[1]
    rec = arm.throw_record(w, model)
    pos, vel, q_release = arm.release_state_c(model, w)
    _, _, q_full = arm.release_state_c(model, w, arm.DMP.n_steps)
    np.testing.assert_array_equal(rec["qpos"], q_full)
    np.testing.assert_array_equal(rec["qpos"][: arm.RELEASE_STEP + 1], q_release)
    np.testing.assert_array_equal(rec["flight"][0], pos)
    np.testing.assert_array_equal(rec["release_vel"], vel)
    assert abs(rec["flight"][-1, 2]) < 1e-9  # on the ground at flight_time
    np.testing.assert_allclose(rec["flight"][-1, :2], rec["landing"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec["landing"], arm.landing_point_np(pos, vel), rtol=0, atol=0)
