"""The C-REPS dual's value baseline on the policy's features plus Nyström ones
(``value_features``, docs/algorithms.md §2), against float64 NumPy/SciPy."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as reference
import pytest

from jcps import Learner, episodes, schema
from jcps.core import reps_dual
from jcps.core.features import FeatureSpec
from jcps.methods import creps


def nystroem_np(s: np.ndarray, n: int = 10, gamma: float = 10.0) -> np.ndarray:
    """Nyström features of 1-D normalised contexts, evenly spaced landmarks, K^{-1/2}
    by an eigendecomposition, without the constant (float64 NumPy)."""
    landmarks = np.linspace(0.0, 1.0, n)
    K = np.exp(-gamma * (landmarks[:, None] - landmarks[None, :]) ** 2)
    w, V = np.linalg.eigh(K)
    keep = w > 1e-12 * w.max()
    inv_sqrt = (V[:, keep] / np.sqrt(w[keep])) @ V[:, keep].T
    return np.exp(-gamma * (s[:, None] - landmarks[None, :]) ** 2) @ inv_sqrt


def _batch(static, n=200, seed=0):
    """A history of n samples on 1-D contexts whose reward's context dependence is no
    polynomial (a sine), and the C-REPS state to update."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 1, (n, 1))
    theta = rng.normal(size=(n, 2))
    r = -np.sum((theta - np.c_[np.sin(6 * s[:, 0]), np.cos(4 * s[:, 0])]) ** 2, 1)
    h = episodes.empty_history(n, 1, 2, jnp.float64)
    h = episodes.append(h, jnp.asarray(s), jnp.asarray(theta), jnp.asarray(r))
    bounds = ([0.0], [1.0], [-5.0] * 2, [5.0] * 2, [0.0] * 2)
    task = episodes.Task(*(jnp.asarray(v, jnp.float64) for v in bounds))
    batch = episodes.Batch(h, None, None, None, task)
    state = creps.init(static, schema.make_hyper(), task)
    return batch, state, s[:, 0], r


def test_the_weights_are_the_dual_optimum_on_the_value_features():
    eta_of = {vf: _check_update(vf) for vf in ("policy+nystroem", "policy")}
    # the sine's context dependence is no quadratic: the richer baseline explains more
    # of the rewards, so the same KL needs another temperature
    assert eta_of["policy+nystroem"] < 0.99 * eta_of["policy"]


def _check_update(value_features: str) -> float:
    static = schema.make_static(FeatureSpec("quadratic", 1), n_updates=1, update_every=200,
                                value_features=value_features)  # fmt: skip
    batch, state, s, r = _batch(static)
    phi = np.c_[np.ones_like(s), s, s**2]
    phi_v = phi if value_features == "policy" else np.c_[phi, nystroem_np(s)]
    mask = jnp.ones(len(s), bool)
    got = creps.value_features(static, jnp.asarray(s[:, None]), jnp.asarray(phi), mask, 1.0)
    np.testing.assert_allclose(np.asarray(got), phi_v, atol=1e-10)

    _, info = jax.jit(creps.update, static_argnums=0)(
        static, schema.make_hyper(), state, batch, None
    )
    # The oracle: L-BFGS-B on an orthonormal basis of φ_V's span (the dual depends on ν
    # only through Φ_V ν; on φ_V itself, whose Nyström columns are nearly collinear,
    # L-BFGS-B stops 2e-6 above the optimum after a minute).
    q, _ = np.linalg.qr(phi_v)
    eta, _, d_ref, g_ref = reference.solve_creps_dual(r, q * np.sqrt(len(r)), 1.0)
    assert float(info.eta) == pytest.approx(eta, rel=1e-6)
    assert float(info.kl) == pytest.approx(1.0, abs=1e-6)
    sol, _ = reps_dual.solve_dual(
        jnp.asarray(r), jnp.asarray(phi_v), jnp.ones(len(r), bool), 1.0, eta_floor="relative"
    )
    np.testing.assert_allclose(np.asarray(sol.d), d_ref, atol=1e-7)
    g, _ = reference.creps_dual(np.r_[float(sol.eta), np.asarray(sol.nu)], r, phi_v, 1.0)
    assert g <= g_ref + 1e-9
    # At the optimum the weighted value features match their sample mean (∂g/∂ν = 0):
    # the extra features' moments are matched too.
    np.testing.assert_allclose(np.asarray(sol.d) @ phi_v, phi_v.mean(0), atol=1e-7)
    return float(info.eta)


def test_nystroem_policy_features_are_not_doubled():
    spec = FeatureSpec("nystroem", 1, n_components=10, gamma=10.0)
    static = schema.make_static(spec, n_updates=1, update_every=200)
    phi = jnp.ones((5, 11))
    assert creps.value_features(static, jnp.zeros((5, 1)), phi, jnp.ones(5, bool), 1.0) is phi


def test_too_few_samples_for_epsilon_drop_the_extra_features():
    """13 value features' moments leave 50 samples room for a KL of about 1.6: at ε = 2
    the dual would not converge, so the extra columns are zero there, and the update
    is the one on the policy's features."""
    static = schema.make_static(FeatureSpec("quadratic", 1), n_updates=1, update_every=50)
    policy_only = schema.make_static(FeatureSpec("quadratic", 1), n_updates=1, update_every=50,
                                     value_features="policy")  # fmt: skip
    batch, state, s, _ = _batch(static, n=50)
    phi = jnp.asarray(np.c_[np.ones_like(s), s, s**2])
    mask = jnp.ones(50, bool)
    for epsilon, used in ((0.5, True), (2.0, False)):
        phi_v = np.asarray(
            creps.value_features(static, jnp.asarray(s[:, None]), phi, mask, epsilon)
        )
        assert phi_v.shape == (50, 13) and np.any(phi_v[:, 3:] != 0) == used
        # ε = 0.5 needs 13 · e^(0.5 + 0.5) ≈ 35 samples: 50 are enough, 15 are not
        few = mask.at[:35].set(False)
        phi_few = creps.value_features(static, jnp.asarray(s[:, None]), phi, few, epsilon)
        assert not np.any(np.asarray(phi_few)[:, 3:])
    hyper = schema.make_hyper(epsilon=2.0)
    _, info = creps.update(static, hyper, state, batch, None)
    _, ref = creps.update(policy_only, hyper, state, batch, None)
    assert float(info.dual_residual) < 1e-6 and float(info.kl) == pytest.approx(2.0, abs=1e-6)
    assert float(info.eta) == pytest.approx(float(ref.eta), rel=1e-9)


def test_a_wrong_value_names_the_choices():
    with pytest.raises(ValueError, match=r"value_features must be one of .*'policy'.*'polcy'"):
        schema.make_static(FeatureSpec("quadratic", 1), n_updates=1, update_every=10,
                           value_features="polcy")  # fmt: skip
    with pytest.raises(ValueError, match="value_features"):
        Learner(context_low=[0.0], context_high=[1.0], param_low=[-1.0], param_high=[1.0],
                initial_mean=[0.0], algorithm=dict(value_features="polcy"))  # fmt: skip
