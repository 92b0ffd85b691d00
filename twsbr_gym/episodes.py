"""Episodes as data: what fixes an episode of each sub-env, tabulated, and where its randomness comes from.

An episode draw
([`twsbr_gym.uncertainty.UncertaintySet.sample_episode`][twsbr_gym.uncertainty.UncertaintySet.sample_episode])
becomes an `Episodes` table, one row per sub-env: the true plant, the force terms and the heights they act at,
the sensor's noise and the amplifier. The single env holds a table of one row, the vector env one of
``num_envs`` rows, and `EpisodeBatch` adds what a whole episode needs ahead (the reference, the forces and the
sensor noise at every step) for the fused loop of [`twsbr_gym.kernels`][twsbr_gym.kernels]. A plain
configuration (no model, no random reference) holds the neutral row; only what the table holds differs.

`EpisodeSource` owns the randomness: one generator per sub-env, drawn in the single env's
order (start tilt, the models' episode values, a random reference, then each observation's noise),
so that sub-env ``i`` of a vector env reset with seed ``s`` is a single env reset with ``s + i``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from gymnasium.utils import seeding

from twsbr_gym.errors import is_integer
from twsbr_gym.params import PlantConstants, PlantParams
from twsbr_gym.step import Amplifier, Task
from twsbr_gym.task import EnvConfig, episode_payload, episode_plant
from twsbr_gym.uncertainty import TERM_FIELDS, force_terms

__all__ = ["Episodes", "tabulate", "EpisodeSource", "EpisodeBatch", "TILT_BLOCK", "start_tilt", "parse_seeds"]

TILT_BLOCK = 64
"""Start tilts drawn ahead per sub-env of a plain config (one generator call per 64 episodes)."""


class Episodes(NamedTuple):
    """The episode of ``n`` sub-envs (leading axis ``n``): the true ``plant`` (arrays ``(n,)``),
    the force ``heights`` [m] of the top, CoM and axle ``(n, 3)``, the ``force_terms``
    ``(n, K, 6)``, ``noise_std`` and ``noise_bias`` ``(n, 7)`` with ``noisy`` ``(n,)``, the
    ``amplifier``, the ``payload`` ``(n, 2)`` [kg, factor of com_height] and the mismatch
    ``factors`` ``(n, 10)``."""

    plant: PlantConstants
    heights: np.ndarray
    force_terms: np.ndarray
    noise_std: np.ndarray
    noise_bias: np.ndarray
    noisy: np.ndarray
    amplifier: Amplifier
    payload: np.ndarray
    factors: np.ndarray

    @classmethod
    def empty(cls, n: int, terms: int = 0) -> Episodes:
        return cls(
            PlantConstants(*(np.zeros(n) for _ in PlantConstants._fields)),
            np.zeros((n, 3)),
            np.zeros((n, terms, TERM_FIELDS)),
            np.zeros((n, 7)),
            np.zeros((n, 7)),
            np.zeros(n, dtype=bool),
            Amplifier(np.full(n, np.inf), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)),
            np.zeros((n, 2)),
            np.ones((n, len(PlantParams.names()))),
        )

    def assign(self, rows: Any, other: Episodes) -> None:
        """Write ``other`` (one row per index of ``rows``) into rows ``rows`` in place."""
        for mine, theirs in zip(_leaves(self), _leaves(other), strict=True):
            if mine.ndim == 3:  # force terms: fewer columns than the table's are padded with zeros
                mine[rows] = 0.0
                mine[rows, : theirs.shape[1]] = theirs
            else:
                mine[rows] = theirs

    def copy(self) -> Episodes:
        return Episodes(*(type(v)(*(np.array(a) for a in v)) if isinstance(v, tuple) else v.copy() for v in self))

    def force_table(self, horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(force [N], moment [N m])`` held over steps ``0..horizon-1``, each ``(horizon, n)``."""
        terms, n = self.force_terms, self.heights.shape[0]
        force, moment = np.zeros((horizon, n)), np.zeros((horizon, n))
        if terms.shape[1]:
            t = np.arange(horizon)[:, None, None] * dt
            active = ((t >= terms[None, :, :, 2]) & (t < terms[None, :, :, 3])).any(axis=(1, 2))
            for k in np.flatnonzero(active).tolist():
                force[k], moment[k] = force_terms(np.full(n, k * dt), terms, self.heights)
        return force, moment


def _leaves(e: Episodes) -> list[np.ndarray]:
    return [a for v in e for a in (v if isinstance(v, tuple) else (v,))]


def tabulate(config: EnvConfig, draw: dict[str, np.ndarray], index: Any = slice(None)) -> Episodes:
    """The `Episodes` of the sub-envs ``index`` of ``config`` for one episode draw."""
    plant, heights = episode_plant(config, draw, index)
    mass, position = episode_payload(config, draw, index)
    n = draw["factors"].shape[0]
    return Episodes(
        plant,
        heights,
        draw["force_terms"],
        draw["noise_std"],
        draw["noise_bias"],
        np.full(n, config.uncertainties.has_noise),
        Amplifier(draw["voltage_limit"], draw["dead_zone"], draw["voltage_offset"], draw["delay"]),
        np.stack([mass, position], axis=1),
        draw["factors"],
    )


class EpisodeBatch(NamedTuple):
    """Whole episodes of ``n`` sub-envs tabulated ahead, for a compiled loop that runs them without stepping
    the env
    ([`twsbr_gym.vector_env.TWSBRVectorEnv.start_episodes`][twsbr_gym.vector_env.TWSBRVectorEnv.start_episodes]):
    the true start ``state`` ``(4, n)``, the ``episodes``, the ``first_observation`` ``(n, 7)``, the
    ``reference`` ``(H + 1, 3)`` at steps ``0..H``, ``force`` and ``force_moment`` ``(H, n)`` [N, N m] held
    over step ``k``, the sensor ``noise`` ``(H, rows, 7)`` added after step ``k + 1`` (row ``noise_row[i]``
    for sub-env ``i``, -1 without noise) and the ``task``."""

    state: np.ndarray
    episodes: Episodes
    first_observation: np.ndarray
    reference: np.ndarray
    force: np.ndarray
    force_moment: np.ndarray
    noise: np.ndarray
    noise_row: np.ndarray
    task: Task

    @property
    def horizon(self) -> int:
        return self.force.shape[0]

    @property
    def num_envs(self) -> int:
        return self.state.shape[1]


def start_tilt(drawn: float, draw: dict[str, np.ndarray]) -> float:
    """The start tilt [rad] of an episode: a model's (the draw's ``initial_tilt`` channel) where
    one drew it, else the one drawn from the env's start-tilt distribution."""
    tilt = float(draw["initial_tilt"][0])
    return tilt if tilt == tilt else drawn


def parse_seeds(seed: Any, n: int, group: int | None) -> list[Any]:
    """``reset``'s ``seed`` as one seed per sub-env: None, ``s + i`` (``s + i % group`` with
    common random numbers) or a list of ``n`` seeds."""
    if seed is None:
        return [None] * n
    if is_integer(seed):
        return [int(seed) + (i % group if group else i) for i in range(n)]
    try:
        seeds = list(seed)
    except TypeError:
        raise ValueError(f"seed must be None, an int or a list of {n} seeds, got {seed!r}") from None
    if len(seeds) != n:
        raise ValueError(f"seed must be None, an int or a list of {n} seeds, got a list of {len(seeds)}")
    bad = [s for s in seeds if s is not None and (not is_integer(s) or s < 0)]
    if bad:
        raise ValueError(f"seeds must be None or integers >= 0, got {bad[:3]!r}")
    return seeds


class EpisodeSource:
    """The generators of ``n`` sub-envs under the configs ``configs`` (sub-env ``i`` follows
    ``configs[slot_of[i]]``) and what they draw."""

    def __init__(self, configs: Sequence[EnvConfig], slot_of: np.ndarray):
        n = slot_of.size
        self.configs, self.slot_of = configs, slot_of
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.streams: list[Any] = list(range(-1, -n - 1, -1))  # which sub-envs share a generator state
        self.tilt_block = np.zeros((n, TILT_BLOCK))
        self.tilt_next = np.full((1, n), TILT_BLOCK)  # a block of one row: a compiled loop advances it in place
        self.prefetched: tuple[np.ndarray, np.ndarray] | None = None
        """A noise table drawn ahead (`noise_table`) that `step_noise` reads instead."""

    def reseed(self, idx: np.ndarray, seeds: list[Any] | None) -> None:
        """New generators for the sub-envs ``idx`` that are given a seed (or have none yet)."""
        for i in idx.tolist():
            s = None if seeds is None else seeds[i]
            if seeds is not None and (s is not None or self.rngs[i] is None):
                self.rngs[i], _ = seeding.np_random(s)
                self.tilt_next[0, i] = TILT_BLOCK  # a new generator: its block is drawn anew
            self.streams[i] = (s, int(self.slot_of[i])) if s is not None else -1 - i

    def fill(self) -> None:
        """A generator for every sub-env still without one (left out of a first, masked reset)."""
        for i, rng in enumerate(self.rngs):
            if rng is None:
                self.rngs[i], _ = seeding.np_random(None)

    def forget_blocks(self) -> None:
        """Start tilts drawn under another reference are not reused."""
        self.tilt_next[:] = TILT_BLOCK

    def start_tilts(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(tilts (n, B), next (1, n))`` with every sub-env of ``idx`` holding at least one unused start tilt
        (plain configs, whose generators draw nothing else): one generator call per 64 episodes,
        the same numbers as as many single-env resets."""
        nxt = self.tilt_next
        for i in idx[nxt[0, idx] >= TILT_BLOCK].tolist():
            self.tilt_block[i] = self.configs[self.slot_of[i]].initial_tilt.sample(self.rngs[i], TILT_BLOCK)
            nxt[0, i] = 0
        return self.tilt_block, nxt

    def next_tilts(self, idx: np.ndarray) -> np.ndarray:
        tilts, nxt = self.start_tilts(idx)
        out = tilts[idx, nxt[0, idx]]
        nxt[0, idx] += 1
        return out

    def draw(self, idx: np.ndarray, tilts: bool) -> tuple[list[float], dict[int, dict[str, np.ndarray]], dict[int, Any]]:
        """Each sub-env of ``idx`` draws in the single env's order: its start tilt (if ``tilts``),
        its models' episode values, its random reference. Returns the tilts, the draws and the
        references by sub-env."""
        out_tilts: list[float] = []
        draws: dict[int, dict[str, np.ndarray]] = {}
        refs: dict[int, Any] = {}
        for i, slot in zip(idx.tolist(), self.slot_of[idx].tolist(), strict=True):
            cfg, rng = self.configs[slot], self.rngs[i]
            if tilts:
                out_tilts.append(cfg.initial_tilt.sample_one(rng))
            if cfg.uncertainties:
                draws[i] = cfg.uncertainties.sample_episode(rng, 1)
                if tilts:
                    out_tilts[-1] = start_tilt(out_tilts[-1], draws[i])
            if cfg.reference.random:  # after the uncertainties, as the single env draws
                refs[i] = cfg.reference.sample(rng)
        return out_tilts, draws, refs

    def noise(self, rows: np.ndarray, episodes: Episodes) -> np.ndarray:
        """This step's sensor noise of the sub-envs ``rows`` ``(len(rows), 7)``, each from its own generator."""
        out = np.empty((rows.size, 7))
        for j, i in enumerate(rows.tolist()):
            out[j] = episodes.noise_bias[i] + episodes.noise_std[i] * self.rngs[i].standard_normal(7)
        return out

    def step_noise(self, k: np.ndarray, episodes: Episodes) -> np.ndarray:
        """The noise ``(n, 7)`` of the observations after this step of sub-envs at steps ``k`` (rows
        of the noisy ones; ``(0, 7)`` with none), drawn now or read from the prefetched table."""
        if not episodes.noisy.any():
            return _NO_NOISE
        noisy = np.flatnonzero(episodes.noisy)
        noise = np.zeros((k.size, 7))
        if self.prefetched is not None:
            table, row = self.prefetched
            if k[noisy].max() >= table.shape[0]:
                raise ValueError(f"stepped past the {table.shape[0]} prefetched steps; reset first")
            noise[noisy] = table[k[noisy], row[noisy]]
        else:
            noise[noisy] = self.noise(noisy, episodes)
        return noise

    def noise_table(self, steps: int, episodes: Episodes) -> tuple[np.ndarray, np.ndarray]:
        """The noise of the next ``steps`` observations ``(steps, rows, 7)`` drawn ahead, each noisy
        sub-env's from its own generator in the order stepping draws it; sub-envs seeded alike
        share one row. Returns the table and each sub-env's row (-1 without noise)."""
        rows: dict[Any, int] = {}
        noise_row = np.full(self.slot_of.size, -1, dtype=np.int64)
        leaders: dict[int, int] = {}
        for i in np.flatnonzero(episodes.noisy).tolist():
            row = rows.setdefault(self.streams[i], len(rows))
            noise_row[i] = row
            leaders.setdefault(row, i)
        table = np.zeros((steps, len(rows), 7))
        for row, i in leaders.items():
            table[:, row] = episodes.noise_bias[i] + episodes.noise_std[i] * self.rngs[i].standard_normal((steps, 7))
        return table, noise_row


_NO_NOISE = np.zeros((0, 7))
