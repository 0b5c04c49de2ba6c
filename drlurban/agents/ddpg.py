"""DDPG from pixels (Lillicrap et al., 2016): the paper's front-view baseline.

Paper (Chen, Yuan, Tomizuka 2019), Sec. IV-B (DDPG) and VI-A (the baseline): DDPG "trained directly on the front
view images, with the same input sizes, network architectures, exploration strategies and
hyper-parameters as in" Lillicrap et al. Their pixel settings, which we follow:

* Input: 64x64 RGB images (here one front-view frame, HWC uint8, scaled to [0, 1]).
* Actor mu_phi and critic Q_theta each: 3 convolutional layers of 32 filters (no pooling),
  then 2 dense layers of 200 units, ReLU; the actor ends in a tanh layer. The action enters
  the critic at its 2nd dense layer. Final-layer weights and biases uniform in
  +-3e-4; other layers uniform in +-1/sqrt(fan_in) (PyTorch's default). Lillicrap et al. do
  not give kernel sizes or strides; ours are 3x3, stride 2 (about 0.37 M parameters a
  network, near their ~430 k).
* Adam: actor 1e-4, critic 1e-3 with L2 weight decay 1e-2; gamma 0.99; tau 1e-3; mini-batch
  16 on pixels. Their buffer held 1e6 transitions; ours 1e5 (12 KiB an image, s and s'
  stored).
* Exploration: an Ornstein-Uhlenbeck process, theta 0.15, sigma 0.2 (dt = 1), reset each
  episode: x <- x - theta x + sigma N(0, I); a = clip(mu_phi(s) + x, -1, 1).
* Update on a mini-batch (s, a, r, s', d):

      y = r + gamma (1 - d) Q_theta'(s', mu_phi'(s'))                      (paper eq. 7)
      L(theta) = mean (y - Q_theta(s, a))^2
      grad_phi J = mean grad_a Q_theta(s, a)|_{a = mu_phi(s)} grad_phi mu_phi(s)   (eq. 8)
      theta' <- tau theta + (1 - tau) theta',  phi' <- tau phi + (1 - tau) phi'   (eq. 9)

Lillicrap et al. stacked 3 frames with an action repeat of 3; the task env repeats each
action 4 frames (frame skip) and returns one frame, which we feed as is.

Speed: the critic's L2 weight decay shrinks the weights that get no gradient (those of dead
units) until they are subnormal floats (below 1.2e-38), and on some CPUs arithmetic on
subnormals is many times slower (how much: `benchmarks/ddpg_subnormals.py`, whose last
recorded run is `benchmarks/results/ddpg_subnormals.md`). `update` therefore runs with
subnormals flushed to zero (`torch.set_flush_denormal`, for the calling thread; with one torch
thread that is every operation of the update), which changes no value of 1.2e-38 or more.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from drlurban.agents.common import Agent, adam, check_unit_box, polyak_


@dataclass
class DDPGConfig:
    conv_channels: tuple[int, ...] = (32, 32, 32)
    kernel_size: int = 3
    stride: int = 2
    hidden_sizes: tuple[int, int] = (200, 200)
    final_init: float = 3e-4
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    critic_weight_decay: float = 1e-2
    gamma: float = 0.99
    tau: float = 1e-3
    batch_size: int = 16
    buffer_size: int = 100_000
    learning_starts: int = 0  # Lillicrap et al. explore with the OU noise from the start
    ou_theta: float = 0.15
    ou_sigma: float = 0.2
    precision: str = "float32"  # greedy actions' arithmetic: "float32" or "float64" (`Agent.greedy`)


@contextmanager
def subnormals_flushed():
    """Subnormal floats read and computed as zero within the block (this thread; off after it,
    torch's default)."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class ConvEncoder(nn.Module):
    """uint8 HWC images -> features: 3 conv layers, ReLU, flattened."""

    def __init__(self, image_shape, channels, kernel_size: int, stride: int):
        super().__init__()
        h, w, c_in = image_shape
        layers: list[nn.Module] = []
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, kernel_size, stride), nn.ReLU()]
            c_in = c_out
        self.conv = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            self.n_features = self.conv(torch.zeros(1, image_shape[2], h, w)).shape[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x.permute(0, 3, 1, 2).to(self.conv[0].weight.dtype).div(255.0))


def _small_init(layer: nn.Linear, bound: float) -> nn.Linear:
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.uniform_(layer.bias, -bound, bound)
    return layer


class Actor(nn.Module):
    def __init__(self, image_shape, n_act: int, c: DDPGConfig):
        super().__init__()
        self.encoder = ConvEncoder(image_shape, c.conv_channels, c.kernel_size, c.stride)
        h1, h2 = c.hidden_sizes
        self.fc1 = nn.Linear(self.encoder.n_features, h1)
        self.fc2 = nn.Linear(h1, h2)
        self.out = _small_init(nn.Linear(h2, n_act), c.final_init)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.fc1(self.encoder(s)))
        return torch.tanh(self.out(F.relu(self.fc2(h))))


class Critic(nn.Module):
    def __init__(self, image_shape, n_act: int, c: DDPGConfig):
        super().__init__()
        self.encoder = ConvEncoder(image_shape, c.conv_channels, c.kernel_size, c.stride)
        h1, h2 = c.hidden_sizes
        self.fc1 = nn.Linear(self.encoder.n_features, h1)
        self.fc2 = nn.Linear(h1 + n_act, h2)  # the action joins at the 2nd dense layer
        self.out = _small_init(nn.Linear(h2, 1), c.final_init)

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.fc1(self.encoder(s)))
        return self.out(F.relu(self.fc2(torch.cat([h, a], dim=1)))).squeeze(-1)


class DDPG(Agent):
    name = "ddpg"
    Config = DDPGConfig
    loss_names = ("loss_q", "loss_pi", "q_mean")

    def __init__(self, observation_space, action_space, config: DDPGConfig | None = None, seed: int = 0, device: str = "cpu"):
        super().__init__(observation_space, action_space, config, seed, device)
        c = self.config
        check_unit_box(action_space)
        if len(observation_space.shape) != 3:
            raise ValueError(f"DDPG expects HWC images, got observation shape {observation_space.shape}")
        shape, n_act = observation_space.shape, int(np.prod(action_space.shape))
        self.actor, self.actor_target = Actor(shape, n_act, c).to(self.device), Actor(shape, n_act, c).to(self.device)
        self.critic, self.critic_target = Critic(shape, n_act, c).to(self.device), Critic(shape, n_act, c).to(self.device)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_target.requires_grad_(False)
        self.critic_target.requires_grad_(False)
        self.nets.update(dict(actor=self.actor, actor_target=self.actor_target, critic=self.critic, critic_target=self.critic_target))
        self.optimizers["actor"] = adam([{"params": self.actor.parameters()}], lr=c.actor_lr)
        self.optimizers["critic"] = adam(
            [{"params": self.critic.parameters(), "weight_decay": c.critic_weight_decay}], lr=c.critic_lr
        )
        self.ou_state = np.zeros(n_act)

    # -- acting -------------------------------------------------------------------------------
    @torch.no_grad()
    def _mu(self, obs, greedy: bool = False) -> np.ndarray:
        """mu(s); with `greedy` in the arithmetic of greedy actions (`Agent.greedy`)."""
        x, single = self.obs_tensor(obs, greedy)
        a = (self.greedy(self.actor) if greedy else self.actor)(x).cpu().numpy()
        return a[0] if single else a

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        a = self._mu(obs, greedy=deterministic)
        if not deterministic:
            a = np.clip(a + self._ou_step(), -1.0, 1.0)
        return a.astype(np.float32)

    def reset_noise(self) -> None:
        self.ou_state = np.zeros_like(self.ou_state)

    def _ou_step(self) -> np.ndarray:
        c = self.config
        self.ou_state = self.ou_state - c.ou_theta * self.ou_state + c.ou_sigma * self.rng.normal(size=self.ou_state.shape)
        return self.ou_state

    def explore(self, obs, step: int, episode_step: int) -> np.ndarray:
        return self.act(obs, deterministic=False)

    def extra_state(self) -> dict:
        return {"ou_state": self.ou_state.copy()}

    def load_extra_state(self, state: dict) -> None:
        self.ou_state = np.array(state["ou_state"])

    # -- learning -----------------------------------------------------------------------------
    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        with subnormals_flushed():  # see the module's docstring: subnormal weights slow the critic down
            return self._update(batch)

    def _update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        c = self.config
        s, a, r, s2, d = batch["obs"], batch["action"], batch["reward"], batch["next_obs"], batch["terminated"]

        with torch.no_grad():
            y = r + c.gamma * (1.0 - d) * self.critic_target(s2, self.actor_target(s2))  # eq. 7
        q = self.critic(s, a)
        loss_q = F.mse_loss(q, y)
        self.optimizers["critic"].zero_grad(set_to_none=True)
        loss_q.backward()
        self.optimizers["critic"].step()

        self.critic.requires_grad_(False)  # the policy gradient goes to phi only
        loss_pi = -self.critic(s, self.actor(s)).mean()  # its gradient is eq. 8's
        self.optimizers["actor"].zero_grad(set_to_none=True)
        loss_pi.backward()
        self.optimizers["actor"].step()
        self.critic.requires_grad_(True)

        polyak_(self.actor_target.parameters(), self.actor.parameters(), c.tau)  # eq. 9
        polyak_(self.critic_target.parameters(), self.critic.parameters(), c.tau)
        self.n_updates += 1
        return {"loss_q": loss_q.detach(), "loss_pi": loss_pi.detach(), "q_mean": q.detach().mean()}
