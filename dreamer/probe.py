"""Linear probes: how much of the physical state a representation carries, as the R² of a ridge
regression from it, fitted on some samples and scored on others.

The encoder benchmark (``benchmarks/encoder_probe.py``) probes the frozen embedding of one frame;
``python -m dreamer.evaluate … probe=true`` probes the world model's posterior state s_t = (h_t, z_t)
on evaluation episodes, where velocities — which no single frame shows — must have been integrated
by the RSSM. A cartpole policy that spins the pole instead of balancing it may lack the angle or
angular velocity near upright, or have them and not use them: the probe tells these apart.
"""
from __future__ import annotations

import numpy as np

PENALTIES = (1e-1, 1e1, 1e3, 1e4)  # ridge's λ on standardised features, picked per fit


def ridge_r2(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """R² and root-mean-square error per target (columns of y) of ridge regression fitted on the
    training samples, on the test samples. The features are standardised by the training samples,
    and λ is the one of :data:`PENALTIES` that scores best on the last fifth of the training
    samples when fitted on the rest: with samples in time order, a block later in time than what
    it is fitted on, so that neighbouring, nearly equal steps cannot flatter a small λ."""
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-6
    x_train, x_test = (x_train - mu) / sd, (x_test - mu) / sd
    cut = int(0.8 * len(x_train))

    def fit(x, y, lam):
        xb = np.hstack([x, np.ones((len(x), 1))])
        penalty = lam * np.eye(xb.shape[1])
        penalty[-1, -1] = 0  # the intercept is not shrunk
        return np.linalg.solve(xb.T @ xb + penalty, xb.T @ y)

    def errors(w, x, y):
        residual = np.hstack([x, np.ones((len(x), 1))]) @ w - y
        return 1 - (residual ** 2).sum(0) / ((y - y.mean(0)) ** 2).sum(0), np.sqrt((residual ** 2).mean(0))

    lam = max(PENALTIES, key=lambda penalty: errors(fit(x_train[:cut], y_train[:cut], penalty),
                                                     x_train[cut:], y_train[cut:])[0].mean())
    return errors(fit(x_train, y_train, lam), x_test, y_test)


def episode_probe(features: list[np.ndarray], variables: list[dict[str, np.ndarray]]) -> dict:
    """:func:`ridge_r2` from per-step features (one (T, F) array per episode) to named per-step
    variables (one dict of (T,) arrays per episode, the same names in each), fitted on the
    even-numbered episodes and scored on the odd-numbered ones, so that no test step has a
    neighbour in the fit. Needs two episodes at least."""
    if len(features) < 2:
        raise ValueError("a probe fits on some episodes and scores on others: it needs 2 at least")
    names = list(variables[0])
    x = [np.asarray(f, np.float64) for f in features]
    y = [np.stack([v[name] for name in names], -1).astype(np.float64) for v in variables]
    r2, rmse = ridge_r2(np.concatenate(x[0::2]), np.concatenate(y[0::2]),
                        np.concatenate(x[1::2]), np.concatenate(y[1::2]))
    return {"fit_steps": sum(map(len, x[0::2])), "test_steps": sum(map(len, x[1::2])),
            "r2": {name: float(v) for name, v in zip(names, r2)},
            "rmse": {name: float(v) for name, v in zip(names, rmse)}}
