"""One learning run as one pure function: ``make_run(static, env) -> run(hyper, key)``.

A run is a ``lax.scan`` over policy updates. Between two updates the policy is
fixed, so the ``update_every`` episodes are sampled and evaluated as one batch,
together with the policy's test grid (one call of the reward per run, so a
simulator is compiled once); then the training set is chosen (C-REPS: the last
N_upd samples, SPEC §2), the dual is solved and the policy refitted. A last scan
step only tests the final policy. Sweeps vmap ``run`` over seeds and over
the traced hyperparameters (purejaxrl's pattern).

Example:
    >>> import jax
    >>> from jcps import envs, runner
    >>> from jcps.features import FeatureSpec
    >>> env = envs.make("rastrigin")
    >>> static = runner.Static(FeatureSpec("quadratic", 1), n_updates=3, update_every=50)
    >>> run = jax.jit(runner.make_run(static, env))
    >>> state, metrics = run(runner.Hyper(epsilon=1.0), jax.random.key(0))
    >>> metrics.test_error.shape
    (4,)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jcps import acreps, bandit, creps, features, policy, pubsve, svr
from jcps.envs.base import Env
from jcps.features import FeatureSpec

METHODS = ("creps", "acreps")
# The automatic SVR landmark grid grows as 8^M; above this a run's (L+1)² Cholesky
# factor alone passes 67 MB (M = 5 would need 4.3 GB per run): ask for a number.
MAX_AUTO_LANDMARKS = 4096
CONTEXT_SELECTIONS = ("uniform", "active", "round_robin")


@dataclass(frozen=True)
class Static:
    """Shapes, counts and names, closed over at trace time.

    Args:
        features: the context feature map.
        n_updates: policy updates per run.
        update_every: episodes between two updates (the first after this many).
        n_samples_per_update: N_upd, the training-set size.
        method: ``creps`` (train on the last N_upd samples) or ``acreps`` (N_upd
            samples drawn from the whole history by a softmax over normalised
            rewards, SPEC §5).
        covariance_mean: ``old`` or ``new`` (SPEC §1).
        dual_iters: Newton iterations of the C-REPS dual.
        pubsve_capacity: support vectors carried between PUBSVE fits.
        pubsve_max_sweeps, pubsve_tol: the SOR budget and stopping rule.
        svr_max_samples: the SVR's uniform subsample of the history (reservoir).
        svr_iters: SVR solver steps per fit (ADMM with landmarks; warm-started).
        svr_landmarks: Nyström landmarks of the SVR's kernel (a grid over the
            normalised context box); 0 uses the exact kernel; −1 (the default)
            16 on 1-D contexts and 8 per axis on more (``svr.default_landmarks``).
        context_selection: ``uniform`` (contexts drawn from the box, a batch per
            update), or the training contexts chosen episode by episode by the
            discounted-UCB bandit (``active``, paper §5) or in turn (``round_robin``).
        n_training_contexts: K, evenly spaced over the normalised box (a grid for M > 1).
        intrinsic_reward: the bandit's reward: ``monotonic_progress`` (beyond the
            PUBSVE V̂, the paper's choice), ``best_reward`` or ``one_step_progress``.
    """

    features: FeatureSpec
    n_updates: int
    update_every: int
    n_samples_per_update: int = 200
    method: str = "creps"
    covariance_mean: str = "old"
    dual_iters: int = 20
    pubsve_capacity: int = 64
    pubsve_max_sweeps: int = 50
    pubsve_tol: float = 1e-4
    svr_max_samples: int = 5000
    svr_iters: int = 50
    svr_landmarks: int = -1
    context_selection: str = "uniform"
    n_training_contexts: int = 17
    intrinsic_reward: str = "monotonic_progress"

    def __post_init__(self):
        ints = ("n_updates", "update_every", "n_samples_per_update", "dual_iters")
        ints += ("pubsve_capacity", "pubsve_max_sweeps", "svr_max_samples", "svr_iters")
        ints += ("n_training_contexts",)
        if not isinstance(self.svr_landmarks, int) or self.svr_landmarks < -1:
            raise ValueError(
                f"svr_landmarks must be an integer >= 0, or -1 (automatic), "
                f"got {self.svr_landmarks!r}"
            )
        for name in ints:
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        tol = self.pubsve_tol
        if isinstance(tol, bool) or not isinstance(tol, int | float) or not 0 < tol < math.inf:
            raise ValueError(f"pubsve_tol must be a finite number > 0, got {tol!r}")
        if self.method == "acreps" and self.svr_landmarks == -1:
            n_landmarks = svr.default_landmarks(self.features.n_context_dims)
            if n_landmarks > MAX_AUTO_LANDMARKS:
                raise ValueError(
                    f"aC-REPS on {self.features.n_context_dims}-D contexts would use "
                    f"8^{self.features.n_context_dims} = {n_landmarks} SVR landmarks (a "
                    f"{(n_landmarks + 1) ** 2 * 4 / 1e9:.1f} GB factor per run); set "
                    f"svr_landmarks <= {MAX_AUTO_LANDMARKS} explicitly"
                )
        if self.context_selection not in CONTEXT_SELECTIONS:
            raise ValueError(
                f"unknown context_selection {self.context_selection!r}; "
                f"choose one of {CONTEXT_SELECTIONS}"
            )
        if self.intrinsic_reward not in bandit.INTRINSIC_REWARDS:
            raise ValueError(
                f"unknown intrinsic_reward {self.intrinsic_reward!r}; "
                f"choose one of {bandit.INTRINSIC_REWARDS}"
            )
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose one of {METHODS}")
        if self.covariance_mean not in ("old", "new"):
            raise ValueError(
                f"covariance_mean must be 'old' or 'new', got {self.covariance_mean!r}"
            )

    @property
    def n_episodes(self) -> int:
        return self.n_updates * self.update_every

    @property
    def history_capacity(self) -> int:
        return max(self.n_episodes, self.n_samples_per_update)


class Hyper(NamedTuple):
    """Traced, vmappable hyperparameters (scalars, or arrays under vmap)."""

    epsilon: Float[Array, ""] | float = 1.0  # KL bound ε
    ridge: Float[Array, ""] | float = 1e-4  # λ of the weighted fit
    ridge_constant: Float[Array, ""] | float = 1.0  # λ's factor on the constant feature
    sigma0: Float[Array, ""] | float = 1.0  # initial exploration σ0
    eta_min: Float[Array, ""] | float = 1e-8
    tau: Float[Array, ""] | float = 10.0  # softmax temperature of aC-REPS's selection
    H: Float[Array, ""] | float = 100.0  # PUBSVE offset weight
    gamma: Float[Array, ""] | float = 0.0  # RBF width of PUBSVE and SVR; 0: γ = 10·d̄
    omega: Float[Array, ""] | float = 1.0  # SOR relaxation
    svr_C: Float[Array, ""] | float = 1.0
    svr_epsilon: Float[Array, ""] | float = 0.1
    ducb_gamma: Float[Array, ""] | float = 0.99  # bandit discount γ
    ducb_B: Float[Array, ""] | float = 10.0  # bandit reward bound B
    ducb_xi: Float[Array, ""] | float = 1e-4  # bandit exploration ξ


_HYPER_RULES = {
    "epsilon": (lambda v: v > 0, "> 0"),
    "ridge": (lambda v: v >= 0, ">= 0"),
    "ridge_constant": (lambda v: v >= 0, ">= 0 (0: an unpenalised intercept)"),
    # σ0² must be a normal float32 (Σ0 = σ0² I): below ~1e-19 it underflows to 0.
    "sigma0": (lambda v: v >= 1e-15, ">= 1e-15 (σ0² underflows float32 below ~1e-19)"),
    "eta_min": (lambda v: v > 0, "> 0"),
    "tau": (lambda v: v >= 0, ">= 0"),
    "H": (lambda v: v > 0, "> 0"),
    "gamma": (lambda v: v >= 0, ">= 0 (0 selects the rule 10·d̄)"),
    "omega": (lambda v: (v > 0) & (v < 2), "in (0, 2)"),
    "svr_C": (lambda v: v > 0, "> 0"),
    "svr_epsilon": (lambda v: v >= 0, ">= 0"),
    "ducb_gamma": (lambda v: (v > 0) & (v <= 1), "in (0, 1]"),
    "ducb_B": (lambda v: v >= 0, ">= 0"),
    "ducb_xi": (lambda v: v >= 0, ">= 0"),
}


def check_hyper(hyper: Hyper) -> None:
    """Eager validation: raise ValueError naming the first bad value (before compiling)."""
    for name, value in hyper._asdict().items():
        arr = np.asarray(value, dtype=float)
        rule, text = _HYPER_RULES[name]
        bad = ~(np.isfinite(arr) & rule(arr))
        if np.any(bad):
            raise ValueError(f"hyperparameter {name} must be finite and {text}, got {arr[bad][0]}")


class History(NamedTuple):
    s: Float[Array, "cap M"]  # normalised contexts
    theta: Float[Array, "cap N"]  # clipped parameters
    r: Float[Array, " cap"]  # rewards
    n: Int[Array, ""]  # episodes stored


class RewardModels(NamedTuple):
    """aC-REPS's reward normalisation: PUBSVE upper boundary and SVR reward level."""

    upper: pubsve.PubsveModel  # support vectors of the last fit (fixed capacity)
    svr_index: Int[Array, " S"]  # history rows of the SVR's reservoir subsample
    svr_beta: Float[Array, " S"]  # warm start of the SVR dual


class RunState(NamedTuple):
    policy: policy.PolicyState
    history: History
    feature_params: features.NystroemParams | None
    models: RewardModels | None  # None for C-REPS with uniform contexts
    bandit: bandit.BanditState | None  # None for uniform contexts


class Metrics(NamedTuple):
    """Per-update records; ``test_error`` has the initial policy's error first."""

    test_error: Float[Array, " U+1"]  # mean V(s) − r(π(s), s) on the test grid
    mean_reward: Float[Array, " U"]  # mean reward of the episodes before each update
    eta: Float[Array, " U"]
    kl: Float[Array, " U"]
    dual_residual: Float[Array, " U"]
    dual_iters: Float[Array, " U"]
    n_nonfinite: Int[Array, " U"]  # non-finite rewards (dropped from training)
    update_failed: Bool[Array, " U"]  # non-finite fit: the old policy was kept
    pubsve_sweeps: Int[Array, " U"]  # aC-REPS only (zeros for C-REPS)
    pubsve_n_sv: Int[Array, " U"]
    pubsve_overflow: Int[Array, " U"]
    pubsve_violation: Float[Array, " U"]  # max (r_i − V̂(s_i)) / range(r) on its data
    svr_kkt: Float[Array, " U"]
    ess: Float[Array, " U"]  # effective sample size 1/Σd² of the update's weights
    trace_sigma: Float[Array, " U"]  # trace of the policy's Σ after the update
    arm_counts: Int[Array, "U K"]  # episodes per training context before each update
    arm_rho: Float[Array, "U K"]  # their mean intrinsic reward ρ (K = 0: uniform contexts)
    rho_positive: Float[Array, " U"]  # fraction of those episodes with ρ > 0
    final_context_errors: Float[Array, " T"]  # the final policy's error per test context


class Parts(NamedTuple):
    """A run's steps, closed over one run's hyperparameters and feature parameters."""

    init_state: Callable
    step: Callable
    learn: Callable
    sample_batch: Callable
    choose: Callable
    observe: Callable


class Core(NamedTuple):
    """The pure steps of a run, for the batched runner and the ask/tell learner.

    ``run(hyper, key)`` is the whole run. The others are its pieces, each a pure
    function that takes the hyperparameters first:
    ``init(hyper, key) -> (state, update_keys)``;
    ``sample_batch(hyper, state, key_update) -> (u, θ, key_select)`` (uniform
    contexts); ``choose(hyper, state, bandit, key_episode) -> (arm, u, θ)`` and
    ``observe(hyper, state, bandit, arm, u, r) -> bandit`` (one bandit episode);
    ``learn(hyper, state, u, θ, r, bandit, key_select) -> (state, metrics)``.
    Contexts u are normalised onto [0, 1]^M.
    """

    run: Callable
    init: Callable
    sample_batch: Callable
    choose: Callable
    observe: Callable
    learn: Callable


def make_core(static: Static, env: Env) -> Core:
    """Build the pure steps of a run (``Core``); ``make_run`` is ``make_core(...).run``."""
    if static.features.n_context_dims != env.n_context_dims:
        raise ValueError(
            f"features are for {static.features.n_context_dims}-D contexts but "
            f"{env.name} has {env.n_context_dims}-D contexts"
        )
    spec = static.features
    ue, n_upd, cap = static.update_every, static.n_samples_per_update, static.history_capacity
    n_svr = min(static.svr_max_samples, cap)  # the reservoir never outgrows the history
    M, N = env.n_context_dims, env.n_action_dims

    def consts(dtype):
        c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
        return dict(
            c_lo=c(env.context_low),
            c_hi=c(env.context_high),
            a_lo=c(env.action_low),
            a_hi=c(env.action_high),
            test_s=c(env.test_contexts),
            test_v=c(env.test_optimum),
            mean0=c(env.initial_mean),
        )

    def test_actions(pol, fparams, k):
        """The policy's mean action on every test context."""
        s_norm = (k["test_s"] - k["c_lo"]) / (k["c_hi"] - k["c_lo"])
        phi = jax.vmap(lambda s: features.apply(spec, fparams, s))(s_norm)
        return jax.vmap(lambda p: policy.mean(pol, p, k["a_lo"], k["a_hi"]))(phi)

    def context_errors(pol, fparams, k):
        r = jax.vmap(env.reward_fn)(k["test_s"], test_actions(pol, fparams, k))
        return k["test_v"] - r

    def run(hyper: Hyper, key: jax.Array) -> tuple[RunState, Metrics]:
        # GPUs default to TF32 (10-bit mantissa) for float32 products, which breaks the
        # dual's whitening and the weighted fit (measured on an H200: KL off ε by 1.5
        # and NaN policies in 16 % of the runs); full float32 products everywhere.
        with jax.default_matmul_precision("highest"):
            return _run(hyper, key)

    def _parts(hyper: Hyper, fparams, dtype) -> Parts:
        """The run's steps for given (cast) hyperparameters and feature parameters."""
        k = consts(dtype)
        phi_of = jax.vmap(lambda s: features.apply(spec, fparams, s))

        selection = static.context_selection
        # PUBSVE serves aC-REPS's normalisation and the active bandit's baseline only.
        needs_upper = static.method == "acreps" or (
            selection == "active" and static.intrinsic_reward == "monotonic_progress"
        )
        ducb = bandit.DUCB(hyper.ducb_gamma, hyper.ducb_B, hyper.ducb_xi)
        train_contexts = svr.grid_landmarks(static.n_training_contexts, M, dtype)
        n_arms = train_contexts.shape[0]
        no_arms = dict(
            arm_counts=jnp.zeros((0,), jnp.int32),
            arm_rho=jnp.zeros((0,), dtype),
            rho_positive=jnp.zeros((), dtype),
        )
        phi_one = lambda s: features.apply(spec, fparams, s)  # noqa: E731

        def sample_batch(state: RunState, key):
            """``update_every`` contexts uniform over the box and their parameters."""
            key_contexts, key_theta = jax.random.split(key)
            u = jax.random.uniform(key_contexts, (ue, M), dtype)
            theta = jax.vmap(
                lambda kk, p: policy.sample(kk, state.policy, p, k["a_lo"], k["a_hi"])
            )(jax.random.split(key_theta, ue), phi_of(u))
            return u, theta

        def raw(u):
            return k["c_lo"] + u * (k["c_hi"] - k["c_lo"])

        def choose(state: RunState, b, key_episode):
            """One episode's training context (the bandit's arm) and parameters."""
            arm = bandit.select(b, ducb, selection)
            u = train_contexts[arm]
            theta = policy.sample(key_episode, state.policy, phi_one(u), k["a_lo"], k["a_hi"])
            return arm, u, theta

        def observe(state: RunState, b, arm, u, r):
            """The bandit's update with the episode's intrinsic reward ρ."""
            return observe_rho(state, b, arm, u, r)[0]

        def observe_rho(state: RunState, b, arm, u, r):
            """``observe``, and the episode's ρ (recorded in the metrics)."""
            upper = state.models.upper if needs_upper else None
            fitted = jnp.any(upper.mask) if needs_upper else None  # ρ = 0 before the first fit
            if static.intrinsic_reward != "monotonic_progress":
                rho = bandit.intrinsic_reward(static.intrinsic_reward, r, arm, b, None)
            elif needs_upper:
                baseline = pubsve.predict(upper, u[None])[0]
                rho = jnp.where(fitted, bandit.monotonic_progress(r, baseline), 0.0)
            else:  # round robin ignores ρ: no baseline is fitted for it
                rho = jnp.zeros_like(r)
            ok = jnp.isfinite(r)
            rho = jnp.where(ok, rho, 0.0)
            return bandit.update(b, arm, rho, ducb, jnp.where(ok, r, jnp.nan)), rho

        def sequential_episodes(state: RunState, key):
            """Episode by episode: the bandit picks each context (SPEC §6)."""

            def episode(b, key_episode):
                arm, u, theta = choose(state, b, key_episode)
                r = env.reward_fn(raw(u), theta)
                b, rho = observe_rho(state, b, arm, u, r)
                return b, (u, theta, r, arm, rho)

            b, (u, theta, r, arm, rho) = jax.lax.scan(
                episode, state.bandit, jax.random.split(key, ue)
            )
            # Per training context: how often it was played and its mean ρ (Fig. 5's
            # diagnostics: is the bandit steered by ρ or by its exploration bonus?).
            hits = arm[:, None] == jnp.arange(n_arms, dtype=jnp.int32)
            counts = jnp.sum(hits, axis=0).astype(jnp.int32)
            rho_sum = jnp.sum(jnp.where(hits, rho[:, None], 0.0), axis=0)
            stats = dict(
                arm_counts=counts,
                arm_rho=rho_sum / jnp.maximum(counts, 1).astype(dtype),
                rho_positive=jnp.mean((rho > 0).astype(dtype)),
            )
            return u, theta, r, b, stats

        def learn(state: RunState, u, theta, r, bandit_state, key_select):
            """Store the batch, choose the training set, solve the dual, refit."""
            h = state.history
            h = History(
                jax.lax.dynamic_update_slice(h.s, u, (h.n, jnp.int32(0))),
                jax.lax.dynamic_update_slice(h.theta, theta, (h.n, jnp.int32(0))),
                jax.lax.dynamic_update_slice(h.r, r, (h.n,)),
                h.n + ue,
            )
            models, extra = state.models, no_models
            if needs_upper:
                upper, gamma, extra = fit_upper(state.models.upper, h, hyper)
                models = models._replace(upper=upper)
            if static.method == "acreps":
                models, idx, mask, extra = training_set(models, h, hyper, gamma, key_select, extra)
            else:
                # C-REPS training set: the last N_upd samples (a sliding window).
                start = jnp.maximum(h.n - n_upd, 0)
                idx = start + jnp.arange(n_upd, dtype=jnp.int32)
                mask = idx < h.n
            s_t, theta_t, r_t = h.s[idx], h.theta[idx], h.r[idx]
            mask = mask & jnp.isfinite(r_t)
            r_t = jnp.where(mask, r_t, 0.0)
            phi_t = phi_of(s_t)
            sol, info = creps.solve_dual(
                r_t, phi_t, mask, hyper.epsilon, hyper.eta_min, static.dual_iters
            )
            fitted = policy.fit(
                phi_t,
                theta_t,
                sol.d,
                state.policy,
                hyper.ridge,
                static.covariance_mean,
                hyper.ridge_constant,
            )
            # A failed update (non-finite fit) keeps the old policy and is counted.
            ok = jnp.all(jnp.isfinite(fitted.W)) & jnp.all(
                jnp.isfinite(jnp.linalg.cholesky(fitted.Sigma))
            )
            new_policy = jax.tree.map(lambda a, b: jnp.where(ok, a, b), fitted, state.policy)
            metrics = dict(
                mean_reward=jnp.sum(jnp.where(jnp.isfinite(r), r, 0.0))
                / jnp.maximum(jnp.sum(jnp.isfinite(r)), 1).astype(dtype),
                eta=sol.eta,
                kl=info.kl,
                dual_residual=info.residual,
                dual_iters=info.n_iter,
                n_nonfinite=jnp.sum(~jnp.isfinite(r)).astype(jnp.int32),
                update_failed=~ok,
                ess=1.0 / jnp.sum(sol.d**2),
                trace_sigma=jnp.trace(new_policy.Sigma),
                **extra,
            )
            return RunState(new_policy, h, state.feature_params, models, bandit_state), metrics

        no_models = dict(
            pubsve_sweeps=jnp.zeros((), jnp.int32),
            pubsve_n_sv=jnp.zeros((), jnp.int32),
            pubsve_overflow=jnp.zeros((), jnp.int32),
            pubsve_violation=jnp.zeros((), dtype),
            svr_kkt=jnp.zeros((), dtype),
        )

        def fit_upper(up: pubsve.PubsveModel, h: History, hyper: Hyper):
            """Refit PUBSVE on the new samples plus the carried support vectors."""
            new = h.n - ue + jnp.arange(ue, dtype=jnp.int32)
            s_new, r_new = h.s[new], h.r[new]
            ok_new = jnp.isfinite(r_new)
            r_new = jnp.where(ok_new, r_new, 0.0)
            rule = pubsve.kernel_width(
                jnp.concatenate([up.s, s_new]), jnp.concatenate([up.mask & (up.lam > 0), ok_new])
            )
            gamma = jnp.where(hyper.gamma > 0, hyper.gamma, rule)
            upper, p_info = pubsve.incremental_fit(
                up,
                s_new,
                r_new,
                ok_new,
                hyper.H,
                gamma,
                hyper.omega,
                static.pubsve_tol,
                static.pubsve_max_sweeps,
            )
            extra = no_models | dict(
                pubsve_sweeps=p_info.sweeps,
                pubsve_n_sv=p_info.n_sv,
                pubsve_overflow=p_info.overflow,
                pubsve_violation=p_info.violation,
            )
            return upper, gamma, extra

        def training_set(models: RewardModels, h: History, hyper: Hyper, gamma, key, extra):
            """Refit the SVR, normalise every reward, draw the aC-REPS training set."""
            key_reservoir, key_draw = jax.random.split(key)
            upper = models.upper
            index, changed = acreps.reservoir(key_reservoir, models.svr_index, h.n - ue, ue)
            valid = (index >= 0) & jnp.isfinite(h.r[jnp.maximum(index, 0)])
            rows = jnp.maximum(index, 0)
            y = jnp.where(valid, h.r[rows], 0.0)
            level, s_info = svr.fit(
                h.s[rows],
                y,
                valid,
                gamma,
                hyper.svr_C,
                hyper.svr_epsilon,
                static.svr_iters,
                jnp.where(changed, 0.0, models.svr_beta),
                svr_landmarks,
            )
            hist_ok = (jnp.arange(cap, dtype=jnp.int32) < h.n) & jnp.isfinite(h.r)
            r_hist = jnp.where(hist_ok, h.r, 0.0)
            # r̃ over the whole history in blocks: a [cap, S] kernel would not fit.
            block = min(cap, 1024)
            n_blocks = -(-cap // block)
            s_pad = jnp.zeros((n_blocks * block, M), dtype).at[:cap].set(h.s)
            level_hist = jax.lax.map(
                lambda sb: svr.predict(level, sb), s_pad.reshape(n_blocks, block, M)
            ).reshape(-1)[:cap]
            r_bar = acreps.normalised_rewards(
                r_hist, pubsve.predict(upper, h.s), level_hist, hist_ok
            )
            idx, mask = acreps.select(key_draw, r_bar, hist_ok, hyper.tau, n_upd)
            extra = extra | dict(svr_kkt=s_info.kkt_violation)
            return RewardModels(upper, index, level.beta), idx, mask, extra

        svr_landmarks = None
        if static.svr_landmarks != 0:
            n_landmarks = static.svr_landmarks
            if n_landmarks < 0:
                n_landmarks = svr.default_landmarks(M)
            svr_landmarks = svr.grid_landmarks(n_landmarks, M, dtype)

        def init_state(pol, history):
            models0 = None
            if needs_upper:
                models0 = RewardModels(
                    pubsve.empty(static.pubsve_capacity, M, dtype=dtype),
                    jnp.full(n_svr, -1, jnp.int32),
                    jnp.zeros(n_svr, dtype),
                )
            bandit0 = (
                None if selection == "uniform" else bandit.init(train_contexts.shape[0], dtype)
            )
            return RunState(pol, history, fparams, models0, bandit0)

        def step(state: RunState, key_update, apply):
            """The episodes under the current policy, its test errors, and the update
            (kept only where ``apply``: the run's last step only evaluates).

            With uniform contexts the batch and the test grid go through one
            vectorised call of the reward: a simulator (the arm's MJX rollout) is
            then traced and compiled once per run, not once per call site.
            """
            key_episodes, key_select = jax.random.split(key_update)
            if selection == "uniform":
                u, theta = sample_batch(state, key_episodes)
                s_all = jnp.concatenate([raw(u), k["test_s"]])
                a_all = jnp.concatenate([theta, test_actions(state.policy, fparams, k)])
                r_all = jax.vmap(env.reward_fn)(s_all, a_all)
                r, errors = r_all[:ue], k["test_v"] - r_all[ue:]
                bandit_state, arm_stats = state.bandit, no_arms
            else:
                u, theta, r, bandit_state, arm_stats = sequential_episodes(state, key_episodes)
                errors = context_errors(state.policy, fparams, k)
            learned, metrics = learn(state, u, theta, r, bandit_state, key_select)
            metrics = metrics | arm_stats
            state = jax.tree.map(lambda a, b: jnp.where(apply, a, b), learned, state)
            return state, metrics, errors

        return Parts(
            init_state=init_state,
            step=step,
            learn=learn,
            sample_batch=sample_batch,
            choose=choose,
            observe=observe,
        )

    def cast(hyper: Hyper) -> Hyper:
        dtype = jnp.result_type(float)
        return Hyper(*(jnp.asarray(h, dtype) for h in hyper))

    def parts_of(hyper: Hyper, state: RunState) -> Parts:
        return _parts(cast(hyper), state.feature_params, jnp.result_type(float))

    def init(hyper: Hyper, key: jax.Array) -> tuple[RunState, jax.Array]:
        """The run's initial state and its per-update keys [n_updates]."""
        dtype = jnp.result_type(float)
        hyper = cast(hyper)
        k = consts(dtype)
        key_features, key_updates = jax.random.split(key)
        fparams = features.init(spec, key_features, dtype)
        pol = policy.init(k["mean0"], spec.n_features, hyper.sigma0)
        history = History(
            jnp.zeros((cap, M), dtype),
            jnp.zeros((cap, N), dtype),
            jnp.zeros((cap,), dtype),
            jnp.zeros((), jnp.int32),
        )
        state0 = _parts(hyper, fparams, dtype).init_state(pol, history)
        return state0, jax.random.split(key_updates, static.n_updates)

    def _run(hyper: Hyper, key: jax.Array) -> tuple[RunState, Metrics]:
        state0, update_keys = init(hyper, key)
        parts = parts_of(hyper, state0)

        # n_updates + 1 steps: step i tests policy i; the last step only tests (its
        # update is discarded), so the test grid needs no call site outside the scan.
        def body(carry, xs):
            state, _ = carry
            state, metrics, errors = parts.step(state, *xs)
            return (state, errors), (metrics, jnp.mean(errors))

        n = static.n_updates
        keys = jnp.concatenate([update_keys, update_keys[-1:]])
        apply = jnp.arange(n + 1) < n
        errors0 = jnp.zeros(env.test_contexts.shape[0], jnp.result_type(float))
        # The last step's metrics are dropped; its context errors are the run's final ones.
        (state, errors), (m, test_error) = jax.lax.scan(body, (state0, errors0), (keys, apply))
        m = {name: v[:n] for name, v in m.items()}
        m["test_error"] = test_error
        m["final_context_errors"] = errors
        return state, Metrics(**m)

    def sample_batch(hyper, state, key_update):
        """Uniform contexts: the update's batch (u, θ) and the key of its training set."""
        key_episodes, key_select = jax.random.split(key_update)
        u, theta = parts_of(hyper, state).sample_batch(state, key_episodes)
        return u, theta, key_select

    def choose(hyper, state, b, key_episode):
        return parts_of(hyper, state).choose(state, b, key_episode)

    def observe(hyper, state, b, arm, u, r):
        return parts_of(hyper, state).observe(state, b, arm, u, r)

    def learn(hyper, state, u, theta, r, b, key_select):
        with jax.default_matmul_precision("highest"):
            return parts_of(hyper, state).learn(state, u, theta, r, b, key_select)

    return Core(run, init, sample_batch, choose, observe, learn)


# Bumped when a change of code alters a component's results; part of every sweep
# configuration's hash that uses it, so that ``--resume`` reruns it instead of mixing.
# svr 2: ADMM on the Nyström primal (was FISTA on the dual, 300 steps, 64 landmarks).
# creps 2: damped Newton on the dual (version 1 stalled where the weights collapse).
NUMERICS = {"svr": 2, "creps": 3}


def numerics(static: Static) -> dict:
    """What a configuration's arrays depend on beyond its TOML: versions and defaults
    of the components it uses (every method solves the C-REPS dual)."""
    out = {"creps": NUMERICS["creps"]}
    if static.method != "acreps":
        return out
    svr_fields = ("svr_max_samples", "svr_iters", "svr_landmarks")
    return out | {"svr": NUMERICS["svr"]} | {k: getattr(static, k) for k in svr_fields}


def make_run(static: Static, env: Env):
    """Build ``run(hyper, key) -> (RunState, Metrics)`` for one run (pure, jittable)."""
    return make_core(static, env).run


def episodes(static: Static) -> np.ndarray:
    """Episode count at each entry of ``Metrics.test_error`` (0 = initial policy)."""
    return np.arange(static.n_updates + 1) * static.update_every


def n_updates_for(n_episodes: int, update_every: int) -> int:
    """Updates that fit into ``n_episodes`` (rounded up)."""
    return math.ceil(n_episodes / update_every)
