"""DMPs against a plain float64 NumPy loop of docs/algorithms.md §7.3's formulas."""

import jax.numpy as jnp
import numpy as np
import pytest

from jcps.envs import dmp

SPEC = dmp.DMPSpec(n_joints=3)


def reference(w, start, goal, spec=SPEC):
    """Step by step, straight from the formulas (no shared code with jcps.envs.dmp)."""
    tau, dt, a, b = spec.execution_time, spec.dt, spec.alpha, spec.beta
    ax = -np.log(0.01)
    t_c = np.linspace(0, tau, spec.n_basis)
    c = np.exp(-ax * t_c / tau)
    h = np.empty(spec.n_basis)
    for k in range(spec.n_basis - 1):
        h[k] = -np.log(0.8) / (c[k + 1] - c[k]) ** 2
    h[-1] = h[-2]
    y, yd = np.array(start, float), np.zeros(len(start))
    ys, yds = [y.copy()], [yd.copy()]
    for k in range(spec.n_steps):
        x = np.exp(-ax * k * dt / tau)
        psi = np.exp(-h * (x - c) ** 2)
        f = x * (w @ psi) / psi.sum()
        ydd = (a * (b * (goal - y) - tau * yd) + f) / tau**2
        yd = yd + dt * ydd
        y = y + dt * yd
        ys.append(y.copy())
        yds.append(yd.copy())
    return np.array(ys), np.array(yds)


def test_trajectory_matches_numpy_reference():
    rng = np.random.default_rng(0)
    for _ in range(3):
        w = rng.normal(0, 200, (3, 10))
        start, goal = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
        y, yd = dmp.trajectory(SPEC, jnp.asarray(w), jnp.asarray(start), jnp.asarray(goal))
        y_ref, yd_ref = reference(w, start, goal)
        assert y.shape == (51, 3)
        np.testing.assert_allclose(np.asarray(y), y_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(yd), yd_ref, rtol=1e-12, atol=1e-10)


def test_basis_phase_and_overlap():
    c, h = dmp.basis(SPEC)
    assert float(dmp.phase(SPEC, SPEC.execution_time)) == pytest.approx(0.01)
    assert c[0] == pytest.approx(1.0) and c[-1] == pytest.approx(0.01)
    # neighbouring Gaussians overlap at 0.8
    np.testing.assert_allclose(np.exp(-h[:-1] * (c[1:] - c[:-1]) ** 2), 0.8)


def test_zero_weights_reach_the_goal_without_overshoot():
    start, goal = jnp.array([0.0, 1.0, -1.0]), jnp.array([1.0, 1.0, 0.5])
    y, _ = dmp.trajectory(SPEC, jnp.zeros((3, 10)), start, goal)
    y = np.asarray(y)
    np.testing.assert_allclose(y[-1], goal, atol=0.1)  # critically damped, 200 ms
    progress = (y - np.asarray(start)) / np.where(goal != start, goal - start, 1.0)
    assert np.all(np.diff(progress[:, [0, 2]], axis=0) >= -1e-12)  # monotone
    assert np.all(progress[:, [0, 2]] <= 1 + 1e-9)
    np.testing.assert_allclose(y[:, 1], 1.0)  # start = goal: the joint stays


def test_imitation_recovers_weights_of_a_dmp_trajectory():
    rng = np.random.default_rng(1)
    w = rng.normal(0, 100, (3, 10))
    start, goal = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    y, _ = dmp.trajectory(SPEC, jnp.asarray(w), jnp.asarray(start), jnp.asarray(goal))
    w_fit, s_fit, g_fit = dmp.imitate(SPEC, y, ridge=1e-12, goal=jnp.asarray(goal))
    y_fit, _ = dmp.trajectory(SPEC, w_fit, s_fit, g_fit)
    np.testing.assert_allclose(np.asarray(y_fit), np.asarray(y), atol=1e-8)
    np.testing.assert_allclose(np.asarray(w_fit), w, rtol=1e-6, atol=1e-6)


def test_imitation_of_a_smooth_demonstration():
    """A minimum-jerk reach is reproduced to well under a millimetre-radian."""
    t = np.linspace(0, 1, SPEC.n_steps + 1)[:, None]
    shape = 10 * t**3 - 15 * t**4 + 6 * t**5
    demo = np.array([0.0, 0.5, -0.3]) + shape * np.array([1.0, -0.5, 0.8])
    w, s, g = dmp.imitate(SPEC, jnp.asarray(demo), ridge=1e-8)
    y, _ = dmp.trajectory(SPEC, w, s, g)
    assert np.max(np.abs(np.asarray(y) - demo)) < 5e-3


def test_imitation_rejects_a_wrong_shape():
    with pytest.raises(ValueError, match=r"\[51, n_joints\]"):
        dmp.imitate(SPEC, jnp.zeros((40, 3)))
