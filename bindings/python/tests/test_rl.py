"""The paper's RL environment (fitmat.rl) against `fitmat fit`, and its Gymnasium contract.
The training smoke test runs only where the study's packages are installed."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fitmat

gymnasium = pytest.importorskip("gymnasium")
from fitmat.rl import BaseChoiceEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
CLI = os.environ.get("FITMAT_CLI") or str(ROOT / "build" / "tools" / "fitmat")
SCAN = ROOT / "tests" / "data" / "white_paint"


@pytest.fixture(scope="module")
def problem():
    return fitmat.BaseProblem(fitmat.Dataset(SCAN), grid=2, encoding="u8")


@pytest.fixture(scope="module")
def fit_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit") / "m"
    subprocess.run([CLI, "fit", SCAN, "--out", out, "--grid", "2", "--encoding", "u8", "--base", "single", "--no-correct",
                    "--folds", "0"], check=True, capture_output=True, text=True)
    return json.loads((out / "fit.json").read_text())


def test_reward_is_the_fits(problem, fit_report):
    runs = fit_report["optimizers"]
    grid = next(r for r in runs if r["algorithm"] == "grid")
    # The reward map batches the rays as the fit's grid search does (one batch of 64
    # roughnesses per family), so its best is the search's to the last bit.
    maps, values, roughnesses = BaseChoiceEnv([problem]).reward_map(0)
    assert maps.max() == grid["reward"]
    f, i, j = np.unravel_index(maps.argmax(), maps.shape)
    assert (["diffuse", "simple_glossy"][f], values[i], roughnesses[j]) == (grid["family"], grid["value"], grid["roughness"])
    # Nelder-Mead's points were simulated one at a time, as the environment simulates an
    # action: the same reward exactly.
    for r in runs:
        if r["algorithm"] == "neldermead":
            got = float(problem.evaluate(r["family"] != "diffuse", r["value"], r["roughness"]))
            assert got == r["reward"], r
    # A single base at the grid search's point is a batch of one: the engine's float32
    # sums then run in another order, within 1e-5 of the batch's reward.
    one = float(problem.evaluate(0, grid["value"], grid["roughness"]))
    assert one == pytest.approx(grid["reward"], rel=1e-5)


def test_bases_outside_the_unit_square_are_refused(problem):
    with pytest.raises(fitmat.BadInputError, match=r"\[0, 1\]"):
        problem.evaluate(0, 1.5, 0.2)
    with pytest.raises(fitmat.BadInputError):
        problem.evaluate(1, 0.5, -0.1)


def test_spaces_and_episode_length(problem):
    env = BaseChoiceEnv([problem])
    steps, n, _ = problem.shape
    assert env.observation_space.shape == (2 * steps * n * n,)
    assert env.action_space.shape == (3,)
    assert (env.action_space.low == 0).all() and (env.action_space.high == 1).all()
    obs, info = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert np.isfinite(obs).all()
    for k in range(10):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (k == 9)
    assert BaseChoiceEnv([problem], observe_simulated=False).observation_space.shape == (steps * n * n,)


def test_observation_holds_the_reference_and_the_action_simulated(problem):
    env = BaseChoiceEnv([problem])
    obs, _ = env.reset(seed=1)
    half = obs.size // 2
    np.testing.assert_array_equal(obs[:half], np.nan_to_num(problem.reference, nan=0.0).astype(np.float32).ravel())
    action = np.array([0.3, 0.8, 0.0])   # roughness, value, diffuse
    obs, reward, *_ , info = env.step(action)
    want_reward, power = problem.evaluate(0, 0.8, 0.3, power=True)
    assert reward == float(want_reward) and info["reward_w"] == reward
    np.testing.assert_array_equal(obs[half:], np.nan_to_num(power, nan=0.0).astype(np.float32).ravel())
    assert env.base_of([0.3, 0.8, 0.6]) == (True, 0.8, 0.3)   # the paper's rounded boolean


def test_seeding_repeats_and_differs(problem):
    other = fitmat.BaseProblem(fitmat.Dataset(SCAN), grid=2, encoding="float")
    runs = []
    for seed in (5, 5, 6):
        env = BaseChoiceEnv([problem, other])
        obs, info = env.reset(seed=seed)
        runs.append((obs, info["material"], info["value"], info["roughness"]))
    assert runs[0][1:] == runs[1][1:] and np.array_equal(runs[0][0], runs[1][0])
    assert runs[0][2:] != runs[2][2:]


def test_reward_scales_rank_alike(problem):
    actions = np.random.default_rng(3).uniform(0, 1, (20, 3))
    rewards = {}
    for scale in ("paper", "relative", "negative_relative"):
        env = BaseChoiceEnv([problem], reward_scale=scale)
        env.reset(seed=1)
        rewards[scale] = [env.step(a)[1] for a in actions]
    order = np.argsort(rewards["paper"])
    assert (np.argsort(rewards["relative"]) == order).all()
    assert (np.argsort(rewards["negative_relative"]) == order).all()
    assert max(rewards["negative_relative"]) < 0


def test_bad_options_are_refused(problem):
    with pytest.raises(ValueError, match="reward_scale"):
        BaseChoiceEnv([problem], reward_scale="watts")
    with pytest.raises(ValueError, match="at least one"):
        BaseChoiceEnv([])
    env = BaseChoiceEnv([problem])
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0.5, 0.5, 0.5])


def test_gymnasium_checker_passes(problem):
    from gymnasium.utils.env_checker import check_env
    check_env(BaseChoiceEnv([problem]), skip_render_check=True)


def test_training_smoke(problem):
    pytest.importorskip("stable_baselines3")
    sys.path.insert(0, str(ROOT / "studies" / "rl"))
    from agent import PaperTD3
    env = BaseChoiceEnv([problem])
    env.reset(seed=1)
    model = PaperTD3(env, network="td3_2", seed=1, learning_starts=50, batch_size=32)
    model.learn(total_timesteps=120)
    obs, _ = env.reset(seed=2)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (3,) and ((action >= 0) & (action <= 1)).all()
    # The critic's learning rate is Table 1's, not the actor's.
    assert model.critic.optimizer.param_groups[0]["lr"] == 1e-4
    assert model.actor.optimizer.param_groups[0]["lr"] == 1e-3
