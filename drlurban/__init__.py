"""drlurban: model-free deep RL for urban autonomous driving (Chen, Yuan, Tomizuka, 2019),
reproduced on highway-env's roundabout.

Importing the package registers the task with gymnasium as "drlurban/Roundabout-v0".
"""

import gymnasium as _gym

__version__ = "0.1.0"

if "drlurban/Roundabout-v0" not in _gym.registry:
    _gym.register(
        id="drlurban/Roundabout-v0",
        entry_point="drlurban.env:RoundaboutTask",
        disable_env_checker=False,
    )
