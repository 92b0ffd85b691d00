"""The two-wheeled self-balancing robot as a Gymnasium environment (``TWSBR-v0``)."""

from __future__ import annotations

import functools
import importlib.util
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from twsbr_gym import jit
from twsbr_gym.episodes import start_tilt, tabulate
from twsbr_gym.kernels import compiled_step, use_numba
from twsbr_gym.observations import observation_channels
from twsbr_gym.params import PlantConstants, PlantParams
from twsbr_gym.references import make_reference
from twsbr_gym.scenarios import merge_scenario
from twsbr_gym.step import BATCHED_STEP, HIGH, SCALAR_STEP, pack_period, task_of
from twsbr_gym.task import OBS_HIGH, ConfiguredEnv, EnvConfig, action_to_float, check_options, parse_state
from twsbr_gym.uncertainty import Model, force_terms

RENDER_MODES = ("human", "rgb_array")
"""The render modes the env can serve with pygame (the ``render`` extra); without pygame it
advertises none, so Gymnasium's ``check_env`` passes on a core install."""

__all__ = ["TWSBREnv"]

RESET_OPTIONS = ("state", "reference")


class TWSBREnv(ConfiguredEnv, gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    A two-wheeled self-balancing robot: a body (an inverted pendulum) on one axle with two wheels,
    each driven by a DC motor with the same voltage. The goal is to keep the body upright and make
    the axle position ``x`` track a reference ``x_ref(t)`` (by default a 1 m step at t = 1 s). The
    model is that of Karam, Habeeb and Mjeed (Table I parameters), with the paper's sign errors
    corrected (docs/model.md): full DC-motor model with back-EMF, no inductance or
    friction. Units are SI: m, s, rad, V, N, kg.

    Sign conventions: ``x`` is positive forward; the tilt ``theta`` is measured from upright and is
    **positive when the top of the body leans forward (towards +x)**, as in CartPole. The paper's
    tilt is the negative of this. A positive voltage drives the wheels forward.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``: the normalised motor voltage, ``Va = action * max_voltage``
    (24 V by default). Values outside [-1, 1] are clipped (the amplifier saturates) and reported
    in ``info["saturated"]``; NaN or inf raise ``ValueError``.

    ## Observation Space

    ``Box(7,) float64``:

    | Num | Observation   | Unit   | Bound  |
    |-----|---------------|--------|--------|
    | 0   | x             | m      | +-1e3  |
    | 1   | x_dot         | m/s    | +-1e3  |
    | 2   | theta         | rad    | +-pi   |
    | 3   | theta_dot     | rad/s  | +-1e3  |
    | 4   | x_ref         | m      | +-1e3  |
    | 5   | x_ref_dot     | m/s    | +-1e3  |
    | 6   | x_ref_ddot    | m/s^2  | +-1e4  |

    With a sensor-noise model the returned observation is noisy, clipped into the bounds (a sensor
    reads within its range); the true state is not noisy.

    ## Rewards

    ``r = (1 - min(1, (theta / 0.5)^2 + 0.01 a^2)) * (1 - 0.8 |e| / (|e| + 0.5))`` with
    ``e = x_ref - x`` and ``a`` the clipped action, on the state after the step. Every upright step
    earns in (0, 1], so falling never beats staying up. The weights are the ``reward_weights``
    argument ([`twsbr_gym.task.RewardWeights`][twsbr_gym.task.RewardWeights]).

    ## Starting State

    ``x = x_dot = theta_dot = 0`` and ``theta ~ U(-0.05, 0.05)`` rad (``initial_tilt`` argument,
    a number or a distribution). ``reset(options={"state": [x, x_dot, theta, theta_dot]})`` sets an
    exact start; ``reset(options={"reference": ...})`` changes the reference (it persists).
    A reset draws from ``np_random`` in this order: the start tilt (unless ``state`` is given),
    the uncertainty models' episode values, then (for ``reference="random"``) the episode's
    reference, which ``episode_reference`` holds.

    ## Episode End

    Termination: ``|theta| > 0.5`` rad (fallen, ``info["fallen"]``), ``|x - x_ref| > 5`` m
    (lost, ``info["lost"]``), or a state that is non-finite or outside the observation bounds
    (``info["numerical_blowup"]``; the observation is then clipped into the bounds).
    Truncation: 1000 steps (10 s) through ``TimeLimit`` when made with ``gym.make``.

    ## Step

    ``dt = 0.01`` s; one classical RK4 step (``substeps`` of them if asked) with the voltage held.
    ``info`` holds ``t`` [s], ``voltage`` (applied, after clipping and the actuator) [V],
    ``saturated``, ``tracking_error`` [m] (at the new time), ``fallen``, ``lost``,
    ``numerical_blowup``, ``force`` [N] (the disturbance held over the step) and the episode's
    ``payload_mass`` [kg] and ``payload_position``. ``reset`` returns ``tracking_error`` and the
    sampled uncertainty values, so the episode's ISE ``sum e_k^2 dt`` is recoverable from info.

    ## Arguments

    * every Table I parameter by its readable name (``body_mass``, ``wheel_mass``,
      ``wheel_inertia``, ``body_inertia``, ``com_height``, ``wheel_radius``, ``torque_constant``,
      ``back_emf_constant``, ``resistance``, ``gravity``), see [`twsbr_gym.params.PlantParams`][twsbr_gym.params.PlantParams];
    * ``max_voltage`` (24 V), ``simplified_motor`` (False: back-EMF on the wheel speed only if
      True, the paper's printed model), ``payload_mass`` [kg] and ``payload_position`` (a factor of
      ``com_height``), ``force_height`` [m] (where a "top" force acts, default ``2 com_height``),
      ``substeps`` (1), ``dt`` (0.01 s);
    * ``reference``: ``"step"``, ``"sine"``, ``"s-curve"``, ``"zero"``, ``"random"`` (a fresh
      step, s-curve, sine or hold per episode, [`twsbr_gym.references.RandomReference`][twsbr_gym.references.RandomReference]),
      a dict with parameters, or a callable ``t_array -> (x_ref, x_ref_dot, x_ref_ddot)``;
    * ``scenario``: a registered name (``twsbr scenarios``), a ``.json``/``.toml`` file or a
      [`twsbr_gym.scenarios.Scenario`][twsbr_gym.scenarios.Scenario]; ``uncertainties``: extra models;
    * ``observation``: ``"full"`` (the seven channels above), ``"measured"`` (``x``, ``theta`` and
      the reference: what a real robot senses, no velocity) or a tuple of channel names
      ([`twsbr_gym.observations`][twsbr_gym.observations]); the observation space holds those channels' bounds;
    * ``tilt_limit`` (0.5 rad), ``error_limit`` (5 m), ``reward_weights``, ``render_mode``
      (``"rgb_array"`` or ``"human"``; needs pygame, the ``render`` extra).

    Invalid values raise ``ValueError`` naming the argument and what is allowed.
    """

    metadata = {
        "render_modes": list(RENDER_MODES) if importlib.util.find_spec("pygame") else [],
        "render_fps": 100,
    }  # 1 / dt: "human" plays in real time; the modes only where pygame can serve them

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        scenario: Any = None,
        reference: Any = None,
        initial_tilt: Any = None,
        uncertainties: Any = (),
        observation: Any = "full",
        **kwargs: Any,
    ):
        if render_mode in RENDER_MODES and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} needs pygame, the render extra: pip install -c constraints.txt -e '.[render]'"
            )
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {list(RENDER_MODES)} or None, got {render_mode!r}")
        reference, initial_tilt, models = merge_scenario(scenario, reference, initial_tilt, uncertainties)
        for name in ("payload_mass", "payload_position", "force_height"):
            if name in kwargs and kwargs[name] is not None and np.ndim(kwargs[name]) != 0:
                raise ValueError(f"{name} must be a number for the single env, got {kwargs[name]!r}")
        self.config = EnvConfig.build(
            reference=reference if reference is not None else "step", initial_tilt=initial_tilt, uncertainties=models, **kwargs
        )
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / self.config.dt))}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.channels = observation_channels(observation)
        """The indices of the observed channels (``observation``, [`twsbr_gym.observations`][twsbr_gym.observations])."""
        self._all_channels = len(self.channels) == len(OBS_HIGH) and self.channels == tuple(range(len(OBS_HIGH)))
        high = OBS_HIGH[list(self.channels)]
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        self._values: Any = None  # the state the period steps: an array (compiled) or a list
        self._state: tuple[float, float, float, float] | None = None
        self.plant: PlantConstants | None = None
        self._renderer = None
        self._k = 0
        self._ref_table: list[list[float]] = []
        self._last_force = 0.0
        self._ended = False
        self._warned_after_end = False
        self._plant_cache: tuple[Any, Any] = (None, None)
        self._ref_cache: tuple[Any, Any] = (None, None)
        self.episode_reference = self.config.reference

    @property
    def state(self) -> tuple[float, float, float, float] | None:
        """``(x, x_dot, theta, theta_dot)`` [m, m/s, rad, rad/s] now; None before the first
        ``reset``. Set between steps, it is where the next step starts from (as CartPole's)."""
        return self._state

    @state.setter
    def state(self, value: Any) -> None:
        self._state = None if value is None else tuple(float(v) for v in value)
        if self._state is not None and self._values is not None:
            self._values[:] = self._state

    # -- configuration seams used by the wrappers (one implementation of each model) --------
    def add_uncertainty(self, model: Model) -> None:
        """Attach an uncertainty model; it acts from the next ``reset``."""
        self.config.uncertainties = self.config.uncertainties.add(model)

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = check_options(options, RESET_OPTIONS)  # every option is checked before anything changes
        reference = make_reference(options["reference"]) if "reference" in options else None
        state = parse_state(options["state"]) if "state" in options else None
        super().reset(seed=seed)
        self._ended = self._warned_after_end = False
        cfg = self.config
        if reference is not None:
            cfg.reference = reference
        if state is not None:
            x, x_dot, theta, theta_dot = (float(v) for v in state)
        else:
            x = x_dot = theta_dot = 0.0
            theta = cfg.initial_tilt.sample_one(self.np_random)
        self.draw = cfg.uncertainties.sample_episode(self.np_random, 1)
        if state is None:
            theta = start_tilt(theta, self.draw)
        self.episode_reference = cfg.reference.sample(self.np_random) if cfg.reference.random else cfg.reference
        key = (id(cfg.uncertainties), cfg.params, cfg.simplified_motor)
        if cfg.uncertainties or self._plant_cache[0] != key:  # random plants are derived every episode
            self._plant_cache = (key, tabulate(cfg, self.draw))
        e = self.episode = self._plant_cache[1]
        self.plant = PlantConstants(*(float(v[0]) for v in e.plant))
        self._heights, self._terms, self._noisy = e.heights, e.force_terms, bool(e.noisy[0])
        self._amplifier = tuple(float(v[0]) for v in e.amplifier[:3])
        self._delay = int(e.amplifier.delay[0])
        self._ring = np.zeros((1, max(1, self._delay)))  # the actuator's last commands (zeros at first)
        self._head = 0
        self._forced = bool(self._terms.shape[1])
        self._task = task_of(cfg, 0)
        self.state = (x, x_dot, theta, theta_dot)
        self._compiled = use_numba()  # one compiled call a period, or the same text on Python floats
        if self._compiled:  # through jit.call: a first call that compiles says so on stderr
            self._period = functools.partial(jit.call, compiled_step().period, "single-env step")
        else:
            self._period = SCALAR_STEP.period
        row = pack_period(self.plant, self._amplifier, self._task)
        self._row, self._values = (np.array(row), np.array(self.state)) if self._compiled else (row, list(self.state))
        self._k = 0
        self._last_force = 0.0
        self._last_voltage = 0.0
        ref = self.episode_reference
        if self._ref_cache[0] is not ref:  # references are pure functions of time
            times = np.arange(1001) * cfg.dt
            self._ref_cache = (ref, np.stack(ref(times), axis=1).tolist())
        self._ref_table = self._ref_cache[1]
        episode = self.episode_info()
        self._payload = (episode["payload_mass"], episode["payload_position"])
        obs = self._observation()
        info = {"t": 0.0, "tracking_error": self._ref(0)[0] - x, **episode}
        if self.render_mode == "human":
            self.render()
        return obs, info

    def episode_info(self) -> dict[str, Any]:
        """The sampled uncertainty values of this episode."""
        mass, position = self.episode.payload[0].tolist()
        return {
            "payload_mass": mass,
            "payload_position": position,
            "mismatch_factors": dict(zip(PlantParams.names(), self.episode.factors[0].tolist(), strict=True)),
        }

    def step(self, action: Any):
        if self.state is None or self.plant is None:
            raise gym.error.ResetNeeded("Call reset before step.")
        if self._ended:
            if not self._warned_after_end:
                gym.logger.warn(
                    "You are calling 'step()' even though this environment has already returned "
                    "terminated = True. You should always call 'reset()' once you receive "
                    "'terminated = True' -- any further steps are undefined behavior."
                )
                self._warned_after_end = True
        a = action_to_float(action)
        cfg = self.config
        force = moment = 0.0
        if self._forced:
            f, m = force_terms(np.array([self._k * cfg.dt]), self._terms, self._heights)
            force, moment = float(f[0]), float(m[0])
        ref = self._ref(self._k + 1)
        values = self._values
        a, saturated, self._head, voltage, error, fallen, lost, blown, r = self._period(
            values, self._ring, self._head, self._delay, a, self._row, force, moment, ref[0]
        )
        # Python floats and bools either way (on the Python path a delayed voltage comes out of
        # the ring, an array, as a numpy scalar)
        voltage, error, r = float(voltage), float(error), float(r)
        saturated, fallen, lost, blown = bool(saturated), bool(fallen), bool(lost), bool(blown)
        self._k += 1
        self._state = tuple(values.tolist()) if self._compiled else tuple(map(float, values))
        self._last_force, self._last_voltage = force, voltage
        obs = self._observation(ref)
        if blown:
            obs = BATCHED_STEP.settle(obs, HIGH[list(self.channels)])
        info = {
            "t": self._k * cfg.dt,
            "voltage": voltage,
            "saturated": saturated,
            "tracking_error": error,
            "fallen": fallen,
            "lost": lost,
            "numerical_blowup": blown,
            "force": force,
            "payload_mass": self._payload[0],
            "payload_position": self._payload[1],
        }
        if self.render_mode == "human":
            self.render()
        if self._ended:  # as Gymnasium's classic-control envs do: no reward after the end
            r = 0.0
        self._ended = bool(fallen or lost or blown) or self._ended
        return obs, r, self._ended, False, info

    def _ref(self, k: int) -> list[float]:
        if k < len(self._ref_table):
            return self._ref_table[k]
        return [float(v[0]) for v in self.episode_reference(np.array([k * self.config.dt]))]

    def _observation(self, ref: list[float] | None = None) -> np.ndarray:
        obs = np.array([*self.state, *(self._ref(self._k) if ref is None else ref)])
        if self._noisy:
            e = self.episode
            obs = BATCHED_STEP.read(obs, e.noise_bias[0] + e.noise_std[0] * self.np_random.standard_normal(7), HIGH)
        return obs if self._all_channels else obs[list(self.channels)]

    def render(self):
        if self.render_mode is None:
            assert self.spec is not None
            gym.logger.warn(
                "You are calling render without specifying any render mode. Set "
                f'render_mode at initialization, e.g. gym.make("{self.spec.id}", render_mode="rgb_array")'
            )
            return None
        if self.state is None:
            return None
        from twsbr_gym.rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, self.metadata["render_fps"])
        ref = self._ref(self._k)[0]
        frame = self._renderer.draw(self.state, ref, self.params, *self._payload, self._last_force)
        return frame if self.render_mode == "rgb_array" else None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
