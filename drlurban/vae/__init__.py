"""Stage 4, the latent state: the paper's VAE, its bird-view dataset and training, the
reconstruction metrics, and `observation="latent"` (the frozen encoder on the bird-view).

Imports the perception, the task and the simulation stages.
"""

from drlurban.vae.model import (
    DEFAULT_WEIGHTS,
    LATENT_SIZE,
    VAE,
    Encoder,
    load_weights,
    loss_terms,
    resolve_weights,
    save_weights,
    to_tensor,
    to_uint8,
)

__all__ = ["DEFAULT_WEIGHTS", "LATENT_SIZE", "VAE", "Encoder", "load_weights", "loss_terms", "resolve_weights",
           "save_weights", "to_tensor", "to_uint8"]
