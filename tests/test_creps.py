"""C-REPS dual against SciPy's L-BFGS-B (tests/oracles.py), and its invariants."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as reference
import pytest

from jcps.core import reps_dual as creps

problem = reference.creps_problem
solve = jax.jit(creps.solve_dual, static_argnames="n_iter")


@pytest.fixture(scope="module")
def dual_oracle():
    """L-BFGS-B at ftol 1e-15 on the cases below, stored (tests/oracle_data, recomputed
    and compared by tests/test_oracles.py)."""
    return reference.stored_oracle("creps_dual_cases")


@pytest.mark.parametrize(("scale", "n", "F", "epsilon"), reference.CREPS_DUAL_CASES)
def test_dual_matches_lbfgsb(scale, n, F, epsilon, dual_oracle):
    R, phi = problem(n * F, n, F, scale)
    inputs, outputs = dual_oracle
    key = reference.case_key(scale, n, F, epsilon)
    # The stored oracle is of these very inputs.
    np.testing.assert_array_equal(inputs[f"{key}/R"], R)
    np.testing.assert_array_equal(inputs[f"{key}/phi"], phi)
    assert float(inputs[f"{key}/epsilon"]) == epsilon
    eta_ref, d_ref, g_ref = (outputs[f"{key}/{k}"] for k in ("eta", "d", "g"))
    sol, info = solve(jnp.asarray(R), jnp.asarray(phi), jnp.ones(n, bool), epsilon)
    # jcps works in standardised units, where it converges to ~1e-12; L-BFGS-B in
    # raw units stops earlier at extreme scales, so jcps may only be *lower*.
    tol = 1e-9 * (abs(g_ref) + scale)
    assert float(info.dual_value) <= g_ref + tol
    assert float(info.residual) < 1e-8
    d = np.asarray(sol.d)
    # Weights agree to what the reference's own accuracy allows (tight at scale 1).
    assert np.abs(d - d_ref).max() < (1e-6 if scale == 1.0 else 1e-3)
    assert float(sol.eta) == pytest.approx(eta_ref, rel=1e-4 if scale == 1.0 else 1e-2)


@pytest.mark.parametrize("epsilon", [0.05, 0.5, 2.0])
def test_weights_invariants(epsilon):
    R, phi = problem(1, 200, 3, 1.0)
    sol, info = solve(jnp.asarray(R), jnp.asarray(phi), jnp.ones(200, bool), epsilon)
    d = np.asarray(sol.d)
    assert np.all(d >= 0)
    assert d.sum() == pytest.approx(1.0, abs=1e-12)
    assert float(sol.eta) >= 1e-8
    assert not bool(info.eta_at_bound)
    assert float(info.kl) == pytest.approx(epsilon, abs=1e-8)


def test_eta_at_bound_when_epsilon_exceeds_log_n():
    # The sample KL can never exceed log n: with ε above it, η sits on its bound.
    R, phi = problem(2, 50, 1, 1.0)
    sol, info = solve(jnp.asarray(R), jnp.asarray(phi), jnp.ones(50, bool), 10.0)
    assert bool(info.eta_at_bound)
    assert float(info.kl) <= np.log(50) + 1e-9
    assert np.asarray(sol.d).max() == pytest.approx(1.0, abs=1e-6)


def test_mask_equals_dropping_samples():
    R, phi = problem(3, 120, 3, 1.0)
    mask = np.arange(120) < 80
    R_bad = np.where(mask, R, 1e6)  # masked rewards must not matter
    full, _ = solve(jnp.asarray(R_bad), jnp.asarray(phi), jnp.asarray(mask), 0.5)
    sub, _ = solve(jnp.asarray(R[:80]), jnp.asarray(phi[:80]), jnp.ones(80, bool), 0.5)
    np.testing.assert_allclose(np.asarray(full.d)[:80], np.asarray(sub.d), atol=1e-10)
    assert np.all(np.asarray(full.d)[80:] == 0)


def test_degenerate_rewards_give_uniform_weights():
    phi = np.ones((30, 1))
    for R in (np.full(30, 7.0), np.full(30, -1e6), np.zeros(30)):
        sol, info = solve(jnp.asarray(R), jnp.asarray(phi), jnp.ones(30, bool), 0.5)
        np.testing.assert_allclose(np.asarray(sol.d), 1 / 30, atol=1e-12)
        assert np.isfinite(float(sol.eta)) and np.isfinite(float(info.residual))


def test_single_sample():
    sol, info = solve(jnp.array([3.0]), jnp.ones((1, 3)), jnp.ones(1, bool), 0.5)
    assert float(sol.d[0]) == 1.0 and np.isfinite(float(info.dual_value))


def test_float32_stays_accurate_on_converged_policies():
    # Rewards almost explained by the context (a converged policy): the case where a
    # naive float32 solver loses the exploration signal in rounding.
    rng = np.random.default_rng(4)
    u = rng.uniform(size=200)
    phi = np.stack([np.ones(200), u, u**2], 1)
    R = -9.0 + 0.1 * u + 0.05 * u**2 - 1e-4 * rng.exponential(size=200)
    sol, info = solve(
        jnp.asarray(R, jnp.float32), jnp.asarray(phi, jnp.float32), jnp.ones(200, bool), 0.5
    )
    _, _, d_ref, _ = reference.solve_creps_dual(R, phi, 0.5)
    assert float(info.kl) == pytest.approx(0.5, abs=2e-3)
    assert np.abs(np.asarray(sol.d, float) - d_ref).max() < 2e-3


def test_updates_where_the_weights_collapse_reach_the_optimum():
    """Twelve catapult updates (ε = 2, 11 Nyström features, 200 samples, float32) on
    which the undamped Newton solver stalled after one step with the sample KL at
    3.0–5.0 (tests/data/creps_dual_stalls.npz, found by scanning 200 random policies):
    the damped solver must reach L-BFGS-B's dual value and the KL bound."""
    from pathlib import Path

    data = np.load(Path(__file__).parent / "data" / "creps_dual_stalls.npz")
    inputs, outputs = reference.stored_oracle("creps_dual_stalls")  # L-BFGS-B, stored
    np.testing.assert_array_equal(inputs["R"], data["R"])
    np.testing.assert_array_equal(inputs["phi"], data["phi"])
    for R, phi, g_ref in zip(data["R"], data["phi"], outputs["g"], strict=True):
        _, info = solve(jnp.asarray(R), jnp.asarray(phi), jnp.ones(len(R), bool), 2.0)
        assert abs(float(info.kl) - 2.0) < 0.05, float(info.kl)
        assert float(info.dual_value) - g_ref < 1e-3 * (1.0 + abs(g_ref))


@pytest.mark.parametrize("F", [1, 11])
def test_float32_kl_meets_epsilon_at_the_99th_percentile(F):
    """Issue 21's target, |KL − ε| ≤ 0.02 at the 99th percentile in float32, on 300
    random fits with all-equal contexts (F = 1: only the constant feature) and with a
    constant plus 10 random features, rewards scaled 1e-2 … 1e2. Before the features
    were centred, the constant direction was a null direction of the Newton system and
    the 99th percentile was 0.08–0.16 (benchmarks.numerics)."""
    rng = np.random.default_rng(F)
    B, n = 300, 200
    R = rng.normal(size=(B, n)) * 10.0 ** rng.uniform(-2, 2, (B, 1))
    phi = np.concatenate([np.ones((B, n, 1)), rng.normal(size=(B, n, F - 1))], 2)
    eps = rng.choice([0.5, 1.0, 2.0], size=B)
    batched = jax.jit(jax.vmap(lambda R, p, e: creps.solve_dual(R, p, jnp.ones(n, bool), e)))
    _, info = batched(*(jnp.asarray(x, jnp.float32) for x in (R, phi, eps)))
    free = ~np.asarray(info.eta_at_bound)
    miss = np.abs(np.asarray(info.kl) - eps)[free]
    assert free.sum() > 250
    assert np.quantile(miss, 0.99) <= 0.02, np.quantile(miss, 0.99)


def test_stops_once_converged_and_each_run_on_its_own():
    """Solver version 4 stops at the Newton decrement's rounding level: a well-posed
    problem takes a few iterations of the budget, reaches the float64 optimum up to the
    dual's rounding, and a run's iteration count is the same alone as inside a vmapped
    batch with harder problems (the batched while_loop freezes finished runs)."""
    problems = [problem(seed, 200, 3, 1.0) for seed in range(4)]
    R = np.stack([p[0] for p in problems])
    R[1] = R[1] ** 3  # skewed rewards: more iterations
    phi = np.stack([p[1] for p in problems])
    eps = np.array([0.5, 2.0, 1.0, 0.1])
    alone = [
        solve(jnp.asarray(r), jnp.asarray(p), jnp.ones(200, bool), e)
        for r, p, e in zip(R, phi, eps, strict=True)
    ]
    batched = jax.jit(jax.vmap(lambda r, p, e: creps.solve_dual(r, p, jnp.ones(200, bool), e)))
    sol_b, info_b = batched(jnp.asarray(R), jnp.asarray(phi), jnp.asarray(eps))
    iters = [int(info.n_iter) for _, info in alone]
    assert max(iters) < 20 and len(set(iters)) > 1, iters
    for i, (sol, info) in enumerate(alone):
        # The same iterations alone and batched: the finished lanes were frozen.
        assert int(info_b.n_iter[i]) == int(info.n_iter)
        # Converged, alone and batched, to the dual's rounding: a step is taken only
        # where the trials' dual values allow it (within 8 eps (1 + |g|) near the
        # optimum), so rounding can stop the solver one step short. Measured: all eight
        # residuals below 3e-15 with jax 0.10.1; with 0.10.2 problem 3 alone does not
        # move in its third iteration and ends at its second's residual, 6.9e-9 (KL
        # 9e-10 from ε, weights 2e-8 from the batched run's, which reached 3e-16).
        for inf in (info, jax.tree.map(lambda x, i=i: x[i], info_b)):
            assert float(inf.residual) < 1e-7
            assert float(inf.kl) == pytest.approx(eps[i], abs=1e-8)
        np.testing.assert_allclose(np.asarray(sol_b.d[i]), np.asarray(sol.d), rtol=1e-6, atol=1e-12)


def test_float32_stops_at_rounding_level():
    # The stopping rule is relative to the dtype: float32 stops with a KL as close to
    # ε as float32 allows (|KL - ε| ~ 1e-6), within the budget.
    R, phi = problem(7, 200, 3, 1.0)
    _, info = solve(
        jnp.asarray(R, jnp.float32), jnp.asarray(phi, jnp.float32), jnp.ones(200, bool), 1.0
    )
    assert int(info.n_iter) < 20
    assert abs(float(info.kl) - 1.0) < 1e-4


@pytest.mark.parametrize(("n", "F", "rank"), [(200, 11, 11), (200, 11, 6), (50, 3, 3), (7, 7, 5)])
def test_householder_svd_matches_numpy(n, F, rank):
    """The accelerators' route to the thin SVD (creps.thin_svd) against NumPy's LAPACK
    SVD, float64, full-rank and rank-deficient, with zero rows (masked samples)."""
    rng = np.random.default_rng(n + F + rank)
    A = rng.normal(size=(n, rank)) @ rng.normal(size=(rank, F)) * np.logspace(0, 3, F)
    A[: n // 4] = 0.0
    U, S, Vt = (np.asarray(x) for x in jax.jit(creps.householder_svd)(jnp.asarray(A)))
    S_ref = np.linalg.svd(A, compute_uv=False)
    assert np.abs(S - S_ref).max() <= 1e-13 * S_ref[0]
    assert np.abs(U.T @ U - np.eye(F)).max() < 1e-13
    assert np.abs((U * S) @ Vt - A).max() < 1e-13 * np.abs(A).max()
    # The same span: the projectors on the directions above the rank cut-off agree.
    keep = S_ref > 1e-10 * S_ref[0]
    U_ref = np.linalg.svd(A, full_matrices=False)[0][:, keep]
    assert np.abs(U[:, keep] @ U[:, keep].T - U_ref @ U_ref.T).max() < 1e-12


def test_accelerator_route_solves_the_same_dual(monkeypatch):
    """Through the Householder route (the GPU's), the twelve float32 stalls of
    tests/data/creps_dual_stalls.npz reach the float64 solution as the LAPACK route
    (the CPU's) does: the KL bound to 1e-4 and the weights to 5e-4 (the LAPACK route's
    largest deviation is 7.5e-5, the Householder route's 3.6e-4: both float32 rounding
    on these nearly collinear features, whose weights collapse)."""
    from pathlib import Path

    data = np.load(Path(__file__).parent / "data" / "creps_dual_stalls.npz")
    mask = jnp.ones(data["R"].shape[1], bool)

    def batch(dtype):
        # A fresh trace of solve_dual (its jitted form keeps the trace of the route it
        # first saw), so that it calls the thin_svd of the moment.
        solve = creps.solve_dual.__wrapped__
        solve_all = jax.jit(jax.vmap(lambda R, p: solve(R, p, mask, 2.0)))
        return solve_all(data["R"].astype(dtype), data["phi"].astype(dtype))

    d_ref = np.asarray(batch(np.float64)[0].d)
    routes = {"lapack": batch(np.float32)}
    monkeypatch.setattr(creps, "thin_svd", creps.householder_svd)
    routes["householder"] = batch(np.float32)
    # The patch took effect: the two routes round differently.
    assert not np.array_equal(np.asarray(routes["householder"][0].d), routes["lapack"][0].d)
    for name, (sol, info) in routes.items():
        assert np.abs(np.asarray(info.kl) - 2.0).max() < 1e-4, name
        assert np.abs(np.asarray(sol.d) - d_ref).max() < 5e-4, name


def test_thin_svd_lowers_to_each_platforms_route():
    """Lowered for CUDA (possible on a CPU-only jaxlib), the basis is the Householder
    route: cuSOLVER's SVD of the small 11 × 11 factor only, never a 200 × 200 U, and
    every product at full precision (TF32 would break the basis); for the CPU, LAPACK's
    SVD of the tall matrix."""
    lowered = jax.jit(jax.vmap(creps.thin_svd)).trace(jnp.zeros((12, 200, 11), jnp.float32))
    gpu = lowered.lower(lowering_platforms=("cuda",)).as_text()
    cpu = lowered.lower(lowering_platforms=("cpu",)).as_text()
    svd_calls = [line for line in gpu.splitlines() if "gesvdj" in line]
    assert svd_calls and all("tensor<12x11x11xf32>" in line for line in svd_calls)
    assert "200x200" not in gpu and "gesdd" not in gpu
    dots = [line for line in gpu.splitlines() if "dot_general" in line]
    assert dots and all("precision = [HIGHEST, HIGHEST]" in line for line in dots)
    assert "lapack_sgesdd" in cpu and "gesvdj" not in cpu
