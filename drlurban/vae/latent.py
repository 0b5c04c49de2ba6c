"""`observation="latent"`: the bird-view encoded by the frozen VAE encoder into 64 floats.

The paper's RL networks start with "the same conv-layers and first dense layer copied from
the pretrained VAE model", kept fixed. Since they are fixed, encoding once in the
observation is the same computation, and the replay buffers store 64 floats a state
instead of an image. The latent is the mean of q_phi(s|o).

observation_config: {"vae": path to VAE weights (default: the shipped data/vae/vae.pt),
"birdview": the bird-view's own settings, "motion": a list of the motion entries appended
to the latent (default: none, the paper's state), "precision": the encoder's arithmetic,
"float32" (default, the arithmetic of every run before the setting existed) or "float64"}.

Precision: a float32 convolution rounds by the CPU's instruction set (oneDNN picks its
kernels by it), so the same bird-view gives latents that differ in their last bits on two
kinds of CPU, and a policy near a decision boundary then drives another episode. With
"float64" the encoder computes in float64 and casts the latent to float32 at the end: the
same image gives the same latent on every instruction set tried, as the agents' greedy
actions with their own `precision` setting (drlurban.agents.common.Agent.greedy;
tests/test_greedy_precision.py).

Motion (beyond the paper, whose agents see the 64-d latent only): the paper names the
missing velocity as a cause of its agents' crashes; "motion" appends, always in this order
whatever the list's order,
- "speed": the ego's speed / 10 m/s (1 float);
- "steering": the ego's current steering angle, the last one applied, / 0.3 rad (1 float;
  in [-1, 1], 0 at the episode's start);
- "latent_change": the latent minus the previous decision's latent (64 floats; zeros at
  the episode's first decision).
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces

from drlurban.sim.checks import Rule
from drlurban.sim.scene import STEERING_RANGE
from drlurban.task.observations import make_observation, register
from drlurban.vae.model import DEFAULT_WEIGHTS, PRECISIONS, Encoder, load_weights, weights_digest

KEYS = ("vae", "birdview", "motion", "precision")
#: The motion entries, in the order they follow the latent.
MOTION = ("speed", "steering", "latent_change")
SPEED_SCALE = 10.0  # [m/s]


def _is_motion(value) -> bool:
    return (isinstance(value, (list, tuple)) and all(isinstance(v, str) and v in MOTION for v in value)
            and len(set(value)) == len(value))


MOTION_RULE = Rule(f"a list of distinct names from {list(MOTION)} (empty: none, the paper's state)", _is_motion)


def motion_entries(value) -> tuple[str, ...]:
    """The motion entries named by `value` (observation_config "motion"), in `MOTION`'s order;
    ValueError naming the key, the value and the accepted names otherwise."""
    MOTION_RULE.check("latent observation_config.motion", value)
    return tuple(name for name in MOTION if name in value)


@register("latent")
class LatentObservation:
    def __init__(self, env):
        self.env = env
        settings = dict(env.config.get("observation_config") or {})
        for key in settings:
            if key not in KEYS:
                raise ValueError(f"unknown latent observation_config key {key!r}; accepted: {list(KEYS)}")
        self.motion = motion_entries(settings.get("motion", ()))
        self.birdview = make_observation("birdview", env, settings.get("birdview", {}))
        precision = settings.get("precision", "float32")
        if precision not in PRECISIONS:
            raise ValueError(f"latent observation_config.precision must be one of {list(PRECISIONS)}, got {precision!r}")
        self.encoder = Encoder(load_weights(settings.get("vae", DEFAULT_WEIGHTS))).to(PRECISIONS[precision])
        self.encoder_digest = weights_digest(settings.get("vae", DEFAULT_WEIGHTS))  # recorded by a training run
        self.latent_size = size = self.encoder.mu.out_features
        size += ("speed" in self.motion) + ("steering" in self.motion) + self.latent_size * ("latent_change" in self.motion)
        self.space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)
        self.image = None  # the last bird-view, for pictures
        self.previous = None  # the previous decision's latent ("latent_change")

    def reset(self) -> None:
        self.birdview.reset()
        self.previous = None

    def tick(self) -> None:
        self.birdview.tick()

    def observe(self) -> np.ndarray:
        self.image = self.birdview.observe()
        with torch.inference_mode():
            latent = self.encoder.encode(self.image)[0]
        if not self.motion:
            return latent
        ego = self.env.ego
        parts = [latent]
        if "speed" in self.motion:
            parts.append(np.array([ego.speed / SPEED_SCALE], dtype=np.float32))
        if "steering" in self.motion:
            parts.append(np.array([ego.action["steering"] / STEERING_RANGE], dtype=np.float32))
        if "latent_change" in self.motion:
            parts.append(np.zeros_like(latent) if self.previous is None else latent - self.previous)
        self.previous = latent
        return np.concatenate(parts).astype(np.float32, copy=False)
