"""The objective's fast path: whole episodes of a batched control law in one compiled call.

The vector env tabulates the coming episodes (:meth:`TWSBRVectorEnv.start_episodes`) and the
fused loop of :func:`twsbr_gym.kernels.run_episodes` runs them under the compiled law of
:func:`controllers.laws.compiled_laws` handed in here: the objective holds no env layout. It equals
the step-by-step path of the objective to 1e-12 (tested per uncertainty model); without numba the
objective takes that path.
"""

from __future__ import annotations

import numpy as np

from controllers.laws import compiled_laws
from twsbr_gym import kernels
from twsbr_gym.episodes import EpisodeBatch

__all__ = ["run_episodes", "available"]


def available() -> bool:
    """Whether the compiled path is on (numba installed and ``TWSBR_NUMBA`` != 0)."""
    return kernels.use_numba()


def run_episodes(law_name: str, params: np.ndarray, batch: EpisodeBatch) -> tuple[np.ndarray, np.ndarray]:
    """``(ISE [m^2 s], steps taken)`` per sub-env of ``batch`` under the law ``law_name`` with
    one parameter row per sub-env (``params`` of shape ``(n, d')``, as ``Policy.law_params``)."""
    return kernels.run_episodes(getattr(compiled_laws(), law_name), params, batch, label=law_name)
