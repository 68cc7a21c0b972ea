"""MVAE: shapes, masking, KL, learning, determinism, checkpoints, motion in z, and the CLI."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from cbil_taichi.errors import UserError
from cbil_taichi.mvae import checkpoint as ckpt
from cbil_taichi.mvae.model import (MaskedVideoAutoEncoder, MVAEConfig, active_dimensions, active_units,
                                   kl_per_dim)
from cbil_taichi.video.clips import ClipSet

torch.set_num_threads(1)  # 2 threads on a shared 2-core machine can be 50x slower (OpenMP waits)

# 32 x 32 frames, 80 tokens: fast enough to train inside a test
TINY = dict(height=32, width=32, embed_dim=32, depth=1, heads=2, mlp_ratio=2.0, decoder_dim=32,
            decoder_depth=1, decoder_heads=2, latent_dim=16)


def blob_clips(n, size=32, frames=10, seed=0, direction=None, radius=(2.5, 4.5), speed=(1.5, 2.5)):
    """Binary clips of 1-2 discs moving horizontally (direction 0 = left, 1 = right); returns (clips, dirs)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size]
    clips = np.zeros((n, frames, size, size), bool)
    dirs = rng.integers(0, 2, n) if direction is None else np.full(n, direction)
    for i in range(n):
        for _ in range(rng.integers(1, 3)):
            r = rng.uniform(*radius)
            v = rng.uniform(*speed) * (1 if dirs[i] else -1)
            cy = rng.uniform(r, size - r)
            cx = rng.uniform(size * 0.5 - 4, size * 0.5 + 4) - v * frames / 2
            for t in range(frames):
                clips[i, t] |= (yy - cy) ** 2 + (xx - cx - v * t) ** 2 < r * r
    return clips, dirs


def tiny_model(seed=0, **over):
    torch.manual_seed(seed)
    return MaskedVideoAutoEncoder(MVAEConfig(**{**TINY, **over}))


def test_config_defaults_and_tokens():
    cfg = MVAEConfig()
    assert (cfg.frames, cfg.height, cfg.width, cfg.latent_dim) == (10, 64, 64, 100)
    assert cfg.grid == (5, 8, 8) and cfg.num_tokens == 320 and cfg.num_masked == 160
    assert cfg.beta == 0.5 and cfg.mask_ratio == 0.5
    with pytest.raises(UserError):
        MVAEConfig(embed_dim=30, heads=4)
    with pytest.raises(UserError):
        MVAEConfig.from_json('{"no_such_key": 1}')
    assert MVAEConfig.from_dict(cfg.to_dict()) == cfg


def test_shapes_default_size():
    model = MaskedVideoAutoEncoder()
    clips = np.random.default_rng(0).random((3, 10, 64, 64)) < 0.1
    z = model.encode(clips)
    assert z.shape == (3, 100) and z.dtype == np.float32
    p = model.decode(z)
    assert p.shape == (3, 10, 64, 64) and p.min() >= 0 and p.max() <= 1
    model.train()
    out = model.loss(clips)
    for key in ("total", "recon", "kl", "recon_bce", "recon_mse", "active_dims"):
        assert key in out and torch.isfinite(torch.as_tensor(out[key], dtype=torch.float32))
    assert out["total"].requires_grad
    assert torch.isclose(out["total"], out["recon"] + 0.5 * out["kl"])
    assert torch.is_tensor(model.encode(torch.from_numpy(clips)))
    with pytest.raises(UserError):
        model.encode(np.zeros((2, 8, 64, 64), bool))


def test_conv_decoder_reconstructs_every_pixel():
    model = tiny_model(decoder="conv", decoder_dim=16)
    clips = blob_clips(4)[0]
    p = model.decode(model.encode(clips))
    assert p.shape == clips.shape and 0 <= p.min() and p.max() <= 1
    model.train()
    model.loss(clips)["total"].backward()
    with pytest.raises(UserError, match="power of 2"):
        MVAEConfig(decoder="conv", patch=6, height=60, width=60)


def test_spatial_pool_keeps_where_the_tokens_are():
    """pool="spatial": each patch position's mean over time, masked tokens left out, feeds z."""
    model = tiny_model(pool="spatial")
    _, gh, gw = model.config.grid
    tokens = torch.randn(2, model.config.num_tokens, 5)
    full = model._spatial_pool(tokens, None)
    assert torch.allclose(full, tokens.reshape(2, -1, gh * gw, 5).mean(dim=1), atol=1e-6)
    # only the first time step visible: each position gets exactly that token
    idx = torch.arange(gh * gw).expand(2, -1)
    assert torch.allclose(model._spatial_pool(tokens[:, : gh * gw], idx), tokens[:, : gh * gw])
    clips = blob_clips(4)[0]
    assert model.encode(clips).shape == (4, model.config.latent_dim)
    model.train()
    model.loss(clips)["total"].backward()
    with pytest.raises(UserError, match="pool"):
        MVAEConfig(pool="max")


def test_patchify_roundtrip():
    model = tiny_model()
    x = torch.rand(2, 10, 32, 32)
    assert torch.equal(model.unpatchify(model.patchify(x)), x)


def test_exactly_half_the_tokens_masked_in_training():
    model = tiny_model().train()
    clips = torch.from_numpy(blob_clips(8)[0]).float()
    out = model(clips)
    mask = out["mask"]
    n = model.config.num_tokens
    assert mask.shape == (8, n)
    assert (mask.sum(dim=1) == n // 2).all()
    assert not torch.equal(mask[0], mask[1])  # a fresh pattern per clip
    assert abs(model.mask_pixels(mask).float().mean().item() - 0.5) < 1e-6
    # masked tubelets really are hidden: changing them leaves the posterior unchanged
    hidden = model.mask_pixels(mask)
    noisy = torch.where(hidden, 1.0 - clips, clips)
    with torch.no_grad():
        a = model.encode_stats(clips, mask)
        b = model.encode_stats(noisy, mask)
    assert torch.allclose(a[0], b[0], atol=1e-5) and torch.allclose(a[1], b[1], atol=1e-5)
    # the decoder still produces every pixel of every frame
    assert out["logits"].shape == clips.shape
    # eval mode: no mask
    assert model.eval()(clips)["mask"] is None


def test_kl_closed_form():
    mu, logvar = torch.ones(4, 100), torch.zeros(4, 100)
    assert torch.allclose(kl_per_dim(mu, logvar), torch.full((4, 100), 0.5))
    mu, logvar = torch.randn(5, 7), torch.randn(5, 7)
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mu, (0.5 * logvar).exp()),
                                            torch.distributions.Normal(0.0, 1.0))
    assert torch.allclose(kl_per_dim(mu, logvar), ref, atol=1e-5)
    # the loss sums KL over dims and averages over clips
    model = tiny_model().eval()
    clips = torch.from_numpy(blob_clips(4)[0]).float()
    mu, logvar = model.encode_stats(clips)
    assert torch.allclose(model.loss(clips)["kl"], kl_per_dim(mu, logvar).sum(1).mean())


def _train_steps(model, x, steps, lr=3e-3, batch=32):
    opt = torch.optim.AdamW(model.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for step in range(steps):
        start = (step * batch) % len(x)
        out = model.loss(x[start:start + batch], generator=gen)
        opt.zero_grad()
        out["total"].backward()
        opt.step()
        losses.append(out["total"].item())
    return losses


def test_loss_falls_on_moving_blobs():
    clips, _ = blob_clips(256, seed=1)
    x = torch.from_numpy(clips).float()
    # from scratch (every pixel at p = 0.5) the loss falls steeply ...
    losses = _train_steps(tiny_model(seed=1).train(), x, 30)
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5]), losses
    # ... and from the per-pixel-rate start (the training default) it still falls: z is being used
    model = tiny_model(seed=1).train()
    model.set_output_bias(clips.mean())
    losses = _train_steps(model, x, 30)
    assert np.mean(losses[-5:]) < 0.9 * np.mean(losses[:5]), losses


def test_encode_is_deterministic():
    model = tiny_model().train()
    clips = blob_clips(20)[0]
    a = model.encode(clips)
    b = model.encode(clips, batch_size=7)
    assert model.training  # mode restored
    np.testing.assert_allclose(a, b, atol=1e-5)
    np.testing.assert_array_equal(a, model.encode(clips))
    np.testing.assert_array_equal(a, model.encode(torch.from_numpy(clips)).numpy())


def test_bfloat16_encoding_is_close_to_float32():
    model = tiny_model()
    clips = blob_clips(20)[0]
    exact = model.encode(clips)
    half = model.encode(clips, precision="bfloat16")
    assert half.dtype == np.float32 and half.shape == exact.shape
    assert np.linalg.norm(half - exact) <= 0.05 * np.linalg.norm(exact)
    # small batches stay float32 under "auto" (compared at the same batch size: matmul blocking
    # depends on it, so 3 clips and 20 clips differ in the last bits even in float32)
    np.testing.assert_array_equal(model.encode(clips[:3], precision="auto"), model.encode(clips[:3]))
    with pytest.raises(ValueError, match="precision"):
        model.encode(clips, precision="half")


def test_checkpoint_roundtrip(tmp_path):
    model = tiny_model(seed=3)
    clips = blob_clips(6)[0]
    ckpt.save_mvae(tmp_path / "m", model, metrics={"x": np.float32(1.5)}, command="cbil test")
    loaded, meta = ckpt.load_mvae(tmp_path / "m.npz", expect=model.config)
    assert meta["metrics"]["x"] == 1.5 and meta["command"] == "cbil test"
    np.testing.assert_array_equal(model.encode(clips), loaded.encode(clips))
    z = np.random.default_rng(0).normal(size=(3, 16)).astype(np.float32)
    np.testing.assert_array_equal(model.decode(z), loaded.decode(z))
    with pytest.raises(UserError, match="differs"):
        ckpt.load_mvae(tmp_path / "m.npz", expect=MVAEConfig(**{**TINY, "latent_dim": 8}))


def test_bad_checkpoints_are_user_errors(tmp_path):
    model = tiny_model()
    npz, js = ckpt.save_mvae(tmp_path / "m", model)
    data = npz.read_bytes()
    # truncated
    npz.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match="do not match"):
        ckpt.load_mvae(npz)
    # a corrupt file whose hash was "fixed" still fails to parse as npz
    npz.write_bytes(b"not a zip file at all")
    meta = json.loads(js.read_text())
    import hashlib

    meta["npz_sha256"] = hashlib.sha256(npz.read_bytes()).hexdigest()
    js.write_text(json.dumps(meta))
    with pytest.raises(UserError, match="cannot be read"):
        ckpt.load_mvae(npz)
    # NaN weights
    with torch.no_grad():
        model.to_latent.weight[0, 0] = float("nan")
    ckpt.save_mvae(tmp_path / "nan", model)
    with pytest.raises(UserError, match="NaN"):
        ckpt.load_mvae(tmp_path / "nan.npz")
    # broken sidecar, missing file, config that does not fit the weights
    (tmp_path / "nan.json").write_text("{broken")
    with pytest.raises(UserError):
        ckpt.load_mvae(tmp_path / "nan.npz")
    with pytest.raises(UserError, match="not found"):
        ckpt.load_mvae(tmp_path / "missing.npz")
    npz, js = ckpt.save_mvae(tmp_path / "ok", tiny_model())
    meta = json.loads(js.read_text())
    meta["config"]["embed_dim"] = 64
    js.write_text(json.dumps(meta))
    with pytest.raises(UserError, match="shape"):
        ckpt.load_mvae(npz)
    # no pickles anywhere: plain npz arrays
    with np.load(npz, allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)


def test_latent_carries_motion_direction():
    """Same appearance, opposite motion: a linear probe on z separates left from right."""
    from sklearn.linear_model import LogisticRegression

    clips, dirs = blob_clips(640, seed=5)
    model = tiny_model(seed=5).train()
    model.set_output_bias(clips.mean())
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    x = torch.from_numpy(clips[:512]).float()
    rng = np.random.default_rng(0)
    for step in range(250):
        idx = torch.from_numpy(rng.choice(512, 32, replace=False))
        out = model.loss(x[idx], generator=gen)
        opt.zero_grad()
        out["total"].backward()
        opt.step()
    z = model.encode(clips)
    probe = LogisticRegression(max_iter=2000, C=1.0).fit(z[:512], dirs[:512])
    acc = probe.score(z[512:], dirs[512:])
    assert acc >= 0.8, acc
    assert active_dimensions(model, clips[512:]) >= 1
    assert 1 <= active_units(model, clips[512:]) <= active_dimensions(model, clips[512:])


# -- CLI ------------------------------------------------------------------------------------------


@pytest.fixture
def cli_main(monkeypatch):
    from cbil_taichi import cli

    monkeypatch.setitem(cli.SUBCOMMANDS, "train-mvae", "train_mvae")
    monkeypatch.setitem(cli.SUBCOMMANDS, "latents", "latents")
    return cli.main


def write_clips(path, n=80, size=32, frames=10, seed=0, source="sim:blobs"):
    clips, dirs = blob_clips(n, size=size, frames=frames, seed=seed)
    split = (np.arange(n) % 4 == 0).astype(np.uint8)
    ClipSet(clips, split, np.array([f"{source}:{d}" for d in dirs])).save(path)
    return path


def test_cli_train_resume_latents_and_bad_input(tmp_path, cli_main, capsys):
    data = write_clips(tmp_path / "clips.npz")
    other = write_clips(tmp_path / "ref.npz", seed=1, source="ref")
    out = tmp_path / "priors" / "mvae"
    tiny = json.dumps(TINY)
    base = ["train-mvae", "--data", str(data), "--out", str(out), "--config-json", tiny, "--batch", "16",
            "--quiet", "--threads", "1"]
    assert cli_main(base + ["--epochs", "1"]) == 0
    meta = json.loads((tmp_path / "priors" / "mvae.json").read_text())
    m = meta["metrics"]
    assert {"recon_bce", "baseline_bce", "bce_ratio", "mse_ratio", "active_dims"} <= set(m)
    assert meta["config"]["height"] == 32 and meta["data"][0]["clips"] == 80
    assert "train-mvae" in meta["command"]
    log = (tmp_path / "priors" / "mvae.log.csv").read_text().splitlines()
    assert log[0].startswith("epoch,step,train_loss") and len(log) == 2
    model, _ = ckpt.load_mvae(tmp_path / "priors" / "mvae.npz")
    assert model.encode(ClipSet.load(data).clips[:3]).shape == (3, 16)

    # resume continues the run (same config and data) for a second epoch
    assert cli_main(base + ["--epochs", "2", "--resume"]) == 0
    meta2 = json.loads((tmp_path / "priors" / "mvae.json").read_text())
    assert meta2["training"]["epochs"] == 2 and meta2["training"]["steps"] == 2 * meta["training"]["steps"]
    assert len((tmp_path / "priors" / "mvae.log.csv").read_text().splitlines()) == 3
    final = (tmp_path / "priors" / "mvae.npz").read_bytes()
    capsys.readouterr()
    bad = [
        ["train-mvae", "--data", str(tmp_path / "missing.npz"), "--out", str(out)],
        base + ["--epochs", "0"],
        ["train-mvae", "--data", str(data), "--out", str(out), "--quiet"],  # 32 x 32 clips, 64 x 64 model
        base[:5] + ["--config-json", json.dumps({**TINY, "depth": 2}), "--resume", "--epochs", "3"],
        base + ["--config-json", "{not json"],
    ]
    (tmp_path / "corrupt.npz").write_bytes(b"garbage")
    bad.append(["train-mvae", "--data", str(tmp_path / "corrupt.npz"), "--out", str(out)])
    for argv in bad:
        assert cli_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: "), (argv, err)
    assert (tmp_path / "priors" / "mvae.npz").read_bytes() == final  # nothing overwritten

    # a fresh run does not start over an unfinished (killed) one
    ck = tmp_path / "priors" / "mvae.ckpt.json"
    meta_ck = json.loads(ck.read_text())
    meta_ck["finished"] = False
    ck.write_text(json.dumps(meta_ck))
    assert cli_main(base + ["--epochs", "1"]) == 2
    assert "--resume" in capsys.readouterr().err

    png, grid = tmp_path / "tsne.png", tmp_path / "grid.png"
    assert cli_main(["latents", "--mvae", str(tmp_path / "priors" / "mvae.npz"), "--data", str(other),
                     "--data", str(data), "--out", str(png), "--recon", str(grid), "--perplexity", "10"]) == 0
    import cv2

    img = cv2.imread(str(png))
    assert img is not None and img.shape == (800, 800, 3) and (img < 250).any()
    g = cv2.imread(str(grid))
    assert g is not None and g.shape[0] > g.shape[1] / 4
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]  # no temporary files left
    assert cli_main(["latents", "--mvae", str(tmp_path / "nope.npz"), "--data", str(data),
                     "--out", str(png)]) == 2


def test_augment_clips_applies_symmetries_of_the_square_to_real_clips_only():
    from cbil_taichi.mvae.train import augment_clips

    base = np.zeros((1, 2, 8, 8), bool)
    base[0, :, 1, 1:4] = True   # an L in the top-left corner, the same in both frames
    base[0, :, 1:6, 1] = True
    clips = np.repeat(base, 400, axis=0)
    real = np.arange(400) < 200
    out = augment_clips(clips, real, np.random.default_rng(0))
    assert out.shape == clips.shape and (out.sum(axis=(1, 2, 3)) == clips[0].sum()).all()
    assert (out[:, 0] == out[:, 1]).all()  # every frame of a clip gets the same transform
    symmetries = [np.rot90(f, k) for k in range(4) for f in (base[0, 0], base[0, 0][:, ::-1])]
    keys = lambda frames: {next(i for i, s in enumerate(symmetries) if (s == f).all()) for f in frames}
    assert keys(out[real, 0]) == set(range(8))          # all 8 symmetries appear on real clips
    assert keys(out[~real, 0]) == {0, 1}                # rendered: mirrored or not, never turned
    assert (clips == base).all()                        # the input is left as it was


def test_cli_augment_is_recorded(tmp_path, cli_main):
    data = write_clips(tmp_path / "clips.npz", n=40)
    ref = write_clips(tmp_path / "ref.npz", n=40, seed=1, source="ref")
    out = tmp_path / "aug"
    assert cli_main(["train-mvae", "--data", str(data), "--data", str(ref), "--out", str(out), "--config-json",
                     json.dumps(TINY), "--batch", "16", "--quiet", "--threads", "1", "--epochs", "1",
                     "--augment", "--real-weight", "2"]) == 0
    meta = json.loads((tmp_path / "aug.json").read_text())
    assert meta["settings"]["augment"] is True and meta["settings"]["real_weight"] == 2
    assert "--augment" in meta["command"] and "real" in meta["metrics"]


def test_training_state_round_trip_continues_the_same_run(tmp_path):
    """The trainer's checkpoint (model, AdamW, both RNGs, the epoch's order) read back continues bit for bit."""
    from cbil_taichi.weights import generator_state, set_generator_state

    config = MVAEConfig.from_dict(TINY)
    clips = torch.from_numpy(ClipSet.load(write_clips(tmp_path / "c.npz")).clips[:8]).float()

    def learner(seed):
        torch.manual_seed(seed)
        model = MaskedVideoAutoEncoder(config)
        return model, torch.optim.AdamW(model.parameters(), lr=1e-3), torch.Generator().manual_seed(seed), \
            np.random.default_rng(seed)

    def step(model, opt, gen, rng):
        loss = model.loss(clips[np.sort(rng.permutation(8)[:4])], generator=gen)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    a = learner(0)
    step(*a)
    ckpt.write_training_state(tmp_path / "ck", {"model": a[0].state_dict(), "optimizer": a[1].state_dict(),
                                                "torch_rng": a[2].get_state(), "numpy_rng": generator_state(a[3])},
                              {"kind": "mvae-train", "config": config.to_dict()})
    state, _ = ckpt.read_training_state(tmp_path / "ck")
    b = learner(7)
    b[0].load_state_dict(state["model"])
    b[1].load_state_dict(state["optimizer"])
    b[2].set_state(state["torch_rng"])
    set_generator_state(b[3], state["numpy_rng"])
    step(*a)
    step(*b)
    for (name, x), y in zip(a[0].state_dict().items(), b[0].state_dict().values()):
        assert torch.equal(x, y), name
    model, _ = ckpt.load_mvae(tmp_path / "ck")  # a training checkpoint loads as an MVAE too
    assert model.config == config
    # a checkpoint of the layout before the state trees is refused in one line
    ckpt.write_pair(tmp_path / "old", ckpt.model_arrays(a[0]), {"kind": "mvae-train", "config": config.to_dict()})
    with pytest.raises(UserError, match="older cbil-taichi.*without --resume"):
        ckpt.read_training_state(tmp_path / "old")
