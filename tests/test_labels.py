import math

import numpy as np
import pytest

from safex_cli.safety.labels import safety_labels, safety_of_steps

EPS = 1e-10


def test_single_transition_episode():
    # N = 1: s_0 gets log(1+eps)/log(1+eps) * 1/500 = 1/500, s_1 (final) gets 0.
    np.testing.assert_allclose(safety_labels(1), [1 / 500, 0.0], rtol=1e-6)


def test_two_transition_episode():
    labels = safety_labels(2)
    assert labels[0] == pytest.approx(2 / 500, rel=1e-6)  # i = 0
    assert labels[1] == pytest.approx(math.log(1 + EPS) / math.log(2 + EPS) * 2 / 500, rel=1e-3)
    assert labels[1] < 1e-12  # i = N-1 is almost 0
    assert labels[2] == 0.0


def test_full_episode():
    labels = safety_labels(500)
    assert labels[0] == pytest.approx(1.0, rel=1e-6)  # i = 0, N = C
    # i = N-1 = 499: log(1+eps)/log(500) * 1
    assert labels[499] == pytest.approx(math.log(1 + EPS) / math.log(500 + EPS), rel=1e-3)
    # the middle, by hand: log(250)/log(500)
    assert labels[250] == pytest.approx(math.log(250) / math.log(500), rel=1e-6)
    assert labels[500] == 0.0


@pytest.mark.parametrize("n", [1, 2, 7, 100, 500])
def test_range_and_monotone(n):
    labels = safety_labels(n)
    assert labels.shape == (n + 1,)
    assert labels.min() >= 0 and labels.max() <= n / 500 + 1e-7
    assert np.all(np.diff(labels) <= 0)  # later states are less safe


def test_constants_change_labels():
    np.testing.assert_allclose(safety_labels(10, c=10.0)[0], 1.0, rtol=1e-6)
    assert safety_labels(10, c=10.0)[5] != safety_labels(10, c=500.0)[5]


def test_elementwise_matches_episode_labels():
    steps = np.array([0, 3, 9, 10])
    np.testing.assert_allclose(safety_of_steps(steps, np.full(4, 10)), safety_labels(10)[steps])


def test_the_formula_reading_labels_a_terminated_episodes_final_state():
    from safex_cli.safety.labels import terminal_label

    # log(eps) / log(N + eps) * N / C at i = N: strongly negative, growing with N
    assert terminal_label(97) == pytest.approx(math.log(EPS) / math.log(97) * 97 / 500)
    assert terminal_label(97) == pytest.approx(-0.976, abs=1e-3)
    assert terminal_label(500) == pytest.approx(-3.705, abs=1e-3)
    # N = 1: the literal value is about -4.6e8; the denominator is taken at N = 2
    assert math.log(EPS) / math.log(1 + EPS) / 500 < -4e8
    assert terminal_label(1) == pytest.approx(math.log(EPS) / math.log(2) / 500)
    formula = safety_labels(5, terminal="formula")
    np.testing.assert_array_equal(formula[:5], safety_labels(5)[:5])  # s_0..s_4 alike
    assert formula[5] == pytest.approx(terminal_label(5)) and safety_labels(5)[5] == 0
    # a truncated episode did not fall: its final state is 0 under either reading
    assert safety_labels(5, terminal="formula", terminated=False)[5] == 0
    with pytest.raises(ValueError):
        safety_labels(5, terminal="literal")
