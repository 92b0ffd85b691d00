"""What a result records of where it came from: the versions of the packages that made it."""

from __future__ import annotations

import importlib.metadata
import platform

import gymnasium
import numpy as np

import twsbr_gym

__all__ = ["versions"]


def versions() -> dict[str, str]:
    """twsbr_gym, Python, numpy, scipy and Gymnasium as this process runs them."""
    return {
        "twsbr_gym": twsbr_gym.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": importlib.metadata.version("scipy"),
        "gymnasium": gymnasium.__version__,
    }
