"""The variational auto-encoder that compresses a 64x64 bird-view into a 64-d latent state.

Paper (Section III-B and V-B): an encoder q_phi(s|o) and a decoder p_theta(o|s), trained on
the objective of its eq. 1,

    L(phi, theta, o) = D_KL(q_phi(s|o) || N(0, I)) - E_{q_phi(s|o)}[log p_theta(o|s)].

The paper says this objective "needs to be maximized"; as printed (the KL counted positive,
the log-likelihood negative) it is the negative evidence lower bound, which we minimise. The
network: 4 conv layers of 3x3 kernels, stride 2, 32/64/128/256 channels, each followed by
ReLU, and a 64-d latent fully connected to the last conv layer; Adam, lr 1e-4, 100 epochs on
50k unlabeled bird-views. The RL agents copy the conv layers and the first dense layer (the
mean of q_phi) and keep them frozen: `Encoder`.

The likelihood p_theta(o|s): an independent Bernoulli per pixel and colour channel on the
intensities in [0, 1] (binary cross-entropy with the decoder's logits), summed over the
image. Summed rather than averaged, so that the reconstruction is not drowned by the KL
term; Bernoulli rather than Gaussian, because the bird-view is nearly binary per channel
(black, road gray, pure blue, green and red boxes). The vehicle boxes cover a few per cent
of the pixels (notebook 03 computes the share), and a plain likelihood lets the decoder blur
them away while the road and route dominate the loss; so pixels of vehicle boxes (strongly
green or red in the input) weigh `object_weight` times as much (5 by default): a weighted
likelihood, the usual remedy for rare foreground classes.
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

LATENT_SIZE = 64
#: The arithmetic of what drives a greedy episode, by the setting "precision": the latent
#: observation's encoder (drlurban.vae.latent) and the agents' greedy actions
#: (drlurban.agents.common.Agent.greedy).
PRECISIONS = {"float32": torch.float32, "float64": torch.float64}
IMAGE_SIZE = 64
CHANNELS = (32, 64, 128, 256)
OBJECT_WEIGHT = 5.0
#: The CPU-budget VAE (8 epochs at lr 1e-3; data/vae/README.md): the encoder of every run that
#: recorded neither its VAE nor the VAE's SHA-256 (drlurban.agents.envs.recorded_env_kwargs).
CPU_BUDGET_WEIGHTS = Path(__file__).resolve().parents[2] / "data" / "vae" / "vae.pt"
#: The weights of a latent observation that names none (trained by `python -m drlurban
#: train-vae`; see data/vae/README.md).
DEFAULT_WEIGHTS = CPU_BUDGET_WEIGHTS
#: The paper-budget VAEs (100 epochs at lr 1e-4; data/vae/README.md), relative to the
#: project's root (`resolve_weights`): of the paper's bird-view, and of the speed-stretched one.
PAPER_BUDGET_WEIGHTS = "data/vae-paper/vae.pt"
PAPER_BUDGET_VELOCITY_WEIGHTS = "data/vae-velocity-paper/vae.pt"
#: Every VAE shipped in data/, relative to the project's root.
SHIPPED_WEIGHTS = ("data/vae/vae.pt", PAPER_BUDGET_WEIGHTS, "data/vae-velocity/vae.pt", PAPER_BUDGET_VELOCITY_WEIGHTS)


class ConvEncoder(nn.Module):
    """4 conv layers (3x3, stride 2, ReLU) and the dense layers to mu and log sigma^2."""

    def __init__(self, latent_size: int = LATENT_SIZE):
        super().__init__()
        layers, c_in = [], 3
        for c_out in CHANNELS:
            layers += [nn.Conv2d(c_in, c_out, kernel_size=3, stride=2, padding=1), nn.ReLU()]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        flat = CHANNELS[-1] * (IMAGE_SIZE // 16) ** 2
        self.mu = nn.Linear(flat, latent_size)
        self.log_var = nn.Linear(flat, latent_size)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.conv(images).flatten(1)
        return self.mu(h), self.log_var(h)


class ConvDecoder(nn.Module):
    """The encoder mirrored: a dense layer, then 4 transposed convs (3x3, stride 2)."""

    def __init__(self, latent_size: int = LATENT_SIZE):
        super().__init__()
        self.side = IMAGE_SIZE // 16
        self.fc = nn.Linear(latent_size, CHANNELS[-1] * self.side**2)
        layers = []
        reversed_channels = list(CHANNELS[::-1]) + [3]
        for i, (c_in, c_out) in enumerate(zip(reversed_channels[:-1], reversed_channels[1:])):
            layers.append(nn.ConvTranspose2d(c_in, c_out, kernel_size=3, stride=2, padding=1, output_padding=1))
            if i < len(CHANNELS) - 1:
                layers.append(nn.ReLU())
        self.deconv = nn.Sequential(*layers)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """Logits of the Bernoulli intensities (N, 3, 64, 64)."""
        h = F.relu(self.fc(latent)).view(-1, CHANNELS[-1], self.side, self.side)
        return self.deconv(h)


class VAE(nn.Module):
    def __init__(self, latent_size: int = LATENT_SIZE):
        super().__init__()
        self.latent_size = latent_size
        self.encoder = ConvEncoder(latent_size)
        self.decoder = ConvDecoder(latent_size)

    def forward(self, images: torch.Tensor, sample: bool = True):
        """(reconstruction logits, mu, log_var) for images in [0, 1], (N, 3, 64, 64)."""
        mu, log_var = self.encoder(images)
        s = mu + torch.randn_like(mu) * torch.exp(0.5 * log_var) if sample else mu
        return self.decoder(s), mu, log_var

    @torch.no_grad()
    def reconstruct(self, images_uint8: np.ndarray) -> np.ndarray:
        """Mean reconstructions (decoded from mu) of HxWx3 uint8 images, as uint8."""
        x = to_tensor(images_uint8, next(self.parameters()).device)
        logits, _, _ = self(x, sample=False)
        return to_uint8(torch.sigmoid(logits))


def to_tensor(images_uint8: np.ndarray, device="cpu") -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, H, W) float in [0, 1]."""
    x = torch.as_tensor(np.asarray(images_uint8), device=device)
    if x.ndim == 3:
        x = x[None]
    return x.permute(0, 3, 1, 2).float().div_(255.0)


def to_uint8(x: torch.Tensor) -> np.ndarray:
    return (x.clamp(0, 1) * 255.0).round().byte().permute(0, 2, 3, 1).cpu().numpy()


def object_mask(x: torch.Tensor, margin: float = 0.12) -> torch.Tensor:
    """Pixels of vehicle boxes: strongly green or strongly red (N, 1, H, W) booleans."""
    r, g, b = x[:, 0:1], x[:, 1:2], x[:, 2:3]
    green = (g > r + margin) & (g > b + margin)
    red = (r > g + margin) & (r > b + margin)
    return green | red


def loss_terms(
    logits: torch.Tensor,
    images: torch.Tensor,
    mu: torch.Tensor,
    log_var: torch.Tensor,
    object_weight: float = OBJECT_WEIGHT,
) -> dict[str, torch.Tensor]:
    """Per-image means of the KL term, the reconstruction NLL and their sum (the loss).

    KL(N(mu, sigma^2) || N(0, I)) = 1/2 sum_j (mu_j^2 + sigma_j^2 - log sigma_j^2 - 1);
    NLL = sum over pixels and channels of w * BCE(logit, intensity), w = object_weight on
    vehicle pixels of the input, 1 elsewhere.
    """
    kl = 0.5 * (mu.pow(2) + log_var.exp() - log_var - 1.0).sum(dim=1)
    weights = 1.0 + (object_weight - 1.0) * object_mask(images).float()
    bce = F.binary_cross_entropy_with_logits(logits, images, reduction="none")
    nll = (bce * weights).flatten(1).sum(dim=1)
    return {"kl": kl.mean(), "nll": nll.mean(), "loss": (kl + nll).mean()}


class Encoder(nn.Module):
    """The frozen visual encoding of the RL agents: conv layers and the dense layer to mu.

    Copied from a trained VAE; no gradients, always in eval mode.
    """

    def __init__(self, vae: VAE):
        super().__init__()
        self.conv = vae.encoder.conv
        self.mu = vae.encoder.mu
        self.requires_grad_(False)
        self.eval()

    def train(self, mode: bool = True):  # stays frozen
        return super().train(False)

    @torch.no_grad()
    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.mu(self.conv(images).flatten(1))

    @torch.no_grad()
    def encode(self, images_uint8: np.ndarray) -> np.ndarray:
        """(N, 64, 64, 3) or (64, 64, 3) uint8 -> (N, 64) float32 latents ((1, 64) for one image; the mean of q),
        computed in the encoder's own dtype (float32, or float64 after `.double()`)."""
        return self(to_tensor(images_uint8).to(self.mu.weight.dtype)).numpy().astype(np.float32)


def save_weights(vae: VAE, path: Path, metadata: dict | None = None) -> None:
    """A plain state_dict (loadable with weights_only=True) and its metadata beside it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(vae.state_dict(), path)
    if metadata is not None:
        path.with_suffix(".json").write_text(json.dumps(metadata, indent=2) + "\n")


PROJECT_ROOT = Path(__file__).resolve().parents[2]


def resolve_weights(path: Path | str) -> Path:
    """`path` as given, or, if relative and not found from the working folder, relative to
    the project's root (so that run settings can name the shipped "data/vae-velocity/vae.pt")."""
    path = Path(path)
    if not path.is_absolute() and not path.exists() and (PROJECT_ROOT / path).exists():
        return PROJECT_ROOT / path
    return path


def weights_digest(path: Path | str = DEFAULT_WEIGHTS) -> str:
    """The SHA-256 of a VAE weights file (see `resolve_weights`), in hex: which encoder a
    latent comes from. An agent reads only the latent of the encoder it learned with, so a
    run records this digest and its agent is refused an env whose encoder has another."""
    path = resolve_weights(path).resolve()
    stat = path.stat()
    return _digest(path, stat.st_mtime_ns, stat.st_size)


def describe_weights(path: Path | str = DEFAULT_WEIGHTS) -> str:
    """One line on a VAE weights file: where it is (from the project's root where it lies
    inside it) and the training budget its metadata (vae.json beside it) records, e.g.
    "data/vae/vae.pt: 8 epochs at lr 0.001, 47,500 of 50,000 bird-views (2,500 held out)"; for
    the notebooks, which say which encoder their live runs use."""
    path = resolve_weights(path).resolve()
    shown = path.relative_to(PROJECT_ROOT) if path.is_relative_to(PROJECT_ROOT) else path
    metadata = path.with_suffix(".json")
    if not metadata.is_file():
        return f"{shown}: no metadata beside it ({metadata.name}), so no recorded training budget"
    m = json.loads(metadata.read_text())
    return (f"{shown}: {m['epochs']} epochs at lr {m['lr']:g}, {m['images'] - m['held_out']:,} of {m['images']:,} "
            f"bird-views ({m['held_out']:,} held out)")


@lru_cache(maxsize=16)
def _digest(path: Path, mtime_ns: int, size: int) -> str:  # cached while the file is unchanged
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_weights(path: Path | str = DEFAULT_WEIGHTS) -> VAE:
    """A VAE from a state_dict file (see `resolve_weights`); a missing, corrupt or
    mismatched file raises ValueError."""
    path = resolve_weights(path)
    if not path.is_file():
        raise ValueError(f"no VAE weights at {path}; train them with `python -m drlurban train-vae`")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise ValueError(f"{path} is not a readable torch state_dict ({error})") from error
    if not isinstance(state, dict) or "encoder.mu.weight" not in state:
        raise ValueError(f"{path} does not hold VAE weights (expected keys like 'encoder.mu.weight')")
    latent_size = state["encoder.mu.weight"].shape[0]
    vae = VAE(latent_size)
    try:
        vae.load_state_dict(state)
    except RuntimeError as error:
        raise ValueError(f"{path} does not match the VAE's architecture: {error}") from error
    return vae.eval()
