"""How much a run may ask for: counts are refused before anything large is allocated.

A vector env holds about `BYTES_PER_SUB_ENV` per sub-env (measured: 2.5 kB of state, plant,
uncertainty and generator per sub-env), plus ``24 (H + 1)`` bytes of reference table per sub-env
under ``reference="random"`` and 48 bytes per force term. A count whose arrays would take more than
`MEMORY_SHARE` of the memory this machine has available (``MemAvailable``) is refused with
[`twsbr_gym.errors.InvalidArgument`][twsbr_gym.errors.InvalidArgument] naming the argument, the need and the room.
"""

from __future__ import annotations

import os

from twsbr_gym.errors import InvalidArgument

__all__ = ["BYTES_PER_SUB_ENV", "MEMORY_SHARE", "available_memory", "require_memory", "vector_env_bytes"]

BYTES_PER_SUB_ENV = 3_000
MEMORY_SHARE = 0.8


def available_memory() -> int:
    """Bytes of memory available now (``/proc/meminfo``'s MemAvailable; else free pages; else 4 GiB)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 4 * 2**30


def vector_env_bytes(num_envs: int, horizon: int = 1000, random_reference: bool = False, force_terms: int = 1) -> int:
    """Estimated bytes of a vector env of ``num_envs`` sub-envs."""
    per_env = BYTES_PER_SUB_ENV + 48 * force_terms + (24 * (horizon + 1) if random_reference else 0)
    return int(num_envs) * per_env


def require_memory(nbytes: int, argument: str, what: str) -> None:
    """Refuse (``InvalidArgument(argument)``) a request of ``nbytes`` that would not fit."""
    room = MEMORY_SHARE * available_memory()
    if nbytes > room:
        raise InvalidArgument(
            argument, f"{what} would need about {nbytes / 1e9:.1f} GB of memory; this machine has {room / 1e9:.1f} GB to spare"
        )
