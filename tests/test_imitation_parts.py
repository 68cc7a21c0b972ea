"""The pieces of CBIL's imitation stage on hand-checkable inputs: D's gradient penalty and
objective, the replay buffer, the elbow and cluster weights, the style reward map and StyleReward's
clip bookkeeping."""

import numpy as np
import pytest
import torch
from torch import nn

from cbil_taichi.learn.clustering import ImplicitStateClusters, elbow
from cbil_taichi.learn.discriminator import (Discriminator, DiscriminatorConfig, DiscriminatorLearner,
                                             TransitionReplay, discriminator_loss, gradient_penalty)
from cbil_taichi.learn.style import StyleReward, style_reward_map


class Linear(nn.Module):
    def __init__(self, w, b=0.0):
        super().__init__()
        self.w = torch.tensor(w, dtype=torch.float32)
        self.b = b

    def forward(self, x):
        return x @ self.w + self.b


def test_gradient_penalty_of_a_linear_discriminator_is_its_squared_weight_norm():
    model = Linear([3.0, -4.0, 0.0])
    x = torch.randn(16, 3)
    assert float(gradient_penalty(model, x).detach()) == pytest.approx(25.0)


def test_gradient_penalty_of_a_quadratic_is_the_mean_squared_gradient():
    class Quad(nn.Module):
        def forward(self, x):
            return 0.5 * x.square().sum(-1)   # gradient = x

    x = torch.tensor([[1.0, 2.0], [0.0, 3.0]])
    assert float(gradient_penalty(Quad(), x).detach()) == pytest.approx((5.0 + 9.0) / 2)


def test_discriminator_shape_and_loss_at_zero_logits():
    d = Discriminator(200, (128, 32))
    assert [m.out_features for m in d.modules() if isinstance(m, nn.Linear)] == [128, 32, 1]
    assert d(torch.zeros(5, 200)).shape == (5,)
    model = Linear([0.0, 0.0])
    loss, metrics = discriminator_loss(model, torch.randn(8, 2), torch.randn(8, 2), w_gp=0.0)
    assert float(loss) == pytest.approx(2 * np.log(2), rel=1e-5)   # -log 0.5 twice
    assert metrics["disc_gp"] == 0.0


def test_discriminator_learns_to_separate_and_accuracy_is_logged():
    rng = np.random.default_rng(0)
    ref = rng.normal(2.0, 0.3, (400, 4)).astype(np.float32)
    pol = rng.normal(-2.0, 0.3, (400, 4)).astype(np.float32)
    learner = DiscriminatorLearner(ref, DiscriminatorConfig(learning_rate=3e-3, steps_per_update=30), seed=0)
    for _ in range(5):
        m = learner.update(pol)
    assert m["disc_acc_reference"] > 0.9 and m["disc_acc_policy"] > 0.9
    assert learner.probability(ref[:50]).mean() > 0.8 > 0.2 > learner.probability(pol[:50]).mean()
    assert learner.replay.size == 5 * 400


def test_input_noise_keeps_d_from_separating_close_samples():
    # reference and policy 0.4 reference-stds apart: clean D separates them, D trained under
    # instance noise of 2 stds cannot, and its probabilities stay near 1/2
    rng = np.random.default_rng(2)
    ref = rng.normal(0.0, 1.0, (400, 4)).astype(np.float32)
    pol = ref + np.float32(0.4)
    out = {}
    for noise in (0.0, 2.0):
        cfg = DiscriminatorConfig(learning_rate=3e-3, steps_per_update=40, w_gp=0.0, input_noise=noise)
        learner = DiscriminatorLearner(ref, cfg, seed=0)
        for _ in range(8):
            learner.update(pol)
        out[noise] = learner.probability(ref).mean() - learner.probability(pol).mean()
    assert out[0.0] > 0.1
    assert abs(out[2.0]) < 0.5 * out[0.0]
    with pytest.raises(ValueError, match="input_noise"):
        DiscriminatorConfig(input_noise=-1.0)


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_discriminator_state_round_trip(noise, tmp_path):
    rng = np.random.default_rng(1)
    ref = rng.normal(size=(64, 6)).astype(np.float32)
    a = DiscriminatorLearner(ref, DiscriminatorConfig(steps_per_update=2, batch_size=16, input_noise=noise), seed=3)
    a.update(rng.normal(size=(20, 6)))
    b = DiscriminatorLearner(ref, DiscriminatorConfig(steps_per_update=2, batch_size=16, input_noise=noise), seed=9)
    from cbil_taichi.weights import read_state, write_state

    write_state(tmp_path / "d.npz", {"discriminator": a.state_dict()}, {}, format="test", version=1)
    b.load_state_dict(read_state(tmp_path / "d.npz", format="test", version=1, what="d", fix="-")[0]["discriminator"])
    x = rng.normal(size=(10, 6)).astype(np.float32)
    np.testing.assert_array_equal(a.probability(x), b.probability(x))
    recent = rng.normal(size=(20, 6))
    a.update(recent)
    b.update(recent)
    np.testing.assert_allclose(a.probability(x), b.probability(x), rtol=1e-6)


def test_replay_buffer_overwrites_the_oldest():
    buf = TransitionReplay(4, 1)
    buf.push(np.arange(3)[:, None])
    buf.push(np.arange(3, 6)[:, None])
    assert buf.size == 4 and sorted(buf.data[:, 0].tolist()) == [2, 3, 4, 5]
    assert set(buf.sample(50, np.random.default_rng(0))[:, 0].tolist()) <= {2, 3, 4, 5}


def test_elbow_picks_three_on_three_separated_blobs():
    rng = np.random.default_rng(0)
    centres = np.array([[0, 0, 0, 0], [10, 0, 0, 0], [0, 10, 0, 0]], float)
    counts = [300, 200, 100]
    x = np.concatenate([c + rng.normal(0, 0.5, (n, 4)) for c, n in zip(centres, counts)])
    clusters = ImplicitStateClusters.fit(x, components=2, seed=0)
    assert clusters.k == 3
    assert clusters.frequencies.sum() == pytest.approx(1.0)
    assert sorted(clusters.frequencies.tolist()) == pytest.approx([1 / 6, 2 / 6, 3 / 6])
    assert clusters.reward_weights.max() == 1.0
    # the assignment of new points follows the blob they come from
    labels = clusters.assign(centres + 0.1)
    assert len(set(labels.tolist())) == 3
    w = clusters.reward_weights[labels]
    assert w.tolist() == pytest.approx([1.0, 2 / 3, 1 / 3])


def test_elbow_rule_and_cluster_round_trip():
    assert elbow(np.array([100.0, 99.0, 98.5, 98.0])) == 1      # no knee: one group
    assert elbow(np.array([5.0])) == 1
    x = np.random.default_rng(0).normal(size=(300, 5))
    clusters = ImplicitStateClusters.fit(x, seed=0, k=2)
    assert clusters.k == 2
    again = ImplicitStateClusters.from_arrays(clusters.arrays())
    np.testing.assert_array_equal(again.assign(x[:20]), clusters.assign(x[:20]))
    assert elbow(np.array([100.0, 10.0, 9.0, 8.5, 8.0])) == 2


def test_style_reward_rises_with_d_and_stays_in_0_1():
    d = np.linspace(0.0, 1.0, 11)
    r = style_reward_map(d)
    assert np.all(np.diff(r) > 0) and r[0] == 0.0 and r[-1] == pytest.approx(1.0)
    # the paper's r^S = -log(1 - w D) mapped by the complement of its printed map
    rs = -np.log(1 - 0.5 * 0.6)
    assert style_reward_map(0.6, 0.5) == pytest.approx(1 - 2 / (1 + np.exp(rs)))
    assert style_reward_map(0.6, 0.5) < style_reward_map(0.6, 1.0)


class FakeRenderer:
    """Frame of env e at step t: all pixels = (t + e) % 2, so clips are distinguishable."""

    def __init__(self):
        self.t = 0

    def render_school(self, school):
        f = np.zeros((school.num_envs, 4, 4), bool)
        f[:, 0, 0] = True
        f[:, 1, 1] = (self.t % 3) == 0
        self.t += 1
        return f


class FakeMVAE:
    def __init__(self):
        self.calls = []

    def encode(self, clips):
        self.calls.append(len(clips))
        return clips.reshape(len(clips), -1)[:, :2].astype(np.float32) + len(self.calls)


class FakeEnv:
    def __init__(self, envs):
        self.school = type("S", (), {"num_envs": envs})()
        self.env_steps = np.zeros(envs, np.int64)


def test_style_reward_encodes_once_per_clip_and_scores_only_within_an_episode():
    ref = np.random.default_rng(0).normal(size=(50, 4)).astype(np.float32)
    learner = DiscriminatorLearner(ref, DiscriminatorConfig(steps_per_update=1, batch_size=8))
    mvae = FakeMVAE()
    style = StyleReward(mvae, learner, FakeRenderer(), num_envs=3, agents_per_env=2, frames=5)
    env = FakeEnv(3)
    env.env_steps[:] = [3, 7, 11]        # staggered, as SchoolEnv starts them
    for step in range(10):
        r = style(env)
        assert r.shape == (6,) and r.dtype == torch.float32
        env.env_steps += 1
        if step == 6:
            env.env_steps[1] = 0         # env 1 laid out afresh after step 6
    assert mvae.calls == [3, 2]          # one batch per clip boundary; env 1's broken clip dropped
    m = style.update()
    assert m["style_transitions"] == 2   # envs 0 and 2 have (z_0, z_1); env 1 none
    assert 0.0 < m["style_reward"] < 1.0
    held = r.numpy().reshape(3, 2)
    assert np.all(held[:, 0] == held[:, 1])   # one reward per environment, shared by its fish


class FakePositions:
    """school.pos of a FakeEnv: every fish moves +x by its env's index + 1 (metres a step)."""

    def __init__(self, envs, fish):
        self.envs, self.fish, self.t = envs, fish, 0

    def to_numpy(self):
        self.t += 1
        p = np.zeros((self.envs, self.fish, 3), np.float32)
        p[:, :, 0] = self.t * (np.arange(self.envs)[:, None] + 1.0)
        return p.reshape(-1, 3)


def test_style_reward_with_motion_scores_latents_and_motion_clusters_the_latents():
    from cbil_taichi.learn.clustering import ImplicitStateClusters

    seen = []

    def motion(positions):            # [B, T, N, 3] -> one feature: the mean step of the clip
        seen.append(positions.shape)
        return np.diff(positions[..., 0], axis=1).mean(axis=(1, 2))[:, None].astype(np.float32)

    rng = np.random.default_rng(0)
    ref = rng.normal(size=(60, 6)).astype(np.float32)                   # z_prev, z (2 + 2), m_prev, m
    clusters = ImplicitStateClusters.fit(ref[:, :4], k=2)
    learner = DiscriminatorLearner(ref, DiscriminatorConfig(steps_per_update=1, batch_size=8))
    style = StyleReward(FakeMVAE(), learner, FakeRenderer(), num_envs=2, agents_per_env=3, frames=5,
                        clusters=clusters, motion=motion)
    env = FakeEnv(2)
    env.school.pos = FakePositions(2, 3)
    for _ in range(10):
        style(env)
        env.env_steps += 1
    assert seen == [(2, 5, 3, 3), (2, 5, 3, 3)]
    trans = style.pending[0]
    assert trans.shape == (2, 6)
    np.testing.assert_allclose(trans[:, 4:], [[1.0, 1.0], [2.0, 2.0]])   # each env's own speed, both clips
    np.testing.assert_array_equal(style.weight_of(trans), style.weights[clusters.assign(trans[:, :4])])
