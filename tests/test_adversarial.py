"""Nothing silent: bad input raises a ValueError naming the value before any compute,
accepted input gives finite answers, and an interrupted update leaves the learner as
it was (issue 21)."""

import json
import os
import zipfile
from fractions import Fraction
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcps import Learner, envs
from jcps.core import kernels, pubsve, svr
from jcps.core import reps_dual as creps
from jcps.core.features import FeatureSpec
from jcps.engine import schema
from jcps.experiment import config, results

CATAPULT = envs.make("catapult")
REWARDS = jax.jit(jax.vmap(CATAPULT.reward_fn))


def learner(method="creps", selection="uniform", **kwargs):
    args = dict(
        method=method,
        context_selection=selection,
        features="nystroem",
        feature_options=dict(n_components=5, gamma=10.0),
        update_every=20,
        max_episodes=60,
        seed=0,
        hyper=dict(sigma0=2.0),
        algorithm=dict(n_samples_per_update=40, svr_max_samples=100, svr_iters=10),
    )
    c = CATAPULT
    return Learner(
        c.context_low, c.context_high, c.action_low, c.action_high, c.initial_mean,
        **(args | kwargs),
    )  # fmt: skip


def rewards(asked):
    return np.asarray(REWARDS(np.array([a[0] for a in asked]), np.array([a[1] for a in asked])))


def snapshot(L):
    leaves = jax.tree.leaves(L._state) + jax.tree.leaves(L._selection)
    return [np.asarray(x).copy() for x in leaves] + [
        L._i, L._asked, L._told, L._r.copy(), L._u.copy()
    ]  # fmt: skip


def same(a, b):
    def eq(x, y):
        x, y = np.asarray(x), np.asarray(y)
        return x.shape == y.shape and bool(np.all((x == y) | ((x != x) & (y != y))))

    return all(eq(x, y) for x, y in zip(a, b, strict=True))


# --- 1. tell() is a transaction --------------------------------------------------------


@pytest.mark.parametrize("error", [KeyboardInterrupt, MemoryError, RuntimeError])
@pytest.mark.parametrize("selection", ["uniform", "active"])
def test_an_interrupted_update_leaves_the_learner_as_it_was(error, selection, tmp_path):
    L, ref = learner(selection=selection), learner(selection=selection)
    for _ in range(19):
        for x in (L, ref):
            s, theta = x.ask()
            x.tell(float(rewards([(s, theta)])[0]))
    s, theta = L.ask()
    ref.ask()
    r = float(rewards([(s, theta)])[0])
    before = snapshot(L)
    learn = L._learn

    def broken(*args):
        raise error("during the update")

    L._learn = broken
    with pytest.raises(error):
        L.tell(r)
    assert same(snapshot(L), before)
    L._learn = learn
    L.save(tmp_path / "l.npz")  # saving and loading still work after the failure
    loaded = Learner.load(tmp_path / "l.npz")
    m, m_loaded, m_ref = L.tell(r), loaded.tell(r), ref.tell(r)
    assert m is not None and m == m_ref == m_loaded
    assert same(snapshot(L), snapshot(ref)) and same(snapshot(loaded), snapshot(ref))


# --- 2. finite inputs give finite answers ----------------------------------------------


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_creps_dual_is_finite_for_degenerate_rewards(dtype):
    """1,000 problems: equal rewards, one or two samples, scales 1e-12 … 1e20, an
    outlier of 1e20, spreads below η_min (the start point was log of a negative)."""
    rng = np.random.default_rng(0)
    n, F, B = 50, 3, 1000
    kind = rng.integers(0, 5, B)
    scale = 10.0 ** rng.uniform(-12, 20, B)
    R = rng.normal(size=(B, n)) * scale[:, None]
    R[kind == 0] = 3.0  # all equal
    R[kind == 1, 7] = 1e20  # one outlier
    mask = np.ones((B, n), bool)
    mask[kind == 2, 1:] = False  # one sample
    mask[kind == 3, 2:] = False  # two samples
    phi = np.concatenate([np.ones((B, n, 1)), rng.normal(size=(B, n, F - 1))], axis=2)
    phi[kind == 4] = phi[kind == 4, :1]  # duplicate contexts
    solve = jax.jit(jax.vmap(lambda r, p, m: creps.solve_dual(r, p, m, 1.0)))
    sol, info = solve(jnp.asarray(R, dtype), jnp.asarray(phi, dtype), jnp.asarray(mask))
    for name, x in {"eta": sol.eta, "nu": sol.nu, "d": sol.d, "kl": info.kl}.items():
        bad = ~np.isfinite(np.asarray(x)).reshape(B, -1).all(1)
        assert not bad.any(), f"{name} non-finite for kinds {np.unique(kind[bad])}"
    np.testing.assert_allclose(np.asarray(sol.d).sum(1), 1.0, rtol=1e-5)


def test_creps_tiny_spread_from_the_issue():
    R = 3e-9 * jax.random.normal(jax.random.key(0), (50,))
    sol, info = creps.solve_dual(R, jnp.ones((50, 1)), jnp.ones(50, bool), 1.0)
    assert np.isfinite(float(sol.eta)) and np.all(np.isfinite(np.asarray(sol.d)))
    assert float(info.kl) <= 1.0 + 1e-6


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_pubsve_and_svr_are_finite_for_degenerate_rewards(dtype):
    rng = np.random.default_rng(1)
    n, B = 40, 1000
    kind = rng.integers(0, 5, B)
    s = rng.uniform(0, 1, (B, n, 1))
    s[kind == 4] = 0.5  # every context the same
    r = rng.normal(size=(B, n)) * (10.0 ** rng.uniform(-12, 20, B))[:, None]
    r[kind == 0] = -2.0
    r[kind == 1, 3] = -1e20
    mask = np.ones((B, n), bool)
    mask[kind == 2, 1:] = False
    mask[kind == 3, 2:] = False
    args = jnp.asarray(s, dtype), jnp.asarray(r, dtype), jnp.asarray(mask)
    fit = jax.jit(jax.vmap(lambda s, r, m: pubsve.fit(s, r, m, 100.0, 3.0, max_sweeps=50)))
    model, info = fit(*args)
    v = jax.vmap(pubsve.predict)(model, args[0])
    assert np.all(np.isfinite(np.asarray(v))) and np.all(np.isfinite(np.asarray(info.violation)))
    landmarks = kernels.box_grid(16, 1, dtype)
    fit_svr = jax.jit(
        jax.vmap(lambda s, r, m: svr.fit(s, r, m, 3.0, n_iter=20, landmarks=landmarks))
    )
    level, _ = fit_svr(*args)
    assert np.all(np.isfinite(np.asarray(jax.vmap(svr.predict)(level, args[0]))))


def test_an_acreps_reward_outlier_does_not_stop_learning():
    L = learner(method="acreps", max_episodes=200)
    failed = []
    for u in range(10):
        asked = [L.ask() for _ in range(20)]
        r = np.array(rewards(asked))
        if u == 1:
            r[3] = 1e20
        for x in r:
            m = L.tell(float(x))
        failed.append(m["update_failed"])
    assert not any(failed)
    assert np.all(np.isfinite(L.policy.W))


# --- 4. bad input is a ValueError naming the value -------------------------------------


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(max_episodes=50, update_every=20), "not a multiple"),
        (dict(hyper=dict(sigma0=1e-20)), "sigma0"),
        (dict(algorithm=dict(pubsve_tol=float("nan"))), "pubsve_tol"),
        (dict(algorithm=dict(n_training_contexts=0)), "n_training_contexts"),
    ],
)
def test_learner_rejects_bad_settings(kwargs, words):
    with pytest.raises(ValueError, match=words):
        learner(**kwargs)


def test_learner_rejects_an_empty_box_and_bad_rewards():
    c = CATAPULT
    with pytest.raises(ValueError, match="empty"):
        Learner(c.context_low, c.context_high, [], [], [])
    L = learner()
    L.ask()
    before = snapshot(L)
    for bad in ("1.5", True, None, 1e309, float("nan"), [1.0, 2.0], 1 + 2j):
        with pytest.raises(ValueError):
            L.tell(bad)
        assert same(snapshot(L), before)
    with pytest.raises(ValueError, match="one context"):
        learner().ask(context=[[3.0], [4.0]])
    from jcps.engine.learner import _reward_value

    with pytest.raises(ValueError, match="beyond the learner's float32 range"):
        _reward_value(2e37, np.float32)
    assert _reward_value(Fraction(3, 2), np.float32) == 1.5  # any real number


def test_acreps_on_five_context_dims_is_refused_before_any_memory_is_taken():
    with pytest.raises(ValueError, match="svr_landmarks"):
        schema.make_static(FeatureSpec("affine", 5), n_updates=2, update_every=10, method="acreps")


BASE = """
[experiment]
name = "x"
env = "rastrigin"
methods = METHODS
n_runs = 2
n_episodes = 100
{extra}
[features]
name = "quadratic"
[grid]
update_every = [50]
{grid}
"""


@pytest.mark.parametrize(
    "methods, extra, grid, words",
    [
        ('["creps+"]', "", "", "no context selection"),
        ('["creps", "creps"]', "", "", "twice"),
        ("[1]", "", "", "not a method name"),
        ('["creps"]', "max_batch = -5", "", "max_batch"),
        ('["creps"]', "[env]\nn_action_dims = 1.5", "", "n_action_dims"),
        ('["creps"]', "[env]\nseed = 'a'", "", "seed"),
        ('["creps"]', "[algorithm]\npubsve_tol = nan", "", "pubsve_tol"),
        ('["creps"]', "", "epsilon = [0.1, nan]", "epsilon"),
        ('["creps"]', "[profile.paper]\nn_runs = 0", "", "profile.paper"),
    ],
)
def test_experiment_files_name_the_bad_value(tmp_path, methods, extra, grid, words):
    text = BASE.replace("METHODS", methods).format(extra=extra, grid=grid)
    if extra.startswith("[profile"):  # a table after [grid]
        text = BASE.replace("METHODS", methods).format(extra="", grid=grid) + extra
    path = tmp_path / "x.toml"
    path.write_text(text)
    with pytest.raises(config.ConfigError, match=words):
        config.load(path)


def test_episodes_that_are_no_multiple_of_update_every_are_an_error(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text(BASE.replace("METHODS", '["creps"]').format(extra="", grid="") + "\n")
    path.write_text(path.read_text().replace("n_episodes = 100", "n_episodes = 10"))
    with pytest.raises(config.ConfigError, match="not a multiple"):
        config.load(path)


def test_rastrigin_needs_at_least_one_action_dimension():
    with pytest.raises(ValueError, match="n_action_dims"):
        envs.make("rastrigin", n_action_dims=0)


# --- 5. sweeps: unwritable folders, broken files, kills between two writes ------------


TINY = BASE.replace("METHODS", '["creps"]').format(extra='dtype = "float64"', grid="")


def sweep(tmp_path, out, resume=False):
    from jcps.experiment import sweep as sw

    path = tmp_path / "x.toml"
    path.write_text(TINY.replace("update_every = [50]", "update_every = [50, 100]"))
    return sw.run_experiment(config.load(path), out, resume=resume, progress=False)


def test_an_unwritable_out_folder_is_an_error_before_compiling(tmp_path):
    from jcps.experiment import sweep as sw

    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="not writable"):
        sw.check_writable(blocker / "results")


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_resume_recomputes_a_corrupted_file_and_rebuilds_a_lost_manifest(tmp_path):
    out = sweep(tmp_path, tmp_path / "r")
    good = results.load_npz(out / "creps__ue50.npz")["test_error"]
    # A truncated configuration file, and a manifest that lost that entry (a kill
    # between the file and the manifest) or is itself cut short.
    data = (out / "creps__ue50.npz").read_bytes()
    (out / "creps__ue50.npz").write_bytes(data[: len(data) // 2])
    manifest = results.load_json(out / "manifest.json")
    del manifest["configurations"]["creps__ue100.npz"]
    (out / "manifest.json").write_text(json.dumps(manifest)[:-40])
    with pytest.warns(UserWarning, match="unreadable"):
        sweep(tmp_path, out, resume=True)
    np.testing.assert_array_equal(results.load_npz(out / "creps__ue50.npz")["test_error"], good)
    entries = results.load_json(out / "manifest.json")["configurations"]
    assert set(entries) == {"creps__ue50.npz", "creps__ue100.npz"}
    mode = os.stat(out / "creps__ue50.npz").st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


# --- 6. public kernels compile once per shape ---------------------------------------


def test_eager_kernel_calls_compile_once_per_shape():
    """Eager calls (as the docstrings show them) reuse one compilation: before, every
    call of ``creps.solve_dual``, ``pubsve.fit`` or ``svr.fit`` traced and compiled
    its loops anew, and ~400 calls exhausted the process's memory maps."""
    rng = np.random.default_rng(0)
    sizes = None
    for _ in range(3):
        s = jnp.asarray(rng.uniform(size=(30, 1)), jnp.float32)
        r = jnp.asarray(rng.normal(size=30), jnp.float32)
        mask = jnp.ones(30, bool)
        creps.solve_dual(r, jnp.ones((30, 1), jnp.float32), mask, 0.5)
        pubsve.fit(s, r, mask, 100.0, 1.0, max_sweeps=20)
        svr.fit(s, r, mask, 1.0, n_iter=10)
        now = [f._cache_size() for f in (creps.solve_dual, pubsve._fit, svr.fit)]
        assert sizes is None or now == sizes, (sizes, now)  # no new compilation
        sizes = now


# --- 7. checkpoints ----------------------------------------------------------------------


def test_learner_files_corrupted_or_tampered_are_refused(tmp_path):
    L = learner()
    for _ in range(5):
        s, theta = L.ask()
        L.tell(float(rewards([(s, theta)])[0]))
    path = L.save(tmp_path / "l.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["l.npz"]  # no temporary file left
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable"):
        Learner.load(tmp_path / "cut.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["state_0"] = np.full_like(arrays["state_0"], np.nan)  # W
    np.savez(tmp_path / "nan.npz", **arrays)
    with pytest.raises(ValueError, match="not finite"):
        Learner.load(tmp_path / "nan.npz")
    meta = json.loads(str(arrays["meta"]))
    arrays["state_0"] = np.load(path)["state_0"]
    arrays["meta"] = np.asarray(json.dumps(meta | {"told": 9}))
    np.savez(tmp_path / "counts.npz", **arrays)
    with pytest.raises(ValueError, match="inconsistent"):
        Learner.load(tmp_path / "counts.npz")
    assert zipfile.is_zipfile(path)


def _popen_with_sigint(*args, **kwargs):
    """``subprocess.Popen`` with SIGINT at its default in the child. A shell's
    background job (``make test &``) ignores SIGINT, children inherit that, and Python
    then installs no handler: the signal would do nothing. A Python-level handler here
    becomes the default across exec."""
    import signal
    import subprocess

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(*args, **kwargs)
    finally:
        signal.signal(signal.SIGINT, old)


def test_ctrl_c_ends_a_sweep_within_seconds(tmp_path):
    """SIGINT while compilations are queued: the process exits at once (< 5 s), instead
    of waiting for every compilation in the pool (+14 to +20 s before)."""
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "x.toml"
    path.write_text(TINY.replace("update_every = [50]", "update_every = [10, 20, 25, 50]"))
    proc = _popen_with_sigint(
        [
            sys.executable,
            "-m",
            "jcps.experiment.sweep",
            str(path),
            "--out",
            str(tmp_path / "r"),
            "--quiet",
        ],
        cwd=Path(__file__).resolve().parent.parent,
        # No persistent compilation cache (make test sets one): from a warm cache the
        # whole sweep could end within the 6 s below, and there would be nothing to stop.
        env={k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
        | {"JAX_PLATFORMS": "cpu"},
        stderr=subprocess.DEVNULL,
    )
    time.sleep(6)  # past the imports, inside the compilations
    t = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    assert time.perf_counter() - t < 5
    assert proc.returncode in (130, -signal.SIGINT)


def test_ctrl_c_ends_a_sweep_while_xla_runs(tmp_path):
    """SIGINT while the main thread waits inside a long XLA call: the sweep's handler
    exits at once (130, its message), where Python's KeyboardInterrupt would wait for
    the call to return (5.4 s against 0.02 s in a scratch measurement)."""
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "long.py"
    script.write_text(
        "import jax, jax.numpy as jnp\n"
        "from jcps.experiment import sweep\n"
        "sweep._exit_on_ctrl_c('interrupted here')\n"
        "step = lambda i, v: v * 1.0000001\n"
        "f = jax.jit(lambda x: jax.lax.fori_loop(0, 2_000_000_000, step, x))\n"
        "f = f.lower(jnp.ones(4)).compile()\n"
        "print('running', flush=True)\n"
        "f(jnp.ones(4)).block_until_ready()\n"
        "print('finished', flush=True)\n"
    )
    proc = _popen_with_sigint(
        [sys.executable, str(script)],
        cwd=Path(__file__).resolve().parent.parent,
        env=dict(os.environ, JAX_PLATFORMS="cpu"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "running"
        time.sleep(0.5)  # inside the XLA call
        t = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()  # never leave the long loop running
    assert "finished" not in out, "the loop ended before the signal: make it longer"
    assert proc.returncode == 130 and "interrupted here" in err
    assert time.perf_counter() - t < 2


def test_the_ctrl_c_watcher_is_undone_after_the_sweep():
    """``sweep.main`` restores the earlier wake-up fd and stops its watcher, so a later
    Ctrl-C in the same process (IPython, a test calling main) is Python's again."""
    import signal
    import threading

    from jcps.experiment import sweep

    def current():
        fd = signal.set_wakeup_fd(-1)
        signal.set_wakeup_fd(fd)
        return fd

    before = current()
    restore = sweep._exit_on_ctrl_c("interrupted")
    assert current() not in (before, -1)  # the watcher's pipe
    restore()
    assert current() == before
    for thread in threading.enumerate():
        if thread.name == "ctrl-c":
            thread.join(timeout=5)  # the closed pipe ends it
            assert not thread.is_alive()


# --- 8. reward scale ----------------------------------------------------------------


@pytest.mark.parametrize("c", [1e-12, 1e-8, 1e-4, 1.0, 1e4, 1e8, 1e12])
def test_the_dual_gives_the_same_weights_at_any_reward_scale(c):
    """Rewards × c, c from 1e-12 to 1e12: the same weights (to float32 rounding) and
    KL = ε, with the default relative η floor; the paper's absolute floor (η ≥ 1e-8 in
    reward units) binds at tiny scales, as it is meant to."""
    k1, k2 = jax.random.split(jax.random.key(3))
    s = jax.random.uniform(k1, (200, 1))
    phi = jnp.concatenate([jnp.ones((200, 1)), s, s**2], axis=1)
    R = -(jax.random.normal(k2, (200,)) ** 2) - 3 * s[:, 0]
    mask = jnp.ones(200, bool)
    ref, _ = creps.solve_dual(R, phi, mask, 1.0)
    sol, info = creps.solve_dual(R * c, phi, mask, 1.0)
    np.testing.assert_allclose(np.asarray(sol.d), np.asarray(ref.d), rtol=1e-4, atol=1e-7)
    assert abs(float(info.kl) - 1.0) < 1e-3
    _, absolute = creps.solve_dual(R * c, phi, mask, 1.0, eta_floor="absolute")
    if c <= 1e-8:  # spread below η_min / 1e-2: the absolute floor binds
        assert float(absolute.kl) < 0.5
    else:
        assert abs(float(absolute.kl) - 1.0) < 1e-3


def test_a_learner_learns_the_same_at_any_reward_scale():
    """The whole update (dual and weighted fit) on the catapult's rewards × 1e-10:
    the policy moves as it does at scale 1."""
    policies = []
    for scale in (1.0, 1e-10):
        L = learner()
        for _ in range(40):  # two updates
            asked = [L.ask()]
            L.tell(float(rewards(asked)[0]) * scale)
        policies.append(np.asarray(L._state.method.policy.W))
    np.testing.assert_allclose(policies[1], policies[0], rtol=2e-3, atol=1e-5)
