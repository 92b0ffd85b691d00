"""The leaderboard: made by one command from evaluate result files, regenerated unchanged."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from cli_process import ROOT

from twsbr_gym.cli.main import main
from twsbr_gym.tuners.leaderboard import MARKER, band_lines, figure, made_here, read_rows, seed_section, table_lines
from twsbr_gym.tuners.rl.seeds import group_name, groups, median_seed

RESULTS = [
    "docs/results/leaderboard/built-ins/result.json",
    "docs/results/leaderboard/mpc/result.json",
    "docs/results/leaderboard/full-state/result.json",
    "docs/results/leaderboard/rl-ppo/result.json",
    "docs/results/leaderboard/rl-sac/result.json",
]
PAGE = ROOT / "docs" / "leaderboard.md"
FIGURE = "docs/results/leaderboard.png"


def _copy(tmp_path: Path) -> None:
    for rel in RESULTS:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    (tmp_path / "docs" / "leaderboard.md").write_text(PAGE.read_text())


def test_the_documented_command_regenerates_the_page_unchanged(tmp_path, monkeypatch, capsys):
    _copy(tmp_path)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs" / "results" / "leaderboard.png").write_bytes((ROOT / FIGURE).read_bytes())
    assert main(["leaderboard", *RESULTS, "--out", "docs/leaderboard.md", "--figure", FIGURE]) == 0
    assert (tmp_path / "docs" / "leaderboard.md").read_bytes() == PAGE.read_bytes()
    assert f"    twsbr leaderboard {' '.join(RESULTS)} --out docs/leaderboard.md --figure {FIGURE}" in PAGE.read_text()
    assert made_here(tmp_path / FIGURE) and f"]({FIGURE.removeprefix('docs/')})" in PAGE.read_text()


def test_the_page_holds_the_presets_both_agents_and_a_user_law_with_their_pinned_falls():
    rows, shared = read_rows([ROOT / r for r in RESULTS])
    assert (shared["draws"], shared["seed"], shared["floor"], shared["floor_causal"]) == (1000, 0, 0.098, 0.138)
    by = {r["policy"]: r for r in rows}
    assert set(by) == {
        "LQR (default)",
        "SFSMC (default)",
        "SMC decoupled (default)",
        "PPO (results/ppo-model.zip)",
        "PPO (results/ppo-robust-model.zip)",
        "full-state feedback (full-state-tune/result.json)",
        "MPC (default)",
        "PPO (ppo-mirror-seed0/model.zip)",
        *(f"{a.upper()} ({a}-seed{k}/model.zip)" for a in ("ppo", "sac") for k in range(3)),
    }
    # the presets' falls on these draws, pinned since they were tuned (docs/robustness.md)
    assert [round(by[k]["fall_rate"] * 1000) for k in ("LQR (default)", "SFSMC (default)", "SMC decoupled (default)")] == [
        291,
        164,
        174,
    ]
    assert abs(by["MPC (default)"]["fall_rate"] - 0.179) <= 0.01  # the independent prototype's MPC: 0.179
    assert by["LQR (default)"]["ise_step"] == pytest.approx(1.0453, abs=5e-5)
    # the -1 m step from the same lean, the independent prototype's figures: 1.6959 and 1.9703
    assert by["LQR (default)"]["ise_back"] == pytest.approx(1.6959, abs=5e-5)
    assert by["SFSMC (default)"]["ise_back"] == pytest.approx(1.9703, abs=5e-5)
    assert by["full-state feedback (full-state-tune/result.json)"]["command"] == (
        "twsbr evaluate --controller docs/examples/full_state.py:FullState --params "
        "docs/results/leaderboard/full-state-tune/result.json --monte-carlo 1000 --seed 0 --out "
        "docs/results/leaderboard/full-state"
    )
    assert [r["fall_rate"] for r in rows] == sorted(r["fall_rate"] for r in rows)
    # falls by push size: the SFSMC's, the MPC's and the LQR's band counts as the evaluate runs printed them
    bands = {line.split(" | ")[0][2:]: line for line in band_lines(rows, shared)[2:]}
    assert band_lines(rows, shared)[0].startswith(
        "| policy | <0.5 (451) | 0.5-0.75 (251) | 0.75-0.9 (129) | 0.9-1 (71) | >=1 (98) |"
    )
    assert bands["SFSMC (default)"] == "| SFSMC (default) | 0 | 7 | 27 | 39 | 91 | 164 | 3 |"
    assert bands["MPC (default)"] == "| MPC (default) | 3 | 15 | 26 | 41 | 89 | 174 | 5 |"
    assert bands["LQR (default)"] == "| LQR (default) | 10 | 23 | 90 | 70 | 98 | 291 | 120 |"
    readme, page = (ROOT / "README.md").read_text(), PAGE.read_text()
    assert all(line in readme for line in table_lines(rows))  # the README shows the table, the page both
    assert all(line in page for line in table_lines(rows) + band_lines(rows, shared))


def test_the_rl_agents_over_seeds_are_on_the_page_with_each_median_beside_the_references():
    """Three seeds of PPO and of SAC, their training records carried by evaluate; PPO's median seed
    falls no more often than the LQR (the falls pinned as the evaluate run printed them)."""
    rows, _ = read_rows([ROOT / r for r in RESULTS])
    by = {r["policy"]: r for r in rows}
    g = groups(rows)
    assert list(g) == ["PPO relative", "SAC relative"]
    ppo, sac = g["PPO relative"], g["SAC relative"]
    assert [r["training"]["seed"] for r in ppo] == [0, 1, 2] == [r["training"]["seed"] for r in sac]
    assert [round(r["fall_rate"] * 1000) for r in ppo] == [154, 151, 155]
    assert [r["training"]["env_steps"] for r in ppo] == [1_015_808] * 3
    assert [r["training"]["env_steps"] for r in sac] == [100_000] * 3
    assert median_seed(ppo)["training"]["seed"] == 0 and median_seed(ppo)["fall_rate"] <= by["LQR (default)"]["fall_rate"]
    mirror = by["PPO (ppo-mirror-seed0/model.zip)"]
    assert mirror["training"]["mirror"] is True  # one seed: not a group
    # the -1 m / +1 m ratio from rest (docs/ppo.md): 1 by construction for the mirror, learned by the relative agents
    ratio = {r["policy"]: r["ise_back_rest"] / r["ise_step_rest"] for r in (mirror, *ppo)}
    assert [round(v, 3) for v in ratio.values()] == [0.998, 1.017, 0.213, 0.948]
    assert mirror["ise_step_rest"] == pytest.approx(3.7407, abs=5e-5)
    assert ppo[0]["ise_step_rest"] == pytest.approx(2.0165, abs=5e-5)
    lines = seed_section(rows)
    assert lines[-3].startswith("| LQR (default) | - | 0.291 [0.264, 0.320] |")
    assert lines[-2].startswith("| SFSMC (default) | - | 0.164 [0.142, 0.188] |")
    assert any(line.startswith("| **PPO relative median** | 0 (median seed) | **0.154** [0.133, 0.178] |") for line in lines)
    assert "| SAC relative | 2 | 1.000 [0.996, 1.000] | 1.000 | fell | fell | fell |" in "\n".join(lines)
    page, readme = PAGE.read_text(), (ROOT / "README.md").read_text()
    assert all(line in page for line in lines)
    summary = [line for line in lines if line.startswith("| **") or "(default) | - |" in line]
    assert len(summary) == 4 and all(line in readme for line in summary)  # the README: the medians and references


def _result(draws: int = 4, seed: int = 0, fall: float = 0.25, per_step: float | None = 1.5e-6) -> dict:
    return {
        "command": "evaluate",
        "command_line": "twsbr evaluate --controller a|b",
        "settings": {"draws": draws, "seed": seed},
        "policies": [{"label": "mine"}],
        "summary": {
            "floor": 0.25,
            "floor_causal": 0.5,
            "policies": {
                "mine": {
                    "fall_rate": fall,
                    "fall_rate_ci95": [0.1, 0.4],
                    "fall_rate_survivable": 1 / 3,
                    "fall_rate_causal_survivable": 0.0,
                    "seconds_per_step": per_step,
                    "nominal_ise": {
                        "+1 m from theta0 = 0.1": 1.23456,
                        "+1 m from rest": 2.0,
                        "-1 m from rest": 3.0,
                        "-1 m from theta0 = 0.1": 4.0,
                    },
                }
            },
        },
    }


def test_a_row_shows_each_figure_in_its_column(tmp_path):
    (tmp_path / "r.json").write_text(json.dumps(_result()))
    rows, _ = read_rows([tmp_path / "r.json"])
    assert table_lines(rows)[2:] == [
        "| mine | 0.250 [0.100, 0.400] | 0.333 | 0.000 | 0.250 | 0.500 | 1.2346 | 4.0000 | 2.0000 | 3.0000 | 1.50 | 1 |",
        "",
        "1. `twsbr evaluate --controller a|b`",
    ]


def test_a_nominal_episode_that_fell_shows_fell_not_its_ise_and_no_point(tmp_path):
    """The ISE up to a fall is small and would rank a falling policy first: the row says fell, the
    plot leaves a fallen +1 m step out and a fallen -1 m step without its hollow marker."""
    fell = _result()
    fell["policies"] = [{"label": "mine"}, {"label": "faller"}]
    s = fell["summary"]["policies"]
    s["faller"] = {
        **s["mine"],
        "nominal_fell": {
            "+1 m from theta0 = 0.1": False,
            "+1 m from rest": True,
            "-1 m from rest": False,
            "-1 m from theta0 = 0.1": True,
        },
    }
    s["other"] = {**s["mine"], "nominal_fell": dict.fromkeys(s["mine"]["nominal_ise"], True)}
    fell["policies"].append({"label": "other"})
    (tmp_path / "r.json").write_text(json.dumps(fell))
    rows, _ = read_rows([tmp_path / "r.json"])
    by = {r["policy"]: r for r in rows}
    lines = {line.split(" | ")[0][2:]: line for line in table_lines(rows)[2:5]}
    assert "| 1.2346 | fell | fell | 3.0000 |" in lines["faller"]
    assert "| 1.2346 | 4.0000 | 2.0000 | 3.0000 |" in lines["mine"]  # no nominal_fell (an older file): none fell
    assert "| fell | fell | fell | fell |" in lines["other"]
    from twsbr_gym.tuners.leaderboard import pareto_points

    points = {p.label: p for p in pareto_points(rows)}
    assert set(points) == {"mine", "faller"} and points["faller"].ise_back is None and points["mine"].ise_back == 4.0
    assert by["other"]["ise_step"] == float("inf")


@pytest.mark.parametrize(
    ("files", "message"),
    [
        ({"a": _result(), "b": _result(draws=5)}, "judged 5 draws of seed 0, the others 4 of seed 0"),
        ({"a": _result(), "b": _result(seed=1)}, "judged 4 draws of seed 1"),
        ({"a": {"command": "tune"}}, "is not a result.json of twsbr evaluate"),
    ],
)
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


def test_the_figure_draws_each_row_with_its_interval_and_is_never_written_over_a_foreign_png(tmp_path, capsys):
    rows, shared = read_rows([ROOT / r for r in RESULTS])
    ax = figure(rows, shared).axes[0]
    by = {r["policy"]: r for r in rows}
    bars = [c.get_segments()[0][:, 0] for c in ax.collections if c.get_segments()]
    shown = [r for r in rows if np.isfinite(r["ise_step"])]  # SAC seed 2's +1 m step fell: no point
    assert len(shown) == len(rows) - 1
    np.testing.assert_allclose(bars, [by[r["policy"]]["fall_rate_ci95"] for r in shown])  # Wilson, row by row
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    # one entry a row, but one for each RL group's seeds; + the -1 m marker and the two floors
    names = list(dict.fromkeys(group_name(r["training"]) if r.get("training") else r["policy"] for r in rows))
    assert labels[: len(names)] == names and len(labels) == len(names) + 3
    assert "PPO relative" in names and "SAC relative" in names and len(names) == len(rows) - 4
    (tmp_path / "r.json").write_text(json.dumps(_result()))
    foreign = tmp_path / "plot.png"
    foreign.write_bytes(b"\x89PNG not mine")
    assert main(["leaderboard", str(tmp_path / "r.json"), "--figure", str(foreign)]) == 2
    err = capsys.readouterr().err
    assert (
        err.strip() == f"twsbr: error: --figure: {foreign} exists and is not a figure twsbr leaderboard made; choose another file"
        and foreign.read_bytes() == b"\x89PNG not mine"
    )
    assert main(["leaderboard", str(tmp_path / "r.json"), "--figure", str(tmp_path / "p.svg")]) == 2
    assert "--figure: a .png file" in capsys.readouterr().err
    assert main(["leaderboard", str(tmp_path / "r.json"), "--figure", str(tmp_path / "p.png")]) == 0
    assert made_here(tmp_path / "p.png")
    assert main(["leaderboard", str(tmp_path / "r.json"), "--figure", str(tmp_path / "p.png")]) == 0  # its own


def test_the_near_floor_table_is_what_its_run_found_at_the_documented_parameters():
    """docs/robustness.md's near-floor table, row by row, from the result files; each attempt ran
    at the parameters of its file in docs/examples/near-floor/."""
    paths = [ROOT / "docs/results/leaderboard/mpc/result.json", ROOT / "docs/results/near-floor/result.json"]
    by = {r["policy"]: r for r in read_rows(paths)[0]}
    page = (ROOT / "docs" / "robustness.md").read_text()
    names = {
        "SFSMC `default` (for reference)": "SFSMC (default)",
        "MPC, mode bound 0.5 (`default`)": "MPC (default)",
        "MPC, mode bound 0.3": "MPC (near-floor/bound-0.3.json)",
        "MPC, mode bound 0.3, `q_x = 1500` (a gentler step)": "MPC (near-floor/bound-0.3-qx-1500.json)",
        "MPC, mode bound 0.2, `q_x = 1500`": "MPC (near-floor/bound-0.2-qx-1500.json)",
    }
    for text, label in names.items():
        r = by[label]
        lo, hi = r["fall_rate_ci95"]
        assert (
            f"| {text} | {r['fall_rate']:.3f} [{lo:.3f}, {hi:.3f}] | {r['fall_rate_causal_survivable']:.3f} | "
            f"{r['ise_step']:.3f} / {r['ise_back']:.3f} |"
        ) in page, text
    assert round(by["MPC (near-floor/bound-0.3-qx-1500.json)"]["fall_rate"] * 1000) == 157  # the best attempt
    recorded = json.loads(paths[1].read_text())["policies"]
    for ref in recorded[1:]:
        name = ref["source"].rsplit("/", 1)[-1]
        params = json.loads((ROOT / "docs/examples/near-floor" / name).read_text())["params"]
        assert ref["params"] == list(params.values()), name
