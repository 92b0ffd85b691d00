"""The residual agent: ``clip(base(obs) + bound * agent(obs), -1, 1)``, its zip naming its base,
its training env, its refusals."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from twsbr_gym.controllers.lqr import lqr_gain  # noqa: E402
from twsbr_gym.controllers.policy_ref import PolicyRef, ResidualRecord, load_agent  # noqa: E402
from twsbr_gym.controllers.residual import ResidualPolicy  # noqa: E402
from twsbr_gym.controllers.spec import ControllerSpec  # noqa: E402
from twsbr_gym.errors import InvalidArgument  # noqa: E402

LQR_Q = (300.0, 0.0, 10.0, 0.0)
OBS = np.array([[0.1, -0.2, 0.03, 0.4, 1.0, 0.0, 0.0], [0.0, 0.0, -0.3, -2.0, 0.0, 0.0, 0.0]])


def _lqr_record(bound: float = 0.25) -> ResidualRecord:
    return ResidualRecord(PolicyRef("LQR (default)", ControllerSpec("lqr"), LQR_Q), bound)


def _by_hand(obs: np.ndarray) -> np.ndarray:
    """The LQR's normalised action: ``G (s - s_ref) / 24 V`` with ``s_ref = [x_ref, x_ref_dot, 0, 0]``."""
    g = lqr_gain(LQR_Q)
    s = obs[:, :4] - np.column_stack([obs[:, 4], obs[:, 5], np.zeros(len(obs)), np.zeros(len(obs))])
    return s @ g / 24.0


class Constant:
    """An agent that always asks for ``value`` (normalised)."""

    def __init__(self, value: float):
        self.value = value
        self.model = object()

    def act(self, obs):
        return np.full((len(obs), 1), self.value)


def test_the_action_is_the_bases_plus_the_bounded_correction_clipped():
    record = _lqr_record(0.25)
    base = record.build_base()
    for r in (-1.0, 0.0, 0.6, 3.0):  # 3.0: the agent's own action is clipped to 1 first
        policy = ResidualPolicy(base, Constant(r), record)
        expected = np.clip(_by_hand(OBS) + 0.25 * min(r, 1.0), -1.0, 1.0)
        np.testing.assert_allclose(policy.act(OBS)[:, 0], expected, rtol=1e-12)
    assert abs(_by_hand(OBS)[1]) > 1.0  # the second row saturates: the clip is part of what is checked


@pytest.mark.parametrize(
    ("record", "words"),
    [
        ({"base": {"label": "x", "spec": None, "params": None, "model": "a.zip"}, "bound": 0.25}, "not an SB3 agent"),
        ({"base": {"label": "x", "spec": {"controller": "lqr"}, "params": [1.0], "model": None}, "bound": True}, "bound"),
        ({"base": {"label": "x", "spec": {"controller": "lqr"}, "params": None, "model": None}, "bound": 9.0}, "(0, 2]"),
        ({"base": {"label": "x", "spec": {"controller": "pid"}, "params": None, "model": None}, "bound": 0.2}, "pid"),
        ({"base": {"label": "x", "spec": None, "params": [float("nan")], "model": None}, "bound": 0.2}, "finite"),
        ({"base": {"label": "x", "spec": None, "params": None, "model": None, "os": 1}, "bound": 0.2}, "allowed"),
        ({"base": "lqr", "bound": 0.2}, "a table of base and bound"),
    ],
)
def test_a_record_that_is_no_residual_base_is_refused_by_name(record, words):
    with pytest.raises(InvalidArgument, match="residual") as err:
        ResidualRecord.from_dict(record)
    assert words in str(err.value)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A residual PPO agent on the LQR after one short rollout (its model.zip and result)."""
    from twsbr_gym.tuners.rl.training import TrainingSettings, train_agent

    folder = tmp_path_factory.mktemp("residual")
    settings = TrainingSettings(timesteps=256, n_envs=1, eval_episodes=2, residual=_lqr_record().to_dict(), seed=3)
    settings.hyperparams = None
    result = train_agent(settings, folder, log=lambda m: None, progress_bar=False)
    return folder, result


def test_a_residual_zip_names_its_base_in_plain_json_and_loads_as_the_whole_policy(trained):
    folder, _ = trained
    with zipfile.ZipFile(folder / "model.zip") as z:
        data = json.loads(z.read("data"))
    assert data["residual"] == _lqr_record().to_dict()
    policy = load_agent(folder / "model.zip")
    assert isinstance(policy, ResidualPolicy)
    agent = policy.agent.model.predict(OBS.astype(np.float32), deterministic=True)[0].reshape(-1)
    expected = np.clip(_by_hand(OBS) + 0.25 * np.clip(agent, -1, 1), -1.0, 1.0)
    np.testing.assert_allclose(policy.act(OBS)[:, 0], expected, rtol=1e-6)


def test_the_training_env_steps_on_the_bases_action_plus_the_correction():
    from twsbr_gym.controllers.sb3_adapter import make_sb3_vec_env

    env = make_sb3_vec_env(2, _lqr_record(0.25))
    obs = env.reset()
    env.step_async(np.array([[0.0], [1.0]]))
    _, _, _, infos = env.step_wait()
    first = np.clip(_by_hand(np.asarray(obs, dtype=float)), -1, 1)
    volts = [info["voltage"] for info in infos]
    np.testing.assert_allclose(volts, 24.0 * np.clip(first + np.array([0.0, 0.25]), -1, 1), rtol=1e-5)


def test_a_zip_whose_residual_record_was_edited_is_one_line(trained, tmp_path, twsbr):
    folder, _ = trained
    edited = tmp_path / "model.zip"
    with zipfile.ZipFile(folder / "model.zip") as src, zipfile.ZipFile(edited, "w") as dst:
        for info in src.infolist():
            body = src.read(info.filename)
            if info.filename == "data":
                data = json.loads(body)
                data["residual"]["bound"] = "0.25"
                body = json.dumps(data).encode()
            dst.writestr(info.filename, body)
    said = twsbr("evaluate", "--controller", "sb3", "--params", edited, "--monte-carlo", "2", "--out", tmp_path / "e")
    assert "its residual base: bound must be a number in (0, 2]" in said.one_error()


def test_the_residual_kind_in_the_command_line(trained, tmp_path, twsbr):
    folder, _ = trained
    ran = twsbr("evaluate", "--controller", "residual", "--params", folder / "model.zip", "--monte-carlo", "2", "--json")
    assert list(ran.document()["summary"]["policies"]) == [f"PPO residual on LQR (default) ({folder.name})"]
    plain = tmp_path / "plain"
    assert (
        "is not a residual agent's model.zip"
        in twsbr("evaluate", "--controller", "residual", "--params", "docs/results/ppo-model.zip", "--out", plain).one_error()
    )
    assert (
        twsbr("train-rl", "--residual-bound", "0.1", "--out", plain)
        .one_error()
        .endswith("--residual-bound: only with --residual BASE")
    )
    assert "not an SB3 agent" in twsbr("train-rl", "--residual", "sb3", "--out", plain).one_error()
    said = twsbr("train-rl", "--residual", "lqr", "--residual-params", "nope", "--out", plain).one_error()
    assert said.startswith("twsbr: error: --residual-params: 'nope' is neither a file nor a preset of lqr")
    assert not plain.exists()


@pytest.mark.parametrize(
    ("base", "words"),
    [
        ({"law": "/tmp/law.py:law"}, "a user's law without the SHA-256 its file must have"),
        ({"spec": {"controller": "/tmp/law.py:Law"}}, "a user's law without the SHA-256"),
        ({"spec": {"controller": "lqr"}, "law": "/tmp/law.py:law", "sha256": "0" * 64}, "not both"),
    ],
)
def test_a_law_as_the_base_is_pinned_to_its_files_hash(base, words):
    """The sixth pass: a zip naming a law base without its hash was judged on whatever the file
    held at each chunk: a resumed evaluation mixed two laws."""
    record = {"base": {"label": "x", "spec": None, "params": None, "model": None, **base}, "bound": 0.2}
    with pytest.raises(InvalidArgument, match="residual") as err:
        ResidualRecord.from_dict(record)
    assert words in str(err.value)


def test_fine_tuning_keeps_what_the_weights_are(trained, tmp_path, twsbr):
    """The sixth pass: a residual zip as --init-model trained a whole agent from a correction's
    weights, exit 0, the base dropped."""
    folder, _ = trained
    argv = ("train-rl", "--timesteps", "2048", "--n-envs", "1", "--eval-episodes", "1", "--out", tmp_path / "t")
    said = twsbr(*argv, "--init-model", folder / "model.zip").one_error()
    assert "is a residual agent's correction; fine-tune it with the same --residual" in said
    said = twsbr(*argv, "--init-model", folder / "model.zip", "--residual", "lqr", "--residual-bound", "0.5").one_error()
    assert "is a residual agent's correction on another base or bound than this run's" in said
    said = twsbr(*argv, "--init-model", "docs/results/ppo-model.zip", "--residual", "lqr").one_error()
    assert "is a whole agent; a residual agent starts afresh" in said
    assert not (tmp_path / "t").exists()
