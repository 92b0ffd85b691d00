"""Your own law, named where a built-in's name goes: ``PATH.py:NAME`` or ``package.module:NAME``.

``NAME`` is one of:

* a **policy**: a batched callable ``obs (n, 7) -> action (n,) or (n, 1)`` (normalised voltages
  ``Va / max_voltage``), an object with ``act(obs)``, or anything with SB3's ``predict``;
* a **zero-argument factory** (a function or class) that returns such a policy;
* a **tunable law** (`TunableLaw`, an instance or a class taking no arguments): a
  parameter ``space`` and ``build(theta, max_voltage)`` that makes a batched policy from a
  ``(candidates, d)`` array. The built-in families
  ([`twsbr_gym.controllers.registry.Family`][twsbr_gym.controllers.registry.Family])
  implement the same protocol; a tunable law becomes a family of its own
  (`register_law`), so ``twsbr tune``, ``simulate`` and ``evaluate`` run it on the path the
  built-ins take.

A law may also give the compiled episode loop a function (the tuners' fast path):

    @staticmethod
    def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):  # -> Va [V]
        ...                                # straight-line arithmetic on floats; p: one row

    def law_params(self, theta):           # optional: (n, d) -> (n, d') rows of p; default theta
        ...

Your code runs in a process of its own, the law host
([`twsbr_gym.controllers.user.host`][twsbr_gym.controllers.user.host]): the suite's process hashes
the file, asks the host to load it and sends it each batch of observations; nothing of the file
runs in the suite's process (a ``voltage`` is rebuilt there from the file's text,
[`twsbr_gym.controllers.user.compiled`][twsbr_gym.controllers.user.compiled]).

Every load hashes the file (`Source`): a run records the hash, and a resumed run or
``--params result.json`` refuses a file edited since. Refusals are one line
([`twsbr_gym.errors.InvalidArgument`][twsbr_gym.errors.InvalidArgument] naming ``controller`` or ``policy``): a missing file,
module or attribute, something that is not a policy, a space with a lower bound not below the
upper, an action of the wrong shape or dtype, a non-finite action or an exception inside the
policy (with the draw and the step).
"""

from __future__ import annotations

from twsbr_gym.controllers.user.bridge import LawPolicy, as_space, load_policy, register_law
from twsbr_gym.controllers.user.guard import CheckedPolicy, action_function
from twsbr_gym.controllers.user.loading import Source, TunableLaw, is_reference, load

__all__ = [
    "TunableLaw",
    "Source",
    "is_reference",
    "load",
    "register_law",
    "load_policy",
    "as_space",
    "action_function",
    "CheckedPolicy",
    "LawPolicy",
]
