"""The leaderboard: made by one command from evaluate result files, regenerated unchanged."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cli.main import main
from tuners.leaderboard import MARKER, read_rows, table_lines

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ["docs/results/leaderboard/built-ins/result.json", "docs/results/leaderboard/mpc/result.json",
           "docs/results/leaderboard/full-state/result.json"]
PAGE = ROOT / "docs" / "leaderboard.md"


def _copy(tmp_path: Path) -> None:
    for rel in RESULTS:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    (tmp_path / "docs" / "leaderboard.md").write_text(PAGE.read_text())


def test_the_documented_command_regenerates_the_page_unchanged(tmp_path, monkeypatch, capsys):
    _copy(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["leaderboard", *RESULTS, "--out", "docs/leaderboard.md"]) == 0
    assert (tmp_path / "docs" / "leaderboard.md").read_bytes() == PAGE.read_bytes()
    assert f"    twsbr leaderboard {' '.join(RESULTS)} --out docs/leaderboard.md" in PAGE.read_text()


def test_the_page_holds_the_presets_both_agents_and_a_user_law_with_their_pinned_falls():
    rows, shared = read_rows([ROOT / r for r in RESULTS])
    assert (shared["draws"], shared["seed"], shared["floor"], shared["floor_causal"]) == (1000, 0, 0.098, 0.138)
    by = {r["policy"]: r for r in rows}
    assert set(by) == {"LQR (default)", "SFSMC (default)", "SMC decoupled (default)", "PPO (results/ppo-model.zip)",
                       "PPO (results/ppo-robust-model.zip)", "full-state feedback (full-state-tune/result.json)",
                       "MPC (default)"}
    # the presets' falls on these draws, pinned since they were tuned (docs/robustness.md)
    assert [round(by[k]["fall_rate"] * 1000) for k in ("LQR (default)", "SFSMC (default)",
                                                        "SMC decoupled (default)")] == [291, 164, 174]
    assert abs(by["MPC (default)"]["fall_rate"] - 0.179) <= 0.01  # the independent prototype's MPC: 0.179
    assert by["LQR (default)"]["ise_step"] == pytest.approx(1.0453, abs=5e-5)
    # the -1 m step from the same lean, the independent prototype's figures: 1.6959 and 1.9703
    assert by["LQR (default)"]["ise_back"] == pytest.approx(1.6959, abs=5e-5)
    assert by["SFSMC (default)"]["ise_back"] == pytest.approx(1.9703, abs=5e-5)
    assert by["full-state feedback (full-state-tune/result.json)"]["command"] == (
        "twsbr evaluate --controller docs/examples/full_state.py:FullState --params "
        "docs/results/leaderboard/full-state-tune/result.json --monte-carlo 1000 --seed 0 --out "
        "docs/results/leaderboard/full-state")
    assert [r["fall_rate"] for r in rows] == sorted(r["fall_rate"] for r in rows)
    readme = (ROOT / "README.md").read_text()
    assert all(line in readme for line in table_lines(rows))  # the README shows the same table


def _result(draws: int = 4, seed: int = 0, fall: float = 0.25, per_step: float | None = 1.5e-6) -> dict:
    return {"command": "evaluate", "command_line": "twsbr evaluate --controller a|b", "settings": {"draws": draws,
            "seed": seed}, "policies": [{"label": "mine"}], "summary": {"floor": 0.25, "floor_causal": 0.5, "policies": {
                "mine": {"fall_rate": fall, "fall_rate_ci95": [0.1, 0.4], "fall_rate_survivable": 1 / 3,
                         "fall_rate_causal_survivable": 0.0, "seconds_per_step": per_step,
                         "nominal_ise": {"+1 m from theta0 = 0.1": 1.23456, "+1 m from rest": 2.0,
                                         "-1 m from rest": 3.0, "-1 m from theta0 = 0.1": 4.0}}}}}


def test_a_row_shows_each_figure_in_its_column(tmp_path):
    (tmp_path / "r.json").write_text(json.dumps(_result()))
    rows, _ = read_rows([tmp_path / "r.json"])
    assert table_lines(rows)[2:] == ["| mine | 0.250 [0.100, 0.400] | 0.333 | 0.000 | 0.250 | 0.500 | 1.2346 | 4.0000 | "
                                     "3.0000 | 1.50 | 1 |",
                                     "", "1. `twsbr evaluate --controller a|b`"]


@pytest.mark.parametrize(("files", "message"), [
    ({"a": _result(), "b": _result(draws=5)}, "judged 5 draws of seed 0, the others 4 of seed 0"),
    ({"a": _result(), "b": _result(seed=1)}, "judged 4 draws of seed 1"),
    ({"a": {"command": "tune"}}, "is not a result.json of twsbr evaluate"),
])
def test_results_of_other_draws_or_commands_are_refused(files, message, tmp_path, capsys):
    paths = []
    for name, data in files.items():
        (tmp_path / f"{name}.json").write_text(json.dumps(data))
        paths.append(str(tmp_path / f"{name}.json"))
    assert main(["leaderboard", *paths, "--out", str(tmp_path / "page.md")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("twsbr: error: RESULTS: ") and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "page.md").exists()


def test_a_file_the_command_did_not_make_is_never_replaced(tmp_path, capsys):
    (tmp_path / "r.json").write_text(json.dumps(_result()))
    mine = tmp_path / "notes.md"
    mine.write_text("# my notes\n")
    assert main(["leaderboard", str(tmp_path / "r.json"), "--out", str(mine)]) == 2
    assert "is not a page twsbr leaderboard made" in capsys.readouterr().err and mine.read_text() == "# my notes\n"
    page = tmp_path / "page.md"
    assert main(["leaderboard", str(tmp_path / "r.json"), "--out", str(page)]) == 0
    assert page.read_text().startswith(MARKER)
    assert main(["leaderboard", str(tmp_path / "r.json"), "--out", str(page)]) == 0  # its own page: replaced
