"""Every refusal of the references, the uncertainty models and MPSO, with its exact message (one
line naming the argument and what is allowed), and the values on the limits that are allowed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tuners.optimizers.mcs import MCS
from tuners.optimizers.mpso import MPSO
from twsbr_gym.references import CallableReference, RandomReference, SCurveReference, SineReference, StepReference
from twsbr_gym.uncertainty import Actuator, Normal, Payload, UncertaintySet, model_from_dict

INF, NAN = float("inf"), float("nan")
WEIGHTS = "random reference weights must be four numbers >= 0 (step, s-curve, sine, zero) with a positive sum, got "
TYPE_KEY = "an uncertainty model needs a 'type' key, one of ['payload', 'force', 'mismatch', 'noise', 'actuator']; got "
DELAY = "actuator delay must be an integer number of steps in [0, 100], got "
LIMIT = "actuator voltage_limit must be > 0 V (a uniform's low too; no normal), got "

REFUSALS = [
    (lambda: SineReference(amplitude=INF), "reference parameter amplitude must be finite, got inf"),
    (lambda: SineReference(frequency=0.0), "sine frequency must be > 0 Hz, got 0.0"),
    (lambda: SineReference(frequency=NAN), "reference parameter frequency must be finite, got nan"),
    (lambda: SCurveReference(amplitude=NAN), "reference parameter amplitude must be finite, got nan"),
    (lambda: SCurveReference(t0=INF), "reference parameter t0 must be finite, got inf"),
    (lambda: SCurveReference(duration=0.0), "s-curve duration must be > 0 s, got 0.0"),
    (lambda: SCurveReference(duration=INF), "reference parameter duration must be finite, got inf"),
    (lambda: StepReference(t0=NAN), "reference parameter t0 must be finite, got nan"),
    (lambda: CallableReference(3), "reference must be a name or a callable, got 3"),
    (lambda: CallableReference(lambda t: (t,))(np.zeros(2)),
     "a callable reference must return (x_ref, x_ref_dot, x_ref_ddot) broadcastable to the shape of t; "
     "got (array([0., 0.]),)"),
    (lambda: RandomReference(amplitude=5), "random reference amplitude must be a pair [low, high], got 5"),
    (lambda: RandomReference(amplitude=(INF, 1.0)),
     "random reference amplitude must be a pair with finite low <= high, got [inf, 1.0]"),
    (lambda: RandomReference(amplitude=(0.0, INF)),
     "random reference amplitude must be a pair with finite low <= high, got [0.0, inf]"),
    (lambda: RandomReference(start=(2.0, 1.0)), "random reference start must be a pair with finite low <= high, "
                                                "got [2.0, 1.0]"),
    (lambda: RandomReference(duration=(0.0, 1.0)), "random reference duration must be a pair with 0 < low <= high, "
                                                   "got [0.0, 1.0]"),
    (lambda: RandomReference(period=(-1.0, 1.0)), "random reference period must be a pair with 0 < low <= high, "
                                                  "got [-1.0, 1.0]"),
    (lambda: RandomReference(sine_amplitude=NAN), "reference parameter sine_amplitude must be finite, got nan"),
    (lambda: RandomReference(weights=(1, 1, 1)), WEIGHTS + "(1, 1, 1)"),
    (lambda: RandomReference(weights="abcd"), WEIGHTS + "'abcd'"),
    (lambda: RandomReference(weights=(0, 0, 0, 0)), WEIGHTS + "(0, 0, 0, 0)"),
    (lambda: RandomReference(weights=(1, INF, 0, 0)), WEIGHTS + "(1, inf, 0, 0)"),
    (lambda: RandomReference(weights=(1, -0.1, 0, 0)), WEIGHTS + "(1, -0.1, 0, 0)"),
    (lambda: Normal(0.0, -1.0), "normal needs a finite mean and std >= 0, got (0.0, -1.0)"),
    (lambda: Normal(NAN, 1.0), "normal needs a finite mean and std >= 0, got (nan, 1.0)"),
    (lambda: Normal(0.0, INF), "normal needs a finite mean and std >= 0, got (0.0, inf)"),
    (lambda: Actuator(voltage_limit=0.0), LIMIT + "0.0"),
    (lambda: Actuator(voltage_limit={"normal": [12, 1]}), LIMIT + "{'normal': [12.0, 1.0]}"),
    (lambda: Actuator(voltage_limit="high"), "actuator voltage_limit: expected a number or {'uniform': [lo, hi]} / "
                                             "{'normal': [mean, std]}, got 'high'"),
    (lambda: Actuator(dead_zone=-0.1), "actuator dead_zone must be >= 0 V, got -0.1"),
    (lambda: Actuator(dead_zone=INF), "actuator dead_zone must be >= 0 V, got inf"),
    (lambda: Actuator(delay=101), DELAY + "101"),
    (lambda: Actuator(delay=1.5), DELAY + "1.5"),
    (lambda: Actuator(delay=-1), DELAY + "-1"),
    (lambda: model_from_dict([1]), TYPE_KEY + "[1]"),
    (lambda: model_from_dict({"mass": 1}), TYPE_KEY + "{'mass': 1}"),
    (lambda: model_from_dict({"type": "payload", "colour": 1}),
     "bad arguments for uncertainty model 'payload': Payload.__init__() got an unexpected keyword argument 'colour'"),
    (lambda: UncertaintySet.from_list({"type": "payload"}), "uncertainties must be a list of models, got "
                                                            "{'type': 'payload'}"),
    (lambda: MPSO([0], [1], c1=-1.0), "c1 must be >= 0, got -1.0"),
    (lambda: MPSO([0], [1], c2=NAN), "c2 must be >= 0, got nan"),
    (lambda: MPSO([0], [1], vmax_fraction=0.0), "vmax_fraction must be > 0, got 0.0"),
    (lambda: MPSO([0], [1], vmax_fraction=INF), "vmax_fraction must be > 0, got inf"),
    (lambda: MCS([0], [1], inertia="up"), "unknown inertia 'up'; allowed: ['step', 'none', 'position']"),
    (lambda: MCS([0], [1], beta=0.0), "beta must be in (0, 2], got 0.0"),
    (lambda: MCS([0], [1], beta=2.5), "beta must be in (0, 2], got 2.5"),
    (lambda: MCS([0], [1], pa=-0.1), "pa must be in [0, 1], got -0.1"),
    (lambda: MCS([0], [1], pa=1.1), "pa must be in [0, 1], got 1.1"),
    (lambda: MCS([0], [1], alpha0=0.0), "alpha0 must be > 0, got 0.0"),
    (lambda: MCS([0], [1], alpha0=INF), "alpha0 must be > 0, got inf"),
]


@pytest.mark.parametrize(("make", "message"), REFUSALS, ids=[m for _, m in REFUSALS])
def test_each_refusal_names_the_argument_and_what_is_allowed(make, message):
    with pytest.raises(ValueError) as info:
        make()
    assert str(info.value) == message


def test_the_values_on_the_limits_are_allowed():
    assert Actuator(delay=100).delay == 100 and isinstance(Actuator(delay=2.0).delay, int)
    assert Actuator(dead_zone=0.0, voltage_limit=1e-3).dead_zone == 0.0
    assert Normal(0.0, 0.0).std == 0.0
    assert MPSO([0], [1], c1=0.0, c2=0.0).settings()["c1"] == 0.0
    assert (MCS([0], [1], beta=2.0, pa=0.0).beta, MCS([0], [1], pa=1.0).pa) == (2.0, 1.0)
    r = RandomReference(duration=(2.0, 2.0), start=(1.0, 1.0), weights=(1, 0, 0, 0), sine_amplitude=-0.5)
    assert r.duration == (2.0, 2.0) and r.weights == (1.0, 0.0, 0.0, 0.0)
    assert r.sine_amplitude == 0.5 and r.to_dict()["sine_amplitude"] == 0.5  # its size; the sign is drawn
    assert RandomReference(period=(1e-3, 1e-3)).period == (1e-3, 1e-3)
    assert math.isinf(Actuator().sample(np.random.default_rng(0), 2)["voltage_limit"][0])
    assert Payload(mass=1.0).kind == "payload"
