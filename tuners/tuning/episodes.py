"""The objective's fast path: whole episodes of a batched control law in one compiled call.

The vector env tabulates the coming episodes (`TWSBRVectorEnv.start_episodes`) and the fused loop of
[`twsbr_gym.kernels.run_episodes`][twsbr_gym.kernels.run_episodes] runs them under the compiled law of the
controller family ([`Family.compiled_law`][twsbr_gym.controllers.registry.Family.compiled_law]) handed in
here: the objective holds no env layout. It equals the step-by-step path of the objective to 1e-12 (tested per
uncertainty model); without numba the objective takes that path.
"""

from __future__ import annotations

import numpy as np

from twsbr_gym import kernels
from twsbr_gym.controllers.registry import Family
from twsbr_gym.controllers.user.compiled import compiled_failure
from twsbr_gym.episodes import EpisodeBatch

__all__ = ["run_episodes", "available"]


def available() -> bool:
    """Whether the compiled path is on (numba installed and ``TWSBR_NUMBA`` != 0)."""
    return kernels.use_numba()


def run_episodes(family: Family, params: np.ndarray, batch: EpisodeBatch) -> tuple[np.ndarray, np.ndarray]:
    """``(ISE [m^2 s], steps taken)`` per sub-env of ``batch`` under the compiled law of
    ``family`` (a built-in's or a user's) with one parameter row per sub-env (``params`` of shape
    ``(n, d')``, as the family's ``law_params``). A user's compiled ``voltage`` runs with bounds
    checks: reading past its parameter row is its failure, one `InvalidArgument` naming it, never
    stray memory or a crash."""
    if family.law is None:
        return kernels.run_episodes(family.compiled_law(), params, batch, label=family.law_name or family.key)
    try:
        return kernels.run_episodes(family.compiled_law(), params, batch, label=family.key)
    except Exception as exc:  # reading past its row (numba's bounds check), or numba could not compile it
        raise compiled_failure(family.label, exc, params.shape[1]) from None
