"""The paper's reinforcement-learning environment (section 4.3) over fitmat's BaseProblem.

An agent sets the three base parameters of a material, (base_roughness, base_value,
base_is_glossy), each in [0, 1], the last rounded to a boolean. After each action the
scan is simulated again; the observation is the reference and the simulated intensity
grids, the reward 1 / mean RMSE (1/W) over the step limit, exactly as `fitmat fit`'s grid
search scores a base (fitmat.BaseProblem). An episode is 10 actions; each new episode
takes the next reference material (drawn at random) and a random base to start from.

The options change one thing at a time from the paper's setting, for the study in
docs/rl.md; their defaults are the paper's.
"""
import gymnasium
import numpy as np
from gymnasium import spaces

from . import BaseProblem

#: Action index of each base parameter, in the paper's order.
ROUGHNESS, VALUE, GLOSSY = 0, 1, 2


class BaseChoiceEnv(gymnasium.Env):
    """problems: BaseProblem objects, one per reference scan (all of one grid size).

    observe_simulated: include the simulated grids in the observation (the paper: yes).
    observation_scale: "watts", the grids as they are (the paper), or "relative", both
      divided by the reference's mean power, so that a bright and a dark sample look alike.
    reward_scale: "paper", 1 / mean RMSE in 1/W; "relative", that times the reference's mean
      power, i.e. 1 / the RMSE relative to the sample's own brightness (unitless, of order
      1 to 100 whatever the sample); or "negative_relative", minus that relative RMSE
      (bounded above by 0, about -1 for a base that returns nothing). All three rank bases
      alike: each is an increasing function of 1 / mean RMSE.
    family: "action", the third action rounded (the paper), or "diffuse" / "glossy", one
      family for every action (the third action is ignored).
    episode_length: actions per episode (the paper: 10).
    """

    metadata = {"render_modes": []}

    def __init__(self, problems, observe_simulated=True, observation_scale="watts", reward_scale="paper", family="action",
                 episode_length=10):
        super().__init__()
        if not problems:
            raise ValueError("BaseChoiceEnv needs at least one BaseProblem")
        shapes = {p.shape for p in problems}
        if len(shapes) != 1:
            raise ValueError(f"every problem must have the same grid shape, got {sorted(shapes)}")
        if observation_scale not in ("watts", "relative"):
            raise ValueError("observation_scale must be watts or relative")
        if reward_scale not in ("paper", "relative", "negative_relative"):
            raise ValueError("reward_scale must be paper, relative or negative_relative")
        if family not in ("action", "diffuse", "glossy"):
            raise ValueError("family must be action, diffuse or glossy")
        if episode_length < 1:
            raise ValueError("episode_length must be at least 1")
        self.problems = list(problems)
        self.observe_simulated = observe_simulated
        self.observation_scale = observation_scale
        self.reward_scale = reward_scale
        self.family = family
        self.episode_length = episode_length
        self.grid_shape = shapes.pop()
        size = int(np.prod(self.grid_shape)) * (2 if observe_simulated else 1)
        self.action_space = spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Box(0.0, np.inf, shape=(size,), dtype=np.float32)
        # The reference's mean power over the step limit where it has a value: the scale of
        # the "relative" options (W).
        self._mean_power = []
        for p in self.problems:
            used = p.reference[: p.step_limit]
            self._mean_power.append(float(np.nanmean(used)))
        self.index = None
        self._steps = 0
        self._reference_obs = None

    def base_of(self, action):
        """(glossy, value, roughness) of an action, as the environment applies it."""
        a = np.clip(np.asarray(action, dtype=float), 0.0, 1.0)
        if self.family == "action":
            glossy = bool(round(a[GLOSSY]))
        else:
            glossy = self.family == "glossy"
        return glossy, float(a[VALUE]), float(a[ROUGHNESS])

    def _scaled(self, grids):
        # Missing values count as zero power, as the paper's missing returns do.
        g = np.nan_to_num(np.asarray(grids, dtype=np.float64), nan=0.0)
        if self.observation_scale == "relative":
            g = g / self._mean_power[self.index]
        return g.astype(np.float32).ravel()

    def _simulate(self, action):
        glossy, value, roughness = self.base_of(action)
        reward, power = self.problems[self.index].evaluate(glossy, value, roughness, power=True)
        reward = float(reward)
        obs = self._reference_obs
        if self.observe_simulated:
            obs = np.concatenate([obs, self._scaled(power)])
        if self.reward_scale == "relative":
            scaled = reward * self._mean_power[self.index]
        elif self.reward_scale == "negative_relative":
            if not reward > 0:
                raise RuntimeError("a base's reward is not positive: the reference has no value before its step limit")
            scaled = -1.0 / (reward * self._mean_power[self.index])
        else:
            scaled = reward
        info = {"reward_w": reward, "material": self.index, "glossy": glossy, "value": value, "roughness": roughness}
        return obs, scaled, info

    def reset(self, *, seed=None, options=None):
        """options: {"material": index} picks the reference; {"action": a} the start."""
        super().reset(seed=seed)
        options = options or {}
        self.index = int(options["material"]) if "material" in options else int(self.np_random.integers(len(self.problems)))
        if not 0 <= self.index < len(self.problems):
            raise ValueError(f"material must be 0..{len(self.problems) - 1}")
        self._reference_obs = self._scaled(self.problems[self.index].reference)
        start = np.asarray(options["action"], dtype=float) if "action" in options else self.np_random.uniform(0, 1, 3)
        self._steps = 0
        obs, reward, info = self._simulate(start)
        info["start_reward"] = reward
        return obs, info

    def step(self, action):
        if self.index is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, info = self._simulate(action)
        self._steps += 1
        return obs, reward, False, self._steps >= self.episode_length, info

    def reward_map(self, index, values=64, roughnesses=64):
        """The grid search's rewards (1/W) of reference `index`: [family (diffuse, glossy)]
        [value][roughness] over fitmat fit's grid (values 1/64..1, roughness 0..1), and the
        two axes."""
        v = np.linspace(1.0 / 64, 1.0, values)
        r = np.linspace(0.0, 1.0, roughnesses)
        vv, rr = np.meshgrid(v, r, indexing="ij")
        maps = np.stack([self.problems[index].evaluate(g, vv, rr) for g in (0, 1)])
        return maps, v, r
