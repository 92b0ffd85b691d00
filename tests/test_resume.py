"""``--resume`` on a finished run: every command gives the same answer (it says the run is
finished, changes nothing, prints the result under ``--json``, exits 0), through one helper."""

from __future__ import annotations

import json

import pytest

from twsbr_gym.cli.main import main
from twsbr_gym.tuners.runtime.files import write_final

FINISHED = {  # command -> its result file, and the files its finished run holds beside it
    "tune": ("result.json", ["checkpoint.json"]),
    "evaluate": ("result.json", ["evaluate.json"]),
    "train-rl": ("result.json", ["checkpoint.pkl"]),
    "sweep": ("sweep.json", ["spec.json"]),
    "reproduce": ("results.json", ["study.json", "report.md"]),  # report.md, written last, marks it finished
}


def _snapshot(folder):
    """Every file of a run folder (its chunks too) with its bytes, the claim file aside."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".twsbr-run"
    }


@pytest.mark.parametrize("command", sorted(FINISHED))
def test_a_finished_run_resumed_is_answered_the_same_by_every_command(command, tmp_path, capsys):
    result, beside = FINISHED[command]
    folder = tmp_path / "run"
    folder.mkdir()
    document = {"schema_version": 2, "command": command, "answer": [1.5, None, "kept"]}  # its own schema kept
    write_final(folder / result, document)  # as a finished run writes it: sealed under the run key
    for name in beside:
        (folder / name).write_text("{}")
    before = _snapshot(folder)
    code = main([command, "--resume", str(folder), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert json.loads(captured.out) == document  # one document: the finished run's result
    assert f"{folder} is a finished run; nothing to resume (its {result} is unchanged)" in captured.err
    assert _snapshot(folder) == before


@pytest.mark.parametrize("command", sorted(FINISHED))
def test_a_planted_result_is_not_answered_as_finished_by_any_command(command, tmp_path, capsys):
    """The fifth pass: a result.json planted in an interrupted run's folder (every fall rate 0)
    was printed as the finished run's, exit 0. A finished run's result is sealed (`write_final`)."""
    result, beside = FINISHED[command]
    folder = tmp_path / "run"
    folder.mkdir()
    write_final(folder / result, {"schema_version": 1, "command": command, "fall_rate": 0.25})
    (folder / result).write_text(json.dumps({"schema_version": 1, "command": command, "fall_rate": 0.0}))
    for name in beside:
        (folder / name).write_text("{}")
    code = main([command, "--resume", str(folder), "--json"])
    captured = capsys.readouterr()
    assert code == 2 and "is not the file its run wrote" in captured.err, captured.err
    assert json.loads(captured.out)["error"]["code"] == 2


@pytest.mark.parametrize("command", sorted(FINISHED))
def test_an_option_beside_resume_is_refused_by_every_command(command, tmp_path, capsys):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / FINISHED[command][0]).write_text("{}")
    code = main([command, "--resume", str(folder), "--out", str(tmp_path / "other")])
    err = capsys.readouterr().err.strip().splitlines()
    own = (
        "its own folder with its own spec; pass neither SPEC nor --out"
        if command == "sweep"
        else "in its own folder; do not pass --out with it"
    )
    assert code == 2 and err == [f"twsbr: error: --resume: continues {own}"]
    assert not (tmp_path / "other").exists()


def test_a_real_tune_run_resumed_after_it_finished(tuned, twsbr):
    folder, first = tuned
    before = _snapshot(folder)
    again = twsbr("tune", "--resume", folder, "--json")
    assert again.document() == first  # the same result document, read from the finished run
    assert "is a finished run" in again.err
    assert _snapshot(folder) == before


def test_a_real_evaluation_resumed_after_it_finished(evaluated, twsbr):
    folder, _ = evaluated
    before = _snapshot(folder)
    again = twsbr("evaluate", "--resume", folder, "--json", "--executor", "serial")
    assert again.document() == json.loads((folder / "result.json").read_text())
    assert _snapshot(folder) == before


def test_an_unreadable_finished_result_is_one_line(tmp_path, twsbr):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "result.json").write_text("{not json")
    assert "is finished but its result.json is unreadable" in twsbr("evaluate", "--resume", folder).one_error()


def test_another_commands_finished_run_is_not_answered_as_finished(tuned, twsbr):
    """``evaluate --resume`` on a finished tune folder, ``tune --resume`` on an evaluation's: each
    refuses the folder as not its own, as it refuses any folder that is not."""
    folder, _ = tuned
    assert "is not an interrupted `twsbr evaluate` folder" in twsbr("evaluate", "--resume", folder).one_error()
    assert "is not a `twsbr sweep` folder" in twsbr("sweep", "--resume", folder).one_error()


def test_a_study_whose_report_was_never_written_is_not_finished(tmp_path, twsbr):
    """A study stopped while it wrote its outputs (results.json there, report.md not yet) is
    resumed, not answered as finished: here its settings are read and checked again."""
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "results.json").write_text("{}")
    (folder / "study.json").write_text(json.dumps({"seeds": 0, "skip_ppo": True}))
    assert twsbr("reproduce", "--resume", folder).one_error() == "twsbr: error: --seeds: must be an integer in [1, 100], got 0"


def test_train_ppo_does_not_answer_a_finished_sac_run(tmp_path, twsbr):
    """A train-rl folder of SAC is not train-ppo's: it is refused by name, finished or not."""
    folder = tmp_path / "sac"
    folder.mkdir()
    (folder / "result.json").write_text(json.dumps({"schema_version": 1, "command": "train-rl", "algo": "sac"}))
    assert "is a finished run" not in twsbr("train-ppo", "--resume", folder).err
    ppo = tmp_path / "ppo"
    ppo.mkdir()
    write_final(ppo / "result.json", {"schema_version": 1, "command": "train-rl", "algo": "ppo"})
    assert twsbr("train-ppo", "--resume", ppo, "--json").document()["algo"] == "ppo"


def test_a_result_and_its_seal_copied_from_another_finished_run_are_not_this_runs(tuned, tmp_path, twsbr):
    """The sixth pass: another finished run's result.json and .twsbr-done, copied (or linked)
    into an interrupted folder, were answered as its result, exit 0."""
    import shutil

    finished, _ = tuned
    for link in (False, True):
        other = tmp_path / f"other-{link}"
        other.mkdir()
        (other / "checkpoint.json").write_text("{}")
        shutil.copy(finished / ".twsbr-done", other / ".twsbr-done")
        if link:
            (other / "result.json").symlink_to(finished / "result.json")
        else:
            shutil.copy(finished / "result.json", other / "result.json")
        assert "is not the file its run wrote" in twsbr("tune", "--resume", other).one_error()
