"""Ball throwing with the C MuJoCo simulator stepped from Python, learned by ask/tell.

No MJX in the loop: each throw is C MuJoCo (``mujoco.mj_step``) on the arm model of jcps
(jcps/envs/assets/arm6.xml), released at 140 ms, flown ballistically to the ground.
The learner sees only (target, DMP weights) -> reward, as with a real arm.

    python examples/arm_c_mujoco.py [--episodes 3000]
"""

import argparse

import numpy as np

from jcps import Learner
from jcps.envs import arm


def throw(model, weights):
    """One throw in C MuJoCo: the landing point (x, y) of the ball.

    ``arm.release_state_c`` steps the C simulator (``mujoco.mj_step``) from Python
    up to the release; a robot would run the throw here instead."""
    pos, vel, _ = arm.release_state_c(model, weights)
    return arm.landing_point_np(pos, vel)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=3000)
    args = parser.parse_args()
    model = arm.load_model()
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
        return np.mean([np.linalg.norm(throw(model, learner.mean(s)) - s) for s in tests])

    print(f"episode     0: mean landing distance {test_error():.3f} m")
    for _ in range(args.episodes):
        target, weights = learner.ask()
        reward = -np.linalg.norm(throw(model, weights) - target)
        if learner.tell(reward) is not None:
            print(f"episode {learner.episodes_done:5d}: mean landing distance {test_error():.3f} m")


if __name__ == "__main__":
    main()
