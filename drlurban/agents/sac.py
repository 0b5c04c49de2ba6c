"""Soft Actor-Critic: the 2018 version with a value network (Haarnoja et al., 2018a), as in
the paper, and the 2019 version (Haarnoja et al., 2018b) for comparison.

Paper (Chen, Yuan, Tomizuka 2019), Sec. III-C and IV-B:

* Two soft Q networks Q_theta1, Q_theta2, a soft value network V_psi with a target copy
  V_psi', and a Gaussian policy pi_phi. The Q and V networks: after the visual encoding,
  5 dense layers from 256 down to 32 units (ours: 256, 128, 64, 32, then one linear output;
  ReLU). The policy has the same layers except that the last one splits into two branches,
  the mean and the (log) standard deviation of the action. Adam, learning rate 3e-4.
* The policy is the reparameterised f_phi(eps; s) = tanh(mu_phi(s) + sigma_phi(s) * eps),
  eps ~ N(0, I); the tanh keeps actions in [-1, 1] and changes the density:

      log pi(a|s) = log N(u; mu, sigma^2) - sum_j log(1 - tanh(u_j)^2),  a = tanh(u)

* Version "2018" (the paper), on a mini-batch (s, a, r, s', d) from D, with a ~ pi_phi(.|s)
  sampled afresh and min_i Q the smaller of the two Q networks:

      V^(s)   = min_i Q_theta_i(s, a~) - alpha log pi_phi(a~|s)                 (paper eq. 11)
      Q^(s,a) = r + gamma (1 - d) V_psi'(s')                                    (paper eq. 12)
      J_V(psi)     = mean 1/2 (V_psi(s) - V^(s))^2
      J_Q(theta_i) = mean 1/2 (Q_theta_i(s, a) - Q^(s, a))^2
      J_pi(phi)    = mean [alpha log pi_phi(f_phi(eps; s)|s) - min_i Q_theta_i(s, f_phi(eps; s))]  (eq. 13)
      psi' <- tau psi + (1 - tau) psi'

  The paper writes the entropy weight alpha as 1 (reward scale); we keep it explicit,
  `alpha` = 0.2 by default. The three losses use the same sample and the same parameters and
  are stepped together, as in the original implementation: one backward pass, each loss
  reaching only its own network (the policy loss sees Q's weights detached).
* Version "2019" (`variant="2019"`): no V network; twin target Q networks; a learned alpha.

      a' ~ pi_phi(.|s')
      Q^(s,a)  = r + gamma (1 - d) [min_i Q_theta'_i(s', a') - alpha log pi_phi(a'|s')]
      J_alpha  = mean -log(alpha) (log pi_phi(a~|s) + H_target),   H_target = -dim(A)
      theta'_i <- tau theta_i + (1 - tau) theta'_i

  `alpha` is then the initial temperature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from drlurban.agents.common import Agent, EnsembleMLP, adam, check_unit_box, mlp, polyak_


@dataclass
class SACConfig:
    variant: str = "2018"  # "2018": value network (the paper); "2019": twin target Q, learned alpha
    hidden_sizes: tuple[int, ...] = (256, 128, 64, 32)  # + the output layer: 5 dense layers
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 256
    buffer_size: int = 100_000
    learning_starts: int = 1000
    alpha: float = 0.2  # entropy weight (fixed in 2018, initial value in 2019)
    target_entropy: float | None = None  # 2019; None: -dim(A)
    log_std_min: float = -20.0
    log_std_max: float = 2.0


class GaussianPolicy(nn.Module):
    """Dense trunk, then two heads: mu(s) and log sigma(s); actions squashed by tanh."""

    def __init__(self, n_obs: int, hidden, n_act: int, log_std_min: float, log_std_max: float):
        super().__init__()
        self.trunk = mlp((n_obs, *hidden))
        self.trunk.append(nn.ReLU())
        self.mean = nn.Linear(hidden[-1], n_act)
        self.log_std = nn.Linear(hidden[-1], n_act)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(s)
        return self.mean(h), self.log_std(h).clamp(self.log_std_min, self.log_std_max)

    def sample(self, s: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """a = tanh(mu + sigma * eps) and log pi(a|s) (one value a row)."""
        mu, log_std = self(s)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device)
        u = mu + log_std.exp() * eps
        # log N(u; mu, sigma^2) = -eps^2/2 - log sigma - log(2 pi)/2
        log_prob = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)
        # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), exact and stable
        log_prob = log_prob - (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
        return torch.tanh(u), log_prob


class SAC(Agent):
    name = "sac"
    Config = SACConfig
    loss_names = ("loss_q", "loss_v", "loss_pi", "loss_alpha", "alpha", "entropy")

    def __init__(self, observation_space, action_space, config: SACConfig | None = None, seed: int = 0, device: str = "cpu"):
        super().__init__(observation_space, action_space, config, seed, device)
        c = self.config
        check_unit_box(action_space)
        if c.variant not in ("2018", "2019"):
            raise ValueError(f"variant must be '2018' or '2019', got {c.variant!r}")
        n_obs, n_act = int(np.prod(observation_space.shape)), int(np.prod(action_space.shape))
        h = tuple(c.hidden_sizes)

        self.policy = GaussianPolicy(n_obs, h, n_act, c.log_std_min, c.log_std_max).to(self.device)
        self.q = EnsembleMLP(2, (n_obs + n_act, *h, 1)).to(self.device)
        self.nets.update(dict(policy=self.policy, q=self.q))
        groups = [{"params": self.policy.parameters()}, {"params": self.q.parameters()}]
        if c.variant == "2018":
            self.v = mlp((n_obs, *h, 1)).to(self.device)
            self.v_target = mlp((n_obs, *h, 1)).to(self.device)
            self.v_target.load_state_dict(self.v.state_dict())
            self.v_target.requires_grad_(False)
            self.nets.update(dict(v=self.v, v_target=self.v_target))
            groups.append({"params": self.v.parameters()})
            self._online, self._target = list(self.v.parameters()), list(self.v_target.parameters())
        else:
            self.q_target = EnsembleMLP(2, (n_obs + n_act, *h, 1)).to(self.device)
            self.q_target.load_state_dict(self.q.state_dict())
            self.q_target.requires_grad_(False)
            self.log_alpha = nn.Parameter(torch.tensor(math.log(c.alpha), device=self.device))
            self.nets.update(dict(q_target=self.q_target))
            self.nets.register_parameter("log_alpha", self.log_alpha)
            groups.append({"params": [self.log_alpha]})
            self.target_entropy = -float(n_act) if c.target_entropy is None else c.target_entropy
            self._online, self._target = list(self.q.parameters()), list(self.q_target.parameters())
        self.optimizers["adam"] = adam(groups, lr=c.learning_rate)

    # -- acting -------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        x, single = self.obs_tensor(obs)
        x = x.flatten(1)
        if deterministic:
            a = torch.tanh(self.policy(x)[0])
        else:
            a = self.policy.sample(x, self.generator)[0]
        a = a.cpu().numpy().astype(np.float32)
        return a[0] if single else a

    def explore(self, obs, step: int, episode_step: int) -> np.ndarray:
        # the stochastic policy is the exploration strategy
        return self.act(obs, deterministic=False)

    # -- learning -----------------------------------------------------------------------------
    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if self.config.variant == "2018":
            losses = self.losses_2018(batch)
        else:
            losses = self.losses_2019(batch)
        opt = self.optimizers["adam"]
        opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        opt.step()
        polyak_(self._target, self._online, self.config.tau)
        self.n_updates += 1
        return {k: v.detach() for k, v in losses.items() if k != "total"}

    def losses_2018(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        c = self.config
        s, a, r = batch["obs"].flatten(1), batch["action"], batch["reward"]
        s2, d = batch["next_obs"].flatten(1), batch["terminated"]
        alpha = c.alpha

        a_new, log_pi = self.policy.sample(s, self.generator)  # a~ = f_phi(eps; s)
        q_new = self.q(torch.cat([s, a_new], dim=1), detach=True).squeeze(-1).min(dim=0).values
        v_hat = (q_new - alpha * log_pi).detach()  # V^(s)
        with torch.no_grad():
            q_hat = r + c.gamma * (1.0 - d) * self.v_target(s2).squeeze(-1)  # Q^(s, a)

        q = self.q(torch.cat([s, a], dim=1)).squeeze(-1)  # (2, B)
        loss_q = 0.5 * ((q - q_hat) ** 2).mean(dim=1).sum()  # J_Q(theta_1) + J_Q(theta_2)
        loss_v = 0.5 * ((self.v(s).squeeze(-1) - v_hat) ** 2).mean()  # J_V(psi)
        loss_pi = (alpha * log_pi - q_new).mean()  # J_pi(phi)
        zero = torch.zeros((), device=s.device)
        return {
            "total": loss_q + loss_v + loss_pi, "loss_q": loss_q, "loss_v": loss_v, "loss_pi": loss_pi,
            "loss_alpha": zero, "alpha": zero + alpha, "entropy": -log_pi.mean(),
        }

    def losses_2019(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        c = self.config
        s, a, r = batch["obs"].flatten(1), batch["action"], batch["reward"]
        s2, d = batch["next_obs"].flatten(1), batch["terminated"]
        alpha = self.log_alpha.exp().detach()

        with torch.no_grad():
            a2, log_pi2 = self.policy.sample(s2, self.generator)  # a' ~ pi_phi(.|s')
            q2 = self.q_target(torch.cat([s2, a2], dim=1)).squeeze(-1).min(dim=0).values
            q_hat = r + c.gamma * (1.0 - d) * (q2 - alpha * log_pi2)
        a_new, log_pi = self.policy.sample(s, self.generator)
        q_new = self.q(torch.cat([s, a_new], dim=1), detach=True).squeeze(-1).min(dim=0).values

        q = self.q(torch.cat([s, a], dim=1)).squeeze(-1)
        loss_q = 0.5 * ((q - q_hat) ** 2).mean(dim=1).sum()
        loss_pi = (alpha * log_pi - q_new).mean()
        loss_alpha = -(self.log_alpha * (log_pi.detach() + self.target_entropy)).mean()
        return {
            "total": loss_q + loss_pi + loss_alpha, "loss_q": loss_q, "loss_v": torch.zeros_like(loss_q),
            "loss_pi": loss_pi, "loss_alpha": loss_alpha, "alpha": alpha, "entropy": -log_pi.mean(),
        }
