"""What cost a newcomer time, each held: policies of every kind in one ``evaluate`` with one
``--params`` each, a tune's verdict explained, a settling time that never came shown as such, a
tuned user law from Python, the README's speed figures and the model page's matrices taken from
what the code and the committed results say."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from cli_process import ROOT

from twsbr_gym.controllers.spec import ControllerSpec

FULL_STATE = f"{ROOT}/docs/examples/full_state.py:FullState"
INTEGRAL = f"{ROOT}/docs/examples/integral.py:Integral"
LQR_ISE = 1.0453  # the LQR preset's ISE from theta0 = 0.1 (pinned in tests/test_suite.py); FullState's defaults are its gains


def test_a_fixed_policy_a_users_tunable_law_and_a_preset_share_one_evaluate(tmp_path, twsbr):
    ran = twsbr(
        "evaluate", "--controller", FULL_STATE, "--params", "default", "--controller", INTEGRAL, "--params", "default",
        "--controller", "sfsmc", "--params", "default", "--monte-carlo", "4", "--chunk", "4",
        "--out", tmp_path / "e", "--json",
    )  # fmt: skip
    assert ran.code == 0, ran.err
    policies = ran.document()["summary"]["policies"]
    assert list(policies) == ["full-state feedback (default)", "Integral", "SFSMC (default)"]
    lean = next(iter(policies["full-state feedback (default)"]["nominal_ise"].values()))
    assert lean == pytest.approx(LQR_ISE, abs=1e-4)  # the law's space's defaults, not a file named "default"


def test_a_fixed_policy_refuses_parameters_other_than_default(tmp_path, twsbr):
    line = twsbr("evaluate", "--controller", INTEGRAL, "--params", "x.json", "--out", tmp_path / "e").one_error()
    assert "fixed policy" in line and "--params default" in line and not (tmp_path / "e").exists()
    line = twsbr("evaluate", "--controller", "lqr", "--controller", "sfsmc", "--params", "default", "--out", tmp_path / "f")
    assert "`default` for a policy's own defaults" in line.one_error()


def test_a_tune_that_does_not_succeed_says_why_and_a_never_settled_time_reads_never(tmp_path, twsbr):
    ran = twsbr(
        "tune",
        "--algo",
        "random",
        "--controller",
        "smc",
        "--iterations",
        "1",
        "--population",
        "2",
        "--seed",
        "0",
        "--out",
        tmp_path / "t",
        "--json",
    )  # fmt: skip  (two random SMCs: the best falls)
    assert ran.code == 0, ran.err
    result = json.loads((tmp_path / "t" / "result.json").read_text())
    episodes, m = result["episodes"], result["metrics"]
    assert m["success"] is (m["shortfall"] is None)
    for name, e in episodes.items():  # the reason names the first episode that fell or ended off the reference
        if e["fell"] or not e["final_error"] < 0.02:
            assert name in m["shortfall"]
            break
    assert m["success"] is False and m["settling_time"] is None and episodes["theta0=0.1"]["fell"]
    assert f"NOT successful: {m['shortfall']}" in ran.err and "docs/metrics.md" in ran.err
    assert "never" in ran.err.split("settling time")[1].split("\n")[0]


def test_the_shortfall_in_words():
    from twsbr_gym.tuners.suite.nominal import shortfall

    upright = {"fell": False, "fall_time": None, "final_error": 0.01}
    assert shortfall({"theta0=0.1": upright, "rest": upright}) is None
    off = {"fell": False, "fall_time": None, "final_error": 0.0241}
    assert (
        shortfall({"theta0=0.1": upright, "rest": off})
        == "in the episode rest it ends 2.4 cm from the reference, not within 2 cm"
    )
    fell = {"fell": True, "fall_time": 3.456, "final_error": float("nan")}
    assert shortfall({"theta0=0.1": fell, "rest": off}) == "it fell in the episode theta0=0.1 at t = 3.46 s"


def test_a_tuned_user_law_from_python_is_its_file_at_the_runs_best_params():
    result = json.loads((ROOT / "docs/results/leaderboard/full-state-tune/result.json").read_text())
    spec = ControllerSpec(result["controller"])
    tuned = spec.build(result["best_params"])  # a name: value table, as the tune wrote it
    assert tuned.theta.tolist() == [[result["best_params"][k] for k in ("k_x", "k_v", "k_theta", "k_omega")]]
    obs = np.array([[0.1, 0.0, 0.02, 0.0, 1.0, 0.0, 0.0]])
    k = tuned.theta[0]
    expected = (k[0] * (0.1 - 1.0) + k[2] * 0.02) / 24.0
    assert np.asarray(tuned.act(obs)).ravel()[0] == pytest.approx(expected)  # the amplifier clips, not the law
    with pytest.raises(Exception, match="k_omega"):
        spec.build({"k_x": 1.0, "k_v": 1.0, "k_theta": 100.0})


def _speed_paragraph() -> str:
    readme = (ROOT / "README.md").read_text()
    return " ".join(readme.split("## Speed\n", 1)[1].split("\n## ", 1)[0].split())


def test_the_readmes_speed_figures_are_the_committed_benchmark_results():
    rows = json.loads((ROOT / "benchmarks/results.json").read_text())["rows"]
    by = {(r["id"], r["what"].strip()): r for r in rows}
    b3 = next(r for r in rows if r["id"] == "B3")
    b9 = next(r for r in rows if r["id"] == "B9")
    single = by[("B1", "gym.make single env, random actions, steps/s")]
    cartpole = by[("B2", "native vector env env-steps/s, N = 1024")]
    sync = by[("B2", "native vs SyncVectorEnv of TWSBR, N = 256")]
    text = _speed_paragraph()
    expected = [
        f"takes {b3['ours']:.2f} s in one compiled kernel, {b3['ratio']:.0f} times a per-step loop",
        f"env steps at {single['ratio']:.2f} times CartPole-v1's speed",
        f"at {cartpole['ratio']:.2f} times CartPole's vector env speed at N = 1,024",
        f"{sync['ratio']:.0f} times a `SyncVectorEnv` of TWSBR at N = 256",
        f"takes {b9['ours']:.1f} s with the kernel cache warm and {b9['peer']:.1f} s on a first run",
    ]
    assert [e for e in expected if e not in text] == []
    numbers = re.findall(r"\d+(?:\.\d+)?", text.replace("1,025", "").replace("1,024", ""))
    shown = {n for e in expected for n in re.findall(r"\d+(?:\.\d+)?", e)}
    assert set(numbers) - shown - {"10", "2", "3", "0", "1", "5"} == set()  # no other figure typed by hand


def _model_page_matrices() -> tuple[list[list[str]], list[str]]:
    page = (ROOT / "docs/model.md").read_text()
    a = re.search(r"A = \\begin\{bmatrix\}\n(.*?)\\end\{bmatrix\}", page, flags=re.S)[1]
    b = re.search(r"B = \\begin\{bmatrix\}(.*?)\\end\{bmatrix\}", page, flags=re.S)[1]
    rows = [[c.strip() for c in row.split("&")] for row in a.strip().split("\\\\") if row.strip()]
    return rows, [c.strip() for c in b.split("\\\\")]


def _as_printed(shown: str, value: float) -> bool:
    """``shown`` is ``value`` to the digits it prints."""
    digits = len(shown.split(".")[1]) if "." in shown else 0
    return float(shown) == round(value, digits)


def test_the_model_pages_matrices_and_poles_are_what_twsbr_info_prints(twsbr):
    info = twsbr("info", "--json").document()
    rows, b = _model_page_matrices()
    assert len(rows) == 4 and all(len(r) == 4 for r in rows) and len(b) == 4
    wrong = [(i, j, s) for i, r in enumerate(rows) for j, s in enumerate(r) if not _as_printed(s, info["A"][i][j])]
    assert wrong == [] and [s for s, v in zip(b, info["B"], strict=True) if not _as_printed(s, v)] == []
    assert sum(len(s.replace("-", "").replace(".", "").lstrip("0")) >= 7 for r in rows for s in r) >= 4  # seven digits shown
    page = (ROOT / "docs/model.md").read_text()
    poles = re.search(r"Open-loop poles: 0, (\S+), (\S+) and \+(\S+) 1/s", page)
    want = sorted(info["poles_real"])
    assert _as_printed(poles[1], want[1]) and _as_printed(poles[2], want[0]) and _as_printed(poles[3], want[3])


def test_the_matrix_check_sees_a_digit_off():
    assert _as_printed("0.2108315", 0.2108314828114632) and not _as_printed("0.2108306", 0.2108314828114632)


def test_the_leaderboard_figure_is_shown_at_its_size_with_a_legend_a_reader_can_read(tmp_path):
    from twsbr_gym.tuners.figures.plots import ParetoPoint, tracking_figure

    points = [ParetoPoint(f"p{k}", 0.2, (0.18, 0.22), 1.2 + k / 10, None, f"group {k}") for k in range(12)]
    fig = tracking_figure(points, {"physical floor": 0.1}, {"causal tracking floor": 1.0})
    width = fig.get_figwidth() * 110  # saved at 110 dpi
    assert width <= 940  # the text column is 938 px at 1,280 px: the picture is not scaled down
    legend = fig.axes[0].get_legend()
    assert all(t.get_fontsize() >= 11 for t in legend.get_texts()) and len(legend.get_texts()) == 14


def test_the_readmes_verdicts_on_the_papers_claims_are_the_committed_results():
    study = json.loads((ROOT / "docs/results/results.json").read_text())
    suite = json.loads((ROOT / "docs/results/leaderboard/built-ins/result.json").read_text())["summary"]["policies"]
    readme = " ".join(
        (ROOT / "README.md").read_text().split("## What the paper's claims come to", 1)[1].split("\n## ")[0].split()
    )
    evaluations = {c["key"].split("-")[-2]: c["evaluations"] for c in study["configs"] if c["key"].endswith("benchmark")}
    claims = {c["claim"]: c["holds"] for c in study["claims"]}
    mcs = [v for k, v in claims.items() if k.startswith("MCS beats MPSO")]
    assert len(mcs) == 4 and not any(mcs) and "MPSO is ahead in all four pairs" in readme
    assert f"MCS spends {100 * (evaluations['mcs'] / evaluations['mpso'] - 1):.0f} % more evaluations" in readme
    sfsmc, lqr = suite["SFSMC (default)"], suite["LQR (default)"]
    lean = next(iter(sfsmc["nominal_ise"]))
    expected = (
        f"the SFSMC falls in {100 * sfsmc['fall_rate']:.1f} % of the draws against the untuned LQR's "
        f"{100 * lqr['fall_rate']:.1f} %, at a better nominal ISE ({sfsmc['nominal_ise'][lean]:.3f} against "
        f"{lqr['nominal_ise'][lean]:.3f})"
    )
    assert expected in readme


def test_the_light_rl_route_names_a_cpu_build_the_pin_admits():
    from packaging.specifiers import SpecifierSet

    pin = next(
        line.split(";")[0].strip() for line in (ROOT / "constraints.txt").read_text().splitlines() if line.startswith("torch==")
    )
    version = pin.removeprefix("torch==")
    page = " ".join((ROOT / "docs/ppo.md").read_text().split())
    assert f"torch `{version}+cpu`" in page and f"the pin `{pin}`" in page
    assert SpecifierSet(f"=={version}").contains(f"{version}+cpu")  # the constraint takes the CPU build
    assert '-e ".[rl]" --extra-index-url https://download.pytorch.org/whl/cpu' in page
    assert "about 3 GB to download" in page and "about 200 MB" in page


def test_the_add_your_row_command_keeps_every_row_of_the_committed_page():
    made_by = re.search(r"```sh\n(twsbr leaderboard .*?)\n```", (ROOT / "docs/leaderboard.md").read_text())[1]
    page = re.findall(r"docs/results/leaderboard/[\w-]+/result\.json", made_by)
    text = (ROOT / "docs/evaluate.md").read_text()
    (folders,) = re.findall(r"twsbr leaderboard docs/results/leaderboard/\{([\w,-]+)\}/result\.json runs/mine/result\.json", text)
    assert [f"docs/results/leaderboard/{f}/result.json" for f in folders.split(",")] == page and len(page) >= 6
