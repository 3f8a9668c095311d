"""aC-REPS on the catapult, driven from a plain Python loop through ask/tell.

The catapult stands in for any task outside JAX: ``shoot`` is called eagerly,
one shot at a time, exactly as a robot's reading would come in.

    python examples/catapult_ask_tell.py [--episodes 3000]
"""

import argparse

import numpy as np

from jcps import Learner
from jcps.envs import catapult


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--method", default="acreps", choices=["creps", "acreps"])
    args = parser.parse_args()
    learner = Learner(
        context_low=[2.0],
        context_high=[10.0],
        param_low=[0.0, 5.0],  # angle θ, speed v
        param_high=[np.pi / 2, 10.0],
        initial_mean=[np.pi / 4, 7.5],
        method=args.method,
        features="nystroem",
        feature_options=dict(n_components=10, gamma=10.0),
        update_every=200,
        max_episodes=args.episodes,
        hyper=dict(epsilon=0.2, ridge=1e-4, sigma0=1.0),
        algorithm=dict(svr_max_samples=1000),
    )
    targets, best, _ = catapult.best_rewards(21)

    def test_error():
        return float(
            np.mean(
                [best[i] - catapult.shoot(s, learner.mean([s]))[0] for i, s in enumerate(targets)]
            )
        )

    print(f"episode     0: test error {test_error():.3f}")
    for _ in range(args.episodes):
        s, theta = learner.ask()  # a context and the parameters to try there
        reward = catapult.shoot(s, theta)[0]  # run the episode "on the robot"
        if learner.tell(reward) is not None:  # an update happened
            if learner.n_updates_done % 3 == 0:
                print(f"episode {learner.episodes_done:5d}: test error {test_error():.3f}")
    learner.save("catapult_learner.npz")
    print(f"final test error {test_error():.3f}; state saved to catapult_learner.npz")


if __name__ == "__main__":
    main()
