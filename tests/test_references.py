"""The position references: sine, S-curve, callable and the random task reference against their formulas."""

from __future__ import annotations

import numpy as np
import pytest


def test_the_sine_and_the_s_curve_against_their_formulas_and_their_own_derivatives():
    from twsbr_gym.references import SCurveReference, SineReference

    sine = SineReference(amplitude=0.5, frequency=0.1)  # a period of 10 s
    x, xd, xdd = sine(np.array([0.0, 2.5, 5.0, 7.5, 12.5]))
    np.testing.assert_allclose(x, [0.0, 0.5, 0.0, -0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(xd[0], 0.5 * 2 * np.pi * 0.1, rtol=1e-12)
    curve = SCurveReference(amplitude=2.0, t0=1.0, duration=4.0)
    x, xd, xdd = curve(np.array([0.0, 1.0, 3.0, 5.0, 9.0]))
    np.testing.assert_allclose(x, [0.0, 0.0, 1.0, 2.0, 2.0], atol=1e-12)  # half way at the middle
    np.testing.assert_allclose(xd, [0.0, 0.0, 2.0 / 4.0 * 30 / 16, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(xdd, 0.0, atol=1e-12)
    h = 1e-5
    for ref in (sine, curve):
        t = np.linspace(0.3, 9.7, 40)
        (xp, vp, _), (xm, vm, _), (_, v, a) = ref(t + h), ref(t - h), ref(t)
        np.testing.assert_allclose((xp - xm) / (2 * h), v, atol=1e-6)
        np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-5)


def test_references_answer_in_floats_and_a_callable_is_called_with_float_times():
    from twsbr_gym.references import CallableReference, SCurveReference, SineReference, StepReference, ZeroReference

    t = np.array([0, 1, 2, 3])  # integer times
    seen = []

    def ramp(times):
        seen.append(times.dtype)
        return times // 2, 1, 0  # integers and scalars, broadcast to the times

    for ref in (StepReference(), SineReference(), SCurveReference(), ZeroReference(), CallableReference(ramp)):
        out = ref(t)
        assert [v.dtype for v in out] == [np.float64] * 3 and [v.shape for v in out] == [(4,)] * 3, ref
    assert seen == [np.float64]
    np.testing.assert_array_equal(CallableReference(ramp)(t)[0], [0.0, 0.0, 1.0, 1.0])
    assert CallableReference(ramp).to_dict() == {"name": "callable", "fn": "ramp"}

    class Hold:
        def __call__(self, times):
            return 0.0, 0.0, 0.0

        def __repr__(self):
            return "Hold()"

    assert CallableReference(Hold()).to_dict() == {"name": "callable", "fn": "Hold()"}


def test_the_random_reference_draws_by_its_normalised_weights_and_describes_itself():
    from twsbr_gym.references import RandomReference, SCurveReference, StepReference, make_reference

    rng = np.random.default_rng(0)
    kinds = {type(RandomReference(weights=(1, 1, 0, 0)).sample(rng)) for _ in range(100)}
    assert kinds == {StepReference, SCurveReference}  # weights 1:1 of the four: half steps, half s-curves
    default = RandomReference()
    doc = default.to_dict()
    assert doc == {
        "name": "random",
        "amplitude": [-1.5, 1.5],
        "start": [0.5, 4.0],
        "duration": [1.0, 4.0],
        "sine_amplitude": 0.75,
        "period": [5.0, 20.0],
        "weights": [0.4, 0.2, 0.2, 0.2],
    }
    assert make_reference(doc) == default
    with pytest.raises(ValueError) as info:
        default(np.zeros(2))
    assert str(info.value) == "a random reference is drawn per episode: call sample(rng) for a concrete one"
