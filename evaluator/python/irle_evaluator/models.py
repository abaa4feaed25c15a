"""Models from discrete environments, for `irle-simulator --mdp NAME=FILE.npz`.

A discrete environment in Gymnasium's style exposes its dynamics as ``env.unwrapped.P``:
``P[state][action]`` is a list of ``(probability, next_state, reward, terminated)``. This
module writes that as irle's NumPy model (docs/mdp-format.md), with features the user chooses:

    import gymnasium as gym
    from irle_evaluator.models import write_npz

    env = gym.make("Taxi-v4")
    def features(state, action, next_state, reward, terminated):
        return (reward == 20, reward == -10, 1.0)      # delivered, illegal, a step
    write_npz(env, "taxi.npz", features, gamma=0.99,
              feature_names=["delivered", "illegal", "step"])

Each feature must be in [0, 1]; a state-action pair's features are their expectation over its
transitions. A transition that terminates leads to an extra absorbing state, ``end``, where
every action stays and every feature is 0, as the episode's end is for the reward. Only numpy
is needed (``pip install numpy``); the environment's package is the user's.
"""

from irle_evaluator import MAX_FEATURES

__all__ = ["write_npz", "transitions"]


def transitions(env):
    """The environment's dynamics: ``P[state][action]`` of ``env.unwrapped`` (or of ``env``)."""
    model = getattr(env, "unwrapped", env)
    dynamics = getattr(model, "P", None)
    if dynamics is None:
        raise ValueError("the environment has no P (state -> action -> transitions): not a discrete model")
    return model, dynamics


def _initial(model, n_states, np):
    """The initial distribution: the model's ``initial_state_distrib``, else uniform."""
    p0 = getattr(model, "initial_state_distrib", None)
    if p0 is None:
        return np.full(n_states, 1.0 / n_states)
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1)
    if p0.shape != (n_states,) or not np.all(np.isfinite(p0)) or p0.min() < 0 or p0.sum() <= 0:
        raise ValueError(f"initial_state_distrib is not a distribution over {n_states} states")
    return p0 / p0.sum()


def _count(n, noun):
    """`n` and `noun`, plural unless `n` is 1."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _row(dynamics, state, action, features, k, end):
    """One state-action pair: its successors (merged, sorted) and expected features."""
    successors = {}
    phi = [0.0] * k if k else None
    for probability, next_state, reward, terminated in dynamics[state][action]:
        call = f"features({state}, {action}, {next_state}, {reward}, {terminated})"
        given = features(state, action, next_state, reward, terminated)
        try:
            f = [float(x) for x in given]
        except (TypeError, ValueError) as error:
            raise ValueError(f"{call} = {given!r}: not a sequence of numbers ({error})") from None
        if phi is None:
            if not 1 <= len(f) <= MAX_FEATURES:
                raise ValueError(f"{call} = {f}: 1 to {MAX_FEATURES} features were expected")
            k, phi = len(f), [0.0] * len(f)
        if len(f) != k or any(not (0.0 <= x <= 1.0) for x in f):
            raise ValueError(f"{call} = {f}: expected {_count(k, 'number')} in [0, 1]")
        target = end if terminated else int(next_state)
        successors[target] = successors.get(target, 0.0) + float(probability)
        phi = [total + probability * x for total, x in zip(phi, f)]
    return sorted(successors.items()), phi


def write_npz(env, path, features, gamma=0.99, feature_names=None, state_names=None, action_names=None):
    """Writes the dynamics of the discrete environment `env` as irle's ``.npz`` model at `path`.

    `features(state, action, next_state, reward, terminated)` gives the features of one
    transition (numbers in [0, 1]); `gamma` is the discount factor in (0, 1). The names (of
    the features, the states and the actions) are what a person judging in the browser or at
    the terminal is shown (`irle-evaluator --web --mdp NAME=FILE`); by default "feature i",
    "s<state>" and "a<action>". Returns the number of features.
    """
    import numpy as np

    if not 0.0 < gamma < 1.0:
        raise ValueError(f"gamma {gamma} is not in (0, 1)")
    model, dynamics = transitions(env)
    n_states = len(dynamics)
    n_actions = len(dynamics[0])
    end = n_states
    rows, indices, data, phis = [0], [], [], []
    k = 0
    for state in range(n_states):
        if len(dynamics[state]) != n_actions:
            raise ValueError(f"state {state} has {len(dynamics[state])} actions, state 0 has {n_actions}")
        for action in range(n_actions):
            successors, phi = _row(dynamics, state, action, features, k, end)
            k = len(phi)
            indices.extend(target for target, _ in successors)
            data.extend(probability for _, probability in successors)
            rows.append(len(indices))
            phis.append(phi)
    for _ in range(n_actions):
        # The end of an episode: absorbing, worth nothing.
        indices.append(end)
        data.append(1.0)
        rows.append(len(indices))
        phis.append([0.0] * k)
    p0 = np.append(_initial(model, n_states, np), 0.0)
    names = {}
    if feature_names is not None:
        if len(feature_names) != k:
            raise ValueError(f"{_count(len(feature_names), 'feature name')} for {_count(k, 'feature')}")
        names["feature_names"] = np.array(feature_names)
    states = list(state_names) if state_names is not None else [f"s{s}" for s in range(n_states)]
    if len(states) != n_states:
        raise ValueError(f"{_count(len(states), 'state name')} for {_count(n_states, 'state')}")
    names["state_names"] = np.array(states + ["end"])
    if action_names is not None:
        if len(action_names) != n_actions:
            raise ValueError(f"{_count(len(action_names), 'action name')} for {_count(n_actions, 'action')}")
        names["action_names"] = np.array(action_names)
    np.savez(
        path,
        data=np.array(data, dtype=np.float64),
        indices=np.array(indices, dtype=np.int64),
        indptr=np.array(rows, dtype=np.int64),
        shape=np.array([(n_states + 1) * n_actions, n_states + 1], dtype=np.int64),
        format="csr",
        phi=np.array(phis, dtype=np.float64),
        p0=p0,
        gamma=np.float64(gamma),
        **names,
    )
    return k
