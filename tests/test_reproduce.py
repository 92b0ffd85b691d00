"""`twsbr reproduce`: every file, readable, bit-identical for the same seeds, and the checked-in
docs/results are what the code produces for the documented seeds (slow: it runs the study)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from killing import default_sigint

ROOT = Path(__file__).parents[1]
DOCS = ROOT / "docs" / "results"


def run(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli.main", "reproduce", "--out", str(out), "--json", *extra],
                          capture_output=True, text=True, cwd=ROOT)


def test_reproduce_needs_a_ppo_choice_and_valid_seeds(tmp_path):
    out = run(tmp_path / "a")
    assert out.returncode == 2 and "--ppo-model" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = run(tmp_path / "b", "--skip-ppo", "--seeds", "0")
    assert out.returncode == 2 and "--seeds" in out.stderr


@pytest.mark.slow
def test_checked_in_results_are_reproduced_bit_for_bit(tmp_path):
    meta = json.loads((DOCS / "command.json").read_text())
    extra = meta["args"]
    out = run(tmp_path / "r", *extra)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    folder = Path(doc["folder"])
    for f in ("report.md", "results.json", "results.csv", "timings.json", "response_nominal.png",
              "response_paper.png", "convergence.png", "pareto.png"):
        assert (folder / f).exists(), f
    assert (folder / "results.json").read_bytes() == (DOCS / "results.json").read_bytes()
    assert (folder / "results.csv").read_bytes() == (DOCS / "results.csv").read_bytes()
    report = (folder / "report.md").read_text().splitlines()
    checked = (DOCS / "report.md").read_text().splitlines()
    assert [line for line in report if "took" not in line and "per seed" not in line] == \
        [line for line in checked if "took" not in line and "per seed" not in line]
    results = json.loads((folder / "results.json").read_text())
    verdicts = {c["claim"]: c["holds"] for c in results["claims"]}
    assert verdicts["MCS beats MPSO (SFSMC, benchmark objective)"] is False
    assert verdicts["The paper's printed gains balance and track the robot"] is False


@pytest.mark.slow
def test_interrupted_study_resumes_to_the_same_results(tmp_path):
    import signal
    import time

    folder = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "reproduce", "--skip-ppo", "--seeds", "2", "--mc-seeds", "0",
                             "--mc-draws", "0", "--out",
                             str(folder)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((folder / "partial").glob("*.json"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "resume with: twsbr reproduce --resume" in err, err[-1000:]
    assert not (folder / "results.json").exists()
    out = subprocess.run([sys.executable, "-m", "cli.main", "reproduce", "--resume", str(folder)], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-1000:]
    assert "reused" in out.stderr
    fresh = run(tmp_path / "fresh", "--skip-ppo", "--seeds", "2", "--mc-seeds", "0", "--mc-draws", "0")
    assert fresh.returncode == 0
    assert (folder / "results.json").read_bytes() == (Path(json.loads(fresh.stdout)["folder"]) / "results.json").read_bytes()


@pytest.mark.slow
def test_reproduce_is_identical_on_every_executor(tmp_path):
    pytest.importorskip("distributed")
    docs = {}
    for kind in ("serial", "process", "dask"):
        out = run(tmp_path / kind, "--skip-ppo", "--seeds", "1", "--mc-draws", "100", "--executor", kind, "--workers", "2")
        assert out.returncode == 0, out.stderr[-1500:]
        docs[kind] = (Path(json.loads(out.stdout)["folder"]) / "results.json").read_bytes()
    assert docs["serial"] == docs["process"] == docs["dask"]
