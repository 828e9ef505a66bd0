"""LND3QN and baselines: noisy layers, dueling head, double-DQN targets, gradient scale, replay, seeding."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from policy.agent import Agent, preset
from policy.networks import NetworkConfig, NoisyLinear, QNetwork
from policy.replay import Batch, FrameReplay, ParallelReplay, ReplayMemoryError

N_ACTIONS = 7


def obs_batch(n: int, seed: int = 0) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).uniform(0, 10, (n, 4, 128, 160)).astype(np.float32))


def test_noisy_weight_perturbation_is_rank_one():
    layer = NoisyLinear(64, 32)
    for _ in range(3):
        layer.reset_noise()
        noise = layer.weight_noise() / layer.weight_sigma
        s = torch.linalg.svdvals(noise)
        assert s[0] > 0 and (s[1:] < 1e-5 * s[0]).all()


@pytest.mark.parametrize("rows", [1, 32])
def test_factorised_noisy_forward_and_gradients_equal_the_explicit_noisy_weights(rows):
    torch.manual_seed(rows)
    layer = NoisyLinear(64, 32)
    x = torch.randn(rows, 64)
    layer(x).square().sum().backward()
    fast_grads = [p.grad.clone() for p in layer.parameters()]
    layer.zero_grad()
    w = layer.weight_mu + layer.weight_sigma * (layer.eps_out[:, None] * layer.eps_in[None, :])
    b = layer.bias_mu + layer.bias_sigma * layer.eps_out
    explicit = F.linear(x, w, b)
    torch.testing.assert_close(layer(x), explicit)
    explicit.square().sum().backward()
    for fast, slow in zip(fast_grads, [p.grad for p in layer.parameters()], strict=True):
        torch.testing.assert_close(fast, slow, rtol=1e-4, atol=1e-5)  # float32 sums in another order


def test_noise_lives_in_buffers_not_parameters_and_init_follows_the_paper():
    layer = NoisyLinear(100, 10, sigma0=0.4)
    names = {n for n, _ in layer.named_parameters()}
    assert names == {"weight_mu", "weight_sigma", "bias_mu", "bias_sigma"}
    assert {n for n, _ in layer.named_buffers()} == {"eps_in", "eps_out"}
    assert layer.weight_mu.abs().max() <= 0.1 and torch.allclose(layer.weight_sigma, torch.tensor(0.04))


def test_evaluation_mode_switches_noise_off_and_is_deterministic():
    net = QNetwork(N_ACTIONS, NetworkConfig())
    x = obs_batch(2)
    net.eval()
    a = net(x)
    net.reset_noise()
    torch.testing.assert_close(net(x), a)
    net.train()
    assert not torch.allclose(net(x), a)


def test_trunk_has_the_papers_feature_size():
    net = QNetwork(N_ACTIONS)
    x = obs_batch(1) / 10.0
    assert net.conv1(x).shape[-2:] == (16, 20)
    assert net.conv2(net.conv1(x)).shape[-2:] == (8, 10)
    assert net.features == 5120
    assert net(obs_batch(3)).shape == (3, N_ACTIONS)


def test_dueling_aggregation_is_leaky_relu_of_value_plus_centred_advantage():
    net = QNetwork(N_ACTIONS, NetworkConfig(noisy=False, bfloat16=False))
    net.eval()
    x = obs_batch(4)
    feats = net.trunk(net.normalise(x))
    v, a = net.value(feats), net.advantage(feats)
    torch.testing.assert_close(net(x), F.leaky_relu(v + a - a.mean(1, keepdim=True)))
    plain = QNetwork(N_ACTIONS, NetworkConfig(noisy=False, leaky_aggregation=False, bfloat16=False))
    plain.load_state_dict(net.state_dict())
    plain.eval()
    feats = plain.trunk(plain.normalise(x))
    v, a = plain.value(feats), plain.advantage(feats)
    torch.testing.assert_close(plain(x), v + a - a.mean(1, keepdim=True))


def test_mixed_precision_q_values_are_float32_and_close_to_full_precision():
    full = QNetwork(N_ACTIONS, NetworkConfig(bfloat16=False))
    mixed = QNetwork(N_ACTIONS, NetworkConfig(bfloat16=True))
    mixed.load_state_dict(full.state_dict())
    full.eval()
    mixed.eval()
    x = obs_batch(8)
    q_full, q_mixed = full(x), mixed(x)
    assert q_mixed.dtype == torch.float32
    scale = q_full.abs().max()
    assert (q_mixed - q_full).abs().max() < 0.05 * scale


def test_gradients_into_the_conv_trunk_are_halved():
    torch.manual_seed(0)
    net = QNetwork(N_ACTIONS, NetworkConfig(noisy=False))
    ref = QNetwork(N_ACTIONS, NetworkConfig(noisy=False, conv_grad_scale=1.0))
    ref.load_state_dict(net.state_dict())
    x = obs_batch(2)
    for model in (net, ref):
        model(x).sum().backward()
    torch.testing.assert_close(net.conv1.weight.grad, 0.5 * ref.conv1.weight.grad)
    torch.testing.assert_close(net.value[0].weight.grad, ref.value[0].weight.grad)  # heads are not scaled


def random_batch(n: int = 6, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(window=rng.integers(0, 9000, (n, 5, 128, 160)).astype(np.uint16),
                 actions=rng.integers(0, N_ACTIONS, n), rewards=rng.normal(0, 1, n).astype(np.float32),
                 terminals=np.array([0, 1, 0, 0, 1, 0], np.float32))


@pytest.mark.parametrize("algo", ["dqn", "ddqn", "d3qn", "lnd3qn"])
def test_targets_match_a_brute_force_computation(algo):
    config = preset(algo)  # float32, so that batched and one-by-one passes round alike
    config = dataclasses.replace(config, network=dataclasses.replace(config.network, bfloat16=False))
    agent = Agent(config, N_ACTIONS, seed=0, device=torch.device("cpu"))
    with torch.no_grad():  # make the target net differ from the online net
        for p in agent.target.parameters():
            p.add_(0.01 * torch.randn_like(p))
    batch = random_batch()
    agent.online.eval()
    agent.target.eval()
    y = agent.targets(batch).numpy()
    nxt = torch.from_numpy(batch.next_states.astype(np.float32) / 1000.0)
    expected = []
    for i in range(len(batch.rewards)):
        q_t = agent.target(nxt[i:i + 1])[0]
        chooser = agent.online if agent.config.double else agent.target
        a_star = int(chooser(nxt[i:i + 1])[0].argmax())
        bootstrap = 0.0 if batch.terminals[i] else 0.99 * float(q_t[a_star].detach())
        expected.append(batch.rewards[i] + bootstrap)
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-5)
    assert y[1] == pytest.approx(batch.rewards[1]) and y[4] == pytest.approx(batch.rewards[4])


@pytest.mark.parametrize("algo", ["d3qn", "lnd3qn"])
def test_an_update_gives_every_online_parameter_a_gradient(algo):
    # The update's passes share autocast's bfloat16 weight casts; were a no-grad pass to cast a weight
    # first, the cached copy would carry no autograd history and that weight would get no gradient.
    agent = Agent(preset(algo), N_ACTIONS, seed=0, device=torch.device("cpu"))
    agent.update(random_batch())
    for name, p in agent.online.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert all(p.grad is None for p in agent.target.parameters())


def test_layer_norm_input_equals_the_division_by_max_depth_then_the_textbook_layer_norm():
    net = QNetwork(N_ACTIONS, NetworkConfig())
    x = obs_batch(3)
    torch.testing.assert_close(net.normalise(x), F.layer_norm(x / 10.0, x.shape[1:]), rtol=1e-5, atol=1e-5)
    plain = QNetwork(N_ACTIONS, NetworkConfig(layer_norm=False))
    torch.testing.assert_close(plain.normalise(x), x / 10.0)


def test_presets_differ_only_where_the_paper_says():
    cfg = {a: preset(a) for a in ("dqn", "ddqn", "d3qn", "lnd3qn")}
    assert not cfg["dqn"].double and cfg["ddqn"].double
    assert not cfg["ddqn"].network.dueling and cfg["d3qn"].network.dueling
    assert not cfg["d3qn"].network.noisy and cfg["lnd3qn"].network.noisy and cfg["lnd3qn"].network.layer_norm
    assert all(c.epsilon_greedy for a, c in cfg.items() if a != "lnd3qn") and not cfg["lnd3qn"].epsilon_greedy
    assert {(c.lr, c.gamma, c.tau) for c in cfg.values()} == {(1e-4, 0.99, 0.001)}
    with pytest.raises(ValueError, match="unknown algorithm"):
        preset("ppo")


def test_epsilon_decays_from_0_1_to_0_001_for_baselines():
    agent = Agent(preset("d3qn", epsilon_decay_steps=100), N_ACTIONS, device=torch.device("cpu"))
    assert agent.epsilon() == pytest.approx(0.1)
    agent.steps = 50
    assert agent.epsilon() == pytest.approx(0.0505)
    agent.steps = 1000
    assert agent.epsilon() == pytest.approx(0.001)
    assert Agent(preset("lnd3qn"), N_ACTIONS, device=torch.device("cpu")).epsilon() == 0.0


def test_soft_update_moves_the_target_by_tau():
    agent = Agent(preset("d3qn"), N_ACTIONS, device=torch.device("cpu"))
    with torch.no_grad():
        for p in agent.online.parameters():
            p.add_(1.0)
    before = [p.clone() for p in agent.target.parameters()]
    agent.soft_update()
    for b, t, o in zip(before, agent.target.parameters(), agent.online.parameters(), strict=True):
        torch.testing.assert_close(t, b + 0.001 * (o - b))


def frame(value_mm: int) -> np.ndarray:
    return np.full((128, 160), value_mm / 1000.0, np.float32)


def test_replay_stacks_repeat_the_first_frame_at_episode_start_and_never_cross_episodes():
    replay = FrameReplay(capacity=100)
    replay.add_first(frame(100))
    replay.add(1, 0.5, False, frame(101))
    replay.add(2, 0.5, True, frame(102))  # terminal: the env autoresets next
    replay.add_first(frame(200))  # the autoreset frame starts a new episode; no transition into it
    replay.add(3, 1.0, False, frame(201))
    assert len(replay) == 3
    seen = {}
    for _ in range(50):
        b = replay.sample(8, np.random.default_rng(len(seen)))
        for i in range(8):
            seen[int(b.states[i, -1, 0, 0])] = (b.states[i, :, 0, 0].tolist(), b.next_states[i, :, 0, 0].tolist(),
                                                int(b.actions[i]), float(b.terminals[i]))
    assert seen[100] == ([100, 100, 100, 100], [100, 100, 100, 101], 1, 0.0)
    assert seen[101] == ([100, 100, 100, 101], [100, 100, 101, 102], 2, 1.0)
    assert seen[200] == ([200, 200, 200, 200], [200, 200, 200, 201], 3, 0.0)
    assert 102 not in seen  # the terminal frame starts no transition (the autoreset step is dropped)


def test_truncated_steps_still_bootstrap():
    replay = FrameReplay(capacity=10)
    replay.add_first(frame(1))
    replay.add(0, 1.0, False, frame(2))  # a truncation is stored as not terminal
    assert replay.sample(4, np.random.default_rng(0)).terminals.tolist() == [0.0] * 4


def test_replay_wraps_without_stacking_overwritten_frames():
    replay = FrameReplay(capacity=5)
    replay.add_first(frame(10))
    for k in range(11, 20):
        replay.add(0, 0.0, False, frame(k))
    b = replay.sample(64, np.random.default_rng(0))
    oldest = 20 - 5
    assert b.states[:, :, 0, 0].min() >= oldest
    for s, n in zip(b.states[:, :, 0, 0], b.next_states[:, :, 0, 0], strict=True):
        assert n[-1] == s[-1] + 1


def test_replay_refuses_a_capacity_that_does_not_fit_in_ram():
    with pytest.raises(ReplayMemoryError, match="lower the capacity"):
        FrameReplay(capacity=10**9)


def test_replay_stores_frames_as_uint16_millimetres():
    replay = FrameReplay(capacity=10)
    replay.add_first(frame(1234))
    replay.add(0, 0.0, False, frame(0))
    b = replay.sample(1, np.random.default_rng(0))
    assert b.states.dtype == np.uint16 and b.states[0, -1, 5, 5] == 1234


def test_parallel_replay_keeps_each_envs_episodes_apart_and_samples_lanes_in_proportion():
    replay = ParallelReplay(capacity=200, lanes=2)
    for lane, base, steps in ((0, 1000, 30), (1, 5000, 10)):
        replay.lanes[lane].add_first(frame(base))
        for k in range(1, steps + 1):
            replay.lanes[lane].add(0, 0.0, False, frame(base + k))
    assert len(replay) == 40
    b = replay.sample(4000, np.random.default_rng(0))
    window = b.window[:, :, 0, 0].astype(int)
    from_lane_0 = window[:, -1] < 5000
    assert abs(from_lane_0.mean() - 0.75) < 0.03
    assert ((window < 5000) == from_lane_0[:, None]).all()  # no stack mixes the two envs' frames


def test_batch_acting_gives_each_observation_its_own_action():
    agent = Agent(preset("lnd3qn"), N_ACTIONS, seed=0, device=torch.device("cpu"))
    obs = obs_batch(3).numpy()
    singles = [agent.act(o, explore=False) for o in obs]
    assert agent.act_batch(obs, explore=False).tolist() == singles


def test_two_agents_with_one_seed_learn_identically():
    losses = []
    for _ in range(2):
        agent = Agent(preset("lnd3qn"), N_ACTIONS, seed=3, device=torch.device("cpu"))
        losses.append([agent.update(random_batch(6, seed=i)) for i in range(5)])
    assert losses[0] == losses[1]


def brute_force_n_step(episodes: list[tuple[list[float], bool]], n: int, gamma: float) -> dict:
    """{first frame value: (return, discount, next frame value)} by hand, per transition of each episode."""
    out = {}
    for base, (rewards, terminated) in enumerate(episodes):
        for k in range(len(rewards)):
            used = rewards[k:k + n]
            ret = sum(r * gamma ** i for i, r in enumerate(used))
            ends_in_termination = terminated and k + len(used) == len(rewards)
            out[100 * (base + 1) + k] = (ret, 0.0 if ends_in_termination else gamma ** len(used),
                                         100 * (base + 1) + k + len(used))
    return out


def test_n_step_returns_sum_along_the_episode_and_stop_at_its_end():
    # A terminated episode, a truncated one, and one still running (the newest frames have no future yet).
    episodes = [([1.0, 2.0, 3.0, 4.0], True), ([5.0, 6.0], False), ([7.0, 8.0, 9.0, 10.0, 11.0], False)]
    replay = FrameReplay(capacity=100)
    for base, (rewards, terminated) in enumerate(episodes):
        replay.add_first(frame(100 * (base + 1)))
        for k, r in enumerate(rewards):
            replay.add(0, r, terminated and k == len(rewards) - 1, frame(100 * (base + 1) + k + 1))
    expected = brute_force_n_step(episodes, n=3, gamma=0.5)
    got = {}
    for seed in range(40):
        b = replay.sample(16, np.random.default_rng(seed), n_step=3, gamma=0.5)
        for i in range(16):
            got[int(b.states[i, -1, 0, 0])] = (float(b.rewards[i]), float(b.discounts[i]),
                                               int(b.next_states[i, -1, 0, 0]))
    assert got.keys() == expected.keys()
    for key, (ret, discount, nxt) in expected.items():
        assert got[key] == (pytest.approx(ret), pytest.approx(discount), nxt), key
    assert got[100] == (1 + 1.0 + 0.75, 0.125, 103) and got[102] == (3 + 2.0, 0.0, 104)  # spelt out


def test_one_step_batches_are_unchanged_by_the_n_step_machinery():
    replay = FrameReplay(capacity=50)
    replay.add_first(frame(10))
    for k in range(11, 30):
        replay.add(0, float(k), k == 29, frame(k))
    a = replay.sample(32, np.random.default_rng(7))
    b = replay._gather(np.random.default_rng(7).integers(0, 19, 0), 1, 0.99)  # the one-step path
    assert a.discounts is None and a.next_offset is None and b.window.shape[1] == 5
    np.testing.assert_array_equal(a.next_states, a.window[:, 1:])


def test_n_step_targets_bootstrap_with_the_batch_discount_from_the_returns_end():
    agent = Agent(dataclasses.replace(preset("d3qn"), n_step=3), N_ACTIONS, seed=0, device=torch.device("cpu"))
    batch = Batch(window=np.random.default_rng(0).integers(500, 5000, (2, 7, 128, 160)).astype(np.uint16),
                  actions=np.zeros(2, np.int64), rewards=np.array([1.0, 2.0], np.float32),
                  terminals=np.zeros(2, np.float32), discounts=np.array([0.5, 0.0], np.float32),
                  next_offset=np.array([3, 2]), frames=4)
    y = agent.targets(batch)
    nxt = torch.from_numpy(batch.next_states.astype(np.float32) / 1000.0)
    with torch.no_grad():
        q_target = agent.target(nxt)
        a_star = agent.online(nxt).argmax(1)
    assert float(y[0]) == pytest.approx(1.0 + 0.5 * float(q_target[0, a_star[0]]), rel=0.05)
    assert float(y[1]) == pytest.approx(2.0)  # terminated inside the return: no bootstrap


def test_hard_target_updates_copy_the_online_net_every_k_updates_and_leave_it_alone_between():
    agent = Agent(dataclasses.replace(preset("d3qn"), target_update_every=3), N_ACTIONS, seed=0,
                  device=torch.device("cpu"))
    before = [p.clone() for p in agent.target.parameters()]
    for i in range(2):
        agent.update(random_batch(6, seed=i))
    assert all(torch.equal(a, b) for a, b in zip(before, agent.target.parameters(), strict=True))
    agent.update(random_batch(6, seed=2))
    assert all(torch.equal(o, t) for o, t in zip(agent.online.parameters(), agent.target.parameters(), strict=True))


def test_reward_scale_multiplies_the_rewards_the_targets_see():
    agent = Agent(dataclasses.replace(preset("dqn"), reward_scale=0.1), N_ACTIONS, seed=0, device=torch.device("cpu"))
    batch = random_batch(6)
    done = batch.terminals == 1
    np.testing.assert_allclose(agent.targets(batch).numpy()[done], 0.1 * batch.rewards[done], rtol=1e-6)


def test_the_huber_loss_is_quadratic_within_delta_and_linear_beyond_and_off_by_default():
    q, y = torch.tensor([0.0, 0.0, 0.0]), torch.tensor([0.5, 3.0, -10.0])
    plain = Agent(preset("dqn"), N_ACTIONS, seed=0, device=torch.device("cpu"))
    assert plain.td_loss(q, y).tolist() == [0.25, 9.0, 100.0]
    huber = Agent(dataclasses.replace(preset("dqn"), huber_delta=1.0), N_ACTIONS, seed=0, device=torch.device("cpu"))
    # 0.5 e^2 within delta, delta (|e| - 0.5 delta) beyond: a crash's TD error of 10 weighs 9.5, not 100.
    assert huber.td_loss(q, y).tolist() == [0.125, 2.5, 9.5]
    with pytest.raises(ValueError, match="huber_delta"):
        dataclasses.replace(preset("dqn"), huber_delta=-1.0)


def test_augmentation_shifts_every_frame_of_a_sample_alike_and_repeats_the_edges():
    agent = Agent(dataclasses.replace(preset("lnd3qn"), augment_shift=4), N_ACTIONS, seed=0,
                  device=torch.device("cpu"))
    rows = torch.arange(128, dtype=torch.float32)[:, None].expand(128, 160)
    cols = torch.arange(160, dtype=torch.float32)[None, :].expand(128, 160)
    window = torch.stack([rows * 1000 + cols + 100000 * f for f in range(5)])[None].repeat(8, 1, 1, 1)
    out = agent.shifted(window)
    for b in range(8):
        dy = int(out[b, 0, 64, 80] // 1000) - 64
        dx = int(out[b, 0, 64, 80] % 1000) - 80
        assert -4 <= dy <= 4 and -4 <= dx <= 4
        for f in range(5):  # the state and its next state move together
            assert float(out[b, f, 64, 80]) == 100000 * f + (64 + dy) * 1000 + (80 + dx)
        assert float(out[b, 0, 0, 0]) == max(0, dy) * 1000 + max(0, dx)  # the edge is repeated, not zero
    assert len({(int(out[b, 0, 64, 80])) for b in range(8)}) > 1  # samples get their own shifts


def small_frame(value_mm: int) -> np.ndarray:
    return np.full((8, 8), value_mm / 1000.0, np.float32)


def filled(replay: FrameReplay, base: int, steps: int) -> FrameReplay:
    replay.add_first(small_frame(base))
    for k in range(1, steps + 1):
        replay.add(k % 3, 0.0, False, small_frame(base + k))
    return replay


def test_prioritised_replay_draws_in_proportion_to_td_error_and_new_transitions_get_the_largest():
    replay = filled(FrameReplay(capacity=50, frame_shape=(8, 8), alpha=1.0), 100, 10)
    td = np.full(10, 1.0 - 1e-3)
    td[4] = 9.0 - 1e-3  # priorities 1 everywhere, 9 at slot 4: slot 4 is half the mass
    replay.update_priorities(np.arange(10), td)
    b = replay.sample(20_000, np.random.default_rng(0))
    share = float(np.mean(b.slots == 4))
    assert abs(share - 0.5) < 0.02 and np.allclose(b.probs[b.slots == 4], 0.5)
    replay.add(0, 0.0, False, small_frame(111))  # a new transition enters at the largest priority seen (9)
    b = replay.sample(20_000, np.random.default_rng(1))
    assert abs(float(np.mean(b.slots == 10)) - 9 / 27) < 0.02


def test_prioritised_batches_carry_importance_weights_over_all_lanes():
    replay = ParallelReplay(capacity=100, lanes=2, frame_shape=(8, 8), alpha=1.0)
    filled(replay.lanes[0], 100, 10)
    filled(replay.lanes[1], 500, 10)
    replay.lanes[1].update_priorities(np.arange(10), np.full(10, 3.0 - 1e-3))  # lane 1 is 3/4 of the mass
    b = replay.sample(4000, np.random.default_rng(0), beta=1.0)
    assert abs(float(np.mean(b.lanes == 1)) - 0.75) < 0.03
    assert np.allclose(b.probs[b.lanes == 1], 3 / 40) and np.allclose(b.probs[b.lanes == 0], 1 / 40)
    # beta = 1: weights (N P)^-1 / max undo the bias exactly: a 3x likelier sample weighs a third.
    assert np.allclose(b.weights[b.lanes == 0], 1.0) and np.allclose(b.weights[b.lanes == 1], 1 / 3)
    replay.update_priorities(b, np.zeros(len(b.actions)))  # all errors 0: every priority becomes eps
    assert np.allclose(replay.sample(10, np.random.default_rng(2)).probs, 1 / 20)


def test_uniform_replay_batches_carry_no_weights():
    replay = ParallelReplay(capacity=100, lanes=2, frame_shape=(8, 8))
    filled(replay.lanes[0], 100, 5)
    filled(replay.lanes[1], 500, 5)
    b = replay.sample(16, np.random.default_rng(0))
    assert b.weights is None and b.probs is None and len(b.slots) == 16


def test_the_paper_preset_is_the_paper_and_the_recommended_one_changes_only_what_it_states():
    from policy.agent import RECOMMENDED, preset

    paper, recommended = preset("lnd3qn", "paper"), preset("lnd3qn", "recommended")
    assert (paper.tau, paper.lr, paper.gamma, paper.batch_size, paper.network.leaky_aggregation) == (
        0.001, 1e-4, 0.99, 32, True)
    changed = {f: getattr(recommended, f) for f in ("tau", "lr", "gamma", "batch_size", "n_step", "priority_alpha")
               if getattr(recommended, f) != getattr(paper, f)}
    assert changed == {"tau": RECOMMENDED["tau"]}
    assert dataclasses.replace(recommended.network, leaky_aggregation=True) == paper.network
    assert preset("ddqn", "recommended").network == preset("ddqn", "paper").network  # no dueling head to change
    with pytest.raises(ValueError, match="unknown preset"):
        preset("lnd3qn", "fast")


def test_twin_train_defaults_to_the_recommended_preset_and_paper_is_one_option_away():
    from policy.commands import training_config
    from twin.cli import build_parser

    for flags, tau in (([], 0.01), (["--preset", "paper"], 0.001), (["--preset", "paper", "--tau", "0.05"], 0.05)):
        args = build_parser().parse_args(["train", *flags])
        config = training_config(args, scenes="open_few", steps=100)
        assert config.agent.tau == tau and config.preset == (flags[1] if flags else "recommended")
    args = build_parser().parse_args(["train", "--gamma", "0.998"])
    assert training_config(args, scenes="open_few", steps=100).agent.gamma == 0.998


def test_the_averaged_weights_follow_the_online_ones_by_the_decay_and_only_the_greedy_policy_acts_with_them():
    agent = Agent(dataclasses.replace(preset("d3qn"), average_decay=0.9), N_ACTIONS, seed=0, device=torch.device("cpu"))
    expected = [p.detach().clone() for p in agent.online.parameters()]
    for i in range(3):
        agent.update(random_batch(6, seed=i))
        expected = [e + 0.1 * (o.detach() - e) for e, o in zip(expected, agent.online.parameters(), strict=True)]
    for e, a in zip(expected, agent.averaged.parameters(), strict=True):
        torch.testing.assert_close(a, e)
    obs = obs_batch(2).numpy()
    with torch.no_grad():
        online_q = agent.online.eval()(torch.from_numpy(obs)).float().numpy()
        averaged_q = agent.averaged(torch.from_numpy(obs)).float().numpy()
    assert not np.allclose(online_q, averaged_q)
    np.testing.assert_array_equal(agent.q_values(obs, explore=False), averaged_q)
    np.testing.assert_array_equal(agent.q_values(obs, explore=True), online_q)  # exploring acts online
    assert Agent(preset("d3qn"), N_ACTIONS, device=torch.device("cpu")).averaged is None  # off: the paper


def test_a_checkpoint_keeps_the_average_and_its_loaded_and_shipped_policies_act_with_it(tmp_path):
    from policy.checkpoint import load_policy, read_checkpoint, save_checkpoint
    from policy.shipped import export_policy
    from scenes.contract import ObservationContract

    contract = ObservationContract()
    config = dataclasses.replace(preset("lnd3qn"), average_decay=0.5)
    agent = Agent(config, len(contract.actions), seed=0, device=torch.device("cpu"))
    for i in range(2):
        agent.update(random_batch(6, seed=i))
    save_checkpoint(tmp_path / "run.pt", {"agent": agent.state_dict(), "contract": contract.to_dict()})
    resumed = Agent(config, len(contract.actions), seed=1, device=torch.device("cpu"))
    resumed.load_state_dict(read_checkpoint(tmp_path / "run.pt")["agent"])
    for a, b in zip(agent.averaged.parameters(), resumed.averaged.parameters(), strict=True):
        assert torch.equal(a, b)
    obs = obs_batch(2).numpy()
    np.testing.assert_array_equal(load_policy(tmp_path / "run.pt").agent.q_values(obs, explore=False),
                                  agent.q_values(obs, explore=False))
    shipped = read_checkpoint(export_policy(tmp_path / "run.pt", tmp_path / "policy.pt"))["agent"]["online"]
    averaged = agent.averaged.state_dict()
    assert shipped and all(torch.equal(v, averaged[k].to(v.dtype)) for k, v in shipped.items())
    assert not torch.equal(averaged["value.2.weight_mu"], agent.online.state_dict()["value.2.weight_mu"])
