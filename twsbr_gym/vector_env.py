"""``TWSBRVectorEnv``: ``num_envs`` robots stepped together, one array per state component."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from twsbr_gym import kernels
from twsbr_gym.env import NUMERIC_KINDS, check_options, merge_scenario, parse_state
from twsbr_gym.limits import require_memory, vector_env_bytes
from twsbr_gym.params import PlantConstants, PlantParams
from twsbr_gym.references import make_reference
from twsbr_gym.task import OBS_HIGH, ConfiguredEnv, EnvConfig, episode_payload, episode_plant, sensor_reading
from twsbr_gym.uncertainty import TERM_FIELDS, force_terms

TILT_BLOCK = 64
"""Start tilts drawn ahead per sub-env of a plain config (one generator call per 64 episodes)."""

__all__ = ["TWSBRVectorEnv", "EpisodeBatch"]


@dataclass(frozen=True)
class EpisodeBatch:
    """What fixes the coming episode of every sub-env, tabulated: enough for a compiled kernel to
    run whole episodes without stepping the env (:meth:`TWSBRVectorEnv.start_episodes`).

    Shapes for ``n`` sub-envs and a horizon of ``H`` steps: ``state`` ``(4, n)`` (the true start
    state ``x, x_dot, theta, theta_dot``), ``plant`` the true :class:`PlantConstants` (arrays
    ``(n,)``), ``first_observation`` ``(n, 7)`` (what ``reset`` returned), ``reference``
    ``(H + 1, 3)`` (``x_ref, x_ref_dot, x_ref_ddot`` at steps ``0..H``), ``force`` and
    ``force_moment`` ``(H, n)`` [N, N m] (held over step ``k``), ``voltage_limit``, ``dead_zone``
    [V] and ``delay`` [steps] ``(n,)``, ``noise`` ``(H, rows, 7)`` (added to the observation after
    step ``k + 1``; row ``noise_row[i]`` for sub-env ``i``, -1 if it has no sensor noise), and the
    task's constants ``max_voltage`` [V], ``dt`` [s], ``substeps``, ``tilt_limit`` [rad],
    ``error_limit`` [m] and reward ``weights``."""

    state: np.ndarray
    plant: PlantConstants
    first_observation: np.ndarray
    reference: np.ndarray
    force: np.ndarray
    force_moment: np.ndarray
    voltage_limit: np.ndarray
    dead_zone: np.ndarray
    delay: np.ndarray
    noise: np.ndarray
    noise_row: np.ndarray
    max_voltage: float
    dt: float
    substeps: int
    tilt_limit: float
    error_limit: float
    weights: Any

    @property
    def horizon(self) -> int:
        return self.force.shape[0]

    @property
    def num_envs(self) -> int:
        return self.state.shape[1]


class TWSBRVectorEnv(ConfiguredEnv, VectorEnv):
    """The :class:`twsbr_gym.env.TWSBREnv` task for ``num_envs`` robots at once, natively batched.

    Spaces, reward, termination and info are those of the single env (batched: actions
    ``(num_envs, 1)``, observations ``(num_envs, 7)``, info a dict of arrays with ``_key``
    masks). Sub-env ``i`` behaves exactly like a single env reset with seed ``seed + i``: each
    sub-env owns a generator, and the same dynamics code steps both (tested to 1e-12).

    Args:
        num_envs: number of sub-envs.
        max_episode_steps: truncation limit (1000 steps = 10 s), a counter per sub-env.
        autoreset_mode: ``NEXT_STEP`` (default), ``SAME_STEP`` (what SB3 expects; the final
            observation is in ``info["final_obs"]`` with mask ``info["_final_obs"]`` and the final
            info in ``info["final_info"]``) or ``DISABLED``.
        scenario: a scenario for all sub-envs, or a list of ``m`` scenarios: sub-env ``i`` gets
            ``scenario[i % m]`` (so a population of candidates times ``m`` episodes tiles as
            candidate-major). All scenarios must share one reference.
        common_random_numbers: ``m`` or None. When set, ``reset(seed=s)`` seeds sub-env ``i`` with
            ``s + i % m`` instead of ``s + i``: sub-env ``k`` of every group of ``m`` sees the
            same draw (common random numbers for comparing a population).
        Every other argument (plant parameters, ``max_voltage``, ``payload_mass``, ...) is that of
        the single env; ``payload_mass``, ``payload_position``, ``force_height`` and any plant
        parameter may also be an array of shape ``(num_envs,)`` (one value per sub-env).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, max_episode_steps: int = 1000,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, scenario: Any = None,
                 reference: Any = None, initial_tilt: Any = None, uncertainties: Any = (),
                 common_random_numbers: int | None = None, render_mode: str | None = None, **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int | np.integer) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
        if render_mode is not None:
            raise ValueError(f"the vector env does not render; render_mode must be None, got {render_mode!r}")
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode must be one of {allowed}, got {autoreset_mode!r}") from None
        n = int(num_envs)
        for name, value in kwargs.items():
            if np.ndim(value) not in (0,) and np.shape(value) != (n,):
                raise ValueError(f"{name} must be a number or an array of shape ({n},), got shape {np.shape(value)}")
        crn = common_random_numbers
        if crn is not None and (isinstance(crn, bool) or int(crn) < 1):
            raise ValueError(f"common_random_numbers must be None or an integer >= 1, got {common_random_numbers!r}")
        slots = scenario if isinstance(scenario, list | tuple) else [scenario]
        if not slots:
            raise ValueError("scenario list must not be empty")
        require_memory(vector_env_bytes(n, max_episode_steps), "num_envs", f"{n:,} sub-envs")
        self.configs: list[EnvConfig] = []
        for sc in slots:
            ref, tilt, models = merge_scenario(sc, reference, initial_tilt, uncertainties)
            self.configs.append(EnvConfig.build(reference=ref if ref is not None else "step",
                                                initial_tilt=tilt, uncertainties=models, **kwargs))
        n_terms = max(c.uncertainties.n_force_terms for c in self.configs)
        require_memory(vector_env_bytes(n, max_episode_steps, self.configs[0].reference.random, n_terms), "num_envs",
                       f"{n:,} sub-envs")
        refs = {repr(c.reference) for c in self.configs}
        if len(refs) > 1:
            raise ValueError(f"all scenarios of one vector env must share a reference, got {sorted(refs)}")
        self.config = self.configs[0]
        self.num_envs = n
        self.max_episode_steps = int(max_episode_steps)
        self.autoreset_mode = autoreset_mode
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.render_mode = None
        self.common_random_numbers = None if common_random_numbers is None else int(common_random_numbers)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.single_observation_space = spaces.Box(-OBS_HIGH, OBS_HIGH, dtype=np.float64)
        self.observation_space = batch_space(self.single_observation_space, n)
        m = len(self.configs)
        self._slot_index = [np.arange(k, n, m) for k in range(m)]
        self._slot_of = np.arange(n) % m
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._x = np.zeros(n)
        self._x_dot = np.zeros(n)
        self._theta = np.zeros(n)
        self._theta_dot = np.zeros(n)
        self._k = np.zeros(n, dtype=np.int64)
        self._terms = np.zeros((n, n_terms, TERM_FIELDS))
        self._heights = np.zeros((n, 3))
        self._noise_std = np.zeros((n, 7))
        self._noise_bias = np.zeros((n, 7))
        self._noisy = np.zeros(n, dtype=bool)
        self._any_noise = False
        self._limit = np.full(n, math.inf)
        self._dead_zone = np.zeros(n)
        self._delay = np.zeros(n, dtype=np.int64)
        self._max_delay = 0
        self._delay_buffer = np.zeros((n, 1))
        self._payload = np.zeros((n, 2))
        self._factors = np.ones((n, len(PlantParams.names())))
        self.plant = PlantConstants(*(np.zeros(n) for _ in PlantConstants._fields))
        self._done = np.zeros(n, dtype=bool)
        self._static_ready = [False] * m
        self._ref_table: tuple[Any, np.ndarray] = (None, np.zeros((1, 3, 0)))
        self._ref_rows = np.zeros(n, dtype=np.int64)  # row of the reference table each sub-env follows
        self._episode_refs: list[Any] = [self.config.reference] * n
        self._has_reset = False
        self._streams: list[Any] = list(range(-1, -n - 1, -1))  # which sub-envs share a generator state
        self._prefetched = None
        self._actuated = any(c.uncertainties and any(mm.kind == "actuator" for mm in c.uncertainties) for c in self.configs)
        self._tilt_block = np.zeros((n, 0))
        self._tilt_next = np.full(n, TILT_BLOCK)
        self._set_plain()
        self._everyone = _read_only(np.ones(n, dtype=bool))
        self._nobody = np.zeros(n, dtype=bool)  # never written: the restart mask without autoreset
        self._no_force = np.zeros(n)  # never written: force and moment [N, N m] without force terms
        self._compiled = kernels.use_numba()

    # -----------------------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The true states, shape ``(num_envs, 4)``."""
        return np.stack([self._x, self._x_dot, self._theta, self._theta_dot], axis=1)

    def _seeds(self, seed: Any, mask: np.ndarray) -> list[Any]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            group = self.common_random_numbers
            return [int(seed) + (i % group if group else i) for i in range(n)]
        try:
            seeds = list(seed)
        except TypeError:
            raise ValueError(f"seed must be None, an int or a list of {n} seeds, got {seed!r}") from None
        if len(seeds) != n:
            raise ValueError(f"seed must be None, an int or a list of {n} seeds, got a list of {len(seeds)}")
        bad = [s for s in seeds if s is not None and (isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0)]
        if bad:
            raise ValueError(f"seeds must be None or integers >= 0, got {bad[:3]!r}")
        return seeds

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None):
        options = check_options(options, ("state", "reference", "reset_mask"))
        n = self.num_envs
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) "
                                 f"with at least one True, got {mask!r}")
        seeds = self._seeds(seed, mask)  # every argument is checked before anything changes
        ref = make_reference(options["reference"]) if "reference" in options else None
        states = parse_state(options["state"], n) if "state" in options else None
        if states is not None and states.ndim == 1:
            states = np.tile(states, (n, 1))
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool) and mask.all():
            super().reset(seed=int(seed))
        if ref is not None:
            for c in self.configs:
                c.reference = ref
            self._ref_table = (None, self._ref_table[1][:0])
            self._set_plain()
        self._reset_subset(mask, seeds, states)
        for i in np.flatnonzero([r is None for r in self._rngs]):  # sub-envs left out of a first, masked reset
            self._rngs[i], _ = seeding.np_random(None)
        self._done[mask] = False
        self._has_reset = True
        self._prefetched: tuple[np.ndarray, np.ndarray] | None = None
        self._whole_reset = bool(mask.all())  # what prefetching the noise needs
        obs = self._observation_rows(np.arange(n), noise=mask)  # sub-envs not reset draw no noise
        info = {"t": self._k * self.dt, "tracking_error": self.tracking_error(),
                "payload_mass": self._payload[:, 0].copy(), "payload_position": self._payload[:, 1].copy()}
        return obs, _with_masks(info, mask.copy())

    def _reset_subset(self, mask: np.ndarray, seeds: list[Any] | None = None, states: np.ndarray | None = None) -> None:
        """Reset the sub-envs in ``mask``: each draws from its own generator in the single env's
        order (start tilt, then the episode's uncertainty values). ``seeds`` (one per sub-env, or
        None for autoresets) reseeds them."""
        idx = np.flatnonzero(mask)
        rngs = self._rngs
        if seeds is not None:
            for i in idx:
                if seeds[i] is not None or rngs[i] is None:
                    rngs[i], _ = seeding.np_random(seeds[i])
                    self._tilt_next[i] = TILT_BLOCK  # a new generator: its block is drawn anew
                self._streams[i] = (seeds[i], int(self._slot_of[i])) if seeds[i] is not None else -1 - int(i)
        else:
            for i in idx.tolist():
                self._streams[i] = -1 - i
        draws: dict[int, dict[str, np.ndarray]] = {}
        tilt: Any = []
        if self._plain and states is None:  # plain configs draw nothing else: no Python loop per sub-env
            tilt = self._next_tilts(idx)
        per_sub_env = [] if self._plain else zip(idx.tolist(), self._slot_of[idx].tolist(), strict=True)
        for i, slot in per_sub_env:
            cfg = self.configs[slot]
            if states is None:
                tilt.append(cfg.initial_tilt.sample_one(rngs[i]))
            if cfg.uncertainties:
                draws[i] = cfg.uncertainties.sample_episode(rngs[i], 1)
            if cfg.reference.random:  # after the uncertainties, as the single env draws
                self._episode_refs[i] = cfg.reference.sample(rngs[i])
        if states is None:
            self._x[idx] = 0.0
            self._x_dot[idx] = 0.0
            self._theta[idx] = tilt
            self._theta_dot[idx] = 0.0
        else:
            self._x[idx], self._x_dot[idx], self._theta[idx], self._theta_dot[idx] = states[idx].T
        self._k[idx] = 0
        if self.config.reference.random:
            self._write_reference_rows(idx)
        for slot, cfg in enumerate(self.configs):
            if not cfg.uncertainties:
                if not self._static_ready[slot]:  # a plant without randomness is derived once
                    sub = self._slot_index[slot]
                    self._apply_draw(slot, sub, cfg.uncertainties.sample_episode(None, sub.size))  # type: ignore[arg-type]
                    self._static_ready[slot] = True
                continue
            sub = idx[self._slot_of[idx] == slot]
            if sub.size:
                stacked = {key: np.concatenate([draws[i][key] for i in sub]) for key in draws[int(sub[0])]}
                self._apply_draw(slot, sub, stacked)
        if self._actuated:  # only actuator models delay
            max_delay = int(self._delay.max(initial=0))
            if max_delay != self._max_delay:
                self._delay_buffer = np.zeros((self.num_envs, max(max_delay, 1)))
                self._max_delay = max_delay
            self._delay_buffer[idx] = 0.0

    def _set_plain(self) -> None:
        """Whether every config is plain (no uncertainty model, no random reference: an episode
        draws its start tilt only, from a block drawn ahead); set again when the reference changes."""
        self._plain = not any(c.uncertainties or c.reference.random for c in self.configs)
        if self._plain and self._tilt_block.shape[1] == 0:
            self._tilt_block = np.zeros((self.num_envs, TILT_BLOCK))
        self._tilt_next[:] = TILT_BLOCK  # blocks drawn under another reference are not reused

    def _fill_tilt_blocks(self, idx: np.ndarray) -> None:
        """Draw a new block of :data:`TILT_BLOCK` start tilts for each sub-env in ``idx`` whose
        block is used up (plain configs, whose generators draw nothing else), in one call per
        sub-env (``Distribution.sample`` gives the same numbers as as many ``sample_one``): an
        autoreset costs no Python call per sub-env, and the tilts are a single env's."""
        nxt = self._tilt_next
        for i in idx[nxt[idx] >= TILT_BLOCK].tolist():
            self._tilt_block[i] = self.configs[self._slot_of[i]].initial_tilt.sample(self._rngs[i], TILT_BLOCK)
            nxt[i] = 0

    def _next_tilts(self, idx: np.ndarray) -> np.ndarray:
        """The next start tilt of each sub-env in ``idx`` (plain configs), from its block."""
        self._fill_tilt_blocks(idx)
        nxt = self._tilt_next
        tilts = self._tilt_block[idx, nxt[idx]]
        nxt[idx] += 1
        return tilts

    def _apply_draw(self, slot: int, sub: np.ndarray, stacked: dict[str, np.ndarray]) -> None:
        cfg = self.configs[slot]
        consts, heights = episode_plant(cfg, stacked, sub)
        for field, value in zip(PlantConstants._fields, consts, strict=True):
            getattr(self.plant, field)[sub] = value
        self._heights[sub] = heights
        k = stacked["force_terms"].shape[1]
        self._terms[sub] = 0.0
        self._terms[sub, :k] = stacked["force_terms"]
        self._noise_std[sub] = stacked["noise_std"]
        self._noise_bias[sub] = stacked["noise_bias"]
        self._noisy[sub] = cfg.uncertainties.has_noise
        self._any_noise = bool(self._noisy.any())
        self._limit[sub] = stacked["voltage_limit"]
        self._dead_zone[sub] = stacked["dead_zone"]
        self._delay[sub] = stacked["delay"]
        self._payload[sub, 0], self._payload[sub, 1] = episode_payload(cfg, stacked, sub)
        self._factors[sub] = stacked["factors"]

    def tracking_error(self) -> np.ndarray:
        """The true ``x_ref - x`` [m] of every sub-env now (noise-free)."""
        return self._reference(self._k)[0] - self._x

    @property
    def episode_references(self) -> list[Any]:
        """The reference each sub-env follows in its current episode (drawn at reset for
        ``reference="random"``, else the env's one reference)."""
        if self.config.reference.random:
            return list(self._episode_refs)
        return [self.config.reference] * self.num_envs

    def reference_now(self) -> np.ndarray:
        """``x_ref, x_ref_dot, x_ref_ddot`` of every sub-env at its current step, shape ``(3, num_envs)``."""
        return self._reference(self._k)

    def start_episodes(self, horizon: int, *, seed: Any = None, options: dict[str, Any] | None = None) -> EpisodeBatch:
        """Reset every sub-env (as :meth:`reset`) and tabulate its coming episode of ``horizon`` steps.

        Forces and the reference are the env's own functions at the step times; the sensor noise
        of the observations after steps ``1..horizon`` is drawn from each sub-env's own generator
        in the order :meth:`step` draws it (sub-envs seeded alike, as with
        ``common_random_numbers``, share one row). The generators are then spent: call
        :meth:`reset` before stepping this env again."""
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if options and "reset_mask" in options:
            raise ValueError("start_episodes resets every sub-env; options['reset_mask'] is not allowed")
        horizon = int(horizon)
        if self.config.reference.random or (options and make_reference(options.get("reference")).random):
            raise ValueError("start_episodes tabulates one reference for every sub-env; reference='random' is not allowed")
        obs, _ = self.reset(seed=seed, options=options)
        n = self.num_envs
        force = np.zeros((horizon, n))
        moment = np.zeros((horizon, n))
        if self._terms.shape[1]:
            t = np.arange(horizon)[:, None, None] * self.dt
            active = ((t >= self._terms[None, :, :, 2]) & (t < self._terms[None, :, :, 3])).any(axis=(1, 2))
            for k in np.flatnonzero(active).tolist():
                force[k], moment[k] = force_terms(np.full(n, k * self.dt), self._terms, self._heights)
        noise, noise_row = self._draw_noise(horizon)
        self._has_reset = False  # the generators are spent
        cfg = self.config
        return EpisodeBatch(
            state=np.stack([self._x, self._x_dot, self._theta, self._theta_dot]).copy(),
            plant=PlantConstants(*(np.array(v, dtype=float) for v in self.plant)), first_observation=obs,
            reference=np.ascontiguousarray(self._reference_table(horizon)[0, :, : horizon + 1].T),
            force=force, force_moment=moment, voltage_limit=self._limit.copy(), dead_zone=self._dead_zone.copy(),
            delay=self._delay.copy(), noise=noise, noise_row=noise_row, max_voltage=float(cfg.max_voltage),
            dt=float(cfg.dt), substeps=int(cfg.substeps), tilt_limit=float(cfg.tilt_limit),
            error_limit=float(cfg.error_limit), weights=cfg.weights)

    def _draw_noise(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The sensor noise of the observations after the next ``steps`` steps, ``(steps, rows, 7)``,
        each noisy sub-env's from its own generator in the order :meth:`step` draws it; sub-envs
        seeded alike at the last reset share one row. Returns the table and each sub-env's row
        (-1 without noise)."""
        rows: dict[Any, int] = {}
        noise_row = np.full(self.num_envs, -1, dtype=np.int64)
        leaders: dict[int, int] = {}
        for i in np.flatnonzero(self._noisy).tolist():
            row = rows.setdefault(self._streams[i], len(rows))
            noise_row[i] = row
            leaders.setdefault(row, i)
        noise = np.zeros((steps, len(rows), 7))
        for row, i in leaders.items():
            noise[:, row] = self._noise_bias[i] + self._noise_std[i] * self._rngs[i].standard_normal((steps, 7))
        return noise, noise_row

    def prefetch_noise(self, steps: int | None = None) -> None:
        """Draw the sensor noise of the next ``steps`` (default ``max_episode_steps``) observations
        now, for a recorded episode: :meth:`step` then adds the same numbers it would have drawn,
        without a generator call per sub-env and step. Only without autoreset and right after a
        :meth:`reset` of every sub-env. Sub-envs seeded alike (``common_random_numbers``) share
        the draws, drawn from the first one's generator; afterwards the generators are not where
        per-step drawing would have left them, so reset with a seed before the next episode (the
        results stay a function of the seeds)."""
        if self.autoreset_mode != AutoresetMode.DISABLED:
            raise ValueError("prefetch_noise is for recorded episodes: autoreset_mode must be DISABLED")
        if not self._has_reset or self._k.any() or not self._whole_reset:
            raise ValueError("prefetch_noise must follow a reset() of every sub-env (no reset_mask) directly")
        steps = self.max_episode_steps if steps is None else int(steps)
        self._prefetched = self._draw_noise(steps) if self._noisy.any() else None

    @property
    def mismatch_factors(self) -> np.ndarray:
        """This episode's parameter factors per sub-env, ``(num_envs, 10)`` in the order of
        :meth:`twsbr_gym.params.PlantParams.names`."""
        return self._factors.copy()

    @property
    def force_terms(self) -> np.ndarray:
        """This episode's sampled force terms, ``(num_envs, K, 6)`` (see ``TERM_FIELDS``)."""
        return self._terms.copy()

    def _reference_table(self, steps: int) -> np.ndarray:
        """The references ``(R, 3, K)`` at steps ``0..K-1`` with ``K > steps``: one row for a fixed
        reference, row ``i`` for sub-env ``i`` under ``reference="random"`` (a reference is a pure
        function of time; the table holds the same values as calling it)."""
        ref = self.config.reference
        table = self._ref_table[1]
        if self._ref_table[0] is not ref or table.shape[2] <= steps:
            size = max(self.max_episode_steps + 1, 2 * steps)
            times = np.arange(size) * self.dt
            if ref.random:
                self._ref_rows = np.arange(self.num_envs, dtype=np.int64)
                table = np.zeros((self.num_envs, 3, size))
                self._ref_table = (ref, table)
                self._write_reference_rows(np.arange(self.num_envs))
            else:
                self._ref_rows = np.zeros(self.num_envs, dtype=np.int64)
                table = np.ascontiguousarray(np.stack(ref(times))[None])
                self._ref_table = (ref, table)
        return table

    def _write_reference_rows(self, idx: np.ndarray) -> None:
        """Tabulate the episode references of the sub-envs ``idx`` (``reference="random"``)."""
        table = self._ref_table[1]
        if self._ref_table[0] is not self.config.reference:
            self._reference_table(0)  # builds every row
            return
        times = np.arange(table.shape[2]) * self.dt
        for i in idx.tolist():
            ref = self._episode_refs[i]
            table[i] = 0.0 if ref.random else np.stack(ref(times))  # not drawn yet: no episode so far

    def _reference(self, k: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """``x_ref, x_ref_dot, x_ref_ddot`` at steps ``k`` of the sub-envs ``idx`` (default all),
        shape ``(3, len(k))``."""
        table = self._reference_table(int(k.max(initial=0)))
        if table.shape[0] == 1:
            return table[0][:, k]
        rows = np.arange(self.num_envs) if idx is None else idx
        return table[rows, :, k].T

    def _add_noise(self, obs: np.ndarray, rows: np.ndarray, index: np.ndarray | None = None) -> None:
        """Sensor noise on ``obs[j]`` for sub-env ``index[j]`` (``index`` defaults to ``rows``):
        each noisy sub-env draws from its own generator."""
        index = rows if index is None else index
        for j, i in zip(rows, index, strict=True):
            if self._noisy[i]:
                obs[j] = sensor_reading(obs[j], self._noise_bias[i] + self._noise_std[i] * self._rngs[i].standard_normal(7))

    def _observation_rows(self, idx: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """Observations of the sub-envs ``idx`` only; noise is drawn for them (or for those with
        ``noise[j]``)."""
        r = self._reference(self._k[idx], idx)
        obs = np.stack([self._x[idx], self._x_dot[idx], self._theta[idx], self._theta_dot[idx], r[0], r[1], r[2]],
                       axis=1)
        rows = np.arange(idx.size) if noise is None else np.flatnonzero(noise)
        self._add_noise(obs, rows, idx[rows])
        return obs

    def step(self, actions: Any):
        if not self._has_reset:
            raise ResetNeeded("Call reset before step.")
        n = self.num_envs
        a = np.asarray(actions)
        if a.shape not in ((n,), (n, 1)) or a.dtype.kind not in NUMERIC_KINDS:
            raise ValueError(f"actions must be real numbers of shape ({n}, 1) or ({n},), got "
                             f"{'shape ' + str(a.shape) if a.dtype.kind in NUMERIC_KINDS else 'dtype ' + str(a.dtype)}")
        a = np.asarray(a, dtype=float).reshape(n)
        if not np.isfinite(a).all():
            bad = ~np.isfinite(a)
            raise ValueError(f"actions must be finite; sub-env(s) {np.flatnonzero(bad).tolist()} got {a[bad].tolist()}")
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        restart = self._done if next_step else self._nobody
        live = ~restart
        starts = None
        if next_step and restart.any():  # these sub-envs reset instead of stepping; their action is ignored
            if self._plain:  # a plain autoreset draws its start tilt only: the kernel takes it from the block
                self._fill_tilt_blocks(np.flatnonzero(restart))
                starts = kernels.StartTilts(self._tilt_block, self._tilt_next)
            else:
                self._reset_subset(restart)
        if self._terms.shape[1]:
            force, moment = force_terms(self._k * self.dt, self._terms, self._heights)
        else:
            force = moment = self._no_force
        state = (self._x, self._x_dot, self._theta, self._theta_dot)
        amplifier = kernels.Amplifier(self.max_voltage, self._limit, self._dead_zone, self._delay, self._delay_buffer)
        res = kernels.step_batch(state, a, amplifier, force, moment, self.plant, self._k, restart,
                                 self._reference_table(self._furthest_step()), self._ref_rows, self.config,
                                 self.max_episode_steps, starts=starts, compiled=self._compiled)
        obs, rew, terminated, truncated = res.obs, res.reward, res.terminated, res.truncated
        if self._any_noise:
            noisy = np.flatnonzero(self._noisy)
            if self._prefetched is not None:  # drawn ahead in the same order (prefetch_noise)
                table, row = self._prefetched
                if self._k[noisy].max() > table.shape[0]:
                    raise ValueError(f"stepped past the {table.shape[0]} prefetched steps; reset first")
                obs[noisy] = sensor_reading(obs[noisy], table[self._k[noisy] - 1, row[noisy]])
            else:
                self._add_noise(obs, noisy)
        if res.blown.any():
            obs[res.blown] = np.clip(np.nan_to_num(obs[res.blown], nan=0.0), -OBS_HIGH, OBS_HIGH)
        stepped = _read_only(live) if next_step else self._everyone  # the sub-envs that stepped
        everyone = self._everyone
        info = {"t": res.t, "_t": everyone, "voltage": res.voltage, "_voltage": stepped,
                "saturated": res.saturated, "_saturated": stepped, "tracking_error": res.error,
                "_tracking_error": everyone, "fallen": res.fallen, "_fallen": stepped, "lost": res.lost,
                "_lost": stepped, "numerical_blowup": res.blown, "_numerical_blowup": stepped,
                "force": force if force is not self._no_force else _read_only(force.view()), "_force": stepped,
                "payload_mass": self._payload[:, 0].copy(), "_payload_mass": everyone,
                "payload_position": self._payload[:, 1].copy(), "_payload_position": everyone}
        done = terminated | truncated
        if next_step:
            self._done = done
        elif self.autoreset_mode == AutoresetMode.SAME_STEP:
            if done.any():
                final_obs = np.zeros_like(obs)
                final_obs[done] = obs[done]
                info["final_obs"] = final_obs
                info["_final_obs"] = done.copy()
                info["final_info"] = _with_masks({k: v.copy() for k, v in info.items() if not k.startswith("_")}, done.copy())
                info["_final_info"] = done.copy()
                self._reset_subset(done)
                obs[done] = self._observation_rows(np.flatnonzero(done))
                info["t"][done] = 0.0
                info["tracking_error"][done] = self.tracking_error()[done]
                info["payload_mass"][done] = self._payload[done, 0]
                info["payload_position"][done] = self._payload[done, 1]
            self._done = np.zeros(n, dtype=bool)
        else:
            self._done = done
        return obs, rew, terminated, truncated, info

    def _furthest_step(self) -> int:
        """A step count no sub-env's next step passes: ``max_episode_steps`` with autoreset (an
        episode ends there), the largest step counter plus one without."""
        if self.autoreset_mode != AutoresetMode.DISABLED:
            return self.max_episode_steps
        return int(self._k.max()) + 1

    def close_extras(self, **kwargs: Any) -> None:
        pass


def _read_only(mask: np.ndarray) -> np.ndarray:
    mask.flags.writeable = False
    return mask


def _with_masks(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``info`` with Gymnasium's ``_key`` mask beside every key, ``mask`` for all (read-only:
    shared between keys, never copied). :meth:`TWSBRVectorEnv.step` writes its masks out."""
    mask = _read_only(mask)
    out: dict[str, Any] = {}
    for key, value in info.items():
        out[key] = value
        out[f"_{key}"] = mask
    return out
