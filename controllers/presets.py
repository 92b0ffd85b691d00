"""Named parameter sets, and where each came from: the one place their numbers are written.

Each parameter space takes its defaults from here (the ``default`` preset of its family, or of
the SMC variant), so ``SFSMC()`` and ``make_controller("sfsmc", "default")`` are the same controller.

* ``default`` (SFSMC, SMC): robust tuning, CMA-ES on the Monte-Carlo objective (`ROBUST`);
  on 1,000 unseen draws of the suite they fall in 16.4 % and 17.4 % of the draws (the LQR 29.1 %)
  at nominal ISE 0.9200 and 1.0293 (the LQR 1.0453). The LQR's default is
  ``Q = diag(300, 0, 10, 0)``, ``R = 1``.
* ``robust-4`` and the SMC's ``aggregated``: the earlier four-episode ``robust`` objective (the
  project's feasibility study); they fall in 58 % of the same draws.
* ``aggregated-robust``: the aggregated SMC tuned as the defaults; it falls in 17.1 % but does
  not settle within 10 s from rest, so it is not the variant's default.
* ``paper-mpso`` / ``paper-mcs``: the paper's printed gains (Tables IV and V). On the correct
  model they fall (docs/model.md: the tilt gains are ~100x too small; the printed SMC has the
  minimum-phase sign on its position channel). Kept to show it.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PRESETS", "ROBUST", "MPC_ROBUST", "preset_names", "get_preset", "preset_params"]

ROBUST = "twsbr tune --algo cmaes --objective monte-carlo --seed 0"
"""The command (with ``--controller``) that made the robust presets (docs/robustness.md)."""
MPC_ROBUST = (
    "twsbr tune --algo cmaes --controller mpc --objective monte-carlo --seed 0 "
    "--option x0=[4000,10000,10000,0.001736111111111111,0.3,0.5] --option sigma0=0.01 --executor process --workers 2"
)
"""The command that made the MPC's ``robust`` preset: CMA-ES on the Monte-Carlo objective from the
default preset (the weights' boxes are wide, so the search starts at a good point, in small steps)."""

PRESETS: dict[tuple[str, str], dict[str, Any]] = {
    ("lqr", "default"): {"params": [300.0, 0.0, 10.0, 0.0], "source": "Q = diag(300, 0, 10, 0), R = 1 (docs/model.md)"},
    ("lqr-i", "default"): {
        "params": [300.0, 0.0, 10.0, 0.0, 30.0],
        "source": "the LQR's default weights and q_z = 30 (docs/controllers.md)",
    },
    ("observer", "default"): {
        "params": [300.0, 0.0, 10.0, 0.0, 1.0],
        "source": "the LQR's default weights and q_w = 1 V^2 (docs/controllers.md)",
    },
    ("sfsmc", "default"): {
        "params": [
            9.612910144185946,
            20.121856506084658,
            522.0988356716736,
            144.9526881457114,
            0.9620548985796483,
            40.0198503176479,
        ],
        "source": f"{ROBUST} --controller sfsmc",
    },
    ("sfsmc", "robust-4"): {
        "params": [78.24, 90.46, 441.1, 150.0, 0.1, 19.30],
        "source": "robust objective (four episodes), feasibility study (docs/controllers.md)",
    },
    ("sfsmc", "paper-mpso"): {"params": [44.0, 23.0, 1.45, 0.1, 2.0, 44.38], "source": "paper, Table IV (MPSO)"},
    ("sfsmc", "paper-mcs"): {"params": [44.0, 20.0, 1.7, 0.1, 1.8, 44.27], "source": "paper, Table V (MCS)"},
    ("smc", "default"): {
        "params": [1.0791981624243026, 7.331811290907752, 10.709341629150032, 37.70214884079744],
        "variant": "decoupled",
        "source": f"{ROBUST} --controller smc",
    },
    ("smc", "robust-4"): {
        "params": [0.764, 2.534, 12.607, 50.0],
        "variant": "decoupled",
        "source": "robust objective (four episodes), feasibility study (docs/controllers.md)",
    },
    ("smc", "aggregated"): {
        "params": [0.828, 2.936, 0.790, 40.12],
        "variant": "aggregated",
        "source": "robust objective (four episodes), feasibility study (docs/controllers.md)",
    },
    ("smc", "aggregated-robust"): {
        "params": [1.4152038316947626, 27.271997840984373, 2.140151943393553, 1.1604692402416135],
        "variant": "aggregated",
        "source": f"{ROBUST} --controller smc --variant aggregated (does not settle within 10 s from rest: ISE 2.21)",
    },
    ("smc", "paper-mpso"): {"params": [1.3, 1.0, 44.58, 1.0], "variant": "printed", "source": "paper, Table IV (MPSO)"},
    ("smc", "paper-mcs"): {"params": [1.32, 1.0, 43.24, 1.0], "variant": "printed", "source": "paper, Table V (MCS)"},
    ("mpc", "default"): {
        "params": [4000.0, 10000.0, 10000.0, 1.0 / 576.0, 0.3, 0.5],
        "source": "hand-tuned on 100 training draws: Q = diag(4000, 0, 1e4, 1e4), r = 1 on Va/24 V, "
        "the unstable mode bound at half its capacity (docs/controllers.md)",
    },
    ("mpc", "robust"): {
        "params": [
            4420.0320385067425,
            10774.914140324257,
            9372.845422687556,
            0.10642285066742684,
            0.27563799007720463,
            0.5030033487935321,
        ],
        "source": f"{MPC_ROBUST} (from the default preset, sigma0 = 1 % of every range; docs/controllers.md)",
    },
    ("mpc", "lqr-weights"): {
        "params": [300.0, 10.0, 0.0, 1.0, 0.3, 0.0],
        "source": "the LQR's weights, the voltage limit only (no mode bound)",
    },
}
"""The presets: ``(controller, name) -> {"params": [...], "source": how they were made}``; a
preset without a variant belongs to every variant of its controller."""


def preset_names(controller: str) -> list[str]:
    return [name for (c, name) in PRESETS if c == controller]


def get_preset(controller: str, name: str) -> dict[str, Any]:
    if (controller, name) not in PRESETS:
        raise ValueError(f"unknown preset {name!r} for {controller}; allowed: {preset_names(controller)}")
    return dict(PRESETS[(controller, name)])


def preset_params(controller: str, name: str = "default") -> tuple[float, ...]:
    """A preset's parameter vector as a tuple (what a parameter space takes as its defaults)."""
    return tuple(float(v) for v in get_preset(controller, name)["params"])
