"""`observation="latent"`: the bird-view encoded by the frozen VAE encoder into 64 floats.

The paper's RL networks start with "the same conv-layers and first dense layer copied from
the pretrained VAE model", kept fixed. Since they are fixed, encoding once in the
observation is the same computation, and the replay buffers store 64 floats a state
instead of an image. The latent is the mean of q_phi(s|o).

observation_config: {"vae": path to VAE weights (default: the shipped data/vae/vae.pt),
"birdview": the bird-view's own settings}.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces

from drlurban.task.observations import make_observation, register
from drlurban.vae.model import DEFAULT_WEIGHTS, Encoder, load_weights

KEYS = ("vae", "birdview")


@register("latent")
class LatentObservation:
    def __init__(self, env):
        settings = dict(env.config.get("observation_config", {}))
        for key in settings:
            if key not in KEYS:
                raise ValueError(f"unknown latent observation_config key {key!r}; accepted: {list(KEYS)}")
        self.birdview = make_observation("birdview", env, settings.get("birdview", {}))
        self.encoder = Encoder(load_weights(settings.get("vae", DEFAULT_WEIGHTS)))
        size = self.encoder.mu.out_features
        self.space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)
        self.image = None  # the last bird-view, for pictures

    def reset(self) -> None:
        self.birdview.reset()

    def tick(self) -> None:
        self.birdview.tick()

    def observe(self) -> np.ndarray:
        self.image = self.birdview.observe()
        with torch.inference_mode():
            return self.encoder.encode(self.image)[0]
