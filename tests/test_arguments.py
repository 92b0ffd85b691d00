"""Every refusal of the references, the uncertainty models and MPSO, with its exact message (one
line naming the argument and what is allowed), and the values on the limits that are allowed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twsbr_gym.distributions import Normal, as_distribution
from twsbr_gym.references import CallableReference, RandomReference, SCurveReference, SineReference, StepReference, make_reference
from twsbr_gym.task import RewardWeights
from twsbr_gym.tuners.optimizers.mcs import MCS
from twsbr_gym.tuners.optimizers.mpso import MPSO
from twsbr_gym.uncertainty import Actuator, Force, ParameterMismatch, Payload, SensorNoise, UncertaintySet, model_from_dict

INF, NAN = float("inf"), float("nan")
WEIGHTS = "random reference weights must be four numbers >= 0 (step, s-curve, sine, zero) with a positive sum, got "
KINDS = "['payload', 'force', 'mismatch', 'noise', 'actuator', 'monte-carlo']"
TYPE_KEY = f"an uncertainty model needs a 'type' key, one of {KINDS}; got "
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
    (lambda: StepReference(amplitude=NAN), "reference parameter amplitude must be finite, got nan"),
    (
        lambda: make_reference({"amplitude": 1.0}),
        "unknown reference None; allowed: ['step', 'sine', 's-curve', 'zero', 'random']",
    ),
    (
        lambda: make_reference({"name": "step", "height": 1}),
        "bad parameters for reference 'step': StepReference.__init__() got an unexpected keyword argument 'height'",
    ),
    (lambda: make_reference(3), "unknown reference 3; allowed: ['step', 'sine', 's-curve', 'zero', 'random'] or a callable"),
    (
        lambda: make_reference("ramp"),
        "unknown reference 'ramp'; allowed: ['step', 'sine', 's-curve', 'zero', 'random'] or a callable",
    ),
    (lambda: CallableReference(3), "reference must be a name or a callable, got 3"),
    (
        lambda: CallableReference(lambda t: (t,))(np.zeros(2)),
        "a callable reference must return (x_ref, x_ref_dot, x_ref_ddot) broadcastable to the shape of t; got (array([0., 0.]),)",
    ),
    (lambda: RandomReference(amplitude=5), "random reference amplitude must be a pair [low, high], got 5"),
    (
        lambda: RandomReference(amplitude=(INF, 1.0)),
        "random reference amplitude must be a pair with finite low <= high, got [inf, 1.0]",
    ),
    (
        lambda: RandomReference(amplitude=(0.0, INF)),
        "random reference amplitude must be a pair with finite low <= high, got [0.0, inf]",
    ),
    (lambda: RandomReference(start=(2.0, 1.0)), "random reference start must be a pair with finite low <= high, got [2.0, 1.0]"),
    (
        lambda: RandomReference(duration=(0.0, 1.0)),
        "random reference duration must be a pair with 0 < low <= high, got [0.0, 1.0]",
    ),
    (lambda: RandomReference(period=(-1.0, 1.0)), "random reference period must be a pair with 0 < low <= high, got [-1.0, 1.0]"),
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
    (
        lambda: Actuator(voltage_limit="high"),
        "actuator voltage_limit: expected a number or {'uniform': [lo, hi]} / {'normal': [mean, std]}, got 'high'",
    ),
    (lambda: Actuator(dead_zone=-0.1), "actuator dead_zone must be >= 0 V, got -0.1"),
    (lambda: Actuator(dead_zone=INF), "actuator dead_zone must be >= 0 V, got inf"),
    (lambda: Actuator(delay=101), DELAY + "101"),
    (lambda: Actuator(delay=1.5), DELAY + "1.5"),
    (lambda: Actuator(delay=-1), DELAY + "-1"),
    (lambda: model_from_dict([1]), TYPE_KEY + "[1]"),
    (lambda: model_from_dict({"mass": 1}), TYPE_KEY + "{'mass': 1}"),
    (
        lambda: model_from_dict({"type": "payload", "colour": 1}),
        "bad arguments for uncertainty model 'payload': Payload.__init__() got an unexpected keyword argument 'colour'",
    ),
    (lambda: UncertaintySet.from_list({"type": "payload"}), "uncertainties must be a list of models, got {'type': 'payload'}"),
    (lambda: MPSO([0], [1], c1=-1.0), "c1 must be >= 0, got -1.0"),
    (lambda: MPSO([0], [1], c2=NAN), "c2 must be >= 0, got nan"),
    (lambda: MPSO([0], [1], vmax_fraction=0.0), "vmax_fraction must be > 0, got 0.0"),
    (lambda: MPSO([0], [1], vmax_fraction=INF), "vmax_fraction must be > 0, got inf"),
    (lambda: Payload(mass=-1.0), "payload mass must be >= 0 kg (a distribution's support too), got -1.0"),
    (
        lambda: Payload(mass={"uniform": [-1, 2]}),
        "payload mass must be >= 0 kg (a distribution's support too), got {'uniform': [-1.0, 2.0]}",
    ),
    (lambda: Payload(position=INF), "payload position: value must be finite, got inf"),
    (lambda: Payload(mass="x"), "payload mass: expected a number or {'uniform': [lo, hi]} / {'normal': [mean, std]}, got 'x'"),
    (lambda: Force(profile="kick"), "unknown force profile 'kick'; allowed: ['step', 'pulse', 'impulse', 'sine', 'gusts']"),
    (lambda: Force(point="knee"), "unknown force point 'knee'; allowed: ['top', 'com', 'axle']"),
    (lambda: Force(amplitude=NAN), "force amplitude: value must be finite, got nan"),
    (lambda: Force(duration=-0.1), "force duration must be >= 0 (dt > 0), got -0.1"),
    (lambda: Force(profile="gusts", rate=-1.0), "force rate must be >= 0 (dt > 0), got -1.0"),
    (
        lambda: Force(profile="gusts", rate=1e300),
        "gusts: rate x duration (the expected number of gusts, 1e+299) must be at most 8: an episode holds at most 16 gusts",
    ),
    (lambda: ParameterMismatch(relative=-0.1), "mismatch relative must be in [0, 1) so that factors stay > 0, got -0.1"),
    (lambda: ParameterMismatch(relative=1.0), "mismatch relative must be in [0, 1) so that factors stay > 0, got 1.0"),
    (lambda: ParameterMismatch(relative=NAN), "mismatch relative must be in [0, 1) so that factors stay > 0, got nan"),
    (
        lambda: ParameterMismatch(factors={"colour": 1.1}),
        "unknown plant parameter(s) ['colour']; allowed: ['body_mass', 'wheel_mass', 'wheel_inertia', 'body_inertia', "
        "'com_height', 'wheel_radius', 'torque_constant', 'back_emf_constant', 'resistance', 'gravity']",
    ),
    (lambda: ParameterMismatch(factors={"body_mass": -1.0}), "mismatch factor for body_mass must be > 0, got -1.0"),
    (lambda: ParameterMismatch(parameters=5), "mismatch parameters must be a list of parameter names, got 5"),
    (lambda: ParameterMismatch(factors=[1.1]), "mismatch factors must be a table of parameter: factor, got [1.1]"),
    (lambda: as_distribution("x"), "value: expected a number or {'uniform': [lo, hi]} / {'normal': [mean, std]}, got 'x'"),
    (lambda: Force(profile="gusts", duration=INF), "gusts need a finite duration (the window in which they arrive)"),
    (lambda: SensorNoise(std=-0.1), "sensor noise std must be >= 0, got [-0.1, -0.1, -0.1, -0.1, 0.0, 0.0, 0.0]"),
    (
        lambda: SensorNoise(std={"speed": 0.1}),
        "sensor noise std: unknown observation component(s) ['speed']; allowed: ['x', 'x_dot', 'theta', 'theta_dot', "
        "'x_ref', 'x_ref_dot', 'x_ref_ddot']",
    ),
    (
        lambda: SensorNoise(std=[0.1, 0.2]),
        "sensor noise std: expected a scalar, 4 or 7 values, or a dict by component, got shape (2,)",
    ),
    (lambda: SensorNoise(bias_std=-1.0), "sensor noise bias_std must be >= 0, got [-1.0, -1.0, -1.0, -1.0, 0.0, 0.0, 0.0]"),
    (lambda: SensorNoise(bias=INF), "sensor noise bias must be finite, got [inf, inf, inf, inf, 0.0, 0.0, 0.0]"),
    (lambda: UncertaintySet([Payload(), Payload()]), "at most one payload model per env, got several"),
    (lambda: UncertaintySet([3]), f"expected uncertainty models ({KINDS}), got 3"),
    (lambda: model_from_dict({"type": "wind"}), f"unknown uncertainty model 'wind'; allowed: {KINDS}"),
    (lambda: as_distribution(True, "x"), "x: expected a number or {'uniform': [lo, hi]} / {'normal': [mean, std]}, got True"),
    (lambda: as_distribution({"uniform": [2, 1]}, "x"), "x: uniform needs finite low <= high, got [2.0, 1.0]"),
    (
        lambda: as_distribution({"beta": [1, 2]}, "x"),
        "x: expected a number or {'uniform': [lo, hi]} / {'normal': [mean, std]}, got {'beta': [1, 2]}",
    ),
    *[
        (
            lambda w=w: RewardWeights(**w),
            "reward weights: tilt_scale > 0, tracking_scale > 0, action_weight >= 0 and "
            f"0 <= tracking_weight < 1 are allowed, got {RewardWeights.__name__}({text})",
        )
        for w, text in (
            ({"tilt_scale": 0.0}, "tilt_scale=0.0, action_weight=0.01, tracking_weight=0.8, tracking_scale=0.5"),
            ({"tracking_scale": 0.0}, "tilt_scale=0.5, action_weight=0.01, tracking_weight=0.8, tracking_scale=0.0"),
            ({"action_weight": -0.1}, "tilt_scale=0.5, action_weight=-0.1, tracking_weight=0.8, tracking_scale=0.5"),
            ({"tracking_weight": -0.1}, "tilt_scale=0.5, action_weight=0.01, tracking_weight=-0.1, tracking_scale=0.5"),
            ({"tracking_weight": 1.0}, "tilt_scale=0.5, action_weight=0.01, tracking_weight=1.0, tracking_scale=0.5"),
        )
    ],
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
    assert RewardWeights(action_weight=0.0, tracking_weight=0.0).tracking_weight == 0.0
    assert MPSO([0], [1], c1=0.0, c2=0.0).settings()["c1"] == 0.0
    assert (MCS([0], [1], beta=2.0, pa=0.0).beta, MCS([0], [1], pa=1.0).pa) == (2.0, 1.0)
    r = RandomReference(duration=(2.0, 2.0), start=(1.0, 1.0), weights=(1, 0, 0, 0), sine_amplitude=-0.5)
    assert r.duration == (2.0, 2.0) and r.weights == (1.0, 0.0, 0.0, 0.0)
    assert r.sine_amplitude == 0.5 and r.to_dict()["sine_amplitude"] == 0.5  # its size; the sign is drawn
    assert RandomReference(period=(1e-3, 1e-3)).period == (1e-3, 1e-3)
    assert math.isinf(Actuator().sample(np.random.default_rng(0), 2)["voltage_limit"][0])
    assert Payload(mass=1.0).kind == "payload"


def test_a_result_tuned_at_12_v_is_simulated_at_12_v_and_refused_by_the_24_v_suite(tmp_path, capsys):
    import json as _json

    from twsbr_gym.cli.main import main as _main

    assert (
        _main(
            [
                "tune",
                "--algo",
                "random",
                "--controller",
                "lqr",
                "--iterations",
                "1",
                "--population",
                "4",
                "--max-voltage",
                "12",
                "--out",
                str(tmp_path / "t"),
                "--json",
            ]
        )
        == 0
    )
    capsys.readouterr()
    result = str(tmp_path / "t" / "result.json")
    assert _main(["simulate", "--controller", "lqr", "--params", result, "--out", str(tmp_path / "s"), "--json"]) == 0
    run = _json.loads(capsys.readouterr().out)
    assert (run["max_voltage"], run["max_voltage_source"]) == (12.0, "params")
    assert max(abs(v) for v in _voltages(tmp_path / "s")) <= 12.0 + 1e-9  # the limit acted, not 24 V
    assert (
        _main(
            [
                "simulate",
                "--controller",
                "lqr",
                "--params",
                result,
                "--max-voltage",
                "24",
                "--out",
                str(tmp_path / "s24"),
                "--json",
            ]
        )
        == 0
    )
    run = _json.loads(capsys.readouterr().out)
    assert (run["max_voltage"], run["max_voltage_source"]) == (24.0, "option")  # asked for: taken as given
    assert max(abs(v) for v in _voltages(tmp_path / "s24")) > 12.0  # where 12 V is a real limit
    assert _main(["evaluate", "--controller", "lqr", "--params", result, "--monte-carlo", "4", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert f"--params: {result} was tuned at 12 V; the Monte-Carlo suite judges every policy at 24 V" in err
    assert not (tmp_path / "e").exists()


def _voltages(folder):
    import csv

    with open(folder / "trajectory.csv") as fh:
        return [float(row["voltage"]) for row in csv.DictReader(fh)]


def test_the_one_integer_and_number_check_takes_values_as_given():
    """``True`` is not 1, ``3.0`` is not 3, a numpy integer is an integer; the refusal names the
    argument and its range (the one check the seeds, the suite, the plans and the settings use)."""
    import numpy as np

    from twsbr_gym.errors import InvalidArgument, is_integer, is_number, require_integer

    assert [is_integer(v) for v in (3, np.int64(3), True, np.bool_(True), 3.0, "3", None)] == [
        True,
        True,
        False,
        False,
        False,
        False,
        False,
    ]
    assert [is_number(v) for v in (1, 2.5, np.float32(1), True, "1", None)] == [True, True, True, False, False, False]
    assert require_integer("chunk", np.int64(7), 1, 10) == 7 and type(require_integer("chunk", np.int64(7), 1, 10)) is int
    for bad, message in (
        (0, "chunk: must be an integer in [1, 10], got 0"),
        (True, "chunk: must be an integer in [1, 10], got True"),
        (2.0, "chunk: must be an integer in [1, 10], got 2.0"),
    ):
        with pytest.raises(InvalidArgument) as caught:
            require_integer("chunk", bad, 1, 10)
        assert str(caught.value) == message
    with pytest.raises(InvalidArgument, match=r"^seed: must be an integer in \[0, 2\*\*40\), got -1$"):
        require_integer("seed", -1, 0, 2**40 - 1, span="in [0, 2**40)")
    with pytest.raises(InvalidArgument, match=r"^draws: must be an integer >= 1, got 0$"):
        require_integer("draws", 0, low=1)


# ----------------------------------------------------------------------------- checks written against planted bugs


@pytest.mark.parametrize(
    ("argument", "value", "message"),
    [
        ("payload_mass", -1.0, "payload_mass must be >= 0 kg, got -1.0"),
        ("payload_mass", "heavy", "payload_mass must be >= 0 kg, got 'heavy'"),
        ("payload_mass", [1.0, float("nan")], "payload_mass must be >= 0 kg, got [1.0, nan]"),
        ("payload_position", float("inf"), "payload_position must be finite (a multiple of com_height), got inf"),
        ("payload_position", "top", "payload_position must be finite (a multiple of com_height), got 'top'"),
        ("force_height", -0.1, "force_height must be >= 0 m, got -0.1"),
        ("force_height", [0.2, float("nan")], "force_height must be >= 0 m, got [0.2, nan]"),
        ("substeps", 0, "substeps must be an integer in [1, 1000], got 0"),
        ("substeps", 1001, "substeps must be an integer in [1, 1000], got 1001"),
        ("substeps", True, "substeps must be an integer in [1, 1000], got True"),
        ("substeps", 2.0, "substeps must be an integer in [1, 1000], got 2.0"),
        ("simplified_motor", "yes", "simplified_motor must be True or False, got 'yes'"),
        (
            "initial_tilt",
            {"uniform": [1]},
            "initial_tilt: expected a number or {'uniform': [lo, hi]} / {'normal': [mean, std]}, got {'uniform': [1]}",
        ),
        (
            "initial_tilt",
            {"uniform": [-4, 4]},
            "initial_tilt must lie within the observation bounds +-pi rad (a normal's "
            "mean +- 8 std too), got {'uniform': [-4.0, 4.0]}",
        ),
    ],
)
def test_every_env_argument_is_refused_with_its_own_message(argument, value, message):
    from twsbr_gym.task import EnvConfig

    with pytest.raises(ValueError) as info:
        EnvConfig.build(**{argument: value})
    assert str(info.value) == message
