"""A run's settings, grouped by component, and their flat names in experiment files.

Two kinds of input (STYLE: Architecture):

- ``Static`` (frozen dataclass, closed over at trace time): shapes, counts, names,
  iteration budgets and numerical switches. Its component settings are groups:
  ``policy``, ``creps``, ``pubsve``, ``svr``, ``bandit``, ``continuous``.
- ``Hyper`` (NamedTuple of scalars, traced and vmappable): one sub-tuple per
  component: ``policy`` (σ0, ridge, ridge_constant), ``creps`` (ε, η_min), ``acreps`` (τ),
  ``pubsve`` (H, γ, ω), ``svr`` (C, ε), ``bandit`` (the D-UCB's γ, B, ξ, which the
  continuous selection shares), ``continuous`` (its kernel width).

Experiment files name every field flat (``[algorithm] pubsve_capacity``,
``[hyper] svr_C``): the flat name is the group's prefix plus the field's name, and
``FLAT_HYPER`` / ``FLAT_SETTINGS`` are derived from the types below, so the TOML
schema cannot drift from them. ``make_hyper`` and ``make_static`` build the grouped
values from flat names, with an error that names the bad key or value.

Example:
    >>> from jcps.features import FeatureSpec
    >>> hyper = make_hyper(epsilon=0.5, svr_C=2.0)
    >>> hyper.creps.epsilon, hyper.svr.C
    (0.5, 2.0)
    >>> static = make_static(FeatureSpec("quadratic", 1), n_updates=3, update_every=50,
    ...                      method="acreps", pubsve_capacity=32)
    >>> static.pubsve.capacity
    32
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Array, Float

from jcps import bandit
from jcps.features import FeatureSpec

Scalar = Float[Array, ""] | float

# The automatic SVR landmark grid grows as 8^M; above this a run's (L+1)² Cholesky
# factor alone passes 67 MB (M = 5 would need 4.3 GB per run): ask for a number.
MAX_AUTO_LANDMARKS = 4096
PUBSVE_IMPLS = ("xla", "pallas")


# ------------------------------------------------------------ traced groups
class PolicyHyper(NamedTuple):
    sigma0: Scalar = 1.0  # initial exploration σ0 (Σ0 = σ0² I)
    ridge: Scalar = 1e-4  # λ of the weighted fit
    ridge_constant: Scalar = 1.0  # λ's factor on the constant feature


class CrepsHyper(NamedTuple):
    epsilon: Scalar = 1.0  # KL bound ε
    eta_min: Scalar = 1e-8


class AcrepsHyper(NamedTuple):
    tau: Scalar = 10.0  # softmax temperature of the training-set draw


class PubsveHyper(NamedTuple):
    H: Scalar = 100.0  # offset weight
    gamma: Scalar = 0.0  # RBF width of PUBSVE and SVR; 0: γ = 10·d̄
    omega: Scalar = 1.0  # SOR relaxation


class SvrHyper(NamedTuple):
    C: Scalar = 1.0
    epsilon: Scalar = 0.1


class ContinuousHyper(NamedTuple):
    width: Scalar = 100.0  # RBF width w of the progress model on normalised contexts


class Hyper(NamedTuple):
    """Traced, vmappable hyperparameters of every component (scalars, or arrays under
    vmap); a component that a run does not use ignores its group."""

    policy: PolicyHyper = PolicyHyper()
    creps: CrepsHyper = CrepsHyper()
    acreps: AcrepsHyper = AcrepsHyper()
    pubsve: PubsveHyper = PubsveHyper()
    svr: SvrHyper = SvrHyper()
    bandit: bandit.DUCB = bandit.DUCB()
    continuous: ContinuousHyper = ContinuousHyper()


# group name: (its type, the prefix of its flat names)
HYPER_GROUPS = {
    "policy": (PolicyHyper, ""),
    "creps": (CrepsHyper, ""),
    "acreps": (AcrepsHyper, ""),
    "pubsve": (PubsveHyper, ""),
    "svr": (SvrHyper, "svr_"),
    "bandit": (bandit.DUCB, "ducb_"),
    "continuous": (ContinuousHyper, "continuous_"),
}
FLAT_HYPER = {
    prefix + name: (group, name)
    for group, (kind, prefix) in HYPER_GROUPS.items()
    for name in kind._fields
}
# The range of every traced value, by flat name (checked eagerly, never inside jit).
HYPER_RULES = {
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
    "continuous_width": (lambda v: v > 0, "> 0"),
}
assert len(FLAT_HYPER) == sum(len(k._fields) for k, _ in HYPER_GROUPS.values()), (
    "two traced values share a flat name: give one group a prefix"
)
assert set(HYPER_RULES) == set(FLAT_HYPER), "every traced value needs a range rule"


def make_hyper(**flat) -> Hyper:
    """``Hyper`` from flat names (``epsilon``, ``svr_C``, ``ducb_gamma``, …); the
    others keep their defaults. Raises ValueError naming an unknown name."""
    unknown = sorted(set(flat) - set(FLAT_HYPER))
    if unknown:
        raise ValueError(f"unknown hyperparameter(s) {unknown}; known: {sorted(FLAT_HYPER)}")
    groups = {g: {} for g in HYPER_GROUPS}
    for name, value in flat.items():
        group, key = FLAT_HYPER[name]
        groups[group][key] = value
    return Hyper(**{g: HYPER_GROUPS[g][0](**v) for g, v in groups.items()})


def flat_hyper(hyper: Hyper) -> dict[str, Any]:
    """The inverse of ``make_hyper``: {flat name: value}."""
    return {name: getattr(getattr(hyper, g), k) for name, (g, k) in FLAT_HYPER.items()}


def check_hyper(hyper: Hyper) -> None:
    """Eager validation: raise ValueError naming the first bad value (before compiling)."""
    for name, value in flat_hyper(hyper).items():
        arr = np.asarray(value, dtype=float)
        rule, text = HYPER_RULES[name]
        bad = ~(np.isfinite(arr) & rule(arr))
        if np.any(bad):
            raise ValueError(f"hyperparameter {name} must be finite and {text}, got {arr[bad][0]}")


# ------------------------------------------------------------ static groups
def _positive_ints(obj, prefix: str, names: tuple[str, ...], low: int = 1) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"{prefix}{name} must be an integer >= {low}, got {value!r}")


@dataclass(frozen=True)
class PolicySettings:
    covariance_mean: str = "old"  # Σ around the old policy's mean or the new (SPEC §1)

    def __post_init__(self):
        if self.covariance_mean not in ("old", "new"):
            raise ValueError(
                f"covariance_mean must be 'old' or 'new', got {self.covariance_mean!r}"
            )


@dataclass(frozen=True)
class CrepsSettings:
    dual_iters: int = 20  # Newton iterations of the dual

    def __post_init__(self):
        _positive_ints(self, "", ("dual_iters",))


@dataclass(frozen=True)
class PubsveSettings:
    capacity: int = 64  # support vectors carried between fits
    max_sweeps: int = 5  # the SOR budget of full sweeps
    tol: float = 1e-4  # and its stopping rule
    impl: str = "xla"  # "xla" (a fori_loop) or "pallas" (one GPU kernel): same maths
    active_sweeps: int = 50  # before each full sweep, sweeps over the support vectors
    active_size: int = 32  # how many support vectors those cover (the first by index)

    def __post_init__(self):
        _positive_ints(self, "pubsve_", ("capacity", "max_sweeps", "active_size"))
        _positive_ints(self, "pubsve_", ("active_sweeps",), low=0)
        tol = self.tol
        if isinstance(tol, bool) or not isinstance(tol, int | float) or not 0 < tol < math.inf:
            raise ValueError(f"pubsve_tol must be a finite number > 0, got {tol!r}")
        if self.impl not in PUBSVE_IMPLS:
            raise ValueError(f"pubsve_impl must be one of {PUBSVE_IMPLS}, got {self.impl!r}")


@dataclass(frozen=True)
class SvrSettings:
    max_samples: int = 5000  # the uniform subsample of the history (a reservoir)
    iters: int = 50  # ADMM steps per fit (warm-started)
    landmarks: int = -1  # Nyström landmarks; 0: the exact kernel; −1: automatic

    def __post_init__(self):
        _positive_ints(self, "svr_", ("max_samples", "iters"))
        if isinstance(self.landmarks, bool) or not isinstance(self.landmarks, int):
            raise ValueError(
                f"svr_landmarks must be an integer >= 0, or -1 (automatic), got {self.landmarks!r}"
            )
        if self.landmarks < -1:
            raise ValueError(
                f"svr_landmarks must be an integer >= 0, or -1 (automatic), got {self.landmarks!r}"
            )


@dataclass(frozen=True)
class BanditSettings:
    n_training_contexts: int = 17  # K, evenly spaced over the box (a grid for M > 1)
    intrinsic_reward: str = "monotonic_progress"  # ρ: beyond V̂ (the paper), or others

    def __post_init__(self):
        _positive_ints(self, "", ("n_training_contexts",))
        if self.intrinsic_reward not in bandit.INTRINSIC_REWARDS:
            raise ValueError(
                f"unknown intrinsic_reward {self.intrinsic_reward!r}; "
                f"choose one of {bandit.INTRINSIC_REWARDS}"
            )


@dataclass(frozen=True)
class ContinuousSettings:
    candidates: int = 256  # uniform candidate contexts per episode
    memory: int = 1000  # episodes the progress model remembers (a ring buffer)

    def __post_init__(self):
        _positive_ints(self, "continuous_", ("candidates", "memory"))


SETTINGS_GROUPS = {
    "policy": (PolicySettings, ""),
    "creps": (CrepsSettings, ""),
    "pubsve": (PubsveSettings, "pubsve_"),
    "svr": (SvrSettings, "svr_"),
    "bandit": (BanditSettings, ""),
    "continuous": (ContinuousSettings, "continuous_"),
}
FLAT_SETTINGS = {
    prefix + f.name: (group, f.name)
    for group, (kind, prefix) in SETTINGS_GROUPS.items()
    for f in fields(kind)
}
assert len(FLAT_SETTINGS) == sum(len(fields(k)) for k, _ in SETTINGS_GROUPS.values()), (
    "two settings share a flat name: give one group a prefix"
)
_FLAT_TYPES = {"int": int, "float": float, "str": str}


def settings_types() -> dict[str, type]:
    """{flat [algorithm] key: its type}: the experiment file's schema."""
    out = {"n_samples_per_update": int}
    for name, (group, key) in FLAT_SETTINGS.items():
        kind = SETTINGS_GROUPS[group][0]
        out[name] = _FLAT_TYPES[next(f.type for f in fields(kind) if f.name == key)]
    return out


@dataclass(frozen=True)
class Static:
    """Shapes, counts, names and numerical switches, closed over at trace time.

    Args:
        features: the context feature map.
        n_updates: policy updates per run.
        update_every: episodes between two updates (the first after this many).
        method: a name of ``jcps.methods.REGISTRY`` (``creps``, ``acreps``).
        context_selection: a name of ``jcps.selection.REGISTRY`` (``uniform``,
            ``active``, ``round_robin``).
        n_samples_per_update: N_upd, the training-set size.
        dtype: the run's float type; None: JAX's default float.
        policy, creps, pubsve, svr, bandit, continuous: the components' settings.
    """

    features: FeatureSpec
    n_updates: int
    update_every: int
    method: str = "creps"
    context_selection: str = "uniform"
    n_samples_per_update: int = 200
    dtype: str | None = None
    policy: PolicySettings = field(default_factory=PolicySettings)
    creps: CrepsSettings = field(default_factory=CrepsSettings)
    pubsve: PubsveSettings = field(default_factory=PubsveSettings)
    svr: SvrSettings = field(default_factory=SvrSettings)
    bandit: BanditSettings = field(default_factory=BanditSettings)
    continuous: ContinuousSettings = field(default_factory=ContinuousSettings)

    def __post_init__(self):
        from jcps import methods, selection, svr

        for name in ("n_updates", "update_every", "n_samples_per_update"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.method not in methods.REGISTRY:
            raise ValueError(f"unknown method {self.method!r}; choose one of {methods.NAMES}")
        if self.context_selection not in selection.REGISTRY:
            raise ValueError(
                f"unknown context_selection {self.context_selection!r}; "
                f"choose one of {selection.NAMES}"
            )
        for module in (methods.get(self.method), selection.get(self.context_selection)):
            check = getattr(module, "check", None)  # settings the module cannot use
            if check is not None:
                check(self)
        if self.dtype not in (None, "float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        M = self.features.n_context_dims
        uses_svr = "svr" in methods.get(self.method).numerics(self)
        if uses_svr and self.svr.landmarks == -1:
            n_landmarks = svr.default_landmarks(M)
            if n_landmarks > MAX_AUTO_LANDMARKS:
                raise ValueError(
                    f"{self.method} on {M}-D contexts would use 8^{M} = {n_landmarks} SVR "
                    f"landmarks (a {(n_landmarks + 1) ** 2 * 4 / 1e9:.1f} GB factor per "
                    f"run); set svr_landmarks <= {MAX_AUTO_LANDMARKS} explicitly"
                )

    @property
    def n_episodes(self) -> int:
        return self.n_updates * self.update_every

    @property
    def history_capacity(self) -> int:
        return max(self.n_episodes, self.n_samples_per_update)

    @property
    def needs_upper(self) -> bool:
        """Whether a run fits PUBSVE's V̂: its method or its context selection reads it."""
        from jcps import methods, selection

        chosen = selection.get(self.context_selection)
        return methods.get(self.method).needs_upper(self) or chosen.needs_upper(self)


def make_static(
    features: FeatureSpec,
    n_updates: int,
    update_every: int,
    method: str = "creps",
    context_selection: str = "uniform",
    dtype: str | None = None,
    **flat,
) -> Static:
    """``Static`` from flat [algorithm] names (``dual_iters``, ``pubsve_capacity``,
    ``svr_landmarks``, ``n_training_contexts``, …). Raises ValueError naming a bad one."""
    unknown = sorted(set(flat) - set(FLAT_SETTINGS) - {"n_samples_per_update"})
    if unknown:
        raise ValueError(
            f"unknown setting(s) {unknown}; known: "
            f"{[*sorted(FLAT_SETTINGS), 'n_samples_per_update']}"
        )
    groups = {g: {} for g in SETTINGS_GROUPS}
    top = {}
    for name, value in flat.items():
        if name == "n_samples_per_update":
            top[name] = value
            continue
        group, key = FLAT_SETTINGS[name]
        groups[group][key] = value
    built = {g: SETTINGS_GROUPS[g][0](**v) for g, v in groups.items()}
    return Static(
        features,
        n_updates,
        update_every,
        method=method,
        context_selection=context_selection,
        dtype=dtype,
        **top,
        **built,
    )
