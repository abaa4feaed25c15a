"""The baseline of `irle-bench solver --scipy`: policy iteration with scipy.sparse on an irle
.npz model, as a researcher would write it (exact evaluations by sparse LU, greedy updates
that keep the current action unless another is better by 1e-9 of the scale).

Prints one line: load_s solve_s peak_mib evaluations eval
Usage: python scipy_policy_iteration.py MODEL.npz w1,w2,...
"""

import resource
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def main():
    path, weights = sys.argv[1], np.array([float(v) for v in sys.argv[2].split(",")])
    started = time.perf_counter()
    with np.load(path) as z:
        shape = tuple(int(v) for v in z["shape"])
        transitions = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=shape)
        phi, p0, gamma = z["phi"], z["p0"], float(z["gamma"])
    loaded = time.perf_counter()

    states = p0.shape[0]
    actions = shape[0] // states
    rewards = phi @ weights
    q = rewards.reshape(states, actions)
    policy = np.argmax(q, axis=1)
    identity = sp.identity(states, format="csc")
    evaluations = 0
    while True:
        rows = np.arange(states) * actions + policy
        system = (identity - gamma * transitions[rows]).tocsc()
        values = spla.spsolve(system, rewards[rows])
        evaluations += 1
        q = (rewards + gamma * (transitions @ values)).reshape(states, actions)
        best = q.max(axis=1)
        tolerance = 1e-9 * max(1.0, np.abs(q).max())
        current = q[np.arange(states), policy]
        improve = current < best - tolerance
        if not improve.any():
            break
        policy = np.where(improve, np.argmax(q, axis=1), policy)
    occupancy = spla.spsolve(system.T.tocsc(), p0)
    mu = phi[rows].T @ occupancy
    solved = time.perf_counter()
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"{loaded - started:.3f} {solved - loaded:.3f} {peak_mib:.0f} {evaluations} {weights @ mu:.12f}")


if __name__ == "__main__":
    main()
