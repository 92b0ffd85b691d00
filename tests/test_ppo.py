"""The PPO baseline: the SB3 adapter against DummyVecEnv, a short training, reproducibility."""

import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import twsbr_gym

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from twsbr_gym.controllers.sb3_adapter import SB3VecEnv, make_sb3_vec_env  # noqa: E402


def test_twsbr_gym_and_the_cli_import_without_torch_or_sb3():
    code = (
        "import sys; import twsbr_gym, twsbr_gym.controllers, twsbr_gym.tuners.tuning.objective, "
        "twsbr_gym.tuners.tuning.session, twsbr_gym.cli.main; "
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False False"


def test_train_ppo_without_the_rl_extra_says_which_extra():
    code = (
        "import sys; sys.modules['stable_baselines3'] = None; sys.modules['torch'] = None; "
        "from twsbr_gym.cli.main import main; sys.exit(main(['train-ppo', '--timesteps', '10']))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 2 and "rl extra" in out.stderr and "Traceback" not in out.stderr


def test_adapter_matches_dummy_vec_env():
    n = 4
    ours = make_sb3_vec_env(n, payload_mass=1.0)
    ref = DummyVecEnv([lambda: gym.wrappers.TimeLimit(twsbr_gym.TWSBREnv(payload_mass=1.0), 1000) for _ in range(n)])
    ours.seed(3)
    ref.seed(3)
    o1, o2 = ours.reset(), ref.reset()
    np.testing.assert_allclose(o1, o2, rtol=1e-6)
    rng = np.random.default_rng(0)
    dones_seen = 0
    for k in range(1500):
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32) * (0.2 if k % 300 < 200 else 1.0)
        ours.step_async(a)
        ref.step_async(a)
        r1, r2 = ours.step_wait(), ref.step_wait()
        np.testing.assert_allclose(r1[0], r2[0], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(r1[1], r2[1], rtol=1e-6)
        np.testing.assert_array_equal(r1[2], r2[2])
        for i in range(n):
            assert r1[3][i]["TimeLimit.truncated"] == r2[3][i]["TimeLimit.truncated"]
            if r1[2][i]:
                dones_seen += 1
                np.testing.assert_allclose(
                    r1[3][i]["terminal_observation"], r2[3][i]["terminal_observation"], rtol=1e-5, atol=1e-6
                )
    assert dones_seen >= n
    assert ours.env_is_wrapped(gym.Wrapper) == [False] * n
    assert ours.get_attr("max_voltage") == [24.0] * n
    ours.set_options({"state": [0, 0, 0.1, 0]})
    assert np.allclose(ours.reset()[:, 2], 0.1)
    assert SB3VecEnv(twsbr_gym.TWSBRVectorEnv(2)).venv.autoreset_mode.name == "SAME_STEP"  # switched, as SB3 needs


def test_short_training_is_reproducible_and_reloads_identically(tmp_path):
    from twsbr_gym.controllers.ppo import PPOPolicy
    from twsbr_gym.tuners.rl.training import TrainingSettings, train_agent
    from twsbr_gym.tuners.suite.nominal import evaluate_policy_batched

    s = TrainingSettings(timesteps=2048 * 2, n_envs=2, seed=1, eval_every=2048, eval_episodes=8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = train_agent(s, tmp_path, log=lambda m: None, progress_bar=False)
    (tmp_path / "b").mkdir()
    b = train_agent(s, tmp_path / "b", log=lambda m: None, progress_bar=False)
    strip = [{k: v for k, v in c.items() if k != "seconds"} for c in a["curve"]]
    assert strip == [{k: v for k, v in c.items() if k != "seconds"} for c in b["curve"]]
    import matplotlib.image

    assert matplotlib.image.imread(tmp_path / "learning.png").shape[:2] == (660, 770)  # 7 x 6 in at 110 dpi
    here = evaluate_policy_batched(PPOPolicy.load(tmp_path / "model.zip"), 8)
    assert {k: a["best"][k] for k in here} == here  # the saved model is the best evaluated one
    assert a["best"] in a["curve"] and a["final"] == a["curve"][-1]  # the saved and the last model are on the curve
    code = (
        "import json; from twsbr_gym.controllers.ppo import PPOPolicy; "
        "from twsbr_gym.tuners.suite.nominal import evaluate_policy_batched; "
        f"print(json.dumps(evaluate_policy_batched(PPOPolicy.load({str(tmp_path / 'model.zip')!r}), 8)))"
    )
    there = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    assert here == there


@pytest.mark.parametrize(
    "task",
    [{}, pytest.param({"scenario": "monte-carlo", "reference": "random", "voltage_limit": [12, 24]}, marks=pytest.mark.slow)],
)
def test_training_resumes_from_its_checkpoint_bit_identically(tmp_path, task):
    """The checkpoint taken at the start of the last rollout, resumed in another folder, ends in
    exactly the run that never stopped (same evaluations, same final policy), on the nominal task
    and on the training distribution."""
    import shutil

    from twsbr_gym.tuners.rl.training import CHECKPOINT, TrainingSettings, load_checkpoint, train_agent

    s = TrainingSettings(timesteps=2048 * 3, n_envs=1, seed=2, eval_every=2048, eval_episodes=6, **task)
    a = train_agent(s, tmp_path, log=lambda m: None, progress_bar=False)
    assert load_checkpoint(tmp_path)["algorithm"]["num_timesteps"] == 2048 * 2
    (tmp_path / "b").mkdir()
    shutil.copy(tmp_path / CHECKPOINT, tmp_path / "b" / CHECKPOINT)
    b = train_agent(s, tmp_path / "b", log=lambda m: None, progress_bar=False, resume=True)
    strip = [{k: v for k, v in c.items() if k != "seconds"} for c in a["curve"]]
    assert strip == [{k: v for k, v in c.items() if k != "seconds"} for c in b["curve"]]
    assert {k: v for k, v in a["final"].items() if k != "seconds"} == {k: v for k, v in b["final"].items() if k != "seconds"}
    other = TrainingSettings(timesteps=2048 * 4, n_envs=1, seed=2, eval_every=2048, eval_episodes=6, **task)
    with pytest.raises(ValueError, match="settings"):
        train_agent(other, tmp_path / "b", log=lambda m: None, progress_bar=False, resume=True)


def test_ppo_policy_in_simulate_and_bad_model(tmp_path):
    from stable_baselines3 import PPO

    env = make_vec_env(lambda: twsbr_gym.TWSBREnv(), n_envs=1)
    PPO("MlpPolicy", env, seed=0, n_steps=64, batch_size=32).save(tmp_path / "m.zip")
    from twsbr_gym.cli.main import main

    assert main(["simulate", "--controller", "ppo", "--params", str(tmp_path / "m.zip"), "--out", str(tmp_path / "s")]) == 0
    (tmp_path / "bad.zip").write_bytes(b"not a zip")
    assert main(["simulate", "--controller", "ppo", "--params", str(tmp_path / "bad.zip"), "--out", str(tmp_path / "t")]) == 2


def test_the_budget_is_whole_rollouts_and_the_learning_curve_has_a_point_per_update(tmp_path):
    from twsbr_gym.tuners.rl.training import TrainingSettings, train_agent

    s = TrainingSettings(timesteps=20_000, n_envs=8)
    assert s.steps == 32_768 and s.eval_every == 3_272  # 2 rollouts of 8 x 2048; a tenth of them, in whole vector steps
    small = TrainingSettings(timesteps=4_000, n_envs=2, seed=3, eval_episodes=4)
    result = train_agent(small, tmp_path, log=lambda m: None, progress_bar=False)
    # one evaluation per update: the policy only changes between rollouts (2 here)
    assert small.steps == 4_096 and [c["timesteps"] for c in result["curve"]] == [4_096]
    assert all(c["fall_rate"] is not None for c in result["curve"])
    (tmp_path / "ten").mkdir()
    three = train_agent(
        TrainingSettings(timesteps=3 * 2048, n_envs=1, seed=3, eval_episodes=2, eval_every=1000),
        tmp_path / "ten",
        log=lambda m: None,
        progress_bar=False,
    )
    assert [c["timesteps"] for c in three["curve"]] == [2048, 4096, 6144]  # one after each update


def test_training_on_the_distribution_uses_its_own_seeds_and_a_held_out_set(tmp_path, monkeypatch):
    """The sub-envs of a randomised run are seeded from PPO_ENV_SEED (apart from the judged draws),
    and the evaluation that picks the model is the held-out set of the same distribution, scored
    by the mean episode cost: ISE upright, 10 for a fall."""
    from stable_baselines3 import PPO

    from twsbr_gym.controllers.ppo import PPOPolicy
    from twsbr_gym.tuners.rl.training import TrainingSettings, robust_score, train_agent
    from twsbr_gym.tuners.suite.nominal import evaluate_policy_batched
    from twsbr_gym.tuners.suite.seeds import HELD_OUT_SEED, PPO_ENV_SEED
    from twsbr_gym.uncertainty import Actuator

    s = TrainingSettings(
        timesteps=2048, n_envs=2, seed=5, eval_episodes=12, scenario="monte-carlo", reference="random", voltage_limit=[12, 24]
    )
    assert s.randomised and not TrainingSettings().randomised
    from twsbr_gym.controllers.sb3_adapter import SB3VecEnv

    seen = []
    original = SB3VecEnv.seed
    monkeypatch.setattr(SB3VecEnv, "seed", lambda self, seed=None: (seen.append(seed), original(self, seed))[1])
    assert PPO_ENV_SEED > 1_000_003 * (2**40) and HELD_OUT_SEED - PPO_ENV_SEED > 2**32 * 2**20
    result = train_agent(s, tmp_path, log=lambda m: None, progress_bar=False)
    model = PPO.load(tmp_path / "model.zip")
    held_out = evaluate_policy_batched(
        PPOPolicy(model),
        12,
        seed=HELD_OUT_SEED,
        scenario="monte-carlo",
        reference="random",
        uncertainties=[Actuator(voltage_limit={"uniform": [12, 24]})],
    )
    assert {k: v for k, v in result["best"].items() if k in held_out} == held_out
    f = held_out["fall_rate"]
    assert result["best"]["score"] == pytest.approx((1 - f) * (held_out["ise_upright_mean"] or 0) + 10 * f)
    assert robust_score({"ise_upright_mean": None, "fall_rate": 1.0}) == 10.0
    assert robust_score({"ise_upright_mean": 0.5, "fall_rate": 0.25}) == 0.75 * 0.5 + 2.5
    # the SAC seed that kept its untrained weights: upright in 43 % at ISE 5.491 now beats falling always
    kept = robust_score({"ise_upright_mean": 5.491, "fall_rate": 0.57})
    assert kept == pytest.approx(0.43 * 5.491 + 5.7) and kept < robust_score({"ise_upright_mean": None, "fall_rate": 1.0})
    assert seen == [5, PPO_ENV_SEED + 5 * 2**20]  # SB3 seeds it with the PPO seed; the run moves it


def test_the_mirror_policy_acts_on_the_mirror_image_when_the_reference_is_behind():
    """Observations with x_ref >= 0 get the plain MLP policy; with x_ref < 0 the mirror image
    of it: action -mu(-o), value v(-o), and the log-probability of the mirrored action."""
    import torch as th
    from stable_baselines3 import PPO

    from twsbr_gym.controllers.mirror_policy import REFERENCE_INDEX, MirrorPolicy

    env = make_sb3_vec_env(2)
    plain = PPO("MlpPolicy", env, seed=0, device="cpu")
    mirror = PPO(MirrorPolicy, env, seed=1, device="cpu")
    mirror.policy.load_state_dict(plain.policy.state_dict())
    o = np.random.default_rng(0).normal(size=(64, 7)).astype(np.float32)
    o[:, REFERENCE_INDEX] = np.abs(o[:, REFERENCE_INDEX]) + 0.1
    o[0, REFERENCE_INDEX] = 0.0  # zero counts as ahead
    ahead = plain.predict(o, deterministic=True)[0]
    assert np.array_equal(mirror.predict(o, deterministic=True)[0], ahead)
    behind = -o[1:]
    assert np.array_equal(mirror.predict(behind, deterministic=True)[0], -plain.predict(o[1:], deterministic=True)[0])
    with th.no_grad():
        obs, act = th.as_tensor(o[1:]), th.as_tensor(ahead[1:])
        v_plain, lp_plain, _ = plain.policy.evaluate_actions(obs, act)
        v_mirror, lp_mirror, _ = mirror.policy.evaluate_actions(-obs, -act)
    assert th.allclose(v_plain, v_mirror) and th.allclose(lp_plain, lp_mirror)


def test_timesteps_zero_converts_a_trained_agent_to_the_mirror_policy(tmp_path):
    from stable_baselines3 import PPO

    from twsbr_gym.cli.main import main
    from twsbr_gym.controllers.mirror_policy import MirrorPolicy

    assert main(["train-ppo", "--timesteps", "0", "--out", str(tmp_path / "no")]) == 2  # 0 only with --init-model
    assert not (tmp_path / "no").exists()
    source = "docs/results/ppo-model.zip"
    assert (
        main(
            [
                "train-ppo",
                "--init-model",
                source,
                "--mirror",
                "--timesteps",
                "0",
                "--eval-episodes",
                "2",
                "--out",
                str(tmp_path / "m"),
            ]
        )
        == 0
    )
    converted, original = PPO.load(tmp_path / "m" / "model.zip"), PPO.load(source)
    assert isinstance(converted.policy, MirrorPolicy)
    o = np.random.default_rng(1).normal(size=(32, 7)).astype(np.float32)
    o[:, 4] = np.abs(o[:, 4]) + 0.1
    assert np.array_equal(converted.predict(o, deterministic=True)[0], original.predict(o, deterministic=True)[0])
    assert np.array_equal(converted.predict(-o, deterministic=True)[0], -original.predict(o, deterministic=True)[0])
    result = json.loads((tmp_path / "m" / "result.json").read_text())
    assert result["settings"]["mirror"] is True and result["best"]["timesteps"] == 0


def test_the_committed_robust_agent_tracks_both_steps_within_the_lqr_bounds():
    """Issue acceptance: from rest, +1 m at most the LQR's ISE 1.3427 and -1 m within 1.25x of it
    (pinned figures of docs/results/ppo-robust-model.zip)."""
    from twsbr_gym import metrics
    from twsbr_gym.controllers.ppo import PPOPolicy
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.rollout import make_rollout_env, rollout

    def ise(policy, amplitude):
        env = make_rollout_env(1, initial_tilt=0.0, reference={"name": "step", "amplitude": amplitude, "t0": 1.0})
        return float(metrics.summarize(rollout(policy, env, seed=2024))["ise"][0])

    agent = PPOPolicy.load("docs/results/ppo-robust-model.zip")
    lqr = ControllerSpec("lqr").build()
    assert ise(lqr, 1.0) == pytest.approx(1.3427, abs=1e-4) == ise(lqr, -1.0)
    plus, minus = ise(agent, 1.0), ise(agent, -1.0)
    assert plus == pytest.approx(1.1731, abs=1e-3) and plus <= 1.3427
    assert minus == pytest.approx(1.5460, abs=1e-3) and minus <= 1.25 * 1.3427


def test_the_sb3_internals_a_resume_relies_on_are_there():
    """SB3's algorithm keeps what a bit-identical resume needs on the object (some private); the
    adapter reads them by name. This fails first if an SB3 release renames or drops one."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from twsbr_gym.controllers.sb3_adapter import ALGORITHM_STATE, algorithm_state, make_sb3_vec_env, restore_algorithm_state

    model = PPO("MlpPolicy", make_sb3_vec_env(1), n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    state = algorithm_state(model)
    assert list(state) == list(ALGORITHM_STATE) and state["num_timesteps"] == 64 and state["_n_updates"] == 1
    assert state["_last_obs"].shape == (1, 7)
    fresh = PPO("MlpPolicy", make_sb3_vec_env(1), n_steps=64, seed=1, device="cpu")
    restore_algorithm_state(fresh, state)
    assert fresh.num_timesteps == 64 and np.array_equal(fresh._last_obs, state["_last_obs"])
    del model._last_obs
    with pytest.raises(RuntimeError, match=r"has no \['_last_obs'\] on PPO"):
        algorithm_state(model)
    with pytest.raises(ValueError, match="an algorithm state holds"):
        restore_algorithm_state(fresh, {"num_timesteps": 1})


def test_one_line_turns_gym_make_vec_into_an_sb3_vec_env_whatever_its_autoreset_mode():
    """``SB3VecEnv(gym.make_vec("TWSBR-v0", num_envs=n))``: the default next-step env becomes SB3's
    same-step one, and runs the episodes of ``make_sb3_vec_env``; anything else is refused."""
    from stable_baselines3 import PPO

    from twsbr_gym.controllers.sb3_adapter import SB3VecEnv, make_sb3_vec_env

    adapted = SB3VecEnv(gym.make_vec("TWSBR-v0", num_envs=3))
    assert adapted.venv.autoreset_mode.name == "SAME_STEP"
    built = make_sb3_vec_env(3)
    for env in (adapted, built):
        env.seed(7)
    first = [adapted.reset(), built.reset()]
    assert np.array_equal(*first)
    rng = np.random.default_rng(0)
    for _ in range(150):
        a = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        adapted.step_async(a)
        built.step_async(a)
        (o1, r1, d1, _), (o2, r2, d2, _) = adapted.step_wait(), built.step_wait()
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
    PPO(
        "MlpPolicy", SB3VecEnv(gym.make_vec("TWSBR-v0", num_envs=2)), n_steps=32, batch_size=32, n_epochs=1, device="cpu", seed=0
    ).learn(64)
    with pytest.raises(ValueError, match="SB3VecEnv takes a TWSBR vector env"):
        SB3VecEnv(gym.make_vec("CartPole-v1", num_envs=2))


def test_cuda_on_a_machine_without_it_is_refused_not_recorded(tmp_path, capsys):
    """torch without a CUDA device would train on the CPU while the run records "cuda"."""
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    from twsbr_gym.cli.main import main

    rc = main(["train-ppo", "--timesteps", "64", "--device", "cuda", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("twsbr: error: --device: cuda is not available here") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_train_ppo_runs_whole_rollouts_and_evaluates_only_after_updates(tmp_path, capsys):
    """3,000 steps on one env are two rollouts of 2,048: the run says so and runs 4,096 (the
    progress bar's total); with an evaluation asked every 1,000 steps, the policy is judged once
    per update (2,048 and 4,096), never the untrained one a rollout has not changed."""
    from twsbr_gym.cli.main import main
    from twsbr_gym.tuners.rl.training import TrainingSettings

    assert TrainingSettings(timesteps=4096, n_envs=2).steps == 4096 and TrainingSettings(timesteps=4097, n_envs=2).steps == 8192
    assert (
        main(
            [
                "train-ppo",
                "--timesteps",
                "3000",
                "--n-envs",
                "1",
                "--eval-every",
                "1000",
                "--eval-episodes",
                "2",
                "--out",
                str(tmp_path / "p"),
                "--json",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert "--timesteps 3,000: runs 4,096 env-steps" in captured.err.replace("\n", " ")
    assert [c["timesteps"] for c in result["curve"]] == [2048, 4096]
    assert result["final"]["timesteps"] == 4096


SHIFTED = np.array(
    [[5.0, 0.2, 0.1, 0.3, 6.0, 0.4, 0.5], [0.0, 0.2, 0.1, 0.3, 1.0, 0.4, 0.5], [-3.0, 0.2, 0.1, 0.3, -2.0, 0.4, 0.5]]
)
"""One state 1 m behind its reference, at three places along the track."""


def test_the_relative_observation_is_the_error_and_the_reference_s_motion():
    from twsbr_gym.observations import relative_observation

    by_hand = [-1.0, 0.2 - 0.4, 0.1, 0.3, 0.4, 0.5]  # x - x_ref, x_dot - x_ref_dot, theta, theta_dot, x_ref_dot, x_ref_ddot
    np.testing.assert_allclose(relative_observation(SHIFTED), [by_hand] * 3, atol=1e-15)
    with pytest.raises(ValueError, match="7 components"):
        relative_observation(np.zeros(6))


def test_the_relative_wrapper_passes_the_env_checker_and_sees_a_far_step_as_a_near_one():
    from gymnasium.utils.env_checker import check_env

    from twsbr_gym.wrappers import RelativeObservation

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_env's note that a wrapped env is not the raw one
        check_env(RelativeObservation(gym.make("TWSBR-v0")), skip_render_check=True)
    far = RelativeObservation(gym.make("TWSBR-v0"))
    obs, _ = far.reset(seed=0, options={"state": [5.0, 0.0, 0.1, 0.0]})  # 5 m along, the reference still at 0
    assert obs.shape == (6,) and obs.tolist() == [5.0, 0.0, 0.1, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="7 observations"):
        RelativeObservation(gym.make("CartPole-v1"))


def test_an_agent_on_the_relative_observation_acts_alike_wherever_the_step_is_and_stays_so_saved(tmp_path):
    from stable_baselines3 import PPO

    from twsbr_gym.controllers.ppo import PPOPolicy
    from twsbr_gym.controllers.relative import RelativeFeatures, is_relative

    env = make_sb3_vec_env(1)
    relative = PPO("MlpPolicy", env, seed=0, policy_kwargs={"features_extractor_class": RelativeFeatures})
    absolute = PPO("MlpPolicy", env, seed=0)

    def spread(model):  # the largest difference between the three places' actions (float32 products: ~1e-9)
        acts = model.predict(SHIFTED, deterministic=True)[0][:, 0]
        return float(acts.max() - acts.min())

    assert spread(relative) < 1e-6 and spread(absolute) > 1e-4  # the plain network is not invariant
    relative.save(tmp_path / "model.zip")
    loaded = PPOPolicy.load(tmp_path / "model.zip")
    assert is_relative(loaded.model) and not is_relative(absolute)
    np.testing.assert_allclose(loaded.act(SHIFTED), np.repeat(loaded.act(SHIFTED[:1]), 3, axis=0), atol=1e-6)


def test_fine_tuning_across_observations_is_refused_naming_the_model(tmp_path, capsys):
    from twsbr_gym.cli.main import main

    assert (
        main(
            [
                "train-ppo",
                "--init-model",
                "docs/results/ppo-model.zip",
                "--observation",
                "relative",
                "--timesteps",
                "2048",
                "--n-envs",
                "1",
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert err == (
        "twsbr: error: --init-model: docs/results/ppo-model.zip reads the absolute observation; this run "
        "trains on the relative one"
    )
    assert not (tmp_path / "r").exists()
