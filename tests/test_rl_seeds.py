"""RL agents over seeds: the table of every seed and the median, and the learning curves'
median and interquartile band, against hand-computed values."""

from __future__ import annotations

import json

import pytest

from twsbr_gym.tuners.rl.seeds import groups, learning_figure, median_seed, table_lines, training_record


def _row(algo, seed, fall, ise, steps=1000, seconds=600.0, survivable=None):
    return {
        "policy": f"{algo}-{seed}",
        "fall_rate": fall,
        "fall_rate_ci95": [fall - 0.02, fall + 0.03],
        "fall_rate_survivable": fall / 2 if survivable is None else survivable,
        "ise_step": ise,
        "ise_step_rest": ise + 1,
        "ise_back_rest": ise + 2,
        "training": {"algo": algo, "seed": seed, "env_steps": steps, "best_steps": steps // 2, "seconds": seconds},
    }


def test_the_median_row_is_each_column_s_median_with_the_median_seed_s_interval():
    rows = [
        _row("ppo", 0, 0.30, 1.0, seconds=600),
        _row("ppo", 1, 0.20, 3.0, seconds=660),
        _row("ppo", 2, 0.25, 2.0, seconds=900),
        _row("sac", 0, 0.9, float("inf")),
        _row("sac", 1, 0.7, 5.0),
        _row("td3", 0, 0.5, 1.0),  # one seed of TD3: no spread, not a group
        {**_row("ppo", 0, 0.1, 1.0), "training": {**_row("ppo", 0, 0.1, 1.0)["training"], "mirror": True}},
        {**_row("ppo", 3, 0.1, 1.0), "training": {**_row("ppo", 3, 0.1, 1.0)["training"], "observation": "relative"}},
    ]
    # the mirror and the relative agents are other groups than the PPO seeds (of one seed each here)
    assert list(groups(rows)) == ["PPO", "SAC"]
    assert median_seed(groups(rows)["PPO"])["training"]["seed"] == 2  # fall rates 0.20 < 0.25 < 0.30
    assert median_seed(groups(rows)["SAC"])["training"]["seed"] == 1  # of two: the lower middle one
    lines = table_lines(
        rows,
        [
            {
                "policy": "LQR (default)",
                "fall_rate": 0.291,
                "fall_rate_ci95": [0.264, 0.32],
                "fall_rate_survivable": 0.214,
                "ise_step": 1.0453,
                "ise_step_rest": 1.3427,
                "ise_back_rest": None,
            }
        ],
    )
    assert lines[2] == "| PPO | 0 | 0.300 [0.280, 0.330] | 0.150 | 1.0000 | 2.0000 | 3.0000 | 1,000 (500) | 10.0 min |"
    median = lines[5]
    assert median.startswith(
        "| **PPO median** | 2 (median seed) | **0.250** [0.230, 0.280] | 0.125 | 2.0000 | 3.0000 "
        "| 4.0000 | 1,000 (500) | 11.0 min |"
    ), median
    assert "| SAC | 0 | 0.900 [0.880, 0.930] | 0.450 | fell | fell | fell |" in lines[6]
    assert lines[8].startswith("| **SAC median** | 1 (median seed) | **0.800** [0.680, 0.730] | 0.400 | fell |")
    assert lines[-1] == "| LQR (default) | - | 0.291 [0.264, 0.320] | 0.214 | 1.0453 | 1.3427 | - | - | - |"
    assert not any("TD3" in line for line in lines)


def test_the_learning_figure_draws_the_median_and_the_interquartile_band_of_the_seeds():
    steps = [100, 200]
    seeds = [
        [{"timesteps": t, "score": s, "fall_rate": f} for t, s, f in zip(steps, scores, falls, strict=True)]
        for scores, falls in (([1.0, 8.0], [0.1, 0.4]), ([2.0, 4.0], [0.2, 0.2]), ([4.0, 2.0], [0.6, 0.0]))
    ]
    fig = learning_figure({"PPO": seeds}, None)
    score_ax, fall_ax = fig.axes
    thick = [line for line in score_ax.lines if line.get_linewidth() > 2]
    assert len(thick) == 1 and list(thick[0].get_ydata()) == [2.0, 4.0]  # medians of (1, 2, 4) and (8, 4, 2)
    band = score_ax.collections[0].get_paths()[0].vertices
    corners = {(round(x), round(y, 9)) for x, y in band}
    assert corners >= {(100, 1.5), (100, 3.0), (200, 3.0), (200, 6.0)}  # q1, q3 of (1, 2, 4) and of (2, 4, 8)
    assert len([line for line in score_ax.lines if line.get_linewidth() < 1]) == 3  # each seed
    fall_thick = [line for line in fall_ax.lines if line.get_linewidth() > 2]
    assert list(fall_thick[0].get_ydata()) == [0.2, 0.2]
    with pytest.raises(ValueError, match="different steps"):
        learning_figure({"PPO": [seeds[0], [{"timesteps": 5, "score": 1.0, "fall_rate": 0.0}] * 2]}, None)


def test_a_training_record_is_read_only_from_a_train_rl_folder(tmp_path):
    ev = {"timesteps": 4096, "score": 99.0, "fall_rate": 0.25, "balance": 0.75, "ise_upright_mean": 2.0}
    result = {
        "command": "train-rl",
        "algo": "sac",
        "settings": {"seed": 7, "scenario": "monte-carlo", "reference": "random", "observation": "relative"},
        "best": {**ev, "timesteps": 2048},
        "final": ev,
        "curve": [{**ev, "timesteps": 2048}, ev],
        "seconds": 90.5,
    }
    (tmp_path / "result.json").write_text(json.dumps(result))
    (tmp_path / "model.zip").write_bytes(b"")
    record = training_record(tmp_path / "model.zip")
    assert (record["algo"], record["seed"], record["env_steps"], record["best_steps"], record["seconds"]) == (
        "sac",
        7,
        4096,
        2048,
        90.5,
    )
    assert record["observation"] == "relative" and record["mirror"] is False
    assert [c["timesteps"] for c in record["curve"]] == [2048, 4096]
    assert record["curve"][1]["score"] == 0.75 * 2.0 + 10 * 0.25  # rescored by the mean episode cost
    assert training_record(tmp_path / "other.zip") is None  # not the folder's model.zip
    (tmp_path / "result.json").write_text(json.dumps({**result, "command": "evaluate"}))
    assert training_record(tmp_path / "model.zip") is None
    (tmp_path / "result.json").write_text("{not json")
    assert training_record(tmp_path / "model.zip") is None
