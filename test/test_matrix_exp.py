"""The batched matrix exponential against closed forms and scipy's Pade approximant."""

import numpy as np
import pytest
from scipy.linalg import expm

from tether_formation.dynamics.matrix_exp import expm_stack


def test_rotation_generators_give_cos_and_sin():
    # exp([[0, -w], [w, 0]]) is the rotation by w, for small and for many-turn angles.
    angles = np.array([0.0, 1e-6, 0.3, 2.0, 40.0])
    gens = np.zeros((angles.size, 2, 2))
    gens[:, 0, 1], gens[:, 1, 0] = -angles, angles
    out = expm_stack(gens)
    np.testing.assert_allclose(out[:, 0, 0], np.cos(angles), atol=1e-13)
    np.testing.assert_allclose(out[:, 1, 0], np.sin(angles), atol=1e-13)


def test_nilpotent_blocks_are_the_zero_order_hold():
    # exp([[A, B], [0, 0]] h) with A = 0 is [[I, B h], [0, I]]: the held input's effect.
    b = np.arange(6.0).reshape(2, 3)
    block = np.zeros((1, 5, 5))
    block[0, :2, 2:] = b * 0.01
    out = expm_stack(block)[0]
    np.testing.assert_allclose(out[:2, 2:], b * 0.01, rtol=1e-15)
    np.testing.assert_allclose(out[:2, :2], np.eye(2), atol=0.0)


@pytest.mark.parametrize('scale', [1e-3, 0.1, 1.0, 10.0])
def test_matches_scipy_on_random_stacks(scale):
    rng = np.random.default_rng(7)
    m = rng.standard_normal((200, 11, 11)) * scale
    ours, theirs = expm_stack(m), expm(m)
    # Both are accurate to a few hundred ulps of the largest entry at these norms.
    tol = 1e-15 if scale <= 1e-3 else 1e-12
    assert np.max(np.abs(ours - theirs)) / np.max(np.abs(theirs)) < tol
    if scale <= 1.0:
        # exp(M) exp(-M) = I, independently of either implementation, to the rounding of
        # the product: a few ulps of |exp(M)| |exp(-M)| per matrix.
        inverse = expm_stack(-m)
        error = np.abs(ours @ inverse - np.eye(11)).max(axis=(1, 2))
        size = np.abs(ours).sum(axis=2).max(axis=1) * np.abs(inverse).sum(axis=2).max(axis=1)
        assert np.all(error < 64 * np.finfo(float).eps * size)


def test_bad_stacks_are_refused():
    with pytest.raises(ValueError, match='square'):
        expm_stack(np.zeros((3, 2, 4)))
    with pytest.raises(ValueError, match='non-finite'):
        expm_stack(np.full((1, 2, 2), np.nan))
