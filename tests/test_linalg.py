"""The batched matrix exponential against scipy's, on the driveline's own matrices."""

import numpy as np
import scipy.linalg

from ddct_gym.driveline import Driveline
from ddct_gym.linalg import balance, expm


def test_expm_matches_scipy_on_driveline_modes():
    dl = Driveline(1)
    dl.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    for mode in range(3):
        aug = np.zeros((15, 15))
        row = dl._key[0]
        aug[:8, :8], aug[:8, 8:] = dl._tab["a"][row, mode], dl._tab["b"][row, mode]
        for h in (1e-4, 1e-3, 1e-2):
            ours, ref = expm((aug * h)[None])[0], scipy.linalg.expm(aug * h)
            assert np.abs(ours - ref).max() <= 1e-13 * np.abs(ref).max()


def test_expm_is_independent_of_batch_and_takes_a_given_scaling():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 6, 6)) * np.array([0.01, 1.0, 30.0, 300.0])[:, None, None]
    batch = expm(a)
    for i in range(4):
        np.testing.assert_array_equal(batch[i], expm(a[i : i + 1])[0])
        np.testing.assert_allclose(batch[i], scipy.linalg.expm(a[i]), rtol=1e-9, atol=1e-9 * np.abs(batch[i]).max())
    np.testing.assert_array_equal(expm(a * 0.5, balance(a)), expm(a * 0.5, balance(a * 0.5)))
