"""``TWSBRVectorEnv``: ``num_envs`` robots stepped together, one array per state component."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from twsbr_gym import kernels, task
from twsbr_gym.episodes import EpisodeBatch, Episodes, EpisodeSource, parse_seeds, tabulate
from twsbr_gym.errors import is_integer
from twsbr_gym.references import ReferenceTable, make_reference
from twsbr_gym.step import task_of
from twsbr_gym.task import OBS_HIGH, ConfiguredEnv, check_options, parse_state, read_only, with_masks
from twsbr_gym.uncertainty import force_terms

__all__ = ["TWSBRVectorEnv", "EpisodeBatch"]


class TWSBRVectorEnv(ConfiguredEnv, VectorEnv):
    """The [`twsbr_gym.env.TWSBREnv`][twsbr_gym.env.TWSBREnv] task for ``num_envs`` robots at once, natively batched.

    Spaces, reward, termination and info are those of the single env (batched: actions
    ``(num_envs, 1)``, observations ``(num_envs, 7)``, info a dict of arrays with ``_key``
    masks). Sub-env ``i`` behaves exactly like a single env reset with seed ``seed + i``: each
    sub-env owns a generator, and the same step ([`twsbr_gym.step`][twsbr_gym.step]) moves both (tested to 1e-12).
    The per-episode state is the tabulated episode ([`twsbr_gym.episodes.Episodes`][twsbr_gym.episodes.Episodes]).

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
        Every other argument is that of the single env; ``payload_mass``, ``payload_position``,
        ``force_height`` and any plant parameter may also be one value per sub-env ``(num_envs,)``.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int = 1000,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        scenario: Any = None,
        reference: Any = None,
        initial_tilt: Any = None,
        uncertainties: Any = (),
        common_random_numbers: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        n, steps, self.autoreset_mode, crn = task.vector_arguments(
            num_envs, max_episode_steps, autoreset_mode, render_mode, common_random_numbers, kwargs
        )
        self.configs, n_terms = task.slot_configs(n, steps, scenario, reference, initial_tilt, uncertainties, kwargs)
        self.config, self.num_envs, self.max_episode_steps = self.configs[0], n, steps
        self.metadata, self.render_mode = {**self.metadata, "autoreset_mode": self.autoreset_mode}, None
        self.common_random_numbers = crn
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.single_observation_space = spaces.Box(-OBS_HIGH, OBS_HIGH, dtype=np.float64)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._slot_of = np.arange(n) % len(self.configs)
        self._source = EpisodeSource(self.configs, self._slot_of)
        self.episodes = Episodes.empty(n, n_terms)
        self._static = [not c.uncertainties for c in self.configs]  # derived once, at the first reset
        self._state = kernels.StepState.zeros(n)
        self._references = ReferenceTable(n, self.config.dt, steps, self.config.reference)
        self._done = np.zeros(n, dtype=bool)
        self._has_reset, self._whole_reset = False, False
        self._plain = not any(c.uncertainties or c.reference.random for c in self.configs)
        self._everyone = read_only(np.ones(n, dtype=bool))
        self._no_force = read_only(np.zeros(n))  # force and moment [N, N m] without force terms
        self._compiled, self._task = kernels.use_numba(), task_of(self.config, steps)

    @property
    def state(self) -> np.ndarray:
        """The true states, shape ``(num_envs, 4)``."""
        return self._state.values.T.copy()

    @property
    def plant(self) -> Any:
        """This episode's true plant constants per sub-env (arrays ``(num_envs,)``)."""
        return self.episodes.plant

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None):
        options = check_options(options, ("state", "reference", "reset_mask"))
        n = self.num_envs
        mask = options.pop("reset_mask", None)
        mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask)
        if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with at least one True, got {mask!r}")
        seeds = parse_seeds(seed, n, self.common_random_numbers)  # every argument is checked before anything changes
        ref = make_reference(options["reference"]) if "reference" in options else None
        states = np.broadcast_to(parse_state(options["state"], n), (n, 4)) if "state" in options else None
        if is_integer(seed) and mask.all():
            super().reset(seed=int(seed))
        if ref is not None:
            for c in self.configs:
                c.reference = ref
            self._references.use(ref)
            self._plain = not any(c.uncertainties or c.reference.random for c in self.configs)
            self._source.forget_blocks()
        self._reset_rows(mask, seeds, states)
        self._source.fill()
        self._done[mask] = False
        self._has_reset, self._source.prefetched, self._whole_reset = True, None, bool(mask.all())
        obs = self._observation_rows(np.arange(n), noise=mask)  # sub-envs not reset draw no noise
        info = {
            "t": self._state.k * self.dt,
            "tracking_error": self.tracking_error(),
            "payload_mass": self.episodes.payload[:, 0].copy(),
            "payload_position": self.episodes.payload[:, 1].copy(),
        }
        return obs, with_masks(info, mask.copy())

    def _reset_rows(self, mask: np.ndarray, seeds: list[Any] | None = None, states: np.ndarray | None = None) -> None:
        """Reset the sub-envs in ``mask``, each drawing from its own generator in the single env's
        order; ``seeds`` (one per sub-env, None for autoresets) reseeds them."""
        idx = np.flatnonzero(mask)
        self._source.reseed(idx, seeds)
        st = self._state
        if self._plain and states is None:  # plain configs draw nothing else: no Python loop per sub-env
            tilts, draws, refs = self._source.next_tilts(idx), {}, {}
        else:
            tilts, draws, refs = self._source.draw(idx, tilts=states is None)
        values = (0.0, 0.0, tilts, 0.0) if states is None else states[idx].T
        st.x[idx], st.x_dot[idx], st.theta[idx], st.theta_dot[idx] = values
        st.k[idx] = 0
        if refs:
            self._references.draw(refs)
        for slot, cfg in enumerate(self.configs):
            sub = self._slot_of == slot
            if self._static[slot] is True:  # a plant without randomness is derived once
                self.episodes.assign(sub, tabulate(cfg, cfg.uncertainties.sample_episode(None, int(sub.sum())), sub))
                self._static[slot] = None
            elif self._static[slot] is False and (rows := idx[sub[idx]]).size:
                stacked = {key: np.concatenate([draws[i][key] for i in rows]) for key in draws[int(rows[0])]}
                self.episodes.assign(rows, tabulate(cfg, stacked, rows))
        delay = self.episodes.amplifier.delay
        if st.fifo.shape[1] < delay.max(initial=1):  # a longer ring for the longest delay
            self._state = st._replace(fifo=np.zeros((self.num_envs, int(delay.max()))))
        self._state.fifo[idx] = 0.0
        self._state.head[idx] = 0

    def tracking_error(self) -> np.ndarray:
        """The true ``x_ref - x`` [m] of every sub-env now (noise-free)."""
        return self._references.at(self._state.k)[0] - self._state.x

    @property
    def episode_references(self) -> list[Any]:
        """The reference each sub-env follows in its current episode (drawn at reset for
        ``reference="random"``, else the env's one reference)."""
        if self.config.reference.random:
            return list(self._references.episode)
        return [self.config.reference] * self.num_envs

    def reference_now(self) -> np.ndarray:
        """``x_ref, x_ref_dot, x_ref_ddot`` of every sub-env at its current step, shape ``(3, num_envs)``."""
        return self._references.at(self._state.k)

    def start_episodes(self, horizon: int, *, seed: Any = None, options: dict[str, Any] | None = None) -> EpisodeBatch:
        """Reset every sub-env (as `reset`) and tabulate its coming episode of ``horizon``
        steps (an [`twsbr_gym.episodes.EpisodeBatch`][twsbr_gym.episodes.EpisodeBatch]): forces and the reference at the step
        times, the sensor noise drawn as `step` draws it. The generators are then spent:
        call `reset` before stepping this env again."""
        horizon = task.positive_int("horizon", horizon)
        if options and "reset_mask" in options:
            raise ValueError("start_episodes resets every sub-env; options['reset_mask'] is not allowed")
        if self.config.reference.random or (options and make_reference(options.get("reference")).random):
            raise ValueError("start_episodes tabulates one reference for every sub-env; reference='random' is not allowed")
        obs, _ = self.reset(seed=seed, options=options)
        noise, noise_row = self._source.noise_table(horizon, self.episodes)
        self._has_reset = False  # the generators are spent
        return EpisodeBatch(
            self._state.values.copy(),
            self.episodes.copy(),
            obs,
            np.ascontiguousarray(self._references.covering(horizon)[0, :, : horizon + 1].T),
            *self.episodes.force_table(horizon, self.dt),
            noise,
            noise_row,
            task_of(self.config, self.max_episode_steps),
        )

    def prefetch_noise(self, steps: int | None = None) -> None:
        """Draw the sensor noise of the next ``steps`` (default ``max_episode_steps``) observations
        now (a recorded episode, right after a `reset` of every sub-env without autoreset):
        `step` adds the same numbers, without a generator call per sub-env and step."""
        if self.autoreset_mode != AutoresetMode.DISABLED:
            raise ValueError("prefetch_noise is for recorded episodes: autoreset_mode must be DISABLED")
        if not self._has_reset or self._state.k.any() or not self._whole_reset:
            raise ValueError("prefetch_noise must follow a reset() of every sub-env (no reset_mask) directly")
        steps = self.max_episode_steps if steps is None else int(steps)
        self._source.prefetched = self._source.noise_table(steps, self.episodes) if self.episodes.noisy.any() else None

    @property
    def mismatch_factors(self) -> np.ndarray:
        """This episode's parameter factors per sub-env, ``(num_envs, 10)`` (``PlantParams.names()`` order)."""
        return self.episodes.factors.copy()

    @property
    def force_terms(self) -> np.ndarray:
        """This episode's sampled force terms, ``(num_envs, K, 6)`` (see ``TERM_FIELDS``)."""
        return self.episodes.force_terms.copy()

    def _observation_rows(self, idx: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """Observations of the sub-envs ``idx``; noise is drawn for the noisy ones (of ``noise``)."""
        st = self._state
        r = self._references.at(st.k[idx], idx)
        obs = np.stack([st.x[idx], st.x_dot[idx], st.theta[idx], st.theta_dot[idx], r[0], r[1], r[2]], axis=1)
        rows = np.arange(idx.size) if noise is None else np.flatnonzero(noise)
        rows = rows[self.episodes.noisy[idx[rows]]]
        obs[rows] = kernels.BATCHED_STEP.read(obs[rows], self._source.noise(idx[rows], self.episodes), kernels.HIGH)
        return obs

    def _disturbance(self) -> kernels.Disturbance:
        """This step's forces and sensor noise (drawn after any autoreset's draws, as a single env draws)."""
        e, k = self.episodes, self._state.k
        force = moment = self._no_force
        if e.force_terms.shape[1]:
            force, moment = force_terms(k * self.dt, e.force_terms, e.heights)
        return kernels.Disturbance(force, moment, self._source.step_noise(k, e), e.noisy)

    def step(self, actions: Any):
        if not self._has_reset:
            raise ResetNeeded("Call reset before step.")
        n = self.num_envs
        a = task.batched_actions(actions, n)
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        restart = self._done if next_step else np.zeros(n, dtype=bool)
        tilts = None
        if next_step and restart.any():  # these sub-envs reset instead of stepping; their action is ignored
            if self._plain:  # a plain autoreset draws its start tilt only: the step takes it from the block
                tilts = self._source.start_tilts(np.flatnonzero(restart))
            else:
                self._reset_rows(restart)
        dist = self._disturbance()
        furthest = self.max_episode_steps if self.autoreset_mode != AutoresetMode.DISABLED else int(self._state.k.max()) + 1
        ref = self._references.record(furthest)  # (table, rows), as kernels.Reference
        res = kernels.step_batch(
            self._state,
            self.episodes.plant,
            self.episodes.amplifier,
            a,
            dist,
            kernels.Restart(restart, tilts is not None, *(tilts or kernels.NO_RESTART_TILTS)),
            ref,
            self._task,
            compiled=self._compiled,
        )
        stepped = read_only(~restart) if next_step else self._everyone  # the sub-envs that stepped
        force = dist.force if dist.force is not self._no_force else read_only(dist.force.view())
        everyone, pay = self._everyone, self.episodes.payload
        info = {
            "t": res.t,
            "_t": everyone,
            "voltage": res.voltage,
            "_voltage": stepped,
            "saturated": res.saturated,
            "_saturated": stepped,
            "tracking_error": res.error,
            "_tracking_error": everyone,
            "fallen": res.fallen,
            "_fallen": stepped,
            "lost": res.lost,
            "_lost": stepped,
            "numerical_blowup": res.blown,
            "_numerical_blowup": stepped,
            "force": force,
            "_force": stepped,
            "payload_mass": pay[:, 0].copy(),
            "_payload_mass": everyone,
            "payload_position": pay[:, 1].copy(),
            "_payload_position": everyone,
        }
        done = res.terminated | res.truncated
        self._done = done if self.autoreset_mode != AutoresetMode.SAME_STEP else np.zeros(n, dtype=bool)
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            self._same_step_reset(done, res.obs, info)
        return res.obs, res.reward, res.terminated, res.truncated, info

    def _same_step_reset(self, done: np.ndarray, obs: np.ndarray, info: dict[str, Any]) -> None:
        """SB3's autoreset: the final observation and info aside, the new episode's in their place."""
        final_obs = np.zeros_like(obs)
        final_obs[done] = obs[done]
        info["final_obs"], info["_final_obs"] = final_obs, done.copy()
        info["final_info"] = with_masks({k: v.copy() for k, v in info.items() if not k.startswith("_")}, done.copy())
        info["_final_info"] = done.copy()
        self._reset_rows(done)
        obs[done] = self._observation_rows(np.flatnonzero(done))
        info["t"][done] = 0.0
        info["tracking_error"][done] = self.tracking_error()[done]
        info["payload_mass"][done] = self.episodes.payload[done, 0]
        info["payload_position"][done] = self.episodes.payload[done, 1]

    def close_extras(self, **kwargs: Any) -> None:
        pass
