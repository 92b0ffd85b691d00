"""The TWSBR-v0 contract (docs/env.md)."""

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import twsbr_gym
from twsbr_gym.params import PlantParams, derive
from twsbr_gym.uncertainty import Force
from twsbr_gym.vector_env import TWSBRVectorEnv

pytestmark = pytest.mark.portable  # also run on every other supported Python


def test_make_without_prior_import():
    code = "import gymnasium as gym; e = gym.make('twsbr_gym:TWSBR-v0'); print(e.spec.max_episode_steps)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1000"


def test_spaces_and_start_state():
    env = gym.make("TWSBR-v0")
    assert env.action_space == gym.spaces.Box(-1, 1, (1,), np.float32)
    assert env.observation_space.shape == (7,) and env.observation_space.dtype == np.float64
    high = env.observation_space.high
    assert np.all(np.isfinite(high)) and high[2] >= 1.0 and high[0] >= 10
    tilts = []
    for seed in range(50):
        obs, info = env.reset(seed=seed)
        assert obs[0] == obs[1] == obs[3] == 0.0
        tilts.append(obs[2])
        assert info["tracking_error"] == obs[4] - obs[0]
    assert max(np.abs(tilts)) <= 0.05 and np.std(tilts) > 0.01
    obs2, _ = env.reset(seed=7)
    obs3, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs2, obs3)


def test_gymnasium_check_env_passes_with_render():
    pytest.importorskip("pygame")
    env = gym.make("TWSBR-v0", render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    env.reset(seed=0)
    env.step(np.array([0.5], dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # more than a blank canvas


def test_sb3_check_env_passes():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make("TWSBR-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env, warn=True)


def _spec_step(s, va, force_top, force_axle, c, z, dt=0.01):
    """model.md's equations written out again, independently of twsbr_gym.dynamics."""

    def f(st):
        x, xd, th, thd = st
        omega = xd / c.r - thd
        t2 = c.a * (va - c.Ke * omega)
        fx = t2 / c.r + c.mL * thd**2 * math.sin(th) + force_top + force_axle
        fth = c.mL * c.g * math.sin(th) - t2 + force_top * z * math.cos(th)
        m12 = c.mL * math.cos(th)
        d = c.beta * c.J - m12**2
        return np.array([xd, (c.J * fx - m12 * fth) / d, thd, (c.beta * fth - m12 * fx) / d])

    s = np.asarray(s, dtype=float)
    k1 = f(s)
    k2 = f(s + dt / 2 * k1)
    k3 = f(s + dt / 2 * k2)
    k4 = f(s + dt * k3)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_step_is_one_rk4_step_of_the_spec_equations():

    rng = np.random.default_rng(0)
    for _ in range(40):
        mass, y = rng.uniform(0, 3), rng.uniform(0.5, 2)
        f_top, f_axle = rng.uniform(-30, 30), rng.uniform(-30, 30)
        models = [
            Force(profile="step", amplitude=f_top, start=0.0, point="top"),
            Force(profile="step", amplitude=f_axle, start=0.0, point="axle"),
        ]
        env = twsbr_gym.TWSBREnv(payload_mass=mass, payload_position=y, uncertainties=models)
        s = rng.uniform([-1, -1, -0.3, -1], [1, 1, 0.3, 1])
        env.reset(seed=1, options={"state": s})
        a = rng.uniform(-1.5, 1.5)
        obs, _, _, _, info = env.step(np.array([a], dtype=np.float32))
        va = float(np.clip(np.float32(a), -1, 1)) * 24.0
        expected = _spec_step(s, va, f_top, f_axle, derive(PlantParams(), mass, y), z=0.4)
        np.testing.assert_allclose(obs[:4], expected, rtol=1e-12, atol=1e-14)
        assert info["voltage"] == pytest.approx(va)
        assert info["saturated"] == (abs(np.float32(a)) > 1)
        assert info["force"] == pytest.approx(f_top + f_axle)


def test_termination_truncation_and_info():
    env = gym.make("TWSBR-v0")
    env.reset(seed=0, options={"state": [0, 0, 0.49, 2.0]})
    _, r, term, trunc, info = env.step(np.array([0.0], dtype=np.float32))
    assert term and not trunc and info["fallen"] and r == 0.0 and info["t"] == 0.01
    env.reset(seed=0, options={"state": [-4.999, -1.0, 0.0, 0.0]})
    _, _, term, _, info = env.step(np.array([0.0], dtype=np.float32))
    assert term and info["lost"] and not info["fallen"]
    # a controller that balances reaches the time limit: 1000 steps
    g = np.array([17.3205, 29.5269, 263.1277, 48.3097])
    obs, _ = env.reset(seed=0)
    steps = 0
    while True:
        va = g @ (obs[:4] - [obs[4], obs[5], 0, 0])
        obs, r, term, trunc, info = env.step(np.array([va / 24], dtype=np.float32))
        steps += 1
        assert 0 < r <= 1
        if term or trunc:
            break
    assert trunc and not term and steps == 1000 and info["t"] == pytest.approx(10.0)
    assert abs(info["tracking_error"]) < 0.02


def test_reward_formula():
    from twsbr_gym.task import RewardWeights, reward

    w = RewardWeights()
    assert reward(0.0, 0.0, 0.0, w) == 1.0
    assert reward(0.25, 0.0, 0.0, w) == pytest.approx(0.75)
    assert reward(0.0, 0.0, 0.5, w) == pytest.approx(0.6)
    assert reward(0.0, 1.0, 0.0, w) == pytest.approx(0.99)
    # slope 1.6 per metre at zero error; never saturates
    assert (1 - reward(0.0, 0.0, 1e-6, w)) / 1e-6 == pytest.approx(1.6, rel=1e-4)
    assert reward(0.0, 0.0, 4.0, w) > reward(0.0, 0.0, 4.5, w) > 0.2


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = gym.make("TWSBR-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.unwrapped.step(np.array([bad]))
    venv = gym.make_vec("TWSBR-v0", num_envs=3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\]"):
        venv.step(np.array([[0.0], [bad], [0.1]]))


def test_out_of_range_action_is_clipped_and_flagged():
    env = gym.make("TWSBR-v0").unwrapped
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3.0]))
    assert info["saturated"] and info["voltage"] == 24.0
    _, _, _, _, info = env.step(np.array([-0.5]))
    assert not info["saturated"] and info["voltage"] == -12.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"body_mass": -1.0}, "body_mass must be > 0"),
        ({"wheel_mass": -0.1}, "wheel_mass must be >= 0"),
        ({"wheel_radius": 0.0}, "wheel_radius must be > 0"),
        ({"payload_mass": -2.0}, "payload_mass must be >= 0"),
        ({"reference": "zigzag"}, r"unknown reference 'zigzag'; allowed: \['step', 'sine', 's-curve', 'zero', 'random'\]"),
        ({"bogus": 1.0}, "unknown plant parameter"),
        ({"max_voltage": 0.0}, "max_voltage must be > 0"),
        ({"substeps": 0}, "substeps must be an integer"),
        ({"render_mode": "ascii"}, "render_mode must be one of"),
    ],
)
def test_invalid_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        twsbr_gym.TWSBREnv(**kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gym.make warns of an unknown render_mode first
        with pytest.raises(ValueError, match=match):
            gym.make("TWSBR-v0", **kwargs)


@pytest.mark.parametrize("state", [[0, 0, 0], [0, 0, np.nan, 0], "up", [[0, 0, 0, 0]], [0, 0, 10, 0]])
def test_malformed_state_option(state):
    env = gym.make("TWSBR-v0")
    with pytest.raises(ValueError, match=r"options\['state'\]"):
        env.reset(seed=0, options={"state": state})


def test_unknown_reset_option():
    env = gym.make("TWSBR-v0")
    with pytest.raises(ValueError, match="allowed: \\['state', 'reference'\\]"):
        env.reset(options={"stat": [0, 0, 0, 0]})


@pytest.mark.parametrize("name", ["step", "sine", "s-curve", "zero"])
def test_reference_in_the_observation(name):
    env = gym.make("TWSBR-v0", reference=name).unwrapped
    obs, _ = env.reset(seed=0)
    ref = env.config.reference
    for k in range(1, 300):
        obs, *_ = env.step(np.array([0.0]))
        if _[1] or _[0]:
            break
        np.testing.assert_allclose(obs[4:], [v[0] for v in ref(np.array([k * 0.01]))])


def test_references_have_analytic_derivatives():
    from twsbr_gym.references import make_reference

    t = np.linspace(0, 6, 6001)
    for name in ("sine", "s-curve"):
        r, rd, rdd = make_reference(name)(t)
        np.testing.assert_allclose(np.gradient(r, t)[5:-5], rd[5:-5], atol=2e-5)
        np.testing.assert_allclose(np.gradient(rd, t)[5:-5], rdd[5:-5], atol=1e-3)
    r, rd, _ = make_reference("s-curve")(t)
    assert r[0] == 0 and r[-1] == pytest.approx(1.0) and r[1000] == 0
    step = make_reference("step")(np.array([0.99, 1.0]))
    assert step[0].tolist() == [0.0, 1.0] and not step[1].any()
    env = gym.make("TWSBR-v0", reference=lambda tt: (0.3 * tt, 0.3 + 0 * tt, 0 * tt)).unwrapped
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.array([0.0]))
    assert obs[4] == pytest.approx(0.003) and obs[5] == pytest.approx(0.3)


def test_render_without_pygame_message(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake(name, *args, **kwargs):
        if name.startswith("pygame"):
            raise ImportError("no pygame")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    env = gym.make("TWSBR-v0", render_mode="rgb_array")
    env.reset(seed=0)
    hint = r"the render extra: pip install -c constraints.txt -e '\.\[render\]'"
    with pytest.raises(gym.error.DependencyNotInstalled, match=hint):
        env.render()


# ----------------------------------------------------------------------------- vector env
def test_make_vec_returns_the_native_env():
    venv = gym.make_vec("TWSBR-v0", num_envs=5)
    assert isinstance(venv, TWSBRVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = venv.reset(seed=3)
    assert obs.shape == (5, 7) and venv.observation_space.contains(obs)
    sync = gym.make_vec("TWSBR-v0", num_envs=2, vectorization_mode="sync")
    assert isinstance(sync, SyncVectorEnv)


def _compare(native, sync, actions_fn, steps, same_step):
    o1, i1 = native.reset(seed=11)
    o2, i2 = sync.reset(seed=11)
    np.testing.assert_allclose(o1, o2, rtol=1e-12, atol=1e-12)
    resets = 0
    for k in range(steps):
        act = actions_fn(o1, k)
        r1 = native.step(act)
        r2 = sync.step(act)
        np.testing.assert_allclose(r1[0], r2[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(r1[1], r2[1], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(r1[2], r2[2])
        np.testing.assert_array_equal(r1[3], r2[3])
        done = r1[2] | r1[3]
        resets += done.sum()
        if same_step and done.any():
            np.testing.assert_array_equal(r1[4]["_final_obs"], r2[4]["_final_obs"])
            for i in np.flatnonzero(done):
                np.testing.assert_allclose(r1[4]["final_obs"][i], r2[4]["final_obs"][i], rtol=1e-12, atol=1e-12)
        for key in ("voltage", "tracking_error", "payload_mass"):
            m = r2[4].get(f"_{key}", np.zeros(0, bool))
            if m.any():
                np.testing.assert_allclose(r1[4][key][m], r2[4][key][m], rtol=1e-12, atol=1e-12)
        o1 = r1[0]
    return resets


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_equals_single_envs(mode):
    n = 6
    payload = np.array([0.0, 0.5, 1.0, 2.0, 0.0, 3.0])
    position = np.array([1.0, 1.5, 0.5, 1.5, 1.0, 1.0])
    native = TWSBRVectorEnv(n, autoreset_mode=mode, payload_mass=payload, payload_position=position, max_episode_steps=150)
    sync = SyncVectorEnv(
        [
            (lambda i=i: gym.wrappers.TimeLimit(twsbr_gym.TWSBREnv(payload_mass=payload[i], payload_position=position[i]), 150))
            for i in range(n)
        ],
        autoreset_mode=mode,
    )
    g = np.array([17.3205, 29.5269, 263.1277, 48.3097])
    rng = np.random.default_rng(0)

    def policy(obs, k):  # LQR for most, random kicks so that some fall
        va = (obs[:, :4] - np.c_[obs[:, 4], obs[:, 5], 0 * obs[:, :2]]) @ g / 24
        va[:2] += rng.uniform(-2, 2, 2) * (k % 97 > 60)
        return va[:, None]

    resets = _compare(native, sync, policy, 420, mode == AutoresetMode.SAME_STEP)
    assert resets >= n * 2  # truncations and falls crossed several resets


def test_start_tilts_of_many_autoresets_are_the_single_envs_own():
    """Plain sub-envs draw their start tilts in blocks of 64 ahead: over 150 autoresets, an
    unseeded reset and a reseed, sub-env i's tilts are those of a single env seeded 7 + i."""
    from twsbr_gym.episodes import TILT_BLOCK

    n, episodes = 3, 150
    assert episodes > 2 * TILT_BLOCK
    venv = TWSBRVectorEnv(n, max_episode_steps=2)
    obs, _ = venv.reset(seed=7)
    got = [[float(t)] for t in obs[:, 2]]
    done = np.zeros(n, dtype=bool)
    while len(got[0]) < episodes:
        obs, _, term, trunc, _ = venv.step(np.zeros((n, 1)))
        for i in np.flatnonzero(done):
            got[i].append(float(obs[i, 2]))
        done = term | trunc
    obs, _ = venv.reset()  # no seed: each generator goes on
    tail = obs[:, 2].tolist()
    obs, _ = venv.reset(seed=3)  # a reseed starts a new block
    reseeded = obs[:, 2].tolist()
    for i in range(n):
        single = twsbr_gym.TWSBREnv()
        expected = [float(single.reset(seed=7 + i)[0][2])] + [float(single.reset()[0][2]) for _ in range(episodes)]
        assert got[i][:episodes] == expected[:episodes]
        assert tail[i] == expected[len(got[i])]
        assert reseeded[i] == float(single.reset(seed=3 + i)[0][2])


def test_reset_mask_resets_only_the_masked():
    venv = TWSBRVectorEnv(4)
    obs, _ = venv.reset(seed=0)
    for _ in range(5):
        obs, *_ = venv.step(np.zeros((4, 1)))
    mask = np.array([True, False, True, False])
    new, info = venv.reset(options={"reset_mask": mask})
    assert np.all(new[mask, 1] == 0) and np.all(new[~mask] == obs[~mask])
    assert info["_t"].tolist() == mask.tolist()
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.zeros(4, bool)})
    fresh = TWSBRVectorEnv(4)  # a first reset that leaves sub-envs out: they still autoreset later
    fresh.reset(seed=1, options={"reset_mask": mask})
    resets = 0
    for _ in range(200):
        *_, term, trunc, _ = fresh.step(np.ones((4, 1)))
        resets += int((term | trunc)[~mask].sum())
    assert resets >= 2


def test_vector_state_option_and_bad_input():
    venv = TWSBRVectorEnv(3)
    obs, _ = venv.reset(seed=0, options={"state": [[0, 0, 0.1, 0], [0, 0, 0.0, 0], [1, 0, 0, 0]]})
    assert obs[:, 2].tolist() == [0.1, 0.0, 0.0] and obs[2, 0] == 1
    with pytest.raises(ValueError, match="shape"):
        venv.reset(options={"state": np.zeros((2, 4))})
    with pytest.raises(ValueError, match="num_envs"):
        TWSBRVectorEnv(0)
    with pytest.raises(ValueError, match=r"payload_mass must be a number or an array of shape \(3,\)"):
        TWSBRVectorEnv(3, payload_mass=np.ones(2))


@pytest.mark.parametrize(
    "scenarios", [["nominal", "push", "noisy", "hard-12v", "delay", "mismatch"], ["nominal"]], ids=["uncertain", "plain"]
)
def test_fast_step_paths_equal_the_numpy_path(monkeypatch, scenarios):
    """The compiled step on numba's threads, the compiled serial loop and the numpy path give the
    same numbers (1e-12) on a batch large enough for the parallel kernel, with forces, noise,
    actuator limits, delays and autoresets in play; plain sub-envs autoreset inside the step."""
    from twsbr_gym import kernels

    n = kernels.PARALLEL_MIN_ENVS + 40

    def run(numba_on: str, parallel_min: int):
        monkeypatch.setenv("TWSBR_NUMBA", numba_on)
        monkeypatch.setattr(kernels, "PARALLEL_MIN_ENVS", parallel_min)
        env = TWSBRVectorEnv(n, scenario=scenarios, max_episode_steps=120)
        obs, _ = env.reset(seed=5)
        rng = np.random.default_rng(1)
        out = [obs]
        for _ in range(300):
            obs, rew, term, trunc, info = env.step(rng.uniform(-1.2, 1.2, (n, 1)))
            out += [obs, rew[:, None], term[:, None], trunc[:, None]]
            out += [info[key][:, None] for key in ("tracking_error", "t", "voltage", "saturated", "force")]
        return np.concatenate(out, axis=1)

    reference = run("0", n + 1)
    if not kernels.numba_available():
        pytest.skip("numba not installed")
    for parallel_min in (n + 1, 1):
        np.testing.assert_allclose(run("1", parallel_min), reference, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("scenario", ["nominal", "push", "noisy", "hard-12v", "delay", "mismatch"])
def test_the_single_envs_compiled_period_is_its_python_period_bit_for_bit(monkeypatch, scenario):
    """The single env steps one compiled call a period (numba) or the same text on Python floats
    (``TWSBR_NUMBA=0``): the same observations, rewards, ends and info, bit for bit, through
    pushes, noise, the amplifier's limits, delays and resets."""
    from twsbr_gym import kernels

    def run(numba_on: str):
        monkeypatch.setenv("TWSBR_NUMBA", numba_on)
        env = gym.make("TWSBR-v0", scenario=scenario)
        obs, _ = env.reset(seed=3)
        rng = np.random.default_rng(2)
        out = [obs]
        for _ in range(400):
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1.3, 1.3, 1).astype(np.float32))
            values = [info[k] for k in ("voltage", "tracking_error", "force", "saturated", "fallen", "lost")]
            assert [type(v) for v in [reward, *values[:3], *env.unwrapped.state]] == [float] * 8  # not numpy scalars
            assert [type(v) for v in [terminated, *values[3:]]] == [bool] * 4
            out += [obs, [reward, terminated, truncated], values]
            if terminated or truncated:
                out.append(env.reset()[0])
        assert env.unwrapped._compiled is (numba_on == "1")
        return np.concatenate([np.asarray(v, dtype=float) for v in out])

    reference = run("0")
    if not kernels.numba_available():
        pytest.skip("numba not installed")
    np.testing.assert_array_equal(run("1"), reference)


def test_a_state_set_between_steps_is_where_the_next_step_starts():
    """As in CartPole, ``env.unwrapped.state = ...`` moves the robot: the next step starts there."""
    env = gym.make("TWSBR-v0")
    env.reset(seed=0)
    env.unwrapped.state = (0.0, 0.0, 0.2, 0.0)
    moved = env.step(np.zeros(1, dtype=np.float32))[0]
    fresh = gym.make("TWSBR-v0")
    fresh.reset(seed=0, options={"state": [0.0, 0.0, 0.2, 0.0]})
    np.testing.assert_array_equal(moved, fresh.step(np.zeros(1, dtype=np.float32))[0])
    assert env.unwrapped.state == tuple(moved[:4].tolist())


def test_unknown_keywords_list_every_accepted_one_and_human_rendering_is_real_time():
    import gymnasium as gym

    with pytest.raises(ValueError) as info:
        gym.make("TWSBR-v0", theta0=0.1)
    message = str(info.value)
    assert "['theta0']" in message
    for name in ("initial_tilt", "max_voltage", "scenario", "reference", "body_mass", "reward_weights"):
        assert f"'{name}'" in message
    assert gym.make("TWSBR-v0").metadata["render_fps"] == 100  # 1 / dt
    assert gym.make("TWSBR-v0", dt=0.02).unwrapped.metadata["render_fps"] == 50


def test_a_reset_that_makes_the_reference_random_draws_random_references():
    """A vector env built plain and reset with ``reference="random"`` draws each sub-env's
    reference, as one built with it does (it used to keep the fixed step: the plain fast path
    drew start tilts only); back on a fixed reference, the start tilts are again a single env's."""
    built = TWSBRVectorEnv(3, reference="random")
    obs_built, _ = built.reset(seed=4)
    switched = TWSBRVectorEnv(3)
    obs_switched, _ = switched.reset(seed=4, options={"reference": "random"})
    assert switched.episode_references == built.episode_references
    assert len({repr(r) for r in switched.episode_references}) == 3
    np.testing.assert_array_equal(obs_switched, obs_built)
    step = np.zeros((3, 1))
    for _ in range(80):
        np.testing.assert_array_equal(switched.step(step)[0], built.step(step)[0])
    obs, _ = switched.reset(seed=9, options={"reference": "step"})
    assert obs[:, 2].tolist() == [float(twsbr_gym.TWSBREnv().reset(seed=9 + i)[0][2]) for i in range(3)]


def test_without_pygame_the_env_advertises_no_render_mode_and_check_env_passes():
    """A core install (no ``render`` extra): ``check_env`` makes the env in every advertised mode,
    so only what pygame can serve is advertised; asking for a mode names the extra."""
    import subprocess
    import sys

    script = (
        "import sys; sys.modules['pygame'] = None\n"
        "import gymnasium as gym, twsbr_gym\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "env = gym.make('TWSBR-v0')\n"
        "assert env.metadata['render_modes'] == [], env.metadata\n"
        "check_env(env.unwrapped)\n"
        "check_env(env)\n"
        "try:\n"
        "    gym.make('TWSBR-v0', render_mode='rgb_array')\n"
        "except ValueError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == (
        "render_mode 'rgb_array' needs pygame, the render extra: pip install -c constraints.txt -e '.[render]'"
    )


def test_a_step_after_the_end_warns_once_and_earns_nothing():
    import warnings

    env = gym.make("TWSBR-v0", initial_tilt=0.45).unwrapped
    env.reset(seed=0)
    terminated, steps = False, 0
    while not terminated:
        _, _, terminated, _, _ = env.step(np.array([1.0], dtype=np.float32))  # full voltage the wrong way: it falls
        steps += 1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        after = [env.step(np.array([0.0], dtype=np.float32)) for _ in range(3)]
    assert [w for w in caught if "already returned terminated = True" in str(w.message)].__len__() == 1
    assert all(r == 0.0 and term for _, r, term, _, _ in after)
    env.reset(seed=0)
    _, r, term, _, _ = env.step(np.array([0.0], dtype=np.float32))
    assert not term and r != 0.0  # a reset starts a new episode


# ----------------------------------------------------------------------------- checks written against planted bugs


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_termination_thresholds_on_both_sides(sign):
    env = twsbr_gym.TWSBREnv(reference="zero")
    env.reset(options={"state": [sign * 4.999, sign * 1.0, 0.0, 0.0]})  # |e| crosses 5 m after the step
    *_, term, _, info = env.step(np.zeros(1))
    assert term and info["lost"] and not info["fallen"]
    env.reset(options={"state": [sign * 4.9, 0.0, 0.0, 0.0]})  # |e| stays below 5 m
    *_, term, _, info = env.step(np.zeros(1))
    assert not term and not info["lost"]
    env.reset(options={"state": [0.0, 0.0, sign * 0.49, sign * 2.0]})
    *_, term, _, info = env.step(np.zeros(1))
    assert term and info["fallen"]
    env.reset(options={"state": [0.0, 0.0, sign * 0.45, 0.0]})
    *_, term, _, info = env.step(np.zeros(1))
    assert not term and not info["fallen"]


@pytest.mark.parametrize(
    ("theta", "action", "error", "expected"),
    [
        (0.0, 0.0, 0.0, 1.0),
        (0.25, 0.0, 0.0, 0.75),  # 1 - (0.25 / 0.5)^2
        (0.0, 1.0, 0.0, 0.99),  # 1 - 0.01
        (0.0, 0.0, 0.5, 0.6),  # 1 - 0.8 * 0.5 / 1.0
        (0.0, 0.0, -0.5, 0.6),
        (0.25, 1.0, 1.5, 0.74 * (1 - 0.8 * 1.5 / 2.0)),
        (0.6, 0.0, 0.0, 0.0),  # beyond the tilt scale: min(1, .) caps the penalty
    ],
)
def test_reward_formula_at_several_points(theta, action, error, expected):
    from twsbr_gym.task import RewardWeights, reward

    assert reward(theta, action, error, RewardWeights()) == pytest.approx(expected, abs=1e-12)
    got = reward(np.array([theta]), np.array([action]), np.array([error]), RewardWeights(), np.minimum)
    assert got[0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("action", "voltage"),
    [
        (-2.0, -16.5),  # clipped to -1: -24 V, the amplifier's 18 V limit, then 1.5 V of dead-zone
        (-0.5, -10.5),  # -12 V, less the dead-zone
        (0.05, 0.0),  # 1.2 V is inside the 1.5 V dead-zone
        (0.3, 5.7),  # 7.2 V - 1.5 V
        (1.5, 16.5),
    ],
)
def test_the_step_rule_built_now_commands_the_documented_voltage(action, voltage):
    from twsbr_gym.task import float_step_rule, make_step_rule

    for rule, wrap in ((float_step_rule(), float), (make_step_rule(np.where, np.minimum, np.maximum), np.array)):
        a, v = rule.command(wrap(action), 24.0, 18.0, 1.5, 0.0)
        assert float(a) == max(-1.0, min(1.0, action)) and float(v) == pytest.approx(voltage, abs=1e-12)
        # an offset of -3 V before the limit: -2 -> -27 V -> -18 V -> -16.5 V; 0.3 -> 4.2 V -> 2.7 V
        _, shifted = rule.command(wrap(action), 24.0, 18.0, 1.5, -3.0)
        expected = min(18.0, max(-18.0, max(-1.0, min(1.0, action)) * 24.0 - 3.0))
        expected = max(expected - 1.5, 0.0) + min(expected + 1.5, 0.0)
        assert float(shifted) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("state", "error", "expected"),
    [
        ((0.0, 0.0, 0.49, 0.0), 0.0, (False, False, False)),
        ((0.0, 0.0, 0.51, 0.0), 0.0, (True, False, False)),
        ((0.0, 0.0, -0.51, 0.0), 0.0, (True, False, False)),
        ((0.0, 0.0, 0.0, 0.0), 5.01, (False, True, False)),
        ((0.0, 0.0, 0.0, 0.0), -5.01, (False, True, False)),
        ((0.0, 0.0, 0.0, 0.0), -4.99, (False, False, False)),
        ((0.0, 0.0, 0.5, 0.0), 5.0, (False, False, False)),  # on the limits: only beyond them ends the episode
        ((0.0, 0.0, -0.5, 0.0), -5.0, (False, False, False)),
        ((1000.0, -1000.0, 0.0, 1000.0), 0.0, (False, False, False)),  # on the observation bounds: inside
        ((-1000.0, 1000.0, 0.0, -1000.0), 0.0, (False, False, False)),
        ((0.0, 0.0, math.pi, 0.0), 0.0, (True, False, False)),  # fallen, but on the bounds: not blown up
        ((1001.0, 0.0, 0.0, 0.0), 0.0, (False, False, True)),
        ((0.0, -1001.0, 0.0, 0.0), 0.0, (False, False, True)),
        ((0.0, 0.0, 0.0, 1001.0), 0.0, (False, False, True)),
        ((0.0, 0.0, float("nan"), 0.0), 0.0, (False, False, True)),
    ],
)
def test_the_step_rule_built_now_judges_both_sides_of_every_limit(state, error, expected):
    from twsbr_gym.task import RewardWeights, float_step_rule, make_step_rule

    w = RewardWeights()
    for rule, wrap in ((float_step_rule(), float), (make_step_rule(np.where, np.minimum, np.maximum), np.array)):
        fallen, lost, blown, r = rule.judge(*(wrap(v) for v in state), wrap(error), wrap(0.5), 0.5, 5.0, w)
        assert (bool(fallen), bool(lost), bool(blown)) == expected
        theta, e = state[2], abs(error)
        upright = 1.0 - min(1.0, (theta / 0.5) ** 2 + 0.01 * 0.25)
        assert float(r) == (0.0 if expected[2] else pytest.approx(upright * (1 - 0.8 * e / (e + 0.5)), abs=1e-12))


def test_every_step_rule_function_goes_through_the_given_jit():
    from twsbr_gym.task import make_step_rule

    wrapped = []
    make_step_rule(np.where, np.minimum, np.maximum, jit=lambda f: wrapped.append(f.__name__) or f)
    assert sorted(wrapped) == sorted(["outcome", "reward", "where", "command", "judge"])


def test_the_episode_plant_of_chosen_sub_envs_is_their_own_scaled_plant():
    """``episode_plant`` for sub-envs 2 and 0 of per-sub-env parameters, payloads and force
    heights, the simplified motor, and mismatch factors: each row is ``derive`` of its own plant."""
    from twsbr_gym.task import EnvConfig, episode_plant
    from twsbr_gym.uncertainty import Payload

    names = PlantParams.names()
    cfg = EnvConfig.build(
        body_mass=np.array([5.0, 6.0, 7.0]),
        payload_mass=np.array([0.0, 1.0, 2.0]),
        payload_position=np.array([1.0, 1.5, 2.0]),
        force_height=np.array([0.3, 0.4, 0.5]),
        simplified_motor=True,
    )
    factors = np.ones((2, len(names)))
    factors[0, names.index("body_mass")] = 1.1
    factors[1, names.index("com_height")] = 0.9
    c, heights = episode_plant(cfg, {"factors": factors}, np.array([2, 0]))
    expected = [
        derive(PlantParams(body_mass=7.7), 2.0, 2.0, True),
        derive(PlantParams(body_mass=5.0, com_height=0.18), 0.0, 1.0, True),
    ]
    for row, want in enumerate(expected):
        np.testing.assert_allclose([v[row] for v in c], list(want), rtol=1e-12)
    np.testing.assert_allclose(heights, [[0.5, 0.2, 0.0], [0.3, 0.18, 0.0]], rtol=1e-12)

    nominal = EnvConfig.build()  # force height: the top, twice the CoM height; payload 0 kg at y = 1
    c, heights = episode_plant(nominal, {"factors": factors}, slice(None))
    np.testing.assert_allclose(heights, [[0.4, 0.2, 0.0], [0.36, 0.18, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(c.mL, [1.32, 1.08], rtol=1e-12)  # m l with the body 10 % heavier, l 10 % shorter
    np.testing.assert_array_equal(c.coupling, [1.0, 1.0])
    drawn = {"factors": np.ones((2, len(names))), "payload_mass": np.array([3.0, 0.5]), "payload_position": np.array([0.5, 2.0])}
    c, _ = episode_plant(EnvConfig.build(uncertainties=[Payload(mass=1.0)]), drawn, slice(None))
    for row, (m, y) in enumerate(((3.0, 0.5), (0.5, 2.0))):  # a payload model's draw, not the constructor's
        np.testing.assert_allclose([v[row] for v in c], list(derive(PlantParams(), m, y)), rtol=1e-12)


def test_the_env_configuration_defaults_and_refusals_are_the_documented_ones():
    from twsbr_gym.task import EnvConfig

    cfg = EnvConfig.build()
    assert (cfg.payload_mass, cfg.payload_position, cfg.force_height, cfg.dt, cfg.substeps) == (0.0, 1.0, None, 0.01, 1)
    assert cfg.reference.to_dict() == {"name": "step", "amplitude": 1.0, "t0": 1.0}  # docs/env.md
    assert (cfg.max_voltage, cfg.tilt_limit, cfg.error_limit, cfg.simplified_motor) == (24.0, 0.5, 5.0, False)
    for argument, value, message in (
        ("dt", -0.01, "dt must be > 0, got -0.01"),
        ("dt", 0.0, "dt must be > 0, got 0.0"),
        ("max_voltage", float("inf"), "max_voltage must be > 0, got inf"),
        ("tilt_limit", float("nan"), "tilt_limit must be > 0, got nan"),
        ("error_limit", "five", "error_limit must be a number, got 'five'"),
    ):
        with pytest.raises(ValueError) as info:
            EnvConfig.build(**{argument: value})
        assert str(info.value) == message
    assert EnvConfig.build(dt=0.02, error_limit=1e-3).dt == 0.02


def test_the_env_configuration_takes_the_values_on_its_limits_and_every_documented_form():
    from twsbr_gym.task import EnvConfig, RewardWeights
    from twsbr_gym.uncertainty import Payload

    cfg = EnvConfig.build(
        force_height=0.0,
        substeps=1000,
        uncertainties=Payload(mass=1.0),
        reward_weights={"tilt_scale": 0.4},
        initial_tilt=0.02,
        simplified_motor=np.True_,
    )
    assert cfg.force_height == 0.0 and cfg.substeps == 1000 and cfg.simplified_motor is True
    assert [m.kind for m in cfg.uncertainties] == ["payload"] and cfg.weights == RewardWeights(tilt_scale=0.4)
    assert cfg.initial_tilt.bounds == (0.02, 0.02)
    assert EnvConfig.build(substeps=np.int64(1)).substeps == 1


def test_the_module_level_helpers_take_their_documented_defaults(tmp_path):
    from twsbr_gym.dynamics import affine_split
    from twsbr_gym.task import float_step_rule
    from twsbr_gym.tuners.runtime.files import load_checkpoint
    from twsbr_gym.tuners.tuning.objective import _episode
    from twsbr_gym.uncertainty import Payload

    c = derive(PlantParams(), 0.0, 1.0)
    assert affine_split(0.2, 0.1, -0.3, c) == affine_split(0.2, 0.1, -0.3, c, 0.0, 0.0)
    assert affine_split(0.2, 0.1, -0.3, c) != affine_split(0.2, 0.1, -0.3, c, 1.0, 1.0)
    wrapped = []
    float_step_rule(jit=lambda f: wrapped.append(f.__name__) or f)
    assert sorted(wrapped) == ["_choose", "command", "judge", "outcome", "reward"]
    bad = tmp_path / "checkpoint.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"not a twsbr checkpoint \(checkpoint is not valid JSON"):
        load_checkpoint(bad)
    scenario = _episode("payload", 0.05, Payload(mass=1.0))
    assert (scenario.name, scenario.initial_tilt, scenario.uncertainties) == ("payload", 0.05, (Payload(mass=1.0),))
    assert scenario.reference == "step"


def test_the_start_tilt_must_lie_within_the_bounds_normals_by_eight_standard_deviations():
    from twsbr_gym.task import EnvConfig

    for tilt in ({"normal": [0.0, 0.36]}, {"uniform": [-math.pi, math.pi]}, {"normal": [-2.8, 0.04]}):
        EnvConfig.build(initial_tilt=tilt)  # 8 x 0.36 = 2.88 rad; the bounds themselves; -2.8 - 0.32 > -pi
    for tilt in (
        {"normal": [-3.0, 0.02]},
        {"normal": [3.0, 0.02]},
        {"normal": [0.0, 0.4]},
        {"uniform": [-4.0, 0.0]},
        {"uniform": [0.0, 3.2]},
    ):
        with pytest.raises(ValueError, match="initial_tilt must lie within the observation bounds"):
            EnvConfig.build(initial_tilt=tilt)
    assert EnvConfig.build(payload_position=-0.5).payload_position == -0.5  # below the axle is a position too
