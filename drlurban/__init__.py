"""drlurban: model-free deep RL for urban autonomous driving (Chen, Yuan, Tomizuka, 2019),
reproduced on highway-env's roundabout.

Importing the package registers the task with gymnasium as "drlurban/Roundabout-v0". Imported
before numpy, it first switches numpy's AVX-512 loops off, so that the simulation computes
alike on every x86-64 CPU (drlurban.sim.numpy_loops).
"""

from drlurban.sim import numpy_loops as _numpy_loops

_numpy_loops.switch_off_avx512_loops()  # before anything below imports numpy

import gymnasium as _gym  # noqa: E402

from drlurban.task import observations as _observations  # noqa: E402
from drlurban.task.vocabulary import ENV_ID as _ENV_ID  # noqa: E402

__version__ = "0.1.0"

if _ENV_ID not in _gym.registry:
    _gym.register(id=_ENV_ID, entry_point="drlurban.task.env:RoundaboutTask", disable_env_checker=False)

# The task's observation types and its picture come from the stages after it; they are named
# here, by entry point, and imported when first used (drlurban.task.observations).
_observations.register("birdview", "drlurban.perception.birdview:BirdView")
_observations.register("front", "drlurban.perception.frontview:FrontView")
_observations.register("latent", "drlurban.vae.latent:LatentObservation")
_observations.SCENE_RENDERER.setdefault("scene", "drlurban.perception.render:render_scene")
