"""Unit checks of the agents against hand computations: the TD3 noise schedule, the DDQN
target, the Q-weighted exploration, the SAC losses, save/load, the buffer, the CLI."""

import argparse
import math
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

from arithmetic import same_trace, trace_script
from drlurban.agents import ALGOS, DDPG, DDQN, SAC, SAC2019, TD3, ReplayBuffer, SACConfig, TD3Config, load, make_config, summarize
from drlurban.agents.cli import add_evaluate_parser, add_train_parser, env_kwargs_for, parse_env_overrides, parse_overrides
from drlurban.agents.buffer import NStepTransitions
from drlurban.agents.common import EnsembleMLP
from drlurban.agents.ddqn import linear_epsilon, q_weighted_probabilities
from drlurban.agents.td3 import exploration_sigma

torch.set_num_threads(1)

LATENT = gym.spaces.Box(-np.inf, np.inf, (64,), np.float32)
ACTION = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
IMAGE = gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)


def random_batch(n=32, n_obs=64, n_act=2, discrete=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    action = torch.randint(0, discrete, (n,), generator=g) if discrete else torch.rand(n, n_act, generator=g) * 2 - 1
    return {
        "obs": torch.randn(n, n_obs, generator=g), "action": action, "reward": torch.randn(n, generator=g),
        "next_obs": torch.randn(n, n_obs, generator=g), "terminated": (torch.rand(n, generator=g) < 0.3).float(),
    }


# -- TD3 exploration noise (paper eq. 17) -------------------------------------------------------
@pytest.mark.parametrize(
    "t, t_p, expected",
    [
        # t=0: lambda_t=1, lambda_d=max(1, 0.2)=1, lambda_p=1+sin(pi/2)=2
        (0, 0, (1.0, 0.2)),
        # t=10k, t_p=100: lambda_t=0.9, lambda_d=max(0.9, 0.4)=0.9, lambda_p=1+sin(pi)=1
        (10_000, 100, (0.5 * 0.81, 0.1 * 0.81)),
        # t=20k: lambda_p = 1 + sin(3pi/2) = 0: no noise at all
        (20_000, 0, (0.0, 0.0)),
        # t=50k, t_p=250: lambda_t=0.5, lambda_d=max(0.5, 0.7)=0.7, lambda_p=1+sin(3pi)=1
        (50_000, 250, (0.5 * 0.35, 0.1 * 0.35)),
        # t=150k, t_p=500: lambda_t=0.5, lambda_d=max(-0.5, 1.2)=1.2, lambda_p=1+sin(8pi)=1
        (150_000, 500, (0.5 * 0.6, 0.1 * 0.6)),
        # t=25k, t_p=400: lambda_t=0.75, lambda_d=max(0.75, 1.0)=1, lambda_p=1+sin(1.75pi)=1-sqrt(2)/2
        (25_000, 400, (0.5 * 0.75 * (1 - math.sqrt(0.5)), 0.1 * 0.75 * (1 - math.sqrt(0.5)))),
    ],
)
def test_td3_noise_schedule(t, t_p, expected):
    np.testing.assert_allclose(exploration_sigma(t, t_p, (0.5, 0.1)), expected, atol=1e-12)
    agent = TD3(LATENT, ACTION)
    np.testing.assert_allclose(agent.sigma(t, t_p), expected, atol=1e-12)


def test_td3_constant_noise_switch():
    agent = TD3(LATENT, ACTION, TD3Config(exploration="gaussian", gaussian_sigma=0.3))
    np.testing.assert_allclose(agent.sigma(20_000, 0), (0.3, 0.3))
    with pytest.raises(ValueError):
        TD3(LATENT, ACTION, TD3Config(exploration="ou"))


def test_td3_explore_noise_has_the_scheduled_spread():
    agent = TD3(LATENT, ACTION, seed=3)
    obs = np.zeros(64, np.float32)
    mean = agent.act(obs)
    # small sigma (t=10k, t_p=100: 0.405, 0.081) so that clipping at +-1 hardly matters
    draws = np.array([agent.explore(obs, 10_000, 100) for _ in range(4000)]) - mean
    np.testing.assert_allclose(draws.std(axis=0), (0.405, 0.081), rtol=0.06)


# -- DDQN --------------------------------------------------------------------------------------
def table_net(table):
    """Q(s, .) = table[s] for one-hot states s."""
    net = torch.nn.Linear(table.shape[0], table.shape[1], bias=False)
    net.weight.data = torch.as_tensor(table, dtype=torch.float32).T.clone()
    return net


def test_ddqn_target_uses_online_argmax_and_target_value():
    obs_space = gym.spaces.Box(0, 1, (3,), np.float32)
    agent = DDQN(obs_space, gym.spaces.Discrete(3))
    online = np.array([[1.0, 5.0, 2.0], [0.0, 0.0, 9.0], [3.0, 1.0, 2.0]])
    target = np.array([[7.0, 4.0, 0.0], [1.0, 8.0, 6.0], [0.5, 2.5, 3.5]])
    agent.q, agent.q_target = table_net(online), table_net(target)
    s2 = torch.eye(3)[[0, 1, 2, 1]]
    r = torch.tensor([1.0, -1.0, 0.5, 2.0])
    d = torch.tensor([0.0, 0.0, 0.0, 1.0])
    y = agent.td_target(r, s2, d)
    g = agent.config.gamma
    # argmax online: s0 -> 1, s1 -> 2, s2 -> 0; valued by the target network (not its own max)
    expected = [1.0 + g * 4.0, -1.0 + g * 6.0, 0.5 + g * 0.5, 2.0]
    np.testing.assert_allclose(y.numpy(), expected, rtol=1e-6)


def _ddqn_with_sgd(**config):
    """A DDQN whose optimiser is plain SGD with step 1, so that a parameter's change is its gradient."""
    agent = DDQN(LATENT, gym.spaces.Discrete(3), make_config("ddqn", config), seed=0)
    agent.optimizers["adam"] = torch.optim.SGD(agent.q.parameters(), lr=1.0)
    return agent


def test_ddqn_huber_loss_is_linear_beyond_one():
    batch = random_batch(discrete=3)
    batch["reward"] = batch["reward"] * 100.0  # TD errors far beyond 1
    losses = {}
    for loss in ("mse", "huber"):
        agent = DDQN(LATENT, gym.spaces.Discrete(3), make_config("ddqn", {"loss": loss}), seed=0)
        y = agent.td_target(batch["reward"], batch["next_obs"], batch["terminated"])
        q_sa = agent.q(batch["obs"]).gather(1, batch["action"].unsqueeze(1)).squeeze(1).detach()
        error = (q_sa - y).abs()
        assert (error > 1).all()
        losses[loss] = (float(agent.update(batch)["loss_q"]), error)
    mse, error = losses["mse"]
    assert mse == pytest.approx(float((error**2).mean()), rel=1e-5)
    huber, error = losses["huber"]
    assert huber == pytest.approx(float((error - 0.5).mean()), rel=1e-5)  # |e| - 1/2 beyond 1


def test_ddqn_reward_scale_regresses_onto_the_scaled_reward():
    """reward_scale c: the loss is the one of the target c r + gamma Q'(s', argmax Q(s', .))."""
    batch = random_batch(discrete=3)
    agent = DDQN(LATENT, gym.spaces.Discrete(3), make_config("ddqn", {"reward_scale": 0.1, "loss": "mse"}), seed=0)
    y = agent.td_target(0.1 * batch["reward"], batch["next_obs"], batch["terminated"])
    q_sa = agent.q(batch["obs"]).gather(1, batch["action"].unsqueeze(1)).squeeze(1).detach()
    assert float(agent.update(batch)["loss_q"]) == pytest.approx(float(((q_sa - y) ** 2).mean()), rel=1e-5)
    with pytest.raises(ValueError, match="reward_scale"):
        make_config("ddqn", {"reward_scale": 0.0})


def test_ddqn_max_grad_norm_bounds_the_step():
    batch = random_batch(discrete=3)
    batch["reward"] = batch["reward"] * 100.0
    steps = {}
    for clip in (None, 1.0):
        agent = _ddqn_with_sgd(loss="mse", max_grad_norm=clip)
        before = [p.detach().clone() for p in agent.q.parameters()]
        agent.update(batch)
        steps[clip] = float(torch.sqrt(sum(((p.detach() - b) ** 2).sum() for p, b in zip(agent.q.parameters(), before))))
    assert steps[None] > 10.0
    assert steps[1.0] == pytest.approx(1.0, rel=1e-4)


def test_ddqn_dueling_head_splits_value_and_advantage():
    """Q(s, a) = V(s) + A(s, a) - mean_b A(s, b), five dense layers as the plain network."""
    agent = DDQN(LATENT, gym.spaces.Discrete(9), make_config("ddqn", {"dueling": True}), seed=0)
    net = agent.q
    x = torch.randn(5, 64)
    with torch.no_grad():
        q, v, a = net(x), net.value(net.trunk(x)), net.advantage(net.trunk(x))
    torch.testing.assert_close(q, v + a - a.mean(dim=1, keepdim=True))
    torch.testing.assert_close(q.mean(dim=1, keepdim=True), v)
    linear = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linear] == [(64, 256), (256, 128), (128, 64), (64, 32), (32, 1), (64, 32), (32, 9)]
    agent.update(random_batch(16, discrete=9))  # trains and keeps the target in step
    assert set(agent.q_target.state_dict()) == set(agent.q.state_dict())


@pytest.mark.parametrize("config, message", [({"loss": "l1"}, "'l1'"), ({"max_grad_norm": 0.0}, "0.0"),
                                             ({"exploration": "boltzmann"}, "'boltzmann'"),
                                             ({"dueling": True, "hidden_sizes": (32,)}, r"\(32,\)"),
                                             ({"dueling": "true"}, "'true'")])
def test_ddqn_refuses_bad_settings(config, message):
    with pytest.raises(ValueError, match=message):
        DDQN(LATENT, gym.spaces.Discrete(3), make_config("ddqn", config))


def test_q_weighted_probabilities_by_hand():
    p = q_weighted_probabilities(np.array([1.0, 2.0, 3.0]))
    w = np.array([1.0, math.exp(0.5), math.e])  # q~ = 0, 0.5, 1
    np.testing.assert_allclose(p, w / w.sum())
    # scale-free: the same for Q * 100 + 7
    np.testing.assert_allclose(q_weighted_probabilities(np.array([107.0, 207.0, 307.0])), w / w.sum())
    # temperature 0.5 doubles the logits
    w2 = np.array([1.0, math.e, math.e**2])
    np.testing.assert_allclose(q_weighted_probabilities(np.array([1.0, 2.0, 3.0]), 0.5), w2 / w2.sum())
    np.testing.assert_allclose(q_weighted_probabilities(np.array([4.0, 4.0])), [0.5, 0.5])


@pytest.mark.parametrize("exploration", ["q_weighted", "uniform"])
def test_ddqn_random_actions_follow_q(exploration):
    obs_space = gym.spaces.Box(0, 1, (1,), np.float32)
    agent = DDQN(obs_space, gym.spaces.Discrete(3), seed=1)
    agent.config.exploration = exploration
    agent.q = table_net(np.array([[1.0, 3.0, 2.0]]))
    counts = np.bincount([agent.explore(np.ones(1, np.float32), 0, 0) for _ in range(6000)], minlength=3)
    # epsilon(0) = 1: every action is a random one
    expected = q_weighted_probabilities(np.array([1.0, 3.0, 2.0])) if exploration == "q_weighted" else np.full(3, 1 / 3)
    np.testing.assert_allclose(counts / counts.sum(), expected, atol=0.02)
    assert linear_epsilon(50_000, 1.0, 0.05, 100_000) == pytest.approx(0.525)
    assert agent.epsilon(10**6) == pytest.approx(0.05)


# -- SAC ---------------------------------------------------------------------------------------
def member_forward(ens: EnsembleMLP, i: int, x: torch.Tensor) -> torch.Tensor:
    """Q_i written out layer by layer, independently of the batched ensemble code."""
    h = x
    for k, (w, b) in enumerate(zip(ens.weights, ens.biases)):
        h = h @ w[i] + b[i, 0]
        if k < len(ens.weights) - 1:
            h = torch.relu(h)
    return h.squeeze(-1)


def test_sac_squashed_log_prob_matches_change_of_variables():
    agent = SAC(LATENT, ACTION)
    s = torch.randn(64, 64)
    g = torch.Generator().manual_seed(5)
    a, logp = agent.policy.sample(s, g)
    mu, log_std = agent.policy(s)
    eps = torch.randn(mu.shape, generator=torch.Generator().manual_seed(5))
    u = mu + log_std.exp() * eps
    expected = torch.distributions.Normal(mu, log_std.exp()).log_prob(u).sum(-1) - torch.log(1 - torch.tanh(u) ** 2).sum(-1)
    torch.testing.assert_close(a, torch.tanh(u))
    torch.testing.assert_close(logp, expected, rtol=1e-4, atol=1e-4)


def min_member(ens: EnsembleMLP, x: torch.Tensor) -> torch.Tensor:
    """min(Q_1(x), Q_2(x)), member by member."""
    return torch.minimum(member_forward(ens, 0, x), member_forward(ens, 1, x))


def sac_losses_on_a_batch(agent, target: torch.nn.Module):
    """`agent.losses` on a random batch after moving the weights of `target` (a target
    network) away from the online ones, so that a test tells them apart; with the batch, and a
    generator in the state that `agent.losses` drew from, to draw its samples again."""
    with torch.no_grad():
        for p in target.parameters():
            p.add_(0.05)
    batch = random_batch(16)
    g = torch.Generator().manual_seed(0)
    g.set_state(agent.generator.get_state())
    return agent.losses(batch), [batch[k] for k in ("obs", "action", "reward", "next_obs", "terminated")], g


def test_sac_2018_losses_by_hand():
    agent = SAC(LATENT, ACTION, SACConfig(alpha=0.3), seed=2)
    losses, (s, a, r, s2, d), g = sac_losses_on_a_batch(agent, agent.v_target)
    with torch.no_grad():
        a_new, log_pi = agent.policy.sample(s, g)
        q_new = min_member(agent.q, torch.cat([s, a_new], 1))
        v_hat = q_new - 0.3 * log_pi
        q_hat = r + 0.99 * (1 - d) * agent.v_target(s2).squeeze(-1)
        j_q = sum(0.5 * ((member_forward(agent.q, i, torch.cat([s, a], 1)) - q_hat) ** 2).mean() for i in range(2))
        j_v = 0.5 * ((agent.v(s).squeeze(-1) - v_hat) ** 2).mean()
        j_pi = (0.3 * log_pi - q_new).mean()
    torch.testing.assert_close(losses["loss_q"].detach(), j_q)
    torch.testing.assert_close(losses["loss_v"].detach(), j_v)
    torch.testing.assert_close(losses["loss_pi"].detach(), j_pi)
    assert set(losses) == set(agent.loss_names)  # the losses it has, none padded


def test_sac_2019_losses_by_hand():
    agent = SAC2019(LATENT, ACTION, SACConfig(variant="2019", alpha=0.3), seed=2)
    losses, (s, a, r, s2, d), g = sac_losses_on_a_batch(agent, agent.q_target)
    with torch.no_grad():
        a2, log_pi2 = agent.policy.sample(s2, g)  # drawn first: a' for the target
        a_new, log_pi = agent.policy.sample(s, g)
        q_hat = r + 0.99 * (1 - d) * (min_member(agent.q_target, torch.cat([s2, a2], 1)) - 0.3 * log_pi2)
        j_q = sum(0.5 * ((member_forward(agent.q, i, torch.cat([s, a], 1)) - q_hat) ** 2).mean() for i in range(2))
        q_new = min_member(agent.q, torch.cat([s, a_new], 1))
        j_pi = (0.3 * log_pi - q_new).mean()
        j_alpha = -(math.log(0.3) * (log_pi - 2.0)).mean()  # H_target = -dim(A) = -2
    torch.testing.assert_close(losses["loss_q"].detach(), j_q)
    torch.testing.assert_close(losses["loss_pi"].detach(), j_pi)
    torch.testing.assert_close(losses["loss_alpha"].detach(), j_alpha)
    assert float(losses["alpha"]) == pytest.approx(0.3)
    assert set(losses) == set(agent.loss_names)


def test_sac_2018_with_a_learned_temperature_by_hand_and_saved_with_the_agent(tmp_path):
    """learn_alpha (beyond the paper): the 2018 losses with alpha = exp(log alpha), plus
    J_alpha = mean -log(alpha) (log pi + H_target); alpha falls while the policy's entropy
    is above H_target, and a saved agent keeps its learned alpha."""
    agent = SAC(LATENT, ACTION, SACConfig(alpha=0.3, learn_alpha=True), seed=2)
    losses, (s, a, r, s2, d), g = sac_losses_on_a_batch(agent, agent.v_target)
    with torch.no_grad():
        a_new, log_pi = agent.policy.sample(s, g)
        q_new = min_member(agent.q, torch.cat([s, a_new], 1))
        j_v = 0.5 * ((agent.v(s).squeeze(-1) - (q_new - 0.3 * log_pi)) ** 2).mean()
        j_alpha = -(math.log(0.3) * (log_pi - 2.0)).mean()  # H_target = -dim(A) = -2
    torch.testing.assert_close(losses["loss_v"].detach(), j_v)
    torch.testing.assert_close(losses["loss_pi"].detach(), (0.3 * log_pi - q_new).mean())
    torch.testing.assert_close(losses["loss_alpha"].detach(), j_alpha)
    assert float(losses["alpha"]) == pytest.approx(0.3) and set(losses) == set(agent.loss_names)
    assert SAC(LATENT, ACTION).loss_names == ("loss_q", "loss_v", "loss_pi", "entropy")  # the paper's: no alpha term
    for _ in range(20):  # an untrained policy's entropy (about 1 a dimension) is above H_target = -2
        logged = agent.update(random_batch(16))
    assert float(logged["alpha"]) < 0.3 and float(agent.log_alpha.exp()) < float(logged["alpha"]) + 1e-6
    agent.save(tmp_path / "model.pt")
    again = load(tmp_path / "model.pt")
    assert again.config.learn_alpha and float(again.log_alpha) == float(agent.log_alpha)


@pytest.mark.parametrize("Agent", [SAC, SAC2019], ids=["2018", "2019"])
def test_sac_each_loss_reaches_only_its_network(Agent):
    agent = ALGOS["sac"](LATENT, ACTION, SACConfig(variant="2018" if Agent is SAC else "2019"), seed=4)
    assert type(agent) is Agent
    batch = random_batch(16)
    state = agent.generator.get_state()
    losses = agent.losses(batch)
    sum(value for key, value in losses.items() if key.startswith("loss_")).backward()  # as `update` steps them
    agent.generator.set_state(state)
    again = agent.losses(batch)
    own = {"loss_q": agent.q, "loss_pi": agent.policy}
    own |= {"loss_v": agent.v} if Agent is SAC else {"loss_alpha": agent.nets}  # nets' own parameter: log alpha
    for loss, net in own.items():
        params = list(net.parameters(recurse=False) if loss == "loss_alpha" else net.parameters())
        for got, want in zip(params, torch.autograd.grad(again[loss], params, retain_graph=True), strict=True):
            torch.testing.assert_close(got.grad, want)


@pytest.mark.parametrize("variant, Agent", [("2018", SAC), ("2019", SAC2019)])
def test_sac_variant_picks_the_class(variant, Agent, tmp_path):
    """ALGOS["sac"] builds the class of the config's variant, and a saved agent loads as it."""
    agent = ALGOS["sac"](LATENT, ACTION, make_config("sac", {"variant": variant}), seed=0)
    assert type(agent) is Agent and agent.name == "sac" and agent.config.variant == variant
    assert ALGOS["sac"].Config is Agent.Config is SACConfig
    assert type(Agent(LATENT, ACTION)) is Agent and Agent(LATENT, ACTION).config.variant == variant  # its default config
    logged = agent.update(random_batch(8))
    assert tuple(logged) == agent.loss_names  # each logs the losses it has, none padded with zeros
    agent.save(tmp_path / "model.pt")
    assert type(load(tmp_path)) is Agent
    other = "2019" if variant == "2018" else "2018"
    with pytest.raises(ValueError, match=f"variant '{other}'"):
        Agent(LATENT, ACTION, SACConfig(variant=other))
    with pytest.raises(ValueError, match="'2020'"):
        ALGOS["sac"](LATENT, ACTION, SACConfig(variant="2020"))


def test_ensemble_matches_members():
    ens = EnsembleMLP(2, (5, 7, 3, 1))
    x = torch.randn(4, 5)
    out = ens(x).squeeze(-1)
    for i in range(2):
        torch.testing.assert_close(out[i], member_forward(ens, i, x))
    torch.testing.assert_close(ens(x, members=slice(1, 2))[0].squeeze(-1), out[1])



# -- behaviour kept: the recorded trace ------------------------------------------------------------
TRACE = trace_script()


@pytest.mark.parametrize("name", list(TRACE.AGENTS))
def test_updates_repeat_the_recorded_trace(name):
    """The same actions, losses and final weights, bit for bit, as the trace that
    scripts/agent_update_trace.py recorded: the same random draws in the same order and the
    same floating-point arithmetic. Bit for bit holds on one kind of CPU only (the script's
    docstring): on the reference CPU (tests/data/agent_update_trace.json) or on a CPU whose own
    trace is recorded (agent_update_trace_other_cpus.json), the trace must be that one. On
    any other CPU the trace must repeat itself and lie within float32 rounding of the
    reference (every loss's first and last value within 1e-4), and a warning says how to
    record this CPU's trace."""
    reference, own = TRACE.recorded_traces()
    now = TRACE.trace(name, reference[name]["updates"])
    if own is not None:
        assert same_trace(now, own[name]), f"not the trace recorded on this CPU ({TRACE.cpu_description()})"
        return
    if same_trace(now, reference[name]):
        return
    assert now == TRACE.trace(name, reference[name]["updates"])  # repeatable on this CPU
    assert set(now["losses"]) <= set(reference[name]["losses"])
    for loss, values in now["losses"].items():
        for end in ("first", "last"):
            assert values[end] == pytest.approx(reference[name]["losses"][loss][end], rel=1e-4, abs=1e-6), (loss, end)
    warnings.warn(f"{TRACE.cpu_description()} rounds float32 sums otherwise than the CPU of the recorded trace: "
                  f"{name}'s trace repeats itself and is within 1e-4 of it, not bit for bit; record this CPU's "
                  "trace with the code before a change: python scripts/agent_update_trace.py --add-cpu")


# -- saving and loading -------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["ddqn", "td3", "sac", "sac2019", "ddpg"])
def test_save_load_round_trip(algo, tmp_path):
    if algo == "ddqn":
        agent, batch, obs = DDQN(LATENT, gym.spaces.Discrete(9)), random_batch(8, discrete=9), np.random.randn(5, 64)
    elif algo == "ddpg":
        img = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
        agent = DDPG(img, ACTION)
        batch = {**random_batch(8), "obs": torch.randint(0, 256, (8, 16, 16, 3), dtype=torch.uint8),
                 "next_obs": torch.randint(0, 256, (8, 16, 16, 3), dtype=torch.uint8)}
        obs = np.random.randint(0, 256, (5, 16, 16, 3), dtype=np.uint8)
    else:
        agent = {"td3": TD3, "sac": SAC, "sac2019": SAC2019}[algo](LATENT, ACTION)
        batch, obs = random_batch(8), np.random.randn(5, 64)
    for _ in range(3):  # TD3: includes a policy step, so batch-norm statistics moved
        agent.update(batch)
    agent.save(tmp_path / "model.pt")
    loaded = load(tmp_path)
    assert type(loaded) is type(agent) and loaded.config == agent.config
    np.testing.assert_array_equal(loaded.act(obs), agent.act(obs))
    np.testing.assert_array_equal(np.asarray(loaded.act(obs[0])), np.asarray(agent.act(obs[0])))


def test_ddpg_update_flushes_subnormals_and_restores_the_default():
    """The critic's weight decay leaves subnormal weights (ddpg.py), on which CPU kernels run
    many times slower: the update's arithmetic reads and writes them as zero, and subnormals
    are kept again after it (torch's default)."""
    img = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
    batch = {**random_batch(8), "obs": torch.randint(0, 256, (8, 16, 16, 3), dtype=torch.uint8),
             "next_obs": torch.randint(0, 256, (8, 16, 16, 3), dtype=torch.uint8)}
    agent = DDPG(img, ACTION, seed=0)
    subnormal = torch.tensor([1e-39])
    seen = []
    agent.critic.register_forward_hook(lambda *_: seen.append((subnormal * 1.0).item()))
    agent.update(batch)
    assert seen and all(value == 0.0 for value in seen)  # flushed in each critic pass of the update
    assert (subnormal * 1.0).item() == pytest.approx(1e-39, rel=1e-3)  # kept outside it
    agent.act(np.zeros((16, 16, 3), np.uint8))
    seen.clear()
    agent.critic(batch["obs"], batch["action"])
    assert seen == [pytest.approx(1e-39, rel=1e-3)]


def test_agents_refuse_wrong_spaces():
    with pytest.raises(ValueError):
        SAC(LATENT, gym.spaces.Box(-3.0, 3.0, (2,), np.float32))
    with pytest.raises(ValueError):
        DDPG(LATENT, ACTION)


# -- buffer ------------------------------------------------------------------------------------
def test_buffer_ring_and_state():
    buf = ReplayBuffer.for_spaces(gym.spaces.Box(-1, 1, (3,), np.float32), ACTION, capacity=4, seed=0)
    for i in range(6):
        buf.add(np.full(3, i), np.full(2, i / 10), float(i), np.full(3, i + 1), i == 5)
    assert len(buf) == 4 and buf.pos == 2
    assert sorted(buf.rewards.tolist()) == [2.0, 3.0, 4.0, 5.0]
    assert buf.obs.dtype == np.float32
    batch = buf.sample(10)
    assert batch["obs"].shape == (10, 3) and batch["action"].dtype == torch.float32
    np.testing.assert_array_equal(batch["next_obs"][:, 0], batch["obs"][:, 0] + 1)
    other = ReplayBuffer.for_spaces(gym.spaces.Box(-1, 1, (3,), np.float32), ACTION, capacity=4, seed=9)
    other.load_state_dict(buf.state_dict())
    torch.testing.assert_close(other.sample(5), buf.sample(5))
    img = ReplayBuffer.for_spaces(IMAGE, ACTION, capacity=2)
    assert img.obs.dtype == np.uint8 and img.obs.shape == (2, 64, 64, 3)
    disc = ReplayBuffer.for_spaces(LATENT, gym.spaces.Discrete(9), capacity=2)
    assert disc.actions.dtype == np.int64 and disc.actions.shape == (2,)


def written(buf):
    """The buffer's transitions in the order written: (s, a, r, s', d, h), states by their first entry."""
    return [(buf.obs[i, 0], int(buf.actions[i]), pytest.approx(float(buf.rewards[i])), buf.next_obs[i, 0],
             bool(buf.terminated[i]), int(buf.horizons[i])) for i in range(len(buf))]


@pytest.mark.parametrize("end", ["terminated", "truncated"])
def test_n_step_transitions_by_hand(end):
    """n = 3, gamma 0.5, an episode of 4 steps s0..s3 -> s4 with rewards 1, 2, 4, 8: two full
    3-step transitions, then the last two sum their rewards to the episode's end."""
    buf = ReplayBuffer.for_spaces(gym.spaces.Box(-9, 9, (1,), np.float32), gym.spaces.Discrete(3), capacity=10)
    writer = NStepTransitions(buf, n=3, gamma=0.5)
    for t, r in enumerate([1.0, 2.0, 4.0, 8.0]):
        last = t == 3
        writer.add(np.full(1, t), t % 3, r, np.full(1, t + 1), terminated=last and end == "terminated", episode_over=last)
        if t < 2:
            assert len(buf) == 0 and len(writer.pending) == t + 1  # waiting for n rewards
    d = end == "terminated"
    assert written(buf) == [
        (0, 0, 1 + 0.5 * 2 + 0.25 * 4, 3, False, 3),
        (1, 1, 2 + 0.5 * 4 + 0.25 * 8, 4, d, 3),
        (2, 2, 4 + 0.5 * 8, 4, d, 2),
        (3, 0, 8, 4, d, 1),
    ]
    assert not writer.pending
    batch = buf.sample(8)
    assert set(batch["horizon"].tolist()) <= {1.0, 2.0, 3.0}


def test_one_step_transitions_are_the_plain_ones():
    plain = ReplayBuffer.for_spaces(gym.spaces.Box(-9, 9, (1,), np.float32), ACTION, capacity=10)
    via = ReplayBuffer.for_spaces(gym.spaces.Box(-9, 9, (1,), np.float32), ACTION, capacity=10)
    writer = NStepTransitions(via, n=1, gamma=0.99)
    for t in range(5):
        a, r, done = np.full(2, t / 10, np.float32), 0.1 * t + 0.3, t == 4
        plain.add(np.full(1, t), a, r, np.full(1, t + 1), done)
        writer.add(np.full(1, t), a, r, np.full(1, t + 1), done, episode_over=done)
    for key in ("obs", "actions", "rewards", "next_obs", "terminated", "horizons"):
        np.testing.assert_array_equal(getattr(via, key), getattr(plain, key))


@pytest.mark.parametrize("n", [0, 2.0, "3"])
def test_n_step_refuses_bad_n(n):
    with pytest.raises(ValueError, match=re.escape(repr(n))):
        NStepTransitions(ReplayBuffer.for_spaces(LATENT, ACTION, capacity=2), n=n, gamma=0.9)
    with pytest.raises(ValueError, match="n_step"):
        DDQN(LATENT, gym.spaces.Discrete(3), make_config("ddqn", {"n_step": n}))


def test_ddqn_n_step_target_discounts_by_the_horizon():
    """y = r + gamma^h (1 - d) Q'(s', argmax Q(s'))."""
    obs_space = gym.spaces.Box(0, 1, (3,), np.float32)
    agent = DDQN(obs_space, gym.spaces.Discrete(3), make_config("ddqn", {"n_step": 3}))
    online = np.array([[1.0, 5.0, 2.0], [0.0, 0.0, 9.0], [3.0, 1.0, 2.0]])
    target = np.array([[7.0, 4.0, 0.0], [1.0, 8.0, 6.0], [0.5, 2.5, 3.5]])
    agent.q, agent.q_target = table_net(online), table_net(target)
    g = agent.config.gamma
    y = agent.td_target(torch.tensor([1.0, -1.0, 0.5]), torch.eye(3), torch.tensor([0.0, 0.0, 1.0]), torch.tensor([3.0, 1.0, 2.0]))
    np.testing.assert_allclose(y.numpy(), [1.0 + g**3 * 4.0, -1.0 + g * 6.0, 0.5], rtol=1e-6)


# -- evaluation summary and command line ----------------------------------------------------------
def test_summarize_checkpoint_rates_and_causes():
    eps = [{"return": r, "length": 10, "checkpoint": c, "termination": t} for r, c, t in
           [(1.0, 0, "collision"), (3.0, 2, "collision"), (5.0, 5, "goal"), (7.0, 3, "off_road")]]
    s = summarize(eps)
    assert s["return_mean"] == 4.0 and s["return_std"] == pytest.approx(math.sqrt(5.0))
    assert s["reach"] == {"entrance": 0.75, "first_exit": 0.75, "second_exit": 0.5, "desired_exit": 0.25, "goal": 0.25}
    assert s["terminations"] == {"collision": 2, "goal": 1, "off_road": 1}


def test_cli_parsers():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    add_train_parser(sub)
    add_evaluate_parser(sub)
    args = parser.parse_args(["train", "--algo", "sac", "--scenario", "dense", "--steps", "500", "--seed", "3",
                              "--set", "variant=2019", "--set", "alpha=0.1"])
    assert (args.algo, args.scenario, args.steps, args.seed) == ("sac", "dense", 500, 3)
    assert parse_overrides(args.overrides) == {"variant": 2019, "alpha": 0.1}
    assert make_config("sac", parse_overrides(args.overrides)) == SACConfig(variant="2019", alpha=0.1)
    assert make_config("td3", {"delta": [0.3, 0.05], "tau": 1}).delta == (0.3, 0.05)
    with pytest.raises(ValueError):
        make_config("ddqn", {"not_a_field": 1})
    args = parser.parse_args(["evaluate", "runs/x", "--episodes", "7"])
    assert args.agent == "runs/x" and args.episodes == 7
    assert env_kwargs_for("ddqn", "empty", None) == {"scenario": "empty", "action_type": "discrete", "observation": "latent"}
    assert env_kwargs_for("ddpg", "empty", None)["observation"] == "front"
    assert env_kwargs_for("td3", "dense", "kinematic") == {"scenario": "dense", "action_type": "continuous", "observation": "kinematic"}


def test_train_env_overrides_reach_the_run_and_its_evaluation(tmp_path):
    """`train --env` changes the task (here DDQN's discrete grid and a nested reward setting),
    the run's config.json records it, and the saved agent acts on the changed action space."""
    import json

    from drlurban.__main__ import main

    assert parse_env_overrides(["frame_skip=1", "reward.speed_limit=None", "reward.steering_weight=0"]) == {
        "frame_skip": 1, "reward": {"speed_limit": None, "steering_weight": 0}}
    with pytest.raises(argparse.ArgumentTypeError, match="'reward' and a key inside it"):
        parse_env_overrides(["reward=1", "reward.speed_limit=2"])
    run = tmp_path / "run"
    main(["train", "--algo", "ddqn", "--scenario", "empty", "--observation", "kinematic", "--steps", "200",
          "--run-dir", str(run), "--eval-every", "200", "--eval-steps", "20", "--no-progress", "--no-save-buffer",
          "--env", "discrete_steering=(-0.3, -0.15, 0, 0.15, 0.3)", "--env", "reward.speed_limit=6"])
    env_kwargs = json.loads((run / "config.json").read_text())["env_kwargs"]
    assert env_kwargs["config"] == {"discrete_steering": [-0.3, -0.15, 0, 0.15, 0.3], "reward": {"speed_limit": 6}}
    assert load(run).action_space.n == 15
    with pytest.raises(SystemExit, match="unknown config key 'frameskip'"):  # one line, exit status 2
        main(["train", "--algo", "ddqn", "--scenario", "empty", "--observation", "kinematic", "--steps", "10",
              "--run-dir", str(tmp_path / "bad"), "--no-progress", "--env", "frameskip=1"])


# -- value trace ------------------------------------------------------------------------------
@pytest.mark.parametrize("algo, action_type", [("ddqn", "discrete"), ("td3", "continuous")])
def test_value_trace_pairs_q_with_the_discounted_return(algo, action_type):
    from drlurban.agents import ALGOS
    from drlurban.agents.value_trace import action_value, value_trace

    env = gym.make("drlurban/Roundabout-v0", scenario="empty", observation="kinematic", action_type=action_type,
                   config={"max_steps": 30})
    torch.manual_seed(0)
    agent = ALGOS[algo](env.observation_space, env.action_space, seed=0)
    trace = value_trace(agent, env, seed=3, gamma=0.9)
    assert 1 < len(trace) <= 30 and trace["step"].tolist() == list(range(len(trace)))
    assert trace.attrs["termination"] in ("time_limit", "off_road", "off_route", "collision")
    g, r = trace["return_to_go"].to_numpy(), trace["reward"].to_numpy()
    np.testing.assert_allclose(g[:-1], r[:-1] + 0.9 * g[1:])  # G_t = r_t + gamma G_{t+1}
    assert g[-1] == pytest.approx(r[-1])
    obs, _ = env.reset(seed=3)
    assert trace["q"].iat[0] == pytest.approx(action_value(agent, obs, agent.act(obs)))
    if algo == "td3":  # the smaller of the two critics
        s = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
        a = torch.as_tensor(agent.act(obs)).reshape(1, -1)
        with torch.no_grad():
            both = agent.q(torch.cat([s, a], dim=1)).squeeze()
        assert trace["q"].iat[0] == pytest.approx(float(both.min()))


def test_final_stand_is_the_standing_tail():
    import pandas as pd

    from drlurban.agents.value_trace import final_stand

    trace = pd.DataFrame({"speed": [3.0, 0.0, 2.0, 0.05, 0.0, 0.0]})
    assert final_stand(trace).index.tolist() == [3, 4, 5]
    assert final_stand(trace.iloc[:3]).empty
    assert len(final_stand(pd.DataFrame({"speed": [0.0, 0.0]}))) == 2


def test_value_trace_reads_the_ddpg_critic_on_the_front_view():
    from drlurban.agents.value_trace import action_value, value_trace

    env = gym.make("drlurban/Roundabout-v0", scenario="empty", observation="front", action_type="continuous",
                   config={"max_steps": 5})
    torch.manual_seed(0)
    agent = DDPG(env.observation_space, env.action_space, seed=0)
    trace = value_trace(agent, env, seed=3, gamma=0.9)
    obs, _ = env.reset(seed=3)
    action = agent.act(obs)
    with torch.no_grad():
        s, _ = agent.obs_tensor(obs)
        q = float(agent.critic(s, torch.as_tensor(action, dtype=torch.float32).reshape(1, -1)))
    assert trace["q"].iat[0] == pytest.approx(q) == pytest.approx(action_value(agent, obs, action))


def test_value_trace_refuses_agents_without_a_critic_it_reads():
    from drlurban.agents.value_trace import value_trace

    class Scripted:
        name = "scripted"

    with pytest.raises(ValueError, match=r"reads the critic of \['ddqn', 'td3', 'sac', 'ddpg'\], not of 'scripted'"):
        value_trace(Scripted(), None, seed=0)
