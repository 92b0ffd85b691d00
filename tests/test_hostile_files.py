"""The fifth hostile pass, on the files a run reads back: each case broke the run's integrity
(a forged result accepted, a traceback, a hang, unbounded memory) and is now one line, exit 2."""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from pathlib import Path

import pytest
from conftest import TINY_TUNE

ROOT = Path(__file__).resolve().parents[1]
AGENT = ROOT / "docs" / "results" / "ppo-model.zip"
OTHER_AGENT = ROOT / "docs" / "results" / "ppo-robust-model.zip"


@pytest.mark.parametrize("kind", ["fifo", "zero", "huge"])
def test_a_claim_file_that_is_no_claim_is_one_line_at_once(tmp_path, twsbr, kind):
    """A FIFO as the claim hung every ``--resume``; ``/dev/zero`` grew to 23 GB."""
    folder = tmp_path / "run"
    folder.mkdir()
    claim = folder / ".twsbr-run"
    if kind == "fifo":
        os.mkfifo(claim)
    elif kind == "zero":
        claim.symlink_to("/dev/zero")
    else:
        claim.write_bytes(b"1\n" * 2**16)
    said = twsbr("tune", "--resume", folder).one_error()
    assert f"--resume: {folder} is no twsbr run folder" in said


def test_a_model_swapped_between_a_run_and_its_resume_is_refused(tmp_path, twsbr):
    """A plan named its agent by path only: the resume judged half its draws on another agent."""
    agent = tmp_path / "agent" / "model.zip"
    agent.parent.mkdir()
    shutil.copy(AGENT, agent)
    folder = tmp_path / "ev"
    twsbr("evaluate", "--controller", "sb3", "--params", agent, "--monte-carlo", "4", "--chunk", "2", "--out", folder, "--json")
    for name in ("result.json", ".twsbr-done", "tasks/mc-0-0000002.json"):
        (folder / name).unlink()
    shutil.copy(OTHER_AGENT, agent)
    ran = twsbr("evaluate", "--resume", folder)
    said = ran.err.strip().splitlines()[-1]  # after the line that says which chunks are done
    assert ran.code == 2 and "is not the model.zip this run started with (its SHA-256 changed)" in said
    shutil.copy(AGENT, agent)  # the same file again: resumed
    assert twsbr("evaluate", "--resume", folder, "--json").document()["summary"]["draws"] == 4


@pytest.fixture
def swept(tmp_path, twsbr):
    """An interrupted sweep's folder: its spec saved, no task finished yet."""
    spec = tmp_path / "grid.json"
    grid = {"algorithms": ["random"], "controllers": ["lqr"], "seeds": [0], "iterations": 1, "population": 2}
    spec.write_text(json.dumps(grid))
    folder = tmp_path / "sweep"
    twsbr("sweep", spec, "--out", folder, "--json").document()
    for name in ("sweep.json", ".twsbr-done"):
        (folder / name).unlink()
    shutil.rmtree(folder / "tasks")
    return folder


@pytest.mark.parametrize(
    "edit",
    [
        lambda d: [],  # a traceback
        lambda d: {**d, "population": "3"},  # a traceback
        lambda d: {**d, "seeds": [0, 7]},  # ran a seed the sweep never had, exit 0
    ],
)
def test_a_sweeps_saved_grid_edited_is_not_resumed(swept, twsbr, edit):
    data = json.loads((swept / "spec.json").read_text())
    (swept / "spec.json").write_text(json.dumps(edit(data)))
    said = twsbr("sweep", "--resume", swept).one_error()
    assert "spec.json is not the grid this sweep started with" in said
    assert not (swept / "sweep.json").exists()


def test_a_sweeps_own_grid_is_resumed(swept, twsbr):
    assert twsbr("sweep", "--resume", swept, "--json").document()["tasks"] == 1


def _rezipped(tmp_path: Path, name: str, data: dict | None = None, encrypt: bool = False) -> Path:
    """The committed agent with its ``data`` replaced (or its member flagged encrypted)."""
    out = tmp_path / name
    with zipfile.ZipFile(AGENT) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            body = src.read(info.filename)
            if info.filename == "data" and data is not None:
                body = json.dumps(data).encode()
            dst.writestr(info.filename, body)
    if encrypt:  # bit 0 of the general-purpose flags, in the local header and the central directory
        raw = bytearray(out.read_bytes())
        for signature, offset in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
            at = raw.find(signature)
            while at >= 0:
                raw[at + offset] |= 0x1
                at = raw.find(signature, at + 4)
        out.write_bytes(bytes(raw))
    return out


def test_a_zip_with_an_encrypted_member_is_one_line_under_json(tmp_path, twsbr):
    agent = _rezipped(tmp_path, "encrypted.zip", encrypt=True)
    ran = twsbr("simulate", "--controller", "sb3", "--params", agent, "--out", tmp_path / "sim", "--json")
    assert "is encrypted or compressed in a way SB3 never writes" in ran.one_error()
    assert json.loads(ran.out)["error"]["code"] == 2 and not (tmp_path / "sim").exists()


@pytest.mark.parametrize(
    ("net_arch", "words"),
    [
        ({"pi": [30000, 30000], "vf": [8]}, "at most 16 layers of whole widths 1 to 4096"),
        ([4096] * 5, "asks for"),  # 67 million weights: 3.8 GB before any check
        ([64, True], "whole widths"),
    ],
)
def test_a_zip_asking_for_a_huge_network_is_refused_before_it_is_built(tmp_path, twsbr, net_arch, words):
    with zipfile.ZipFile(AGENT) as z:
        data = json.loads(z.read("data"))
    data["policy_kwargs"]["net_arch"] = net_arch
    agent = _rezipped(tmp_path, "big.zip", data)
    said = twsbr("evaluate", "--controller", "sb3", "--params", agent, "--monte-carlo", "2", "--out", tmp_path / "e").one_error()
    assert words in said and not (tmp_path / "e").exists()


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"activation_fn": "os.system"}, "activation_fn 'os.system'; allowed: nn.ReLU"),
        ({"activation_fn": "Module"}, "activation_fn 'Module'"),
        ({"net_arch": {"pi": [100000], "vf": [8]}}, "whole widths 1 to 4096"),
    ],
)
def test_a_hyperparameter_files_policy_kwargs_table_is_checked_like_its_text(tmp_path, twsbr, kwargs, words):
    yml = tmp_path / "hp.yml"
    yml.write_text("TWSBR-v0:\n  policy_kwargs: " + json.dumps(kwargs) + "\n")
    argv = ("train-rl", "--algo", "ppo", "--timesteps", "256", "--n-envs", "1", "--hyperparams", yml)
    said = twsbr(*argv, "--out", tmp_path / "t", "--json").one_error()
    assert words in said and not (tmp_path / "t").exists()


@pytest.mark.parametrize(
    ("ranges", "words"),
    [
        ({"mismatch": 5.0}, "monte-carlo range mismatch: a relative half-width in [0, 1)"),
        ({"payload_mass": [-10, -5]}, "payload mass must be >= 0 kg"),
        ({"push": [True, 5]}, "monte-carlo range push: [low, high] of finite numbers"),
        ({"push": [-1e308, 1e308]}, "monte-carlo range push"),
    ],
)
def test_monte_carlo_ranges_are_checked_at_both_ends_before_a_run(tmp_path, twsbr, ranges, words):
    """One draw of seed 0 was all the check: a range valid there failed later, a traceback
    (simulate, evaluate) or a half-made folder (tune)."""
    scenario = tmp_path / "mc.json"
    scenario.write_text(json.dumps({"name": "x", "uncertainties": [{"type": "monte-carlo", "ranges": ranges}]}))
    assert words in twsbr("simulate", "--controller", "lqr", "--scenario", scenario, "--out", tmp_path / "s").one_error()
    said = twsbr(*TINY_TUNE, "--scenario", scenario, "--out", tmp_path / "t").one_error()
    assert words in said and not (tmp_path / "s").exists() and not (tmp_path / "t").exists()


def test_a_relative_key_file_means_the_folder_the_command_was_started_in(tmp_path, twsbr, monkeypatch):
    """A resume runs in the folder its run started from: a relative TWSBR_KEY_FILE was read from
    there, made a new key and refused the genuine folder as another key's."""
    start, elsewhere = tmp_path / "start", tmp_path / "elsewhere"
    (elsewhere / "keys").mkdir(parents=True)
    start.mkdir()
    monkeypatch.setenv("TWSBR_KEY_FILE", str(elsewhere / "keys" / "key"))
    monkeypatch.chdir(start)
    folder = tmp_path / "ev"
    twsbr("evaluate", "--controller", "lqr", "--monte-carlo", "4", "--chunk", "2", "--out", folder, "--json").document()
    for name in ("result.json", ".twsbr-done", "tasks/mc-0-0000002.json"):
        (folder / name).unlink()
    monkeypatch.chdir(elsewhere)
    monkeypatch.setenv("TWSBR_KEY_FILE", "keys/key")
    assert twsbr("evaluate", "--resume", folder, "--json").document()["summary"]["draws"] == 4
    assert sorted(p.name for p in tmp_path.rglob("key")) == ["key"]  # no second key was made
