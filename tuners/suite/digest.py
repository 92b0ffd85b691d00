"""What a verdict was judged on, and its digest: the draws (every drawn value and both push
limits), the floors they give, the nominal episodes, the draws' reference and the tracking floor.

`suite_facts` reduces a run's draw rows to the figures a result states about its suite (the floor
and its causal version, the bands of push size, the tracking floor); `suite_digest` is the SHA-256
of all of it. A result file records both, and ``twsbr leaderboard`` recomputes them from the code
for the file's draw count and seed (`expected_suite`): a file whose floor, draws or digest was
edited, or that was judged on another suite, is refused. Floats enter the digest at 9 significant
digits, so that the last bits of an eigenvalue on another machine do not change it.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

import numpy as np

from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.references import make_reference
from twsbr_gym.tuners.suite.floors import FLOOR_BANDS, band_name
from twsbr_gym.tuners.suite.nominal import STEP_TIME, nominal_scenarios
from twsbr_gym.tuners.suite.tracking_floor import floor_of

__all__ = ["DIGEST_DIGITS", "draw_flags", "suite_facts", "suite_digest", "expected_suite", "FACT_KEYS"]

DIGEST_DIGITS = 9
"""Significant digits of a float in the digest."""

FACT_KEYS = ("draws", "floor", "floor_draws", "floor_causal", "floor_causal_draws", "bands", "band_draws", "tracking_floor")
"""The figures a result states about its suite (top-level keys of its summary)."""


def draw_flags(rows: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per draw row: beyond the floor, beyond its causal version, and its band of push size (an
    index of `FLOOR_BANDS`): what the facts, a verdict and the leaderboard's checks count."""
    beyond = np.array([r["beyond_floor"] for r in rows], dtype=bool)
    causal = np.array([r["beyond_causal_floor"] for r in rows], dtype=bool)
    band = np.searchsorted(FLOOR_BANDS, np.array([r["push_fraction"] for r in rows]), side="right") - 1
    return beyond, causal, band


def suite_facts(rows: list[dict[str, Any]], max_voltage: float = MAX_VOLTAGE) -> dict[str, Any]:
    """The figures of the suite the draw ``rows`` make: how many, the share and count beyond the
    floor and beyond its causal version, the bands of push size with their draws, and the
    tracking floor at ``max_voltage`` (`floor_of`)."""
    beyond, causal, band = draw_flags(rows)
    return {
        "draws": int(beyond.size),
        "floor": float(beyond.mean()),
        "floor_draws": int(beyond.sum()),
        "floor_causal": float(causal.mean()),
        "floor_causal_draws": int(causal.sum()),
        "bands": [band_name(b) for b in range(len(FLOOR_BANDS) - 1)],
        "band_draws": np.bincount(band, minlength=len(FLOOR_BANDS) - 1).tolist(),
        "tracking_floor": floor_of(max_voltage),
    }


def _canonical(value: Any) -> Any:
    """``value`` with every float at `DIGEST_DIGITS` significant digits (as text)."""
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return repr(value) if not math.isfinite(value) else f"{value:.{DIGEST_DIGITS}g}"
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, np.generic):
        return _canonical(value.item())
    raise TypeError(f"no canonical form for {type(value).__name__}")


def suite_digest(rows: list[dict[str, Any]], max_voltage: float = MAX_VOLTAGE) -> str:
    """SHA-256 of the suite: the draw ``rows``, `suite_facts`, the nominal episodes, the draws'
    reference and the voltage limit."""
    content = {
        "max_voltage": float(max_voltage),
        "draws": sorted(rows, key=lambda r: r["draw"]),
        "facts": suite_facts(rows, max_voltage),
        "nominal": {name: {"start": list(e.start), "amplitude": e.amplitude} for name, e in nominal_scenarios().items()},
        "step_time": STEP_TIME,
        "reference": make_reference("step").to_dict(),
    }
    text = json.dumps(_canonical(content), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def expected_suite(draws: int, seed: int, max_voltage: float = MAX_VOLTAGE) -> dict[str, Any]:
    """`suite_facts` and ``digest`` of ``draws`` draws of evaluation seed ``seed``, made from the
    code (no policy runs: about a second per thousand draws), and ``per_draw``: which draws are
    beyond the floor and its causal version, and each draw's band of push size."""
    from twsbr_gym.tuners.suite.chunks import suite_draws
    from twsbr_gym.tuners.suite.seeds import check_draws

    check_draws(seed, 0, draws)
    rows = suite_draws(seed, 0, draws)[4]
    per_draw = dict(zip(("beyond", "beyond_causal", "band"), draw_flags(rows), strict=True))
    return {**suite_facts(rows, max_voltage), "digest": suite_digest(rows, max_voltage), "per_draw": per_draw}
