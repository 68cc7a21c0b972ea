"""PPO: the shipped GAE against hand-computed numbers, truncation bootstrapping, learning on a tiny
seeded problem (with a control that must not pass), the normaliser, and checkpoint round trips."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch

from cbil_taichi.errors import UserError
from cbil_taichi.learn.normalize import RunningMeanStd
from cbil_taichi.learn.ppo import PPO, PPOConfig, compute_gae, load_checkpoint, rollout, save_checkpoint


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny networks gain nothing from threads, and an oversubscribed 2-core box loses 20x."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


class TargetEnv:
    """M agents; obs = a target in [-1, 1]^3 fixed per episode; reward = -|a - target|^2.

    Episodes last ``horizon`` steps and end by truncation; with ``terminate_below`` an agent whose
    reward falls under it is terminated instead. Follows the interface in ``ppo.py``.
    """

    act_dim = 3

    def __init__(self, num_agents: int = 64, horizon: int = 16, terminate_below: float | None = None):
        self.num_agents, self.obs_dim, self.horizon = num_agents, 3, horizon
        self.terminate_below = terminate_below

    def _sample(self, n: int) -> torch.Tensor:
        return torch.rand(n, 3, generator=self.gen) * 2 - 1

    def reset(self, seed: int) -> torch.Tensor:
        self.gen = torch.Generator().manual_seed(seed)
        self.target = self._sample(self.num_agents)
        self.t = torch.zeros(self.num_agents, dtype=torch.long)
        return self.target.clone()

    def step(self, actions: torch.Tensor):
        assert actions.shape == (self.num_agents, 3) and actions.abs().max() <= 1.0
        rewards = -((actions - self.target) ** 2).sum(-1)
        self.t += 1
        truncated = self.t >= self.horizon
        terminated = (rewards < self.terminate_below) if self.terminate_below is not None \
            else torch.zeros_like(truncated)
        done = truncated | terminated
        final_obs = self.target.clone()
        if done.any():
            self.target[done] = self._sample(int(done.sum()))
            self.t[done] = 0
        info = {"final_obs": final_obs, "reward_terms": {"distance": rewards}}
        return self.target.clone(), rewards, terminated, truncated, info


# -- GAE ------------------------------------------------------------------------------------------

def test_compute_gae_by_hand():
    # gamma 0.9, lambda 0.8; agent 0 ends an episode at step 1, agent 1 never does.
    rewards = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    values = torch.tensor([[0.5, 0.5], [1.0, 1.0], [1.5, 1.5]])
    dones = torch.tensor([[False, False], [True, False], [False, False]])
    last_value = torch.tensor([2.0, 2.0])
    adv, ret = compute_gae(rewards, values, dones, last_value, gamma=0.9, lam=0.8)
    # agent 0:  d2 = 3 + 0.9*2.0 - 1.5 = 3.3            A2 = 3.3
    #           d1 = 2 + 0 (done) - 1.0 = 1.0           A1 = 1.0 (no look past the done)
    #           d0 = 1 + 0.9*1.0 - 0.5 = 1.4            A0 = 1.4 + 0.72*1.0 = 2.12
    # agent 1:  A2 = 3.3
    #           d1 = 2 + 0.9*1.5 - 1.0 = 2.35           A1 = 2.35 + 0.72*3.3 = 4.726
    #           d0 = 1.4                                A0 = 1.4 + 0.72*4.726 = 4.80272
    expected_adv = torch.tensor([[2.12, 4.80272], [1.0, 4.726], [3.3, 3.3]])
    torch.testing.assert_close(adv, expected_adv)
    torch.testing.assert_close(ret, expected_adv + values)  # [[2.62, 5.30272], [2.0, 5.726], [4.8, 4.8]]


def test_compute_gae_lambda_one_is_discounted_return():
    rewards = torch.tensor([1.0, 0.0, 2.0])
    values = torch.tensor([0.3, -0.2, 0.7])
    _, ret = compute_gae(rewards, values, torch.zeros(3, dtype=torch.bool), torch.tensor(5.0), 0.5, 1.0)
    # G2 = 2 + 0.5*5 = 4.5; G1 = 0 + 0.5*4.5 = 2.25; G0 = 1 + 0.5*2.25 = 2.125
    torch.testing.assert_close(ret, torch.tensor([2.125, 2.25, 4.5]))


# -- truncation bootstrapping ---------------------------------------------------------------------

def test_truncated_step_gets_gamma_times_value_of_final_obs():
    cfg = PPOConfig(num_steps=2, gamma=0.9)
    ppo = PPO(obs_dim=3, act_dim=3, num_agents=4, config=cfg, seed=1)
    obs = torch.randn(4, 3)
    ppo.act(obs)
    final_obs = torch.randn(4, 3) * 3
    rewards = torch.tensor([1.0, 2.0, 3.0, 4.0])
    terminated = torch.tensor([False, True, False, True])
    truncated = torch.tensor([False, False, True, True])  # agent 3: both -> a termination
    ppo.process_env_step(rewards, terminated, truncated, final_obs)
    with torch.no_grad():
        v_final = ppo.model.value(ppo.obs_rms.normalize(final_obs))
    stored = ppo.buffer.rewards[0]
    assert stored[0] == 1.0 and stored[1] == 2.0 and stored[3] == 4.0
    torch.testing.assert_close(stored[2], 3.0 + 0.9 * v_final[2])
    assert ppo.buffer.dones[0].tolist() == [False, True, True, True]
    assert abs(float(v_final[2])) > 1e-3  # the check would be vacuous with V = 0

    # the second step, then GAE: the truncated agent's return at step 0 is r + gamma V(final)
    ppo.act(obs)
    ppo.process_env_step(torch.zeros(4), torch.zeros(4, dtype=torch.bool), torch.zeros(4, dtype=torch.bool))
    ppo.compute_returns(obs)
    buf = ppo.buffer
    lam = cfg.gae_lambda
    # step 0 of agent 2 is done: A0 = r0' - V0, where r0' = 3 + 0.9 V(final)
    torch.testing.assert_close(buf.advantages[0, 2], stored[2] - buf.values[0, 2])
    # agent 0 is not done at step 0: its advantage does look one step ahead
    d1 = buf.rewards[1, 0] + 0.9 * ppo.model.value(ppo.normalize(obs))[0].detach() - buf.values[1, 0]
    d0 = buf.rewards[0, 0] + 0.9 * buf.values[1, 0] - buf.values[0, 0]
    torch.testing.assert_close(buf.advantages[0, 0], d0 + 0.9 * lam * d1)


def test_truncation_without_final_obs_is_an_error():
    ppo = PPO(3, 3, 2, PPOConfig(num_steps=1))
    ppo.act(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="final_obs"):
        ppo.process_env_step(torch.zeros(2), torch.zeros(2, dtype=torch.bool), torch.ones(2, dtype=torch.bool))


def test_call_order_is_enforced():
    ppo = PPO(3, 3, 2, PPOConfig(num_steps=1))
    with pytest.raises(RuntimeError):
        ppo.process_env_step(torch.zeros(2), torch.zeros(2, dtype=torch.bool), torch.zeros(2, dtype=torch.bool))
    ppo.act(torch.zeros(2, 3))
    with pytest.raises(RuntimeError):
        ppo.act(torch.zeros(2, 3))
    with pytest.raises(RuntimeError):
        ppo.update()


# -- learning -------------------------------------------------------------------------------------

def train(cfg: PPOConfig, updates: int, seed: int = 0, env: TargetEnv | None = None):
    env = env or TargetEnv(num_agents=64, horizon=16)
    ppo = PPO.for_env(env, cfg, seed=seed)
    obs = env.reset(seed)
    history = []
    for _ in range(updates):
        obs = rollout(env, ppo, obs)
        history.append(ppo.update())
    return ppo, history


LEARN_CFG = PPOConfig(num_steps=16, num_minibatches=4)  # defaults otherwise: lr 3e-4, 3 epochs


@pytest.mark.parametrize("learning_rate, should_learn", [(3e-4, True), (0.0, False)])
def test_ppo_improves_return(learning_rate, should_learn):
    """Mean reward starts near -2 (zero mean, std 0.6); the optimum is ~0. Learning must close at
    least half the gap in 20 updates; the lr=0 control (no learning) must not, so the bar is real."""
    cfg = PPOConfig(**{**LEARN_CFG.__dict__, "learning_rate": learning_rate})
    _, hist = train(cfg, updates=20)
    start = hist[0]["rollout_reward"]
    end = np.mean([h["rollout_reward"] for h in hist[-3:]])
    assert start < -1.5
    learned = end > start / 2
    assert learned == should_learn, (start, end)
    for h in hist:
        assert all(np.isfinite(h[k]) for k in ("policy_loss", "value_loss", "entropy", "approx_kl"))
    assert hist[-1]["episode_length"] == 16.0
    assert hist[-1]["reward/distance"] == pytest.approx(hist[-1]["rollout_reward"], rel=1e-5)


@pytest.mark.parametrize("learning_rate, should_learn", [(3e-4, True), (0.0, False)])
def test_residual_policy_starts_as_its_base_and_learns_the_correction(learning_rate, should_learn):
    """A residual learner's mean is base + actor: it starts exactly at the base actions, and in 6
    updates PPO closes most of the gap between a wrong base (target / 2) and the target (later the
    noisy policy's optimum drifts from the target where actions clip, the documented bias); the
    lr=0 control does not move."""
    env = TargetEnv(num_agents=64, horizon=16)
    cfg = PPOConfig(**{**LEARN_CFG.__dict__, "residual": True, "learning_rate": learning_rate})
    ppo = PPO.for_env(env, cfg, seed=0)
    obs = env.reset(0)
    np.testing.assert_array_equal(ppo.act_deterministic(obs, obs / 2).numpy(), (obs / 2).numpy())
    with pytest.raises(ValueError, match="needs the base"):
        ppo.act_deterministic(obs)
    with pytest.raises(ValueError, match="not residual"):
        PPO.for_env(env, LEARN_CFG).act_deterministic(obs, obs / 2)

    def base(env, obs):
        return obs / 2

    def gap(obs):
        return float(((ppo.act_deterministic(obs, obs / 2) - obs) ** 2).sum(-1).mean())

    start_gap = gap(obs)
    for _ in range(6):
        obs = rollout(env, ppo, obs, base=base)
        ppo.update()
    assert (gap(obs) < start_gap / 3) == should_learn, (start_gap, gap(obs))


def test_terminations_and_metrics():
    cfg = PPOConfig(num_steps=8, num_minibatches=2, update_epochs=2, target_kl=1e-9, normalize_rewards=True,
                    anneal_lr=True, total_updates=4)
    _, hist = train(cfg, updates=2, env=TargetEnv(num_agents=16, horizon=100, terminate_below=-2.5))
    m = hist[0]
    # the first minibatch has ratio 1 (KL 0); after one optimiser step the KL exceeds 1e-9
    assert m["early_stopped"] == 1.0 and m["minibatch_steps"] == 2.0
    assert hist[1]["learning_rate"] == pytest.approx(3e-4 * 0.75)
    assert 0.0 <= m["clip_fraction"] <= 1.0
    assert np.isfinite(m["episode_return"])  # some agents terminated within the first rollout
    assert {"explained_variance", "value_loss", "entropy", "old_approx_kl"} <= m.keys()


# -- normaliser -----------------------------------------------------------------------------------

def test_running_mean_std_matches_numpy_in_chunks():
    rng = np.random.default_rng(0)
    data = rng.normal(loc=[3.0, -1.0, 100.0], scale=[0.1, 5.0, 20.0], size=(1000, 3))
    rms = RunningMeanStd(3)
    start = 0
    for size in (1, 7, 100, 2, 390, 500):
        rms.update(torch.from_numpy(data[start:start + size]).float() if size == 7 else data[start:start + size])
        start += size
    assert start == 1000 and rms.count == 1000
    ref_data = data.copy()
    ref_data[1:8] = data[1:8].astype(np.float32)  # the chunk fed as float32
    np.testing.assert_allclose(rms.mean.numpy(), ref_data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(rms.var.numpy(), ref_data.var(0), rtol=1e-10)
    z = rms.normalize(torch.from_numpy(data).float())
    assert z.dtype == torch.float32
    np.testing.assert_allclose(z.mean(0).numpy(), 0.0, atol=1e-4)
    big = rms.normalize(torch.tensor([[1e6, 1e6, 1e6]]))
    assert big.max() == 10.0

    other = RunningMeanStd(3)
    other.load_state_dict(rms.state_dict())
    assert torch.equal(other.mean, rms.mean) and torch.equal(other.var, rms.var) and other.count == 1000


# -- checkpoints ----------------------------------------------------------------------------------

def test_checkpoint_round_trip_resumes_identically(tmp_path):
    cfg = PPOConfig(num_steps=8, num_minibatches=2, update_epochs=2, normalize_rewards=True)
    env = TargetEnv(num_agents=16, horizon=5)
    ppo = PPO.for_env(env, cfg, seed=3)
    obs = env.reset(3)
    obs = rollout(env, ppo, obs)
    ppo.update()
    path = save_checkpoint(tmp_path / "run" / "ckpt.npz", ppo, {"iteration": 1, "note": "x"})
    assert path.is_file() and path.with_suffix(".json").is_file()
    with np.load(path, allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)

    clone = PPO.for_env(env, cfg, seed=99)  # different init and RNG until loaded
    assert load_checkpoint(path, clone) == ({"iteration": 1, "note": "x"}, {})
    for (name, a), (_, b) in zip(ppo.model.state_dict().items(), clone.model.state_dict().items()):
        assert torch.equal(a, b), name
    s_a, s_b = ppo.optimizer.state_dict(), clone.optimizer.state_dict()
    assert s_a["param_groups"] == s_b["param_groups"]
    assert s_a["state"].keys() == s_b["state"].keys() and len(s_a["state"]) > 0
    for k in s_a["state"]:
        for key in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(s_a["state"][k][key], s_b["state"][k][key]), (k, key)
    assert torch.equal(ppo.obs_rms.mean, clone.obs_rms.mean) and ppo.obs_rms.count == clone.obs_rms.count
    assert clone.num_updates == 1 and clone.global_step == ppo.global_step

    # continuing both from the same env state gives the same update, bit for bit
    env_state = (env.gen.get_state(), env.target.clone(), env.t.clone())
    m_a = (rollout(env, ppo, obs), ppo.update())[1]
    env.gen.set_state(env_state[0])
    env.target, env.t = env_state[1], env_state[2]
    m_b = (rollout(env, clone, obs), clone.update())[1]
    assert m_a == m_b or all(m_a[k] == m_b[k] or (np.isnan(m_a[k]) and np.isnan(m_b[k])) for k in m_a)
    for a, b in zip(ppo.model.parameters(), clone.model.parameters()):
        assert torch.equal(a, b)


def test_checkpoint_keeps_other_states_with_the_learner(tmp_path):
    env = TargetEnv(num_agents=4)
    ppo = PPO.for_env(env, PPOConfig(num_steps=2))
    rng = np.random.default_rng(5)
    rng.random(3)
    disc = {"w": torch.arange(6.0).reshape(2, 3), "counts": np.array([7, 8]), "steps": (1, 2.5),
            "by_id": {0: {"m": torch.ones(2)}}, "rng": rng.bit_generator.state}
    path = save_checkpoint(tmp_path / "c.npz", ppo, {"update": 3}, states={"discriminator": disc})
    extra, states = load_checkpoint(path, PPO.for_env(env, PPOConfig(num_steps=2)))
    got = states["discriminator"]
    assert extra == {"update": 3} and list(states) == ["discriminator"]
    assert torch.equal(got["w"], disc["w"]) and np.array_equal(got["counts"], disc["counts"])
    assert got["steps"] == (1, 2.5) and torch.equal(got["by_id"][0]["m"], torch.ones(2))
    again = np.random.default_rng(0)
    again.bit_generator.state = got["rng"]  # a numpy RNG state, as JSON, continues the same stream
    assert again.random() == rng.random()
    with pytest.raises(ValueError, match="ppo"):
        save_checkpoint(tmp_path / "d.npz", ppo, {}, states={"ppo": {}})


def test_a_checkpoint_of_the_previous_layout_is_refused_in_one_line(tmp_path):
    from cbil_taichi.learn.ppo import CHECKPOINT_FORMAT
    from cbil_taichi.weights import write_weights

    env = TargetEnv(num_agents=4)
    ppo = PPO.for_env(env, PPOConfig(num_steps=2))
    write_weights(tmp_path / "old.npz", {"ppo/model/w": np.zeros(2)}, {"state": {}, "extra": {}},
                  format=CHECKPOINT_FORMAT, version=2)
    with pytest.raises(UserError, match="format version 2.*without --resume") as exc:
        load_checkpoint(tmp_path / "old.npz", ppo)
    assert "\n" not in str(exc.value)


def test_checkpoint_errors_are_user_errors(tmp_path):
    env = TargetEnv(num_agents=4)
    ppo = PPO.for_env(env, PPOConfig(num_steps=2))
    path = save_checkpoint(tmp_path / "c.npz", ppo, {})

    with pytest.raises(UserError, match="not found"):
        load_checkpoint(tmp_path / "missing.npz", ppo)
    with pytest.raises(UserError, match="must end in .npz"):
        save_checkpoint(tmp_path / "c.pt", ppo, {})
    # other network size
    wide = PPO(3, 3, 4, PPOConfig(num_steps=2, hidden=(64, 64)))
    with pytest.raises(UserError, match="does not fit"):
        load_checkpoint(path, wide)
    # an npz from a different save than its JSON
    with torch.no_grad():
        ppo.model.log_std.add_(0.5)
    other = save_checkpoint(tmp_path / "d.npz", ppo, {})
    path.write_bytes(other.read_bytes())
    with pytest.raises(UserError, match="do not match"):
        load_checkpoint(path, ppo)
    # truncated npz
    path.write_bytes(other.read_bytes()[:100])
    with pytest.raises(UserError, match="do not match"):
        load_checkpoint(path, ppo)
    # an unreadable npz whose hash was updated to match
    garbage = b"PK not a zip archive"
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["npz_sha256"] = hashlib.sha256(garbage).hexdigest()
    path.write_bytes(garbage)
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(UserError, match="cannot be read"):
        load_checkpoint(path, ppo)
    # corrupt JSON
    other.with_suffix(".json").write_text("{not json")
    with pytest.raises(UserError, match="not valid JSON") as exc:
        load_checkpoint(other, ppo)
    assert "\n" not in str(exc.value)
    with pytest.raises(TypeError):
        save_checkpoint(tmp_path / "e.npz", ppo, {"bad": object()})
    assert not (tmp_path / "e.npz").exists() and not (tmp_path / "e.json").exists()
    json.loads(path.with_suffix(".json").read_text())  # untouched by the failed saves


# -- teacher-imitation loss (kickstarting) --------------------------------------------------------

def test_teacher_loss_pulls_the_policy_to_the_teacher_and_zero_weight_does_not():
    """With a strong teacher weight and no learning signal from the reward (lr on the same loss),
    the mean action moves to a teacher that always answers 0.5; without the weight it stays put."""
    def run(coef):
        cfg = PPOConfig(num_steps=16, num_minibatches=4, teacher_coef=coef, learning_rate=1e-3)
        env = TargetEnv(num_agents=64, horizon=16)
        ppo = PPO.for_env(env, cfg, seed=0)
        obs = env.reset(0)
        teacher = (lambda env, obs: torch.full((obs.shape[0], 3), 0.5)) if coef > 0 else None
        hist = []
        for _ in range(15):
            obs = rollout(env, ppo, obs, teacher)
            hist.append(ppo.update())
        probe = torch.rand(256, 3) * 2 - 1
        return ppo.act_deterministic(probe), hist

    mean, hist = run(50.0)
    assert (mean - 0.5).abs().mean() < 0.1
    assert hist[-1]["teacher_loss"] < 0.2 * hist[0]["teacher_loss"]
    free, free_hist = run(0.0)
    assert (free - 0.5).abs().mean() > 0.2  # the reward alone wants the target, not 0.5
    assert free_hist[-1]["teacher_loss"] == 0.0


def test_teacher_loss_needs_teacher_actions_every_step():
    env = TargetEnv(num_agents=8, horizon=16)
    ppo = PPO.for_env(env, PPOConfig(num_steps=4, num_minibatches=1, teacher_coef=1.0))
    rollout(env, ppo, env.reset(0))  # no teacher given
    with pytest.raises(RuntimeError, match="record_teacher"):
        ppo.update()
    with pytest.raises(RuntimeError, match="teacher_coef > 0"):
        plain = PPO.for_env(env, PPOConfig(num_steps=4))
        plain.act(env.reset(0))
        plain.record_teacher(torch.zeros(8, 3))
    with pytest.raises(ValueError, match="teacher_coef"):
        PPOConfig(teacher_coef=-1.0)


def test_executed_teacher_loss_ignores_differences_the_clip_removes():
    from cbil_taichi.learn.ppo import teacher_imitation_loss

    mean = torch.tensor([[3.0, -2.5, 0.2], [0.5, -3.0, 2.0]])
    teacher = torch.tensor([[1.0, -1.0, 0.0], [1.0, 1.0, -1.0]])
    # row 1: the first two clip to the teacher's saturated actions; only 0.2 - 0 remains
    # row 2: 0.5 vs 1 (not saturated past), -3 vs +1 and 2 vs -1 (opposite sides) all count
    expected = (0.2 ** 2 + 0.5 ** 2 + 4.0 ** 2 + 3.0 ** 2) / 6
    assert teacher_imitation_loss(mean, teacher, "executed").item() == pytest.approx(expected)
    assert teacher_imitation_loss(mean, teacher, "mse").item() == pytest.approx(
        float((mean - teacher).square().mean()))
    with pytest.raises(ValueError, match="teacher_loss"):
        PPOConfig(teacher_loss="huber")
