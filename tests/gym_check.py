"""The Gymnasium side of tests/gym.rs.

    python gym_check.py write NAME FILE      writes NAME's model as FILE (.npz) with its natural
                                             features; prints the weights of the environment's
                                             own reward over them, as JSON
    python gym_check.py check NAME POLICY    exits 0 if POLICY (a JSON list: an action per state
                                             of the model) is optimal for the environment's own
                                             reward, by value iteration on env.unwrapped.P

NAME is taxi or frozenlake. The check knows nothing of irle: it solves the environment's reward
with the environment's own dynamics.
"""

import json
import sys

import gymnasium as gym

from irle_evaluator.models import write_npz

# Each environment: its id, discount, natural features of a transition, their names, and the
# weights that make <w, features> the environment's reward.
ENVIRONMENTS = {
    "taxi": (
        "Taxi-v4",
        0.99,
        lambda s, a, n, r, t: (r == 20, r == -10, 1.0),
        ["delivered", "illegal", "step"],
        # 20 for a delivery, -10 for an illegal move, -1 for any other step.
        [21.0, -9.0, -1.0],
    ),
    "frozenlake": (
        "FrozenLake-v1",
        0.95,
        lambda s, a, n, r, t: (r == 1, bool(t) and r == 0, 1.0),
        ["goal", "hole", "step"],
        # 1 for reaching the goal, nothing else.
        [1.0, 0.0, 0.0],
    ),
}


def values(P, gamma, policy=None, sweeps=100000, tolerance=1e-12):
    """State values of the environment's reward: optimal (policy None) or of `policy`."""
    V = [0.0] * len(P)
    for _ in range(sweeps):
        change = 0.0
        for s in range(len(P)):
            actions = [policy[s]] if policy is not None else range(len(P[s]))
            best = max(
                sum(p * (r + (0.0 if t else gamma * V[n])) for p, n, r, t in P[s][a])
                for a in actions
            )
            change = max(change, abs(best - V[s]))
            V[s] = best
        if change < tolerance:
            return V
    raise RuntimeError("value iteration did not converge")


def main():
    command, name, argument = sys.argv[1], sys.argv[2], sys.argv[3]
    env_id, gamma, features, names, weights = ENVIRONMENTS[name]
    env = gym.make(env_id)
    if command == "write":
        write_npz(env, argument, features, gamma=gamma, feature_names=names)
        print(json.dumps(weights))
        return 0
    model = env.unwrapped
    policy = json.loads(argument)[: len(model.P)]
    p0 = model.initial_state_distrib
    best, ours = values(model.P, gamma), values(model.P, gamma, policy)
    start = lambda V: sum(p * v for p, v in zip(p0, V))
    gap = start(best) - start(ours)
    print(json.dumps({"optimal": start(best), "learned": start(ours), "gap": gap}))
    return 0 if gap <= 1e-9 * max(1.0, abs(start(best))) else 1


if __name__ == "__main__":
    sys.exit(main())
