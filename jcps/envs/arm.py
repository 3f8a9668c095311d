"""Ball throwing with a 6-DOF arm: DMP joint targets, MuJoCo MJX physics (docs/algorithms.md §7.3).

The arm (``jcps/envs/assets/arm6.xml``: shoulder yaw and pitch, elbow, three wrist
joints, about 1 m of reach on a 1 m pedestal, facing +y) starts at rest in the
start pose; position actuators track the DMP's joint targets, one target per
4 ms control step (the one the DMP reaches at the end of the step), held over
``SUBSTEPS`` physics steps of 2 ms. At ``RELEASE_TIME`` = 140 ms the ball leaves
the hand with the ball site's position and velocity (its Jacobian times q̇) and
flies without drag to the ground (z = 0), in closed form. Reward
r = −‖landing point − target‖; targets s ∈ [−3, 3] × [3, 6] m; 60 parameters,
the DMP weights (6 joints × 10 basis functions), with start and goal fixed.

Nothing after the release changes the reward, and XLA cannot drop the iterations
of a loop whose results are unused, so the reward path stops stepping at the
release; ``throw`` runs the whole 200 ms movement (figures, the C MuJoCo check).

``release_state_c`` steps the C simulator on the same model in float64: the
reference that the MJX rollout is tested against, and the simulator that the
ask/tell example drives from plain Python.

Inside jit a non-finite weight vector gets the finite penalty ``PENALTY``.
"""

from __future__ import annotations

import contextlib
import functools
import io
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps.envs import dmp
from jcps.envs.base import Env

ASSETS = Path(__file__).resolve().parent / "assets"
MODEL_PATH = ASSETS / "arm6.xml"
INITIAL_WEIGHTS_PATH = ASSETS / "arm6_initial_weights.npy"
JOINTS = ("shoulder_yaw", "shoulder_pitch", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")
DMP = dmp.DMPSpec(n_joints=6)
RELEASE_TIME = 0.14
RELEASE_STEP = round(RELEASE_TIME / DMP.dt)  # control steps before the release (35)
SUBSTEPS = 2  # physics steps of 2 ms per 4 ms control step
GRAVITY = 9.81
# Hand-chosen start and goal poses of an overhand throw (radians, JOINTS order).
START = np.array([0.0, 1.2, 1.2, 0.0, 0.5, 0.0])
GOAL = np.array([0.0, 0.8, 0.0, 0.0, -0.5, 0.0])
CONTEXT_LOW = np.array([-3.0, 3.0])
CONTEXT_HIGH = np.array([3.0, 6.0])
WEIGHT_LIMIT = 1.0e4  # the action box: |w| ≤ this (far beyond any useful weight)
PENALTY = -100.0  # finite reward of a non-finite weight vector inside jit
TEST_GRID = 11  # 11 × 11 test targets
SIMULATORS = ("auto", "mjx", "c")  # auto: MJX on accelerators, C MuJoCo on CPUs


def load_model():
    """The C MuJoCo model (``mujoco.MjModel``) of the arm."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    if model.opt.timestep * SUBSTEPS != DMP.dt:
        raise ValueError(f"{MODEL_PATH}: timestep × {SUBSTEPS} must equal {DMP.dt} s")
    return model


def initial_weights() -> np.ndarray:
    """The initial throw's DMP weights (60,), learned by ``fit_initial_throw``."""
    if not INITIAL_WEIGHTS_PATH.exists():
        return np.zeros(DMP.n_weights)
    return np.load(INITIAL_WEIGHTS_PATH)


def joint_targets(w_flat, start=START, goal=GOAL):
    """The DMP's joint positions [n_steps + 1, 6] for weights (60,), joint-major."""
    w = jnp.reshape(w_flat, (DMP.n_joints, DMP.n_basis))
    y, _ = dmp.trajectory(DMP, w, jnp.asarray(start, w.dtype), jnp.asarray(goal, w.dtype))
    return y


# For the host-side callers (``release_state_c``: examples, figures, tests): called
# eagerly, the DMP's integration dispatched op by op took ~0.1 s a throw on the CPU,
# some 300 times C MuJoCo's own stepping to the release (~0.3 ms).
_joint_targets_jit = jax.jit(joint_targets)


def landing_point(pos, vel):
    """Where a ball released at pos [3] with velocity vel [3] meets z = 0 (x, y)."""
    z = jnp.maximum(pos[2], 0.0)
    t = (vel[2] + jnp.sqrt(vel[2] ** 2 + 2 * GRAVITY * z)) / GRAVITY
    return pos[:2] + vel[:2] * t


def _mjx():
    """``mujoco.mjx``, imported without the two "Failed to import warp" lines that
    mujoco-mjx prints to stdout where the Warp backend is not installed (jcps uses
    MJX's JAX backend only)."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


@functools.lru_cache(maxsize=4)
def _sim(dtype_name: str):
    import mujoco

    mjx = _mjx()
    model = load_model()
    dtype = jnp.dtype(dtype_name)
    with jax.ensure_compile_time_eval():  # built once, outside any trace
        mx = mjx.put_model(model)
        mx = jax.tree.map(
            lambda x: (
                x.astype(dtype)
                if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating)
                else x
            ),
            mx,
        )

    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ball")
    return mx, site, int(model.site_bodyid[site])


def _rollout(w_flat, n_control_steps: int):
    """MJX rollout: (qpos per control step [n+1, 6], ball position [3], velocity [3])."""
    # MJX mixes bool and float arrays (mass-matrix masks): trace it under standard
    # promotion even where the caller asked for strict.
    with jax.numpy_dtype_promotion("standard"):
        return _rollout_mjx(w_flat, n_control_steps)


def _rollout_mjx(w_flat, n_control_steps: int):
    mjx = _mjx()
    mx, site, body = _sim(jnp.dtype(w_flat.dtype).name)
    targets = joint_targets(w_flat)
    d = mjx.make_data(mx)
    d = d.replace(qpos=targets[0].astype(d.qpos.dtype))

    def control_step(d, target):
        d = d.replace(ctrl=target)
        # A loop, not SUBSTEPS copies of mjx.step: one traced step compiles ~30 % faster
        # (issue 18: 25 s -> 18 s for the vmapped rollout on the 2-core CPU).
        d = jax.lax.fori_loop(0, SUBSTEPS, lambda _, d: mjx.step(mx, d), d)
        return d, d.qpos

    d, qpos = jax.lax.scan(control_step, d, targets[1 : n_control_steps + 1])
    d = mjx.com_pos(mx, mjx.kinematics(mx, d))
    pos = d.site_xpos[site]
    jacp, _ = mjx.jac(mx, d, pos, body)
    vel = jacp.T @ d.qvel
    return jnp.concatenate([targets[:1], qpos]), pos, vel


@jax.jit
def release_state(w_flat):
    """Ball position and velocity at the release (MJX), for weights (60,).

    Jitted on its own: JAX traces it once per dtype and reuses the trace in every
    program that calls it (the six configurations of a sweep, both methods), instead
    of tracing MJX's step again in each; XLA inlines it, so the arrays are the same."""
    _, pos, vel = _rollout(w_flat, RELEASE_STEP)
    return pos, vel


@functools.lru_cache(maxsize=1)
def _c_pool():
    import os

    import mujoco

    model = load_model()
    return model, [mujoco.MjData(model) for _ in range(os.cpu_count() or 1)]


def release_states_c(targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C MuJoCo on all cores (``mujoco.rollout``): targets [..., ≥ 36, 6] -> pos, vel [..., 3].

    ``targets`` are the DMP's joint targets from t = 0; the first is the start pose.
    """
    import mujoco
    from mujoco import rollout

    model, datas = _c_pool()
    lead = targets.shape[:-2]
    t = np.asarray(targets, np.float64).reshape(-1, *targets.shape[-2:])
    n = t.shape[0]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    data = datas[0]
    mujoco.mj_resetData(model, data)
    state0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    init = np.tile(state0, (n, 1))
    nq = model.nq
    init[:, 1 : 1 + nq] = t[:, 0]  # FULLPHYSICS: time, qpos, qvel, act, ...
    control = np.repeat(t[:, 1 : RELEASE_STEP + 1], SUBSTEPS, axis=1)
    state, _ = rollout.rollout(model, datas, init, control)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ball")
    pos, vel, jacp = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((3, model.nv))
    for i in range(n):
        mujoco.mj_setState(model, data, state[i, -1], spec)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, None, site)
        pos[i], vel[i] = data.site_xpos[site], jacp @ data.qvel
    return pos.reshape(*lead, 3), vel.reshape(*lead, 3)


def release_state_host(w_flat):
    """``release_state`` through the C simulator (``jax.pure_callback``): the fast
    path on CPUs, where XLA runs the vmapped MJX step ~70x slower than C MuJoCo.
    The two agree to 1e-9 in float64 (tests/test_arm.py)."""
    targets = joint_targets(w_flat)[: RELEASE_STEP + 1]
    out = jax.ShapeDtypeStruct((3,), w_flat.dtype)

    def host(t):
        pos, vel = release_states_c(np.asarray(t))
        return pos.astype(t.dtype), vel.astype(t.dtype)

    return jax.pure_callback(host, (out, out), targets, vmap_method="expand_dims")


def throw(w_flat):
    """The whole 200 ms movement: qpos [51, 6], ball release pos, vel, landing (x, y)."""
    q_full, _, _ = _rollout(w_flat, DMP.n_steps)
    _, pos, vel = _rollout(w_flat, RELEASE_STEP)
    return q_full, pos, vel, landing_point(pos, vel)


def make_reward(simulator: str = "mjx"):
    """r(s, w) = −‖landing point − s‖ for one target s (2,) and weights (60,)."""
    if simulator not in SIMULATORS[1:]:
        raise ValueError(f"arm: simulator must be one of {SIMULATORS}, got {simulator!r}")
    release = release_state if simulator == "mjx" else release_state_host

    def reward(s, w_flat):
        # Full float32 products: a GPU's default TF32 would change the rollout (and
        # the tests compare MJX with the C simulator at float32 tolerance).
        with jax.default_matmul_precision("highest"):
            ok = jnp.all(jnp.isfinite(w_flat))
            w = jnp.where(ok, jnp.clip(w_flat, -WEIGHT_LIMIT, WEIGHT_LIMIT), 0.0)
            pos, vel = release(w)
            r = -jnp.linalg.norm(landing_point(pos, vel) - s)
            return jnp.where(ok & jnp.isfinite(r), r, PENALTY)

    return reward


def release_state_c(model, w_flat, n_control_steps: int = RELEASE_STEP):
    """The same rollout in the C simulator (float64): ball position, velocity, qpos."""
    import mujoco

    targets = np.asarray(_joint_targets_jit(jnp.asarray(w_flat)), dtype=np.float64)
    data = mujoco.MjData(model)
    data.qpos[:] = targets[0]
    qpos = [targets[0].copy()]
    for k in range(1, n_control_steps + 1):
        data.ctrl[:] = targets[k]
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
        qpos.append(data.qpos.copy())
    mujoco.mj_forward(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ball")
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site)
    return data.site_xpos[site].copy(), jacp @ data.qvel, np.array(qpos)


def landing_point_np(pos, vel) -> np.ndarray:
    """NumPy twin of ``landing_point`` (for the C simulator's path)."""
    z = max(float(pos[2]), 0.0)
    t = (vel[2] + np.sqrt(vel[2] ** 2 + 2 * GRAVITY * z)) / GRAVITY
    return np.asarray(pos[:2]) + np.asarray(vel[:2]) * t


def flight_time(pos, vel) -> float:
    """Seconds from the release at pos [3] with velocity vel [3] to z = 0."""
    z = max(float(pos[2]), 0.0)
    return float((vel[2] + np.sqrt(vel[2] ** 2 + 2 * GRAVITY * z)) / GRAVITY)


def throw_record(w_flat, model=None, n_flight: int = 60) -> dict[str, np.ndarray]:
    """One throw replayed in C MuJoCo (float64), as the figures store and render it.

    Args:
        w_flat: DMP weights (60,).
        model: the arm's ``mujoco.MjModel`` (loaded if None).
        n_flight: points of the ballistic flight, equally spaced in time.

    Returns:
        ``qpos`` [51, 6] (joint positions per 4 ms control step, the start pose
        first), ``release_step``, ``dt`` (the control period), ``release_pos``,
        ``release_vel`` [3], ``flight`` [n_flight, 3] (the ball from the release
        to the ground), ``flight_time`` (s) and ``landing`` (x, y).
    """
    model = load_model() if model is None else model
    pos, vel, _ = release_state_c(model, w_flat)
    _, _, qpos = release_state_c(model, w_flat, DMP.n_steps)
    t_land = flight_time(pos, vel)
    t = np.linspace(0.0, t_land, n_flight)[:, None]
    flight = pos + vel * t + np.array([0.0, 0.0, -0.5 * GRAVITY]) * t**2
    return dict(
        qpos=qpos,
        release_step=np.array(RELEASE_STEP),
        dt=np.array(DMP.dt),
        release_pos=pos,
        release_vel=vel,
        flight=flight,
        flight_time=np.array(t_land),
        landing=landing_point_np(pos, vel),
    )


def figure_data() -> dict[str, dict[str, np.ndarray]]:
    """Fig. 4(a): the initial throw (``throw_record``), the joint chain's positions
    at every control step (the stick figure drawn where no OpenGL context can be
    made) and the target area.
    """
    import mujoco

    model = load_model()
    data = mujoco.MjData(model)
    record = throw_record(initial_weights(), model)
    chain = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
        for b in ("base", "upper_arm", "forearm", "wrist", "hand")
    ]
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ball")
    frames = []
    for q in record["qpos"]:  # body and site positions depend on qpos only
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        frames.append(np.vstack([data.xpos[chain], data.site_xpos[site]]))
    return {
        "arm_throw": dict(
            record,
            frames=np.array(frames),  # [51, 6, 3]: base … hand, then the ball
            context_low=CONTEXT_LOW,
            context_high=CONTEXT_HIGH,
        )
    }


def test_contexts(n: int = TEST_GRID) -> np.ndarray:
    """The n × n grid of test targets over the target area."""
    gx, gy = np.meshgrid(
        np.linspace(CONTEXT_LOW[0], CONTEXT_HIGH[0], n),
        np.linspace(CONTEXT_LOW[1], CONTEXT_HIGH[1], n),
        indexing="ij",
    )
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def dims(test_grid: int = TEST_GRID, simulator: str = "auto") -> tuple[int, int]:
    """(context, action) dimensions, without loading the model."""
    return len(CONTEXT_LOW), DMP.n_weights


def switches(backend: str, test_grid: int = TEST_GRID, simulator: str = "auto") -> dict:
    """The numerical switches that ``make``'s arguments leave to the backend, resolved:
    ``simulator="auto"`` is MJX unless the backend is a CPU (sweeps record it)."""
    if simulator == "auto":
        simulator = "c" if backend == "cpu" else "mjx"
    return {"simulator": simulator}


def make(test_grid: int = TEST_GRID, simulator: str = "auto") -> Env:
    """The throwing benchmark; the test error is the mean landing distance (V(s) = 0).

    ``simulator``: "mjx" (pure JAX, any backend), "c" (C MuJoCo through a host
    callback) or "auto": MJX unless the default backend is a CPU.
    """
    if test_grid < 2:
        raise ValueError(f"arm: test_grid must be at least 2, got {test_grid}")
    if simulator not in SIMULATORS:
        raise ValueError(f"arm: simulator must be one of {SIMULATORS}, got {simulator!r}")
    simulator = switches(jax.default_backend(), simulator=simulator)["simulator"]
    s_test = test_contexts(test_grid)
    n = DMP.n_weights
    return Env(
        name="arm",
        context_low=CONTEXT_LOW.copy(),
        context_high=CONTEXT_HIGH.copy(),
        action_low=np.full(n, -WEIGHT_LIMIT),
        action_high=np.full(n, WEIGHT_LIMIT),
        initial_mean=initial_weights(),
        test_contexts=s_test,
        test_optimum=np.zeros(len(s_test)),
        reward_fn=make_reward(simulator),
        params=dict(start=START, goal=GOAL, release_time=RELEASE_TIME, simulator=simulator),
        figure_data=figure_data,
    )
