"""`twsbr reproduce`: every file, readable, bit-identical for the same seeds, and the checked-in
docs/results are what the code produces for the documented seeds (slow: it runs the study)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from cli_process import ROOT

from twsbr_gym.tuners.experiments.study import RL_PREFIXES

DOCS = ROOT / "docs" / "results"


def run(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "twsbr_gym.cli.main", "reproduce", "--out", str(out), "--json", *extra],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )


def test_reproduce_needs_a_ppo_choice_and_valid_seeds(tmp_path):
    out = run(tmp_path / "a")
    assert out.returncode == 2 and "--rl-model" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = run(tmp_path / "b", "--skip-ppo", "--seeds", "0")
    assert out.returncode == 2 and "--seeds" in out.stderr


@pytest.mark.slow
def test_checked_in_results_are_reproduced_bit_for_bit(tmp_path):
    meta = json.loads((DOCS / "command.json").read_text())
    extra = meta["args"]
    out = run(tmp_path / "r", *extra, "--executor", "process", "--workers", "2")  # the same bits on any executor (a test)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    folder = Path(doc["folder"])
    want_figures = [p.name for p in DOCS.glob("rl-learning*.png")]
    assert sorted(doc["files"]) == sorted(
        [
            "report.md",
            "results.json",
            "results.csv",
            "timings.json",
            "response_nominal.png",
            "response_paper.png",
            "convergence.png",
            "pareto.png",
            *want_figures,
        ]
    )
    for f in (
        "report.md",
        "results.json",
        "results.csv",
        "timings.json",
        "response_nominal.png",
        "response_paper.png",
        "convergence.png",
        "pareto.png",
        *want_figures,
    ):
        assert (folder / f).exists(), f
    # Bit for bit on the machine that made them. Across CPUs the last bits of three pieces differ
    # (the LQR's LAPACK gain, pycma's eigendecompositions, numpy's SIMD power: to about 1e-13) and
    # the RL agents' float32 torch kernels (to about 1e-8): every number agrees to 1e-9, the RL
    # rows' to 1e-6, and every count, verdict and key exactly.
    got, want = json.loads((folder / "results.json").read_text()), json.loads((DOCS / "results.json").read_text())
    assert [d for d in _disagreements(got, want, 1e-9) if not any(a in d for a in RL_PREFIXES)] == []
    assert _disagreements(got, want, 1e-6) == []
    got_rows, want_rows = _csv(folder / "results.csv"), _csv(DOCS / "results.csv")
    assert [r[0] for r in got_rows] == [r[0] for r in want_rows]
    for g, w in zip(got_rows, want_rows, strict=True):
        assert _disagreements(g, w, 1e-6 if str(w[0]).startswith(RL_PREFIXES) else 1e-9) == [], w[:2]
    report = (folder / "report.md").read_text().splitlines()
    checked = (DOCS / "report.md").read_text().splitlines()
    assert [line for line in report if "took" not in line and "per seed" not in line] == [
        line for line in checked if "took" not in line and "per seed" not in line
    ]
    results = json.loads((folder / "results.json").read_text())
    verdicts = {c["claim"]: c["holds"] for c in results["claims"]}
    assert verdicts["MCS beats MPSO (SFSMC, benchmark objective)"] is False
    assert verdicts["The paper's printed gains balance and track the robot"] is False


@pytest.mark.slow
def test_reproduce_is_identical_on_every_executor(tmp_path):
    """Every configuration is one task and the Monte-Carlo evaluation is chunks of draws, on any
    executor: the same bytes. (The Monte-Carlo objective's configurations are tasks like the others,
    and the checked-in study, which has them, is reproduced on the process executor above.)"""
    pytest.importorskip("distributed")
    docs = {}
    for kind in ("serial", "process", "dask"):
        out = run(
            tmp_path / kind,
            "--skip-ppo",
            "--seeds",
            "1",
            "--mc-seeds",
            "0",
            "--mc-draws",
            "100",
            "--executor",
            kind,
            "--workers",
            "2",
        )
        assert out.returncode == 0, out.stderr[-1500:]
        docs[kind] = (Path(json.loads(out.stdout)["folder"]) / "results.json").read_bytes()
    assert docs["serial"] == docs["process"] == docs["dask"]


def _checked_in_parts(results: dict) -> list:
    """Every tuned controller of the checked-in study, from its checked-in parameters (all seeds)."""
    import numpy as np

    from twsbr_gym.controllers.spec import ControllerSpec

    parts = []
    for c in results["configs"]:
        spec = ControllerSpec(c["controller"], c["variant"], switching=c["switching"])
        x = np.array([[p[name] for name in spec.space.names] for p in c["params"]])
        parts.append((c["key"], spec.build(x), len(c["params"])))
    return parts


def _csv(path: Path) -> list:
    import csv

    with open(path, newline="") as fh:
        return [[_number(v) for v in row] for row in csv.reader(fh)]


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _disagreements(got, want, rel: float = 1e-9, path: str = "") -> list[str]:
    """Where two documents differ: exactly, but floats to ``rel`` (relative)."""
    if isinstance(want, dict) and isinstance(got, dict):
        if list(got) != list(want):
            return [f"{path}: keys {list(got)} != {list(want)}"]
        return [d for k in want for d in _disagreements(got[k], want[k], rel, f"{path}/{k}")]
    if isinstance(want, list) and isinstance(got, list):
        if len(got) != len(want):
            return [f"{path}: {len(got)} items != {len(want)}"]
        return [d for i, (g, w) in enumerate(zip(got, want, strict=True)) for d in _disagreements(g, w, rel, f"{path}[{i}]")]
    if isinstance(want, float) and isinstance(got, float | int) and not isinstance(got, bool):
        return [] if got == pytest.approx(want, rel=rel, abs=0, nan_ok=True) else [f"{path}: {got!r} != {want!r}"]
    return [] if got == want else [f"{path}: {got!r} != {want!r}"]


def _floats(row: dict) -> list:
    """Every number of a matrix row, in a fixed order (None as NaN)."""
    out = []
    for key in sorted(row):
        value = row[key]
        out += _floats(value) if isinstance(value, dict) else [float("nan") if value is None else float(value)]
    return out


def test_the_checked_in_matrix_is_what_the_checked_in_controllers_score():
    """A fast part of the study in the default run: the tuned controllers (their checked-in
    parameters), the LQR, the MPC and the paper's presets on all thirteen scenarios give the checked-in
    matrix number for number (to 1e-12 across CPUs); the LQR's nominal ISE is the pinned 1.0453."""
    from twsbr_gym.tuners.experiments.study import baseline_parts, evaluate_parts, robustness_matrix

    results = json.loads((DOCS / "results.json").read_text())
    evaluation, _ = evaluate_parts(_checked_in_parts(results) + baseline_parts())
    matrix = json.loads(json.dumps(robustness_matrix(evaluation)))  # as results.json holds it
    checked = {label: row for label, row in results["robustness"].items() if not label.startswith(RL_PREFIXES)}
    assert sorted(matrix) == sorted(checked) and len(matrix) == 25
    # Bit for bit on the machine that made it; across CPUs two pieces differ in their last bits,
    # so the matrix agrees to about 1e-14 there: the LQR's gain (a Riccati solution from LAPACK,
    # whose kernels OpenBLAS picks per CPU) and the s-curve reference (numpy's SIMD power).
    assert [sorted(row) for row in matrix.values()] == [sorted(checked[k]) for k in matrix]
    for label, row in matrix.items():
        assert _floats(row) == pytest.approx(_floats(checked[label]), rel=1e-12, abs=0, nan_ok=True), label
    assert matrix["lqr"]["step"]["ise"]["median"] == pytest.approx(1.0453386751, abs=1e-10)
    assert matrix["lqr"]["step-rest"]["ise"]["median"] == pytest.approx(1.3427, abs=1e-4)
    assert matrix["sfsmc-paper-mcs"]["paper"]["fall_rate"] == 1.0  # the paper's own SFSMC falls in its scenario


def test_one_configuration_tunes_to_the_checked_in_parameters():
    """The tuning half, for one configuration (MPSO on the SFSMC, 10 seeds in lockstep, 0.8 s)."""
    from twsbr_gym.tuners.experiments.study import CONFIGS, tune_config

    results = json.loads((DOCS / "results.json").read_text())
    cfg = next(c for c in CONFIGS if c.key == "sfsmc-sw-mpso-benchmark")
    checked = next(c for c in results["configs"] if c["key"] == cfg.key)
    tuned = tune_config(cfg, checked["seeds"])
    assert [r.best_cost for r in tuned["results"]] == checked["best_costs"]
    assert [cfg.spec.space.as_dict(r.best_x) for r in tuned["results"]] == checked["params"]
    assert tuned["env_steps"] == checked["env_steps"]
