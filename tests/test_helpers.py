"""The shared test helpers against closed-form derivatives (so a broken helper cannot pass the other tests)."""
from typing import NamedTuple

import numpy as np
import pytest

from helpers import assert_close, central_difference, directional_derivative, fd_steps


class P(NamedTuple):
    a: np.ndarray
    b: float


def test_central_difference_jacobian_layout_and_accuracy():
    f = lambda x: np.array([x[0] ** 2 * x[1], np.sin(x[1]), np.exp(x[0])])
    x = np.array([0.7, -1.3])
    J = np.array([[2 * x[0] * x[1], x[0] ** 2], [0.0, np.cos(x[1])], [np.exp(x[0]), 0.0]])
    assert_close(central_difference(f, x, eps=1e-5), J, rtol=1e-9, atol=1e-10)


def test_central_difference_of_a_pytree_and_relative_steps():
    f = lambda p: np.sum(p.a ** 3) * p.b
    p = P(np.array([[1.0, -2.0], [0.5, 3.0]]), 2.0)
    g = central_difference(f, p, eps=1e-6, min_scale=1e-3)
    assert_close(g, P(3 * p.a ** 2 * p.b, np.sum(p.a ** 3)), rtol=1e-8, what="grad")
    assert_close(fd_steps(p, 1e-6, min_scale=1.0).a, 1e-6 * np.array([[1.0, 2.0], [1.0, 3.0]]), rtol=1e-15)


def test_directional_derivative():
    f = lambda p: np.sum(np.cos(p.a)) + p.b ** 2
    p, v = P(np.array([0.1, 0.2]), 1.5), P(np.array([1.0, -2.0]), 0.5)
    expected = -np.sin(0.1) * 1.0 + np.sin(0.2) * 2.0 + 2 * 1.5 * 0.5
    assert abs(directional_derivative(f, p, v, eps=1e-5) - expected) < 1e-9


def test_assert_close_fails_and_names_the_leaf():
    assert_close([1.0, 2.0], np.array([1.0, 2.0 + 1e-9]), rtol=1e-8)
    with pytest.raises(AssertionError, match=r"gains\.b"):
        assert_close(P(np.ones(2), 1.0), P(np.ones(2), 1.1), rtol=1e-3, what="gains")
    with pytest.raises(AssertionError):
        assert_close(np.ones(3), np.ones(3) + 1e-6, rtol=1e-7)
    with pytest.raises(AssertionError, match="shape"):
        assert_close(np.ones(3), np.ones((1, 3)))  # no silent broadcasting
    assert_close(np.ones(3), 1.0)  # a scalar desired value broadcasts
    assert_close(np.array([True, False]), np.array([1, 0]))  # flags compare as numbers
