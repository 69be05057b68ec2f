"""The paper's TD3 agent (section 4.3, Table 1) on Stable-Baselines3, with TF-Agents' semantics.

The paper used TF-Agents' Td3Agent. Stable-Baselines3's TD3 differs from it in five
defaults that matter here, and PaperTD3 sets each to TF-Agents' (tf_agents/agents/td3/
td3_agent.py):

- the critic's loss: TF-Agents' default td_errors_loss_fn is an element-wise Huber loss
  (delta 1), summed over the two critics and averaged over the batch; SB3 uses the squared
  error. `loss="huber"` (the paper's) or `"mse"`;
- one learning rate for actor and critic in SB3; Table 1 gives two (actor 0.001, critic
  0.0001);
- actor and target updates every step (TF-Agents' actor_update_period and
  target_update_period default to 1), not every second step (SB3's policy_delay 2);
- noise in the action's own units: TF-Agents adds exploration and target-policy noise to
  actions in [0, 1]; SB3 adds it to actions rescaled to [-1, 1], so its standard
  deviations and the target noise's clip are doubled here to match;
- Table 1's "epsilon 0.3 without decay": TD3 has no epsilon of its own; read as
  epsilon-greedy exploration, a uniform random action instead of the policy's with
  probability 0.3 on every collect step.
"""
import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import polyak_update

#: Table 1 of the paper. Networks: actor layers, critic layers (SB3's critic is one MLP on
#: the observation and action joined, TF-Agents' critic network's "joint" layers).
TABLE1 = {
    "td3_1": {"actor": [250, 250, 250], "critic": [250]},
    "td3_2": {"actor": [64, 64], "critic": [64, 64]},
}
PAPER = {
    "actor_lr": 1e-3, "critic_lr": 1e-4, "gamma": 0.9, "epsilon": 0.3, "tau": 0.01, "exploration_noise": 0.2,
    "target_policy_noise": 0.2, "target_noise_clip": 0.5, "learning_starts": 200, "buffer_size": 1000, "batch_size": 512,
    "loss": "huber",
}


class PaperTD3(TD3):
    """TD3 with the paper's settings in TF-Agents' semantics (see the module's text)."""

    def __init__(self, env, network="td3_2", seed=0, **overrides):
        settings = dict(PAPER)
        unknown = set(overrides) - set(settings)
        if unknown:
            raise ValueError(f"unknown settings {sorted(unknown)}")
        settings.update(overrides)
        self.settings = settings
        self.network = network
        self.epsilon = settings["epsilon"]
        if settings["loss"] not in ("huber", "mse"):
            raise ValueError("loss must be huber or mse")
        dims = env.action_space.shape[0]
        # [0, 1] units to SB3's [-1, 1]: twice the standard deviation and the clip.
        noise = NormalActionNoise(np.zeros(dims), np.full(dims, 2 * settings["exploration_noise"]))
        super().__init__(
            "MlpPolicy", env, learning_rate=settings["actor_lr"], buffer_size=settings["buffer_size"],
            learning_starts=settings["learning_starts"], batch_size=settings["batch_size"], tau=settings["tau"],
            gamma=settings["gamma"], train_freq=1, gradient_steps=1, action_noise=noise, policy_delay=1,
            target_policy_noise=2 * settings["target_policy_noise"], target_noise_clip=2 * settings["target_noise_clip"],
            policy_kwargs={"net_arch": {"pi": TABLE1[network]["actor"], "qf": TABLE1[network]["critic"]}},
            seed=seed, device="cpu", verbose=0)
        for group in self.critic.optimizer.param_groups:
            group["lr"] = settings["critic_lr"]
        self.collect_saturation = []   # per collect step: share of the policy's outputs within 1 % of a bound
        # Per update: the share of TD errors past the Huber loss's delta of 1, where its
        # gradient is the error's sign alone, and the mean |TD target|.
        self.td_beyond_delta, self.td_target_scale = [], []

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if self.num_timesteps >= learning_starts:
            policy_action, _ = self.predict(self._last_obs, deterministic=True)
            scaled = self.policy.scale_action(policy_action)
            self.collect_saturation.append(float(np.mean(np.abs(scaled) > 0.98)))
            if self.np_random.uniform() < self.epsilon:
                action = np.array([self.action_space.sample() for _ in range(n_envs)])
                buffer_action = self.policy.scale_action(action)
        return action, buffer_action

    @property
    def np_random(self):
        if not hasattr(self, "_np_random"):
            self._np_random = np.random.default_rng(self.seed)
        return self._np_random

    def train(self, gradient_steps, batch_size=100):
        # The update of TD3 (Fujimoto et al. 2018) as TF-Agents' Td3Agent._train makes it:
        # twin critics on the clipped-noise target, the actor on the first critic, targets
        # by Polyak averaging, every step; the learning rates stay as set.
        self.policy.set_training_mode(True)
        loss_fn = F.smooth_l1_loss if self.settings["loss"] == "huber" else F.mse_loss
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            with th.no_grad():
                noise = th.randn_like(data.actions) * self.target_policy_noise
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(data.next_observations) + noise).clamp(-1, 1)
                next_q = th.min(th.cat(self.critic_target(data.next_observations, next_actions), dim=1), dim=1, keepdim=True)[0]
                target = data.rewards + (1 - data.dones) * self.gamma * next_q
            current = self.critic(data.observations, data.actions)
            critic_loss = sum(loss_fn(q, target) for q in current)
            with th.no_grad():
                self.td_beyond_delta.append(float(((target - current[0]).abs() > 1).float().mean()))
                self.td_target_scale.append(float(target.abs().mean()))
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            actor_loss = -self.critic.q1_forward(data.observations, self.actor(data.observations)).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
