"""Property-based tests (hypothesis): random valid plants, payloads, forces, states and actions
never give a non-finite observation without terminating, never leave the observation space, and
keep single == vector."""

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import twsbr_gym
from twsbr_gym.uncertainty import Actuator, Force, ParameterMismatch, Payload, SensorNoise
from twsbr_gym.vector_env import TWSBRVectorEnv

finite = dict(allow_nan=False, allow_infinity=False)
plant = st.fixed_dictionaries(
    {
        "body_mass": st.floats(0.5, 50, **finite),
        "wheel_mass": st.floats(0, 5, **finite),
        "com_height": st.floats(0.02, 1.5, **finite),
        "wheel_radius": st.floats(0.01, 0.5, **finite),
        "body_inertia": st.floats(1e-3, 5, **finite),
        "max_voltage": st.floats(1, 200, **finite),
        "payload_mass": st.floats(0, 20, **finite),
        "payload_position": st.floats(-2, 3, **finite),
    }
)
models = st.lists(
    st.one_of(
        st.builds(
            Force,
            profile=st.sampled_from(["step", "pulse", "impulse", "sine", "gusts"]),
            amplitude=st.floats(-1e4, 1e4, **finite),
            start=st.floats(0, 2, **finite),
            duration=st.floats(0, 3, **finite),
            point=st.sampled_from(["top", "com", "axle"]),
        ),
        st.builds(ParameterMismatch, relative=st.floats(0, 0.5, **finite)),
        st.builds(SensorNoise, std=st.floats(0, 1, **finite)),
        st.builds(
            Actuator, voltage_limit=st.floats(0.5, 50, **finite), dead_zone=st.floats(0, 3, **finite), delay=st.integers(0, 3)
        ),
        st.builds(Payload, mass=st.floats(0, 10, **finite), position=st.floats(-1, 2, **finite)),
    ),
    max_size=4,
    unique_by=lambda m: m.kind if m.kind != "force" else id(m),
)
state = st.lists(st.floats(-0.45, 0.45, **finite), min_size=4, max_size=4)
actions = st.lists(st.floats(-1e6, 1e6, **finite), min_size=1, max_size=60)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plant, models, state, actions, st.integers(0, 2**31 - 1))
@example(
    p={
        "body_mass": 1.0,
        "wheel_mass": 0.0,
        "com_height": 1.0,
        "wheel_radius": 0.5,
        "body_inertia": 1.0,
        "max_voltage": 1.0,
        "payload_mass": 0.0,
        "payload_position": 0.0,
    },
    ms=[
        Force(profile="step", amplitude=0.0, start=0.0, duration=0.0, point="top"),
        ParameterMismatch(relative=0.0),
        SensorNoise(std=1.0),
    ],
    s=[0.0, 0.0, 0.0, 0.0],
    acts=[0.0],
    seed=44938612,
)  # noise read theta < -pi
def test_env_never_leaves_its_space_and_equals_the_vector_env(p, ms, s, acts, seed):
    single = twsbr_gym.TWSBREnv(uncertainties=ms, **p)
    vec = TWSBRVectorEnv(1, uncertainties=ms, **p)
    o1, _ = single.reset(seed=seed, options={"state": s})
    o2, _ = vec.reset(seed=seed, options={"state": s})
    assert single.observation_space.contains(o1)
    np.testing.assert_allclose(o1, o2[0], rtol=1e-12, atol=1e-12)
    for a in acts:
        o1, r1, term, trunc, info = single.step(np.array([a]))
        o2, r2, term2, _, _ = vec.step(np.array([[a]]))
        assert single.observation_space.contains(o1), o1
        assert np.all(np.isfinite(o1)) and np.isfinite(r1)
        np.testing.assert_allclose(o1, o2[0], rtol=1e-9, atol=1e-9)
        assert r1 == pytest.approx(float(r2[0]), rel=1e-9, abs=1e-12)  # the same reward, blown-up steps too
        assert term == term2[0]
        if term:
            assert info["fallen"] or info["lost"] or info["numerical_blowup"]
            assert r1 == 0.0 or not info["fallen"]
            break
