"""PUBSVE against SciPy's SLSQP on the primal QP; invariants and degenerate data."""

import functools
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

from jcps.core import pubsve
from jcps.core.pubsve import sor_native

needs_compiler = pytest.mark.skipif(sor_native._compiler() is None, reason="no C++ compiler")

fit = jax.jit(pubsve.fit, static_argnames="max_sweeps")


def primal_reference(s, r, H, gamma):
    """min ½αᵀKα + (H/2)b² s.t. b + Kα ≥ r − min r, by SLSQP; returns V̂ as a function."""
    n = len(r)
    K = np.exp(-gamma * ((s[:, None, :] - s[None, :, :]) ** 2).sum(-1))
    rs = r - r.min()
    res = minimize(
        lambda x: 0.5 * x[:n] @ K @ x[:n] + 0.5 * H * x[n] ** 2,
        np.r_[np.zeros(n), rs.max()],
        jac=lambda x: np.r_[K @ x[:n], H * x[n]],
        constraints=[
            {
                "type": "ineq",
                "fun": lambda x: x[n] + K @ x[:n] - rs,
                "jac": lambda x: np.hstack([K, np.ones((n, 1))]),
            }
        ],
        method="SLSQP",
        options=dict(maxiter=2000, ftol=1e-13),
    )
    alpha, b = res.x[:n], res.x[n]
    # SLSQP may report a line-search stop at this ftol; what counts is feasibility.
    assert np.min(b + K @ alpha - rs) > -1e-9

    def predict(x):
        k = np.exp(-gamma * ((x[:, None, :] - s[None, :, :]) ** 2).sum(-1))
        return r.min() + b + k @ alpha

    return predict, b


@pytest.mark.parametrize("H", [1.0, 100.0, 1e4])
@pytest.mark.parametrize("M", [1, 2])
def test_matches_slsqp(H, M):
    rng = np.random.default_rng(M)
    n = 40
    s = rng.uniform(size=(n, M))
    r = -3 * ((s - 0.4) ** 2).sum(1) - 0.3 * rng.exponential(size=n)
    ref, _ = primal_reference(s, r, H, 5.0)
    model, info = fit(
        jnp.asarray(s), jnp.asarray(r), jnp.ones(n, bool), H, 5.0, tol=1e-11, max_sweeps=50000
    )
    test = rng.uniform(size=(100, M))
    # SOR stops at |Δλ| < 1e-11 · max r; SLSQP at ftol 1e-13: agreement to 1e-5.
    np.testing.assert_allclose(
        np.asarray(pubsve.predict(model, jnp.asarray(test))), ref(test), atol=1e-5
    )
    assert float(jnp.min(pubsve.predict(model, jnp.asarray(s)) - r)) >= -1e-8
    assert int(info.sweeps) < 50000


def test_offset_limits():
    rng = np.random.default_rng(0)
    s = rng.uniform(size=(30, 1))
    r = np.sin(5 * s[:, 0]) + rng.normal(0, 0.1, 30)
    b_of = {}
    for H in (1e-6, 1e6):
        model, _ = fit(
            jnp.asarray(s), jnp.asarray(r), jnp.ones(30, bool), H, 5.0, tol=1e-12, max_sweeps=50000
        )
        b_of[H] = float(jnp.sum(model.lam) / H)
    span = r.max() - r.min()
    assert b_of[1e-6] == pytest.approx(span, rel=1e-3)  # b → max r (shifted) as H → 0
    assert b_of[1e6] < 1e-3 * span  # b → 0 as H → ∞


@pytest.mark.parametrize("case", ["equal", "single", "duplicates", "huge", "tiny"])
def test_degenerate_data_is_finite_and_an_upper_bound(case):
    rng = np.random.default_rng(1)
    s = rng.uniform(size=(25, 1))
    r = rng.normal(size=25)
    mask = np.ones(25, bool)
    if case == "equal":
        r = np.full(25, 3.0)
    elif case == "single":
        mask = np.arange(25) == 4
    elif case == "duplicates":
        s[:] = 0.5
    elif case == "huge":
        r = r * 1e6
    elif case == "tiny":
        r = r * 1e-6
    model, _ = fit(jnp.asarray(s), jnp.asarray(r), jnp.asarray(mask), 100.0, 5.0)
    v = np.asarray(pubsve.predict(model, jnp.asarray(s)))
    assert np.all(np.isfinite(v))
    scale = np.abs(r[mask]).max() + 1e-300
    assert np.all(v[mask] >= r[mask] - 1e-4 * scale)


def test_incremental_keeps_support_vectors_in_a_fixed_buffer():
    rng = np.random.default_rng(2)
    model = pubsve.empty(8, 1, H=100.0, gamma=5.0)
    for it in range(4):
        s = jnp.asarray(rng.uniform(size=(20, 1)))
        r = jnp.asarray(-((np.asarray(s)[:, 0] - 0.5) ** 2) + 0.1 * it)
        model, info = pubsve.incremental_fit(model, s, r, jnp.ones(20, bool), 100.0, 5.0)
        assert model.s.shape == (8, 1)
        assert int(info.overflow) == max(int(info.n_sv) - 8, 0)
        # The carried support vectors are bounded by the new fit.
        v = pubsve.predict(model, model.s)
        assert bool(jnp.all(jnp.where(model.mask, v >= model.r - 1e-4, True)))
    assert int(jnp.sum(model.mask)) > 0


def test_kernel_width_rule():
    s = jnp.array([[0.0], [1.0], [0.5]])
    # Pairwise distances 1, 0.5, 0.5: mean 2/3, γ = 10 · 2/3.
    assert float(pubsve.kernel_width(s, jnp.ones(3, bool))) == pytest.approx(20 / 3)


@pytest.mark.slow  # interpreted Pallas to tol 1e-10 (up to 20,000 sweeps) on two cores
def test_pallas_kernel_matches_slsqp_and_the_xla_loop():
    """The one-kernel SOR (Pallas, interpreted on the CPU) against the same oracle,
    and against the XLA loop: vmapped, masked rows, a warm start, n not a power of 2."""
    rng = np.random.default_rng(7)
    n, B = 37, 3
    s = rng.uniform(size=(B, n, 2))
    r = -3 * ((s - 0.4) ** 2).sum(-1) - 0.3 * rng.exponential(size=(B, n))
    mask = rng.uniform(size=(B, n)) < 0.8
    mask[0] = True
    lam0 = np.where(rng.uniform(size=(B, n)) < 0.3, rng.uniform(0, 0.1, (B, n)), 0.0)

    def solve(impl):
        return jax.jit(
            jax.vmap(
                lambda s, r, m, l0: pubsve.fit(
                    s, r, m, 100.0, 5.0, tol=1e-10, max_sweeps=20000, lam0=l0, impl=impl
                )
            )
        )(*map(jnp.asarray, (s, r, mask, lam0)))

    (m_x, i_x), (m_p, i_p) = solve("xla"), solve("pallas")
    np.testing.assert_allclose(np.asarray(m_p.lam), np.asarray(m_x.lam), rtol=0, atol=1e-9)
    assert np.all(np.asarray(m_p.lam)[~mask] == 0.0)
    assert np.all(np.abs(np.asarray(i_p.sweeps) - np.asarray(i_x.sweeps)) <= 1)
    ref, _ = primal_reference(s[0], r[0], 100.0, 5.0)
    test = jnp.asarray(rng.uniform(size=(50, 2)))
    got = pubsve.predict(jax.tree.map(lambda x: x[0], m_p), test)
    np.testing.assert_allclose(np.asarray(got), ref(np.asarray(test)), atol=1e-5)


def test_pallas_kernel_stops_at_the_sweep_budget():
    rng = np.random.default_rng(3)
    s = jnp.asarray(rng.uniform(size=(20, 1)))
    r = jnp.asarray(rng.normal(size=20))

    def solve(impl, active_sweeps):
        return pubsve.fit(
            s,
            r,
            jnp.ones(20, bool),
            1.0,
            50.0,
            tol=0.0,
            max_sweeps=3,
            impl=impl,
            active_sweeps=active_sweeps,
        )

    # Plain SOR: the same arithmetic in the same order.
    (_, info), (_, ref_info) = solve("pallas", 0), solve("xla", 0)
    assert int(info.sweeps) == 3
    np.testing.assert_allclose(float(info.max_change), float(ref_info.max_change), rtol=1e-9)
    # With active-set sweeps the loop works on a gathered block of Q and the kernel on
    # all of Qλ: the same iterates, rounded differently (max_change is ~2e-11 here).
    (m, info), (ref_m, ref_info) = solve("pallas", 50), solve("xla", 50)
    assert int(info.sweeps) == int(ref_info.sweeps) == 3
    np.testing.assert_allclose(np.asarray(m.lam), np.asarray(ref_m.lam), rtol=0, atol=1e-9)
    assert abs(float(info.max_change) - float(ref_info.max_change)) < 1e-12


def test_unknown_impl_is_refused():
    with pytest.raises(ValueError, match="impl"):
        pubsve.fit(jnp.zeros((3, 1)), jnp.zeros(3), jnp.ones(3, bool), 1.0, 1.0, impl="cuda")


def test_impl_is_explicit_and_auto_follows_the_backend(monkeypatch):
    """impl="pallas" runs the kernel, "xla" the loop; "auto" picks by the backend only
    (no environment variable changes the numerics behind a run's back)."""
    import jcps.core.pubsve.sor_pallas

    calls = []
    real = jcps.core.pubsve.sor_pallas.sor
    monkeypatch.setattr(
        jcps.core.pubsve.sor_pallas, "sor", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    s, r = jnp.linspace(0, 1, 6)[:, None], jnp.arange(6.0)
    pubsve.fit(s, r, jnp.ones(6, bool), 1.0, 1.0, max_sweeps=5, impl="pallas")
    assert calls == [1]
    pubsve.fit(s, r, jnp.ones(6, bool), 1.0, 1.0, max_sweeps=5, impl="xla")
    assert calls == [1]
    monkeypatch.setenv("JCPS_PUBSVE_IMPL", "pallas")  # ignored: "auto" is the backend's
    pubsve.fit(s, r, jnp.ones(6, bool), 1.0, 1.0, max_sweeps=5)
    assert len(calls) == (2 if pubsve.default_impl(jax.default_backend()) == "pallas" else 1)
    assert pubsve.default_impl("gpu") == "pallas" and pubsve.default_impl("cpu") == "xla"


@pytest.mark.parametrize("active_size", [32, 2])
def test_active_sweeps_converge_to_the_qp_solution(active_size):
    """Active-set sweeps change the path, not the fixed point: run to tolerance they
    give SLSQP's V̂, also where fewer support vectors fit the active list than exist
    (those then move in the full sweeps only)."""
    rng = np.random.default_rng(11)
    n = 60
    s = rng.uniform(size=(n, 2))
    r = -3 * ((s - 0.4) ** 2).sum(1) - 0.3 * rng.exponential(size=n)
    ref, _ = primal_reference(s, r, 100.0, 5.0)
    model, info = pubsve.fit(
        jnp.asarray(s),
        jnp.asarray(r),
        jnp.ones(n, bool),
        100.0,
        5.0,
        tol=1e-11,
        max_sweeps=50000,
        active_sweeps=50,
        active_size=active_size,
    )
    assert int(info.n_sv) > 2  # the small list does leave support vectors out
    test = rng.uniform(size=(100, 2))
    np.testing.assert_allclose(
        np.asarray(pubsve.predict(model, jnp.asarray(test))), ref(test), atol=1e-5
    )


def test_active_sweeps_get_closer_for_the_same_full_sweeps():
    """The point of version 2: at a budget of 5 full sweeps on an ill-conditioned
    float32 problem (264 samples in 1-D, γ as the paper's rule gives), active sweeps
    leave V̂ closer to the converged fit than plain SOR does."""
    rng = np.random.default_rng(5)
    n = 264
    s = rng.uniform(size=(n, 1))
    r = -np.abs(np.sin(6 * s[:, 0])) - 0.5 * rng.exponential(size=n)
    gamma = float(pubsve.kernel_width(jnp.asarray(s), jnp.ones(n, bool)))
    args = (jnp.asarray(s), jnp.asarray(r), jnp.ones(n, bool), 100.0, gamma)
    with jax.enable_x64(True):
        exact, _ = pubsve.fit(*args, tol=1e-12, max_sweeps=100000)
        v_exact = np.asarray(pubsve.predict(exact, args[0]))
    span = r.max() - r.min()
    f32 = [
        jnp.asarray(a, jnp.float32) if isinstance(a, jax.Array) and a.dtype != bool else a
        for a in args
    ]

    def error(active_sweeps):
        m, _ = pubsve.fit(*f32, tol=1e-4, max_sweeps=5, active_sweeps=active_sweeps)
        return np.max(np.abs(np.asarray(pubsve.predict(m, f32[0])) - v_exact)) / span

    assert error(50) < 0.5 * error(0)


@pytest.mark.parametrize(
    "kw", [dict(active_sweeps=-1), dict(active_size=0), dict(max_sweeps=0), dict(active_sweeps=1.5)]
)
def test_bad_budgets_are_refused_by_name(kw):
    name = next(iter(kw))
    with pytest.raises(ValueError, match=name):
        pubsve.fit(jnp.zeros((3, 1)), jnp.zeros(3), jnp.ones(3, bool), 1.0, 1.0, **kw)


@pytest.mark.parametrize("impl", ["xla", pytest.param("native", marks=needs_compiler), "pallas"])
def test_budgeted_solve_matches_the_numpy_sweeps(impl):
    """A budget that stops far from convergence (5 full sweeps, 50 active sweeps each),
    float64: the same iterates as the one-coordinate-at-a-time NumPy oracle."""
    from tests.oracles import sor_pubsve

    rng = np.random.default_rng(2)
    n = 80
    s = rng.uniform(size=(n, 1))
    r = -np.abs(np.sin(6 * s[:, 0])) - 0.5 * rng.exponential(size=n)
    lam0 = np.where(rng.uniform(size=n) < 0.2, rng.uniform(0, 0.5, n), 0.0)
    lam_ref, _, sweeps_ref = sor_pubsve(
        s, r, 100.0, 3.0, tol=1e-4, max_sweeps=5, lam0=lam0, active_sweeps=50, active_size=4
    )
    # pubsve.fit's "xla" is the native kernel here: the loops themselves through _fit
    fit = pubsve.fit if impl == "pallas" else partial(pubsve._fit, impl=impl)
    if impl == "native":
        assert sor_native._load() is None
    with jax.enable_x64(True):
        model, info = fit(
            jnp.asarray(s),
            jnp.asarray(r),
            jnp.ones(n, bool),
            100.0,
            3.0,
            tol=1e-4,
            max_sweeps=5,
            lam0=jnp.asarray(lam0),
            active_sweeps=50,
            active_size=4,
            **({"impl": impl} if impl == "pallas" else {}),
        )
    assert int(info.sweeps) == sweeps_ref
    np.testing.assert_allclose(np.asarray(model.lam), lam_ref, rtol=0, atol=1e-9)


@needs_compiler
def test_the_native_kernel_builds_and_runs_here():
    """This machine kind (CI's) has a C++ compiler: "xla" runs as the native kernel."""
    assert sor_native._load() is None
    assert pubsve._resolve("xla") == "native" and pubsve._resolve("auto") == "native"


@needs_compiler
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("budget", [(5, 50, 32), (5, 50, 3), (40, 0, 1), (3, 1, 8)])
def test_native_kernel_gives_the_xla_loops_lambda_bit_for_bit(dtype, budget):
    """vmapped problems with masked rows, warm starts and support vectors beyond the
    active block: λ, sweep counts and the last change are identical, and the
    incremental fit's compacted buffer too."""
    max_sweeps, active_sweeps, active_size = budget
    assert sor_native._load() is None
    rng = np.random.default_rng(max_sweeps + active_size)
    B, n = 7, 48
    with jax.enable_x64(dtype == "float64"):
        s = jnp.asarray(rng.uniform(size=(B, n, 2)), dtype)
        r = jnp.asarray(
            -np.abs(np.sin(5 * s[..., 0] + s[..., 1])) - rng.exponential(size=(B, n)), dtype
        )
        mask = jnp.asarray(rng.uniform(size=(B, n)) < 0.85)
        lam0 = jnp.asarray(
            np.where(rng.uniform(size=(B, n)) < 0.3, rng.uniform(0, 0.3, (B, n)), 0.0), dtype
        )
        out = {}
        solver = (100.0, 4.0, 1.3, 1e-5, max_sweeps)  # H, γ, ω, tol, full sweeps
        for impl in ("xla", "native"):
            kw = dict(impl=impl, active_sweeps=active_sweeps, active_size=active_size)
            fit = jax.vmap(lambda s, r, m, l, kw=kw: pubsve._fit(s, r, m, *solver, l, **kw))
            model, info = jax.jit(fit)(s, r, mask, lam0)
            # the kernel is what runs (the XLA loop on both sides would pass trivially)
            ffi = "jcps_sor_full_sweep" in jax.jit(fit).lower(s, r, mask, lam0).as_text()
            assert ffi == (impl == "native")
            previous = pubsve.PubsveModel(
                s[:, :16], r[:, :16], lam0[:, :16], mask[:, :16], *[jnp.zeros(B, dtype)] * 3
            )
            inc, _ = jax.vmap(
                lambda p, s, r, m, kw=kw: pubsve._incremental_fit(p, s, r, m, *solver, **kw)
            )(previous, s[:, 16:], r[:, 16:], mask[:, 16:])
            out[impl] = [model.lam, info.sweeps, info.max_change, inc.lam, inc.s]
        assert model.lam.dtype == dtype and int(jnp.max(info.sweeps)) > 1
        for a, b in zip(out["xla"], out["native"], strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_native_kernel_off_by_choice_or_failure(monkeypatch, tmp_path):
    """JCPS_NATIVE=0 keeps the XLA loop quietly; a failed build warns and keeps it."""
    monkeypatch.setattr(sor_native, "_load", functools.cache(sor_native._load.__wrapped__))
    monkeypatch.setenv("JCPS_NATIVE", "0")
    assert pubsve._resolve("xla") == "xla"
    sor_native._load.cache_clear()
    monkeypatch.delenv("JCPS_NATIVE")
    monkeypatch.setenv("JCPS_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CXX", "no-such-compiler-here")
    monkeypatch.setattr(
        sor_native, "_warn_once", functools.cache(sor_native._warn_once.__wrapped__)
    )
    with pytest.warns(RuntimeWarning, match="no-such-compiler-here.*XLA loop runs instead"):
        assert pubsve._resolve("xla") == "xla"
    assert not list(tmp_path.iterdir())


@pytest.mark.slow  # a C++ build in a fresh cache (test_adversarial_native builds one too)
@needs_compiler
def test_native_kernel_is_built_and_checked_on_first_use_inside_a_trace(monkeypatch, tmp_path):
    """A fresh cache, first needed while a jit traces (the usual case): built, checked
    (outside the trace) and on."""
    monkeypatch.setattr(sor_native, "_load", functools.cache(sor_native._load.__wrapped__))
    monkeypatch.setenv("JCPS_CACHE_DIR", str(tmp_path))
    seen = []
    jax.jit(lambda x: seen.append(pubsve._resolve("xla")) or x + 1)(1.0)
    assert seen == ["native"]
    (build,) = tmp_path.iterdir()
    names = sorted(p.name for p in build.iterdir())
    assert len(names) == 2 and names[1] == "libjcps_sor.so"
    assert names[0].startswith(f"libjcps_sor.checked-{jax.__version__}-")


@needs_compiler
def test_native_kernel_refuses_mismatched_operands_by_name():
    Q = jnp.eye(4)[None]
    v = jnp.ones((1, 4))
    with pytest.raises(
        Exception, match=r"sor_full_sweep: rs must hold batch x n elements \(batch 3 from omega"
    ):
        jax.block_until_ready(sor_native.full_sweep(Q, v, v, v > 0, v, v, jnp.ones(3)))
    with pytest.raises(Exception, match="sor_active_sweeps: Q must hold batch x n x n"):
        jax.block_until_ready(sor_native.active_sweeps(Q[:, :2], v, v, v, v, 1.0, 1e-6, 3, 2))
    with pytest.raises(TypeError, match="float32 or float64"):
        h = v.astype(jnp.float16)
        sor_native.full_sweep(Q.astype(jnp.float16), h, h, h > 0, h, h, 1.0)


@needs_compiler
def test_native_kernel_takes_large_active_blocks_and_leaves_other_dtypes_to_xla():
    """An active block beyond the old 1024 cap, and float16 (the XLA loop's), run."""
    n = 1100
    s = jnp.linspace(0, 1, n, dtype=jnp.float32)[:, None]
    r = jnp.sin(3 * s[:, 0])
    lam0 = jnp.full(n, 1e-3, jnp.float32)
    args = (s, r, jnp.ones(n, bool), 100.0, 1.0, 1.0, 1e-4, 1, lam0)
    kw = dict(active_sweeps=1, active_size=1100)
    a, _ = pubsve._fit(*args, impl="xla", **kw)
    b, _ = pubsve._fit(*args, impl="native", **kw)
    np.testing.assert_array_equal(np.asarray(a.lam), np.asarray(b.lam))
    half = [x.astype(jnp.float16) if getattr(x, "dtype", None) == jnp.float32 else x for x in args]
    model, _ = pubsve._fit(*half, impl="native", active_sweeps=2, active_size=8)
    assert model.lam.dtype == jnp.float16


@needs_compiler
def test_the_native_check_compares_with_the_xla_loop_and_sees_one_ulp(monkeypatch):
    """The check (run once a build) solves its problems with ``sor_xla`` alone and with
    the kernel's sweeps: equal here, and a sweep off by one ulp is caught."""
    from jcps.core.pubsve import sor_xla

    assert sor_native._load() is None
    assert sor_native._check() is None
    good = sor_native.SWEEPS

    def full(*args):
        lam, qlam, change = good.full(*args)
        return lam * (1 + jnp.finfo(lam.dtype).eps), qlam, change

    monkeypatch.setattr(sor_native, "SWEEPS", sor_xla.Sweeps(full, good.active))
    assert sor_native._check() == "its λ differ from the XLA loop's (float32)"


@needs_compiler
def test_python_m_pubsve_builds_checks_and_says_so(capsys):
    from jcps.core.pubsve.__main__ import main

    assert main() == 0
    assert capsys.readouterr().out == "native SOR kernel: on\n"
