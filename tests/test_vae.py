"""The VAE: shapes, the two loss terms by hand, weights on disk, the frozen encoder."""

import math

import numpy as np
import pytest
import torch

from drlurban.vae.model import VAE, Encoder, load_weights, loss_terms, object_mask, save_weights
from drlurban.vae.metrics import layer_iou, layer_masks

torch.set_num_threads(1)


def test_shapes_follow_the_paper():
    vae = VAE()
    convs = [m for m in vae.encoder.conv if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 64, 128, 256]
    assert all(c.kernel_size == (3, 3) and c.stride == (2, 2) for c in convs)
    x = torch.rand(5, 3, 64, 64)
    logits, mu, log_var = vae(x)
    assert logits.shape == x.shape and mu.shape == (5, 64) and log_var.shape == (5, 64)


def test_kl_and_reconstruction_terms_by_hand():
    # One 1x1 "image" per case is enough for the algebra; the loss sums over pixels.
    images = torch.tensor([[[[1.0]], [[0.0]], [[0.5]]]])  # (1, 3, 1, 1): r=1, g=0, b=0.5
    logits = torch.tensor([[[[0.0]], [[2.0]], [[-1.0]]]])
    mu = torch.tensor([[1.0, 0.0]])
    log_var = torch.tensor([[0.0, math.log(4.0)]])
    terms = loss_terms(logits, images, mu, log_var, object_weight=1.0)
    kl = 0.5 * ((1 + 1 - 0 - 1) + (0 + 4 - math.log(4.0) - 1))

    def bce(z, t):
        p = 1 / (1 + math.exp(-z))
        return -(t * math.log(p) + (1 - t) * math.log(1 - p))

    nll = bce(0.0, 1.0) + bce(2.0, 0.0) + bce(-1.0, 0.5)
    assert terms["kl"].item() == pytest.approx(kl, rel=1e-6)
    assert terms["nll"].item() == pytest.approx(nll, rel=1e-6)
    assert terms["loss"].item() == pytest.approx(kl + nll, rel=1e-6)
    # The pixel is strongly red: a vehicle pixel, so object_weight scales its NLL.
    assert object_mask(images).all()
    weighted = loss_terms(logits, images, mu, log_var, object_weight=5.0)
    assert weighted["nll"].item() == pytest.approx(5 * nll, rel=1e-6)


def test_weights_round_trip_and_bad_files(tmp_path):
    vae = VAE()
    path = tmp_path / "vae.pt"
    save_weights(vae, path, {"seed": 3})
    assert (tmp_path / "vae.json").read_text().strip().startswith("{")
    loaded = load_weights(path)
    for (name, a), (_, b) in zip(vae.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), name
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable torch state_dict"):
        load_weights(tmp_path / "junk.pt")
    torch.save({"something": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="does not hold VAE weights"):
        load_weights(tmp_path / "other.pt")
    state = vae.state_dict()
    state["encoder.mu.bias"] = torch.zeros(64)
    state["encoder.conv.0.weight"] = torch.zeros(16, 3, 3, 3)
    torch.save(state, tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="does not match"):
        load_weights(tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="no VAE weights"):
        load_weights(tmp_path / "missing.pt")


def test_encoder_is_the_frozen_mean_of_q():
    vae = VAE().eval()
    encoder = Encoder(vae)
    encoder.train()  # stays in eval mode
    assert not encoder.training
    assert all(not p.requires_grad for p in encoder.parameters())
    images = np.random.default_rng(0).integers(0, 256, size=(2, 64, 64, 3), dtype=np.uint8)
    latents = encoder.encode(images)
    x = torch.as_tensor(images).permute(0, 3, 1, 2).float() / 255
    mu, _ = vae.encoder(x)
    assert latents.shape == (2, 64) and latents.dtype == np.float32
    np.testing.assert_allclose(latents, mu.detach().numpy(), rtol=1e-6, atol=1e-6)


def test_layer_masks_and_iou_on_painted_images():
    image = np.zeros((1, 8, 8, 3), dtype=np.uint8)
    image[0, :, :4] = (128, 128, 128)  # road on the left half
    image[0, 2, :] = (0, 0, 255)  # a route row
    image[0, 5, 5] = (0, 255, 0)  # a newest vehicle pixel
    image[0, 5, 6] = (0, 128, 0)  # an older one: not the newest frame
    image[0, 7, 7] = (255, 0, 0)  # the ego
    masks = layer_masks(image)
    assert masks["road"].sum() == 4 * 7 and masks["route"].sum() == 8
    assert masks["others"].sum() == 1 and masks["ego"].sum() == 1
    assert layer_iou(image, image) == {"road": 1.0, "route": 1.0, "others": 1.0, "ego": 1.0}
    shifted = image.copy()
    shifted[0, 5, 5] = (128, 128, 128)
    shifted[0, 5, 4] = (0, 255, 0)
    assert layer_iou(image, shifted)["others"] == 0.0


def test_latent_observation_is_the_frozen_encoding_of_the_bird_view(tmp_path):
    import gymnasium as gym

    import drlurban  # noqa: F401

    vae = VAE()
    save_weights(vae, tmp_path / "vae.pt")
    env = gym.make("drlurban/Roundabout-v0", scenario="dense", observation="latent",
                   config={"observation_config": {"vae": str(tmp_path / "vae.pt")}})
    assert env.observation_space.shape == (64,) and env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    latent = env.unwrapped.observation
    assert obs.shape == (64,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs, Encoder(load_weights(tmp_path / "vae.pt")).encode(latent.image)[0], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="unknown latent observation_config key 'vea'"):
        gym.make("drlurban/Roundabout-v0", observation="latent", config={"observation_config": {"vea": "x"}})


def test_shipped_weights_load():
    from drlurban.vae.model import DEFAULT_WEIGHTS

    vae = load_weights(DEFAULT_WEIGHTS)
    assert vae.latent_size == 64
