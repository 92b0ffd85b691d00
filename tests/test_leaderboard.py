"""The leaderboard: made by one command from evaluate result files, regenerated unchanged."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from cli_process import ROOT

from twsbr_gym.cli.main import main
from twsbr_gym.tuners.leaderboard import (
    MARKER,
    attach_attacks,
    band_lines,
    detail_lines,
    figure,
    figure_png,
    headline_lines,
    ise_lines,
    made_here,
    rank_rows,
    read_rows,
    render,
    seed_section,
    tracking_points,
)
from twsbr_gym.tuners.rl.seeds import group_name, groups, median_seed
from twsbr_gym.tuners.suite.nominal import NOMINAL

RESULTS = [
    "docs/results/leaderboard/built-ins/result.json",
    "docs/results/leaderboard/mpc/result.json",
    "docs/results/leaderboard/full-state/result.json",
    "docs/results/leaderboard/memory/result.json",
    "docs/results/leaderboard/rl-ppo/result.json",
    "docs/results/leaderboard/rl-sac/result.json",
]
ATTACKS = [f"docs/results/attack/{name}/result.json" for name in ("lqr", "sfsmc", "mpc", "ppo-robust")]
"""The presets' attacks: each margin in the detail table."""
PAGE = ROOT / "docs" / "leaderboard.md"
FIGURE = "docs/results/leaderboard.png"
COMMAND = [*RESULTS, *(a for path in ATTACKS for a in ("--attack", path))]


def _copy(tmp_path: Path) -> None:
    for rel in RESULTS + ATTACKS:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    (tmp_path / "docs" / "leaderboard.md").write_text(PAGE.read_text())


def test_the_documented_command_regenerates_the_page_unchanged(tmp_path, monkeypatch, capsys):
    _copy(tmp_path)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs" / "results" / "leaderboard.png").write_bytes((ROOT / FIGURE).read_bytes())
    assert main(["leaderboard", *COMMAND, "--out", "docs/leaderboard.md", "--figure", FIGURE]) == 0
    assert (tmp_path / "docs" / "leaderboard.md").read_bytes() == PAGE.read_bytes()
    assert (
        f"\n```sh\ntwsbr leaderboard {' '.join(COMMAND)} --out docs/leaderboard.md --figure {FIGURE}\n```\n" in PAGE.read_text()
    )
    assert made_here(tmp_path / FIGURE) and f"]({FIGURE.removeprefix('docs/')})" in PAGE.read_text()


def test_the_page_holds_the_presets_both_agents_and_a_user_law_with_their_pinned_falls():
    rows, shared = read_rows([ROOT / r for r in RESULTS])
    assert (shared["draws"], shared["seed"], shared["floor"], shared["floor_causal"]) == (1000, 0, 0.098, 0.138)
    by = {r["policy"]: r for r in rows}
    assert set(by) == {
        "LQR (default)",
        "SFSMC (default)",
        "SMC decoupled (default)",
        "PPO (ppo-model)",
        "PPO (ppo-robust-model)",
        "full-state feedback (full-state-tune)",
        "MPC (default)",
        "MPC (robust)",
        "LQR (tuned on the suite)",
        "LQR + integral action (tuned)",
        "observer output feedback (tuned)",
        "PPO (ppo-mirror-seed0)",
        *(f"{a.upper()} ({a}-seed{k})" for a in ("ppo", "sac") for k in range(3)),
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
    assert by["full-state feedback (full-state-tune)"]["command"] == (
        "twsbr evaluate --controller docs/examples/full_state.py:FullState --params "
        "docs/results/leaderboard/full-state-tune/result.json --monte-carlo 1000 --seed 0 --out "
        "docs/results/leaderboard/full-state"
    )
    # ranked by Pareto layer, then by fall rate; layer 1 by brute force: no other row is at least as good on
    # both falls and T and better on one
    assert [(r["layer"], r["fall_rate"]) for r in rows] == sorted((r["layer"], r["fall_rate"]) for r in rows)
    t = {r["policy"]: r["tracking_ratio"] for r in rows}
    front = {
        a["policy"]
        for a in rows
        if not any(
            b["fall_rate"] <= a["fall_rate"]
            and t[b["policy"]] <= t[a["policy"]]
            and (b["fall_rate"], t[b["policy"]]) != (a["fall_rate"], t[a["policy"]])
            for b in rows
        )
    }
    assert front == {r["policy"] for r in rows if r["layer"] == 1}
    # T by hand: the LQR's and the SFSMC's four nominal ISEs (pinned above and in the study) over the causal floors' sum
    assert t["LQR (default)"] == pytest.approx((1.0453387 + 1.3426971 * 2 + 1.6959427) / 3.6857334, rel=1e-6)
    assert t["SFSMC (default)"] == pytest.approx((0.9199701 + 1.3638999 * 2 + 1.9702946) / 3.6857334, rel=1e-6)
    # falls by push size: the SFSMC's, the MPC's and the LQR's band counts as the evaluate runs printed them
    bands = {line.split(" | ")[0][2:]: line for line in band_lines(rows, shared)[2:]}
    assert band_lines(rows, shared)[0].startswith(
        "| policy | <0.5 (451) | 0.5-0.75 (251) | 0.75-0.9 (129) | 0.9-1 (71) | >=1 (98) |"
    )
    assert bands["SFSMC (default)"] == "| SFSMC (default) | 0 | 7 | 27 | 39 | 91 | 164 | 3 |"
    assert bands["MPC (default)"] == "| MPC (default) | 3 | 15 | 26 | 41 | 89 | 174 | 5 |"
    assert bands["LQR (default)"] == "| LQR (default) | 10 | 23 | 90 | 70 | 98 | 291 | 120 |"
    readme, page = (ROOT / "README.md").read_text(), PAGE.read_text()
    assert all(line in readme for line in headline_lines(rows))  # the README shows the headline, the page all
    attach_attacks(rows, [ROOT / a for a in ATTACKS])
    shown = headline_lines(rows) + detail_lines(rows, shared) + ise_lines(rows, shared) + band_lines(rows, shared)
    assert all(line in page for line in shown)
    margins = {r["policy"]: r["margin"] for r in rows if r["attack"]}
    assert set(margins) == {"LQR (default)", "SFSMC (default)", "MPC (default)", "PPO (ppo-robust-model)"}
    assert all(0 < m < 1 for m in margins.values())  # each preset falls somewhere inside the causal floor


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
    mirror = by["PPO (ppo-mirror-seed0)"]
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


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A Python-suite result of two presets on 6 draws, saved as twsbr evaluate writes it."""
    from twsbr_gym.tuners.suite import evaluate

    path = tmp_path_factory.mktemp("small") / "result.json"
    evaluate({"LQR": "lqr", "SFSMC": "sfsmc"}, draws=6, seed=0).save(path)
    return json.loads(path.read_text())


def _write(tmp_path, data, name="r.json"):
    (tmp_path / name).write_text(json.dumps(data))
    return tmp_path / name


def test_a_row_shows_each_figure_in_its_column(tmp_path, small):
    rows, shared = read_rows([_write(tmp_path, small)])
    by = {r["policy"]: r for r in rows}
    lqr = small["summary"]["policies"]["LQR"]
    floor = shared["tracking_floor"]
    # the LQR's T by hand: its four nominal ISEs over the four causal floors
    t = sum(lqr["nominal_ise"].values()) / sum(floor["causal"].values())
    assert by["LQR"]["tracking_ratio"] == pytest.approx(t)
    lo, hi = lqr["fall_rate_ci95"]
    line = next(x for x in headline_lines(rows) if "| LQR |" in x)
    points = 100 * (lqr["fall_rate"] - small["summary"]["floor_causal"])
    assert line.startswith(f"| {by['LQR']['rank']} | {by['LQR']['layer']} | LQR | {lqr['fall_rate']:.3f} [{lo:.3f}, {hi:.3f}] ")
    assert f"| {points:+.1f} pts | {t:.3f} |" in line
    detail = next(x for x in ise_lines(rows, shared) if "| LQR |" in x)
    cells = [f"{lqr['nominal_ise'][n]:.3f} ({lqr['nominal_ise'][n] / floor['causal'][n]:.2f})" for n in NOMINAL]
    assert " | ".join(cells) in detail
    assert f"{floor['causal_sum']:.3f} m^2 s" in render(rows, shared, "twsbr leaderboard r.json")


def _row(label, falls, t, draws=1000):
    return {"policy": label, "fall_rate": len(falls) / draws, "tracking_ratio": t, "fell_draws": sorted(falls)}


def test_three_rows_rank_by_pareto_layer_with_mcnemar_against_the_fewest_falls():
    """A dominates B (fewer falls, better tracking); C tracks better than A but falls more: A and C
    make layer 1, B layer 2. The paired p-values are scipy's exact binomial test on the
    discordant draws, built here by hand."""
    from scipy.stats import binomtest

    a = _row("A", range(100), 1.3)  # falls on draws 0..99
    b = _row("B", [*range(90), *range(100, 160)], 1.5)  # only B: 100..159 (60); only A: 90..99 (10)
    c = _row("C", [*range(95), *range(200, 300)], 1.1)  # only C: 100 draws; only A: 95..99 (5)
    rows = rank_rows([b, c, a], 1000)
    assert [r["policy"] for r in rows] == ["A", "C", "B"]
    assert [r["layer"] for r in rows] == [1, 1, 2] and [r["rank"] for r in rows] == [1, 2, 3]
    by = {r["policy"]: r for r in rows}
    assert by["B"]["dominated_by"] == [1] and by["A"]["dominated_by"] == [] == by["C"]["dominated_by"]
    assert by["A"]["paired"]["reference"] == 1 and by["A"]["paired"]["p"] == 1.0
    assert (by["B"]["paired"]["b"], by["B"]["paired"]["c"]) == (60, 10)
    assert by["B"]["paired"]["p"] == pytest.approx(binomtest(10, 70, 0.5).pvalue, rel=1e-12)
    assert (by["C"]["paired"]["b"], by["C"]["paired"]["c"]) == (100, 5)
    assert by["C"]["paired"]["p"] == pytest.approx(binomtest(5, 105, 0.5).pvalue, rel=1e-12)
    # D falls on A's draws but one and tracks worse: a tie with A on falls, and now the reference
    d = _row("D", range(1, 100), 1.4)
    rows = rank_rows([a, b, c, d], 1000)
    by = {r["policy"]: r for r in rows}
    assert [r["policy"] for r in rows] == ["D", "A", "C", "B"] and [r["layer"] for r in rows] == [1, 1, 1, 2]
    assert by["B"]["dominated_by"] == [1, 2] and by["A"]["dominated_by"] == []
    assert (by["A"]["paired"]["b"], by["A"]["paired"]["c"], by["A"]["paired"]["p"]) == (1, 0, 1.0) and by["A"]["paired"]["tie"]
    assert (by["B"]["paired"]["b"], by["B"]["paired"]["c"]) == (61, 10) and not by["B"]["paired"]["tie"]
    assert by["B"]["paired"]["p"] == pytest.approx(binomtest(10, 71, 0.5).pvalue, rel=1e-12)
    for r in rows:
        r.update(fall_rate_ci95=[0.0, 1.0], seconds_per_step=1e-6, points_above_causal_floor=1.0, command="twsbr x")
        r.update(fall_rate_survivable=0.0, fall_rate_causal_survivable=0.0)
        r.update(dict.fromkeys(("ise_step", "ise_back", "ise_step_rest", "ise_back_rest"), 1.0))
    lines = {x.split(" | ")[2]: x for x in headline_lines(rows)[2:]}
    assert lines["D"] == "| 1 | 1 | D | 0.099 [0.000, 1.000] | +1.0 pts | 1.400 | reference | 1.00 |"
    assert lines["A"] == "| 2 | 1 | A | 0.100 [0.000, 1.000] | +1.0 pts | 1.300 | 1.000 (tie) | 1.00 |"
    assert lines["C"].endswith("| 1.100 | <0.001 | 1.00 |")
    assert lines["B"] == "| 4 | 2 | B | 0.150 [0.000, 1.000] | +1.0 pts | 1.500 | <0.001 | 1.00 |"
    detail = {x.split(" | ")[1]: x for x in detail_lines(rows, {})[2:6]}
    assert detail["B"].startswith("| 4 | B | 1, 2 | ") and detail["B"].endswith("| 61 / 10 | - | 1 |")
    assert detail["D"].startswith("| 1 | D | - | ") and detail["D"].endswith("| - | 1 |")


def test_a_nominal_episode_that_fell_shows_fell_and_has_no_point(tmp_path, small):
    """The ISE up to a fall is small and would rank a falling policy first: T is infinite, the
    row says fell and the plot leaves the row out."""
    data = json.loads(json.dumps(small))
    s = data["summary"]["policies"]["SFSMC"]
    s["nominal_fell"][NOMINAL[1]] = True
    s["tracking_ratio"] = None
    s["nominal_floor_ratio"][NOMINAL[1]] = None
    rows, shared = read_rows([_write(tmp_path, data)])
    by = {r["policy"]: r for r in rows}
    assert by["SFSMC"]["tracking_ratio"] == float("inf") and by["SFSMC"]["ise_step_rest"] == float("inf")
    assert "| fell |" in next(x for x in headline_lines(rows) if "| SFSMC |" in x)
    assert "| fell |" in next(x for x in ise_lines(rows, shared) if "| SFSMC |" in x)
    assert [p.label for p in tracking_points(rows)] == ["LQR"]
    assert by["LQR"]["layer"] == 1  # a fall never dominates


def _edit(data, path, value):
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value(node[path[-1]]) if callable(value) else value
    return data


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("summary", "floor"), lambda v: v + 0.01, "its floor is not what its 6 draws of seed 0 give"),
        (("summary", "floor_causal"), 0.0, "its floor_causal is not what its 6 draws"),
        (("summary", "tracking_floor", "causal", NOMINAL[0]), 0.5, "its tracking_floor is not what"),
        (("settings", "draws"), 5, "its draw count 5 is no whole number or disagrees with its own summary"),
        (("summary", "draws"), 5, "its draw count 6 is no whole number or disagrees with its own summary"),
        # the fifth pass: a count of a million stalled the leaderboard rebuilding its suite; "6", 6.0, true passed
        (("settings", "draws"), 1_000_000, "its draw count 1000000 is no whole number or disagrees"),
        (("settings", "draws"), "6", "its draw count '6' is no whole number"),
        (("settings", "draws"), 6.0, "its draw count 6.0 is no whole number"),
        (("settings", "seed"), True, "is no whole number or disagrees"),
        (("summary", "suite_digest"), "0" * 64, "its suite digest is not that of 6 draws of seed 0"),
        (("summary", "policies", "LQR", "fell_draws"), lambda v: v[1:] if v else [0], "policy 'LQR': its falls"),
        (("summary", "policies", "LQR", "tracking_ratio"), 1.0, "policy 'LQR': its falls, fall rates or T disagree"),
        (
            ("summary", "policies", "LQR", "fall_rate_survivable"),
            lambda v: v + 0.5,
            "policy 'LQR': its falls, fall rates or T disagree",
        ),
        (("summary", "policies", "LQR", "fall_rate_ci95"), [0.0, 1.0], "policy 'LQR': its falls, fall rates or T"),
        (("summary", "policies", "LQR", "band_falls"), lambda v: [sum(v), *[0] * (len(v) - 1)], "policy 'LQR': its falls"),
        (("summary", "policies", "LQR", "nominal_fell"), "none", "policy 'LQR': its falls, fall rates or T"),
        (("summary", "policies", "LQR", "nominal_ise"), lambda v: {k: "x" for k in v}, "policy 'LQR': its falls"),
    ],
)
def test_a_result_with_its_floor_draws_or_digest_edited_is_refused_in_one_line(tmp_path, small, capsys, path, value, message):
    data = _edit(json.loads(json.dumps(small)), path, value)
    if path[-1] == "band_falls":
        assert data["summary"]["policies"]["LQR"]["band_falls"] != small["summary"]["policies"]["LQR"]["band_falls"]
    assert main(["leaderboard", str(_write(tmp_path, data)), "--out", str(tmp_path / "page.md")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("twsbr: error: RESULTS: ") and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "page.md").exists()


def test_an_edited_nominal_ise_whose_t_is_recomputed_but_below_the_floor_is_refused(tmp_path, small, capsys):
    """Consistent with itself, and impossible: no causal controller tracks below the causal floor."""
    from twsbr_gym.tuners.suite.tracking_floor import tracking_ratio

    data = json.loads(json.dumps(small))
    s = data["summary"]["policies"]["LQR"]
    s["nominal_ise"] = {k: 0.5 * v for k, v in data["summary"]["tracking_floor"]["causal"].items()}
    s["tracking_ratio"] = tracking_ratio(s["nominal_ise"], s["nominal_fell"], data["summary"]["tracking_floor"])
    assert s["tracking_ratio"] == pytest.approx(0.5)
    assert main(["leaderboard", str(_write(tmp_path, data))]) == 2
    assert "policy 'LQR': its falls, fall rates or T disagree" in capsys.readouterr().err


def test_results_of_other_draws_or_commands_are_refused(tmp_path, small, capsys):
    from twsbr_gym.tuners.suite import evaluate

    other = tmp_path / "other.json"
    evaluate({"LQR 5": "lqr"}, draws=5, seed=0).save(other)
    cases = [
        ([_write(tmp_path, small), other], "judged 5 draws of seed 0, the others 6 of seed 0"),
        (
            [_write(tmp_path, {"command": "tune"}, "t.json")],
            "is not a result.json of twsbr evaluate (it is a tune's: judge it first",
        ),
        ([_write(tmp_path, small), _write(tmp_path, small, "again.json")], "both hold a policy labelled 'LQR'"),
    ]
    for paths, message in cases:
        assert main(["leaderboard", *map(str, paths), "--out", str(tmp_path / "page.md")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("twsbr: error: RESULTS: ") and message in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "page.md").exists()


LABELS = ["a | b {: onclick=alert(1) }", "two\nlines $\\badcmd$", "<script>alert(1)</script>", "`tick` **bold** [link](x)"]


def test_labels_with_pipes_newlines_html_or_backticks_render_as_text(tmp_path, small):
    """The page through Python-Markdown (what mkdocs renders): every label is one cell holding
    its own text, and no element a label spelled exists."""
    import html
    import re

    import markdown

    data = json.loads(json.dumps(small))
    policies = data["summary"]["policies"]
    for old, new in zip(("LQR", "SFSMC"), LABELS[:2], strict=True):
        policies[new] = policies.pop(old)
    for entry, new in zip(data["policies"], LABELS[:2], strict=True):
        entry["label"] = new
    other = json.loads(json.dumps(data))
    other["summary"]["policies"] = {LABELS[2 + k]: v for k, v in enumerate(policies.values())}
    for entry, new in zip(other["policies"], LABELS[2:], strict=True):
        entry["label"] = new
    rows, shared = read_rows([_write(tmp_path, data), _write(tmp_path, other, "o.json")])
    page = markdown.markdown(render(rows, shared, "twsbr leaderboard r.json o.json"), extensions=["tables", "attr_list"])
    assert "<script>" not in page and "<strong>bold</strong>" not in page and "<code>tick</code>" not in page
    assert "onclick=" not in page.replace("onclick=alert", "")  # an attribute list in a label stays text
    figure_png(rows, shared)  # a label's $...$ is text on the plot too, not math that fails to parse
    assert '<a href="x">' not in page
    for k, table in enumerate(re.findall(r"<table>.*?</table>", page, flags=re.S)[:2]):  # the headline, the details
        body = re.findall(r"<tr>(.*?)</tr>", table, flags=re.S)[1:]
        cells = [[html.unescape(c) for c in re.findall(r"<td>(.*?)</td>", row, flags=re.S)] for row in body]
        assert len(body) == 4 and len({len(c) for c in cells}) == 1  # no label split a row or added a cell
        assert sorted(c[2 - k] for c in cells) == sorted(x.replace("\n", " ") for x in LABELS)


def test_the_python_suite_result_saved_is_a_row_of_the_page(tmp_path, small, capsys, monkeypatch):
    """SuiteResult.save writes what twsbr leaderboard reads: evaluate({...}) to the page."""
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, small, "result.json")
    assert main(["leaderboard", "result.json", "--out", "page.md", "--figure", "page.png", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = {r["policy"]: r for r in doc["rows"]}
    assert set(rows) == {"LQR", "SFSMC"} and doc["digest"] == small["summary"]["suite_digest"]
    for label, r in rows.items():
        assert r["tracking_ratio"] == small["summary"]["policies"][label]["tracking_ratio"]
        assert r["fell_draws"] == small["summary"]["policies"][label]["fell_draws"]
    page = (tmp_path / "page.md").read_text()
    assert "| LQR |" in page and "| SFSMC |" in page and "](page.png)" in page and made_here(tmp_path / "page.png")


def test_a_file_the_command_did_not_make_is_never_replaced(tmp_path, capsys, small):
    _write(tmp_path, small)
    mine = tmp_path / "notes.md"
    mine.write_text("# my notes\n")
    assert main(["leaderboard", str(tmp_path / "r.json"), "--out", str(mine)]) == 2
    assert "is not a page twsbr leaderboard made" in capsys.readouterr().err and mine.read_text() == "# my notes\n"
    page = tmp_path / "page.md"
    assert main(["leaderboard", str(tmp_path / "r.json"), "--out", str(page)]) == 0
    assert page.read_text().startswith(MARKER)
    assert main(["leaderboard", str(tmp_path / "r.json"), "--out", str(page)]) == 0  # its own page: replaced


def test_the_figure_draws_each_row_with_its_interval_and_is_never_written_over_a_foreign_png(tmp_path, capsys, small):
    rows, shared = read_rows([ROOT / r for r in RESULTS])
    ax = figure(rows, shared).axes[0]
    by = {r["policy"]: r for r in rows}
    bars = [c.get_segments()[0] for c in ax.collections if c.get_segments()]
    shown = [r for r in rows if np.isfinite(r["tracking_ratio"])]  # the SAC seeds fell on a nominal step: no point
    assert len(shown) == len(rows) - 3
    np.testing.assert_allclose([b[:, 1] for b in bars], [by[r["policy"]]["fall_rate_ci95"] for r in shown])  # Wilson
    np.testing.assert_allclose([b[0, 0] for b in bars], [r["tracking_ratio"] for r in shown])  # at each row's T
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    # one entry a row, but one for each RL group's seeds; + the two fall-rate floors and the causal tracking floor
    names = list(dict.fromkeys(group_name(r["training"]) if r.get("training") else r["policy"] for r in shown))
    assert labels[: len(names)] == names and len(labels) == len(names) + 3
    assert "PPO relative" in names and labels[-1] == "causal tracking floor (T = 1)"
    _write(tmp_path, small)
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
        "MPC, mode bound 0.3": "MPC (bound-0.3)",
        "MPC, mode bound 0.3, `q_x = 1500` (a gentler step)": "MPC (bound-0.3-qx-1500)",
        "MPC, mode bound 0.2, `q_x = 1500`": "MPC (bound-0.2-qx-1500)",
    }
    for text, label in names.items():
        r = by[label]
        lo, hi = r["fall_rate_ci95"]
        assert (
            f"| {text} | {r['fall_rate']:.3f} [{lo:.3f}, {hi:.3f}] | {r['fall_rate_causal_survivable']:.3f} | "
            f"{r['ise_step']:.3f} / {r['ise_back']:.3f} |"
        ) in page, text
    assert round(by["MPC (bound-0.3-qx-1500)"]["fall_rate"] * 1000) == 157  # the best attempt
    recorded = json.loads(paths[1].read_text())["policies"]
    for ref in recorded[1:]:
        name = ref["source"].rsplit("/", 1)[-1]
        params = json.loads((ROOT / "docs/examples/near-floor" / name).read_text())["params"]
        assert ref["params"] == list(params.values()), name


def test_the_readmes_first_paragraph_says_how_far_the_best_policy_is_from_each_floor():
    rows, _ = read_rows([ROOT / r for r in RESULTS])
    best, tracker = rows[0], min(rows, key=lambda r: r["tracking_ratio"])
    paragraph = " ".join((ROOT / "README.md").read_text().split("\n\n")[1].split())
    assert (
        f"The best-ranked policy on its leaderboard, {best['policy']}, falls on {100 * best['fall_rate']:.1f} % of the "
        f"draws, {best['points_above_causal_floor']:.1f} points above the causal floor of falls, but its nominal ISEs are "
        f"T = {best['tracking_ratio']:.2f} times the tracking floor (the best tracker, {tracker['policy']}, is at "
        f"T = {tracker['tracking_ratio']:.2f})."
    ) in paragraph


def test_evaluate_names_each_policy_by_its_label_or_its_files_name(tmp_path, twsbr):
    from conftest import TINY_EVALUATE

    ran = twsbr(
        *TINY_EVALUATE, "--controller", "sfsmc", "--label", "mine | `x`", "--label", "other", "--out", tmp_path / "a", "--json"
    )
    assert ran.code == 0 and list(ran.document()["summary"]["policies"]) == ["mine | `x`", "other"]
    for argv, message in (
        (("--label", "one"), "--label: give one per policy (2), or none; got 1"),
        (("--label", "x", "--label", "x"), "--label: each label must be distinct and not blank"),
        (("--label", " ", "--label", "x"), "--label: each label must be distinct and not blank"),
    ):
        bad = twsbr(*TINY_EVALUATE, "--controller", "sfsmc", *argv, "--out", tmp_path / "b")
        assert bad.code == 2 and bad.err.strip() == f"twsbr: error: {message}" and not (tmp_path / "b").exists()
    # without --label: a model or a tune result by its folder, never a path
    ran = twsbr(
        "evaluate",
        "--controller",
        "ppo",
        "--params",
        ROOT / "docs/results/ppo-model.zip",
        "--monte-carlo",
        "2",
        "--out",
        tmp_path / "c",
        "--json",
    )
    assert ran.code == 0 and list(ran.document()["summary"]["policies"]) == ["PPO (ppo-model)"]
