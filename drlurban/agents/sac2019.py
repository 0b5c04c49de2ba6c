"""Soft Actor-Critic, the 2019 version (Haarnoja et al., 2018b, "Soft Actor-Critic
Algorithms and Applications"), for comparison with the paper's 2018 version (`sac.SAC`).

It drops the value network: the soft Q target bootstraps from twin target Q networks at an
action drawn for s', and the entropy weight alpha (the temperature) is learned so that the
policy's entropy stays near a target H_target. The networks, the Gaussian policy, the
settings (`SACConfig`, `variant="2019"`) and the acting are those of `sac.py`. On a
mini-batch (s, a, r, s', d) from D, with a~ = f_phi(eps; s) and a' drawn afresh:

    a' ~ pi_phi(.|s')
    Q^(s,a)      = r + gamma (1 - d) [min_i Q_theta'_i(s', a') - alpha log pi_phi(a'|s')]
    J_Q(theta_i) = mean 1/2 (Q_theta_i(s, a) - Q^(s, a))^2
    J_pi(phi)    = mean [alpha log pi_phi(a~|s) - min_i Q_theta_i(s, a~)]
    J_alpha      = mean -log(alpha) (log pi_phi(a~|s) + H_target),   H_target = -dim(A)
    theta'_i <- tau theta_i + (1 - tau) theta'_i

`alpha` in the config is the initial temperature; the three losses are stepped together, as
in the 2018 version.

`sac_agent` is `ALGOS["sac"]`: saved agents and config.json files record the algorithm "sac"
and the variant in its config, and it builds the class of that variant.
"""

from __future__ import annotations

import torch

from drlurban.agents.common import EnsembleMLP, adam, polyak_
from drlurban.agents.sac import SAC, SACConfig, SoftActorCritic


class SAC2019(SoftActorCritic):
    """SAC 2019: the twin soft Q networks and their targets Q_theta'_i, the Gaussian policy
    pi_phi and a learned log alpha."""

    variant = "2019"
    loss_names = ("loss_q", "loss_pi", "loss_alpha", "alpha", "entropy")

    def __init__(self, observation_space, action_space, config: SACConfig | None = None, seed: int = 0, device: str = "cpu"):
        super().__init__(observation_space, action_space, config, seed, device)  # pi_phi, Q_theta1, Q_theta2
        c = self.config
        self.q_target = EnsembleMLP(2, (self.n_obs + self.n_act, *c.hidden_sizes, 1)).to(self.device)  # Q_theta'1, Q_theta'2
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.nets.update(dict(policy=self.policy, q=self.q, q_target=self.q_target))
        self.log_alpha = self.learned_temperature()  # log alpha and H_target
        self.optimizers["adam"] = adam(
            [{"params": self.policy.parameters()}, {"params": self.q.parameters()}, {"params": [self.log_alpha]}],
            lr=c.learning_rate,
        )

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        losses = self.losses(batch)
        self.adam_step(losses["loss_q"] + losses["loss_pi"] + losses["loss_alpha"])
        polyak_(self.q_target.parameters(), self.q.parameters(), self.config.tau)  # theta'_i <- tau theta_i + (1 - tau) theta'_i
        self.n_updates += 1
        return {k: v.detach() for k, v in losses.items()}

    def losses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """J_Q(theta_1) + J_Q(theta_2), J_pi(phi) and J_alpha on one mini-batch (a policy
        sample for s' and one for s), with the temperature alpha they used and the policy's
        entropy estimate -mean log pi_phi(a~|s)."""
        c = self.config
        s, a, r = batch["obs"].flatten(1), batch["action"], batch["reward"]
        s2, d = batch["next_obs"].flatten(1), batch["terminated"]
        alpha = self.log_alpha.exp().detach()

        with torch.no_grad():
            a2, log_pi2 = self.policy.sample(s2, self.generator)  # a' ~ pi_phi(.|s')
            qf1_next, qf2_next = self.q_target(torch.cat([s2, a2], dim=1)).squeeze(-1)  # Q_theta'_i(s', a')
            min_qf_next = torch.min(qf1_next, qf2_next)  # min_i Q_theta'_i(s', a')
            q_hat = r + c.gamma * (1.0 - d) * (min_qf_next - alpha * log_pi2)  # Q^(s, a)
        a_pi, log_pi = self.policy.sample(s, self.generator)  # a~ = f_phi(eps; s)
        qf1_pi, qf2_pi = self.q(torch.cat([s, a_pi], dim=1), detach=True).squeeze(-1)  # Q's weights detached
        min_qf_pi = torch.min(qf1_pi, qf2_pi)  # min_i Q_theta_i(s, a~)

        q = self.q(torch.cat([s, a], dim=1)).squeeze(-1)  # Q_theta1(s, a), Q_theta2(s, a): shape (2, B)
        loss_q = 0.5 * ((q - q_hat) ** 2).mean(dim=1).sum()  # J_Q(theta_1) + J_Q(theta_2)
        loss_pi = (alpha * log_pi - min_qf_pi).mean()  # J_pi(phi)
        loss_alpha = self.temperature_loss(log_pi)  # J_alpha
        return {"loss_q": loss_q, "loss_pi": loss_pi, "loss_alpha": loss_alpha, "alpha": alpha, "entropy": -log_pi.mean()}


#: the SAC agent class of each `SACConfig.variant`
VARIANTS = {"2018": SAC, "2019": SAC2019}


def sac_agent(observation_space, action_space, config: SACConfig | None = None, seed: int = 0,
              device: str = "cpu") -> SAC | SAC2019:
    """The SAC agent of `config.variant`: `SAC` for "2018" (the paper's, the default),
    `SAC2019` for "2019". Registered as `ALGOS["sac"]` (with `sac_agent.Config`, as the
    agent classes have it), so that a saved agent or a run's config.json, which record the
    algorithm "sac" and the variant, is rebuilt as the class it was trained as."""
    config = config if config is not None else SACConfig()
    if config.variant not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {config.variant!r}")
    return VARIANTS[config.variant](observation_space, action_space, config, seed, device)


sac_agent.Config = SACConfig
