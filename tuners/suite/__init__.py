"""Your controller on the suite: the draws ``twsbr evaluate`` judges, the nominal episodes, the floor.

`evaluate` runs one or several policies on the Monte-Carlo suite (the same draws, sensor
noise, floor and statistics as ``twsbr evaluate --monte-carlo N --seed S``) and on the nominal
episodes, and returns a [`SuiteResult`][twsbr_gym.tuners.suite.verdict.SuiteResult], the very type
whose ``to_dict`` ``twsbr evaluate`` writes and ``twsbr leaderboard`` reads:

```python
from twsbr_gym.tuners.suite import evaluate
result = evaluate({"mine": my_policy, "lqr": "lqr"}, draws=200, seed=0)
print(result.table())
```

A policy is any of: a batched callable ``obs (n, 7) -> action (n,) or (n, 1)`` (normalised
voltages, ``Va / 24 V``); an object with ``act(obs)``; anything with SB3's
``predict(obs, deterministic=True)``; or the name of a registered controller family (its
defaults, e.g. ``"lqr"``, ``"smc:aggregated"``). The built-ins take the very path a user's policy
takes. A policy that sees one observation at a time is refused with a pointer to the batched form.

The rooms: `seeds` (the disjoint seed spaces and the draws they make), `nominal` (the nominal and
benchmark episodes), `policies` (what a task carries), `floors` (each draw's physical floor),
`chunks` (draws in batched chunks on any executor), `verdict` (the statistics and the result
type) and `runs` (an evaluation in its folder: plan, chunks, files, resume).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from twsbr_gym.errors import require_integer
from twsbr_gym.tuners.suite.chunks import run_mc_chunk
from twsbr_gym.tuners.suite.nominal import NOMINAL, nominal_of
from twsbr_gym.tuners.suite.policies import as_policy
from twsbr_gym.tuners.suite.seeds import check_draws
from twsbr_gym.tuners.suite.verdict import PolicyResult, SuiteResult, policy_rows, summarize_mc, with_nominal

__all__ = ["evaluate", "SuiteResult", "PolicyResult", "as_policy", "NOMINAL"]


def evaluate(policies: Mapping[str, Any] | list[Any], *, draws: int = 1000, seed: int = 0, chunk: int = 250) -> SuiteResult:
    """Every policy on draws ``0 .. draws - 1`` of evaluation seed ``seed`` (in chunks of
    ``chunk`` draws, one batched rollout each) and on the `NOMINAL` episodes."""
    named = dict(policies) if isinstance(policies, Mapping) else {_label(p, i): p for i, p in enumerate(policies)}
    for name, value in (("draws", draws), ("chunk", chunk)):
        require_integer(name, value, low=1)
    check_draws(seed, 0, draws)
    built = {label: as_policy(p, label) for label, p in named.items()}
    nominal_ise, nominal_fell = nominal_of(built)  # first: a policy that cannot act is refused before any draw
    results = [run_mc_chunk(list(built.items()), seed, start, min(chunk, draws - start)) for start in range(0, draws, chunk)]
    summary = with_nominal(summarize_mc(results, timing=True), nominal_ise, nominal_fell)
    return SuiteResult(
        {"draws": draws, "seed": seed, "chunk": chunk, "executor": "serial"},
        summary,
        [{"label": label, "spec": None, "params": None, "model": None, "source": "python"} for label in built],
        rows={label: policy_rows(results, label) for label in built},
    )


def _label(policy: Any, i: int) -> str:
    return policy if isinstance(policy, str) else f"policy-{i}"
