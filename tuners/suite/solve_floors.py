"""``python -m twsbr_gym.tuners.suite.solve_floors --solutions FILE.npz``: the maintainer's
command that solves every tracking floor ([`twsbr_gym.tuners.suite.tracking_floor`][twsbr_gym.tuners.suite.tracking_floor],
about a minute and a half of IPOPT) and writes the committed summary and the solutions."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from twsbr_gym.tuners.suite.tracking_floor import FLOOR_COMMAND, FLOOR_FILE, solve_floors

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> None:  # pragma: no cover - the maintainer's command, minutes of IPOPT
    """Solve every floor; write `FLOOR_FILE` and the solutions (``--solutions``, an ``.npz``)."""
    import argparse

    parser = argparse.ArgumentParser(prog=FLOOR_COMMAND, description="solve the tracking floors and write them")
    parser.add_argument("--solutions", required=True, type=Path, help="the .npz to write the inputs and states to")
    args = parser.parse_args(argv)
    if args.solutions.suffix != ".npz" or args.solutions.exists() or not args.solutions.parent.is_dir():
        parser.error(f"--solutions: a new .npz file in an existing folder, got {args.solutions}")
    summary, arrays = solve_floors()
    summary["command"] = f"{FLOOR_COMMAND} --solutions {args.solutions.as_posix()}"
    np.savez_compressed(args.solutions, **arrays)
    FLOOR_FILE.write_text(json.dumps(summary, indent=1) + "\n")
    for volts, found in summary["voltages"].items():
        for kind in ("clairvoyant", "causal"):
            print(f"{volts} V {kind}: " + ", ".join(f"{n}: {v:.6f}" for n, v in found[kind]["ise"].items()))


if __name__ == "__main__":  # pragma: no cover
    main()
