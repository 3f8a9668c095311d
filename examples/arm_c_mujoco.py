"""Ball throwing with the C MuJoCo simulator stepped from Python, learned by ask/tell.

No JAX in the loop: each throw is ``mujoco.mj_step`` on the arm model of jcps
(jcps/assets/arm6.xml), released at 140 ms, flown ballistically to the ground.
The learner sees only (target, DMP weights) -> reward, as with a real arm.

    python examples/arm_c_mujoco.py [--episodes 3000]
"""

import argparse

import jax
import mujoco
import numpy as np

from jcps import Learner, dmp
from jcps.envs import arm


def throw(model, data, weights):
    """One throw in C MuJoCo: the landing point (x, y) of the ball."""
    w = weights.reshape(arm.DMP.n_joints, arm.DMP.n_basis)
    targets = dmp_targets(w)
    mujoco.mj_resetData(model, data)
    data.qpos[:] = targets[0]
    for k in range(1, arm.RELEASE_STEP + 1):
        data.ctrl[:] = targets[k]
        for _ in range(arm.SUBSTEPS):
            mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ball")
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site)
    return arm.landing_point_np(data.site_xpos[site], jacp @ data.qvel)


@jax.jit
def _trajectory(w):
    return dmp.trajectory(arm.DMP, w, arm.START, arm.GOAL)[0]


def dmp_targets(w):
    """The DMP's joint targets at 250 Hz (jcps.dmp; any DMP code would do)."""
    return np.asarray(_trajectory(w.astype(np.float32)), dtype=np.float64)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=3000)
    args = parser.parse_args()
    model = arm.load_model()
    data = mujoco.MjData(model)
    n = arm.DMP.n_weights
    learner = Learner(
        context_low=arm.CONTEXT_LOW,
        context_high=arm.CONTEXT_HIGH,
        param_low=np.full(n, -arm.WEIGHT_LIMIT),
        param_high=np.full(n, arm.WEIGHT_LIMIT),
        initial_mean=arm.initial_weights(),  # the REPS-learned initial throw
        method="acreps",
        features="quadratic",
        update_every=200,
        max_episodes=args.episodes,
        hyper=dict(epsilon=2.0, sigma0=50.0, ridge=1e-4),
        algorithm=dict(svr_max_samples=1000),
    )
    tests = arm.test_contexts(5)

    def test_error():
        return np.mean([np.linalg.norm(throw(model, data, learner.mean(s)) - s) for s in tests])

    print(f"episode     0: mean landing distance {test_error():.3f} m")
    for _ in range(args.episodes):
        target, weights = learner.ask()
        reward = -np.linalg.norm(throw(model, data, weights) - target)
        if learner.tell(reward) is not None:
            print(f"episode {learner.episodes_done:5d}: mean landing distance {test_error():.3f} m")


if __name__ == "__main__":
    main()
