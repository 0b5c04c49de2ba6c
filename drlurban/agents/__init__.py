"""The reinforcement-learning agents of the paper and the shared training machinery.

* `ddqn.DDQN`  - Double DQN with Q-weighted exploration (discrete actions)
* `td3.TD3`    - TD3 with the paper's scheduled exploration noise
* `sac.SAC`    - SAC with a value network (2018), as in the paper
* `sac2019.SAC2019` - SAC 2019 (twin target Q, learned temperature; `variant="2019"`), for comparison
* `ddpg.DDPG`  - the front-view-image DDPG baseline (Lillicrap et al.'s pixel settings)

`train()` runs any of them on a gymnasium env, `evaluate()` measures a saved agent,
`load()` reads one back, `recorded_env()` makes the env a saved run's agent learned in; `cli` holds the `train` / `evaluate` command-line parsers.
"""

from drlurban.agents.buffer import ReplayBuffer
from drlurban.agents.ddpg import DDPG, DDPGConfig
from drlurban.agents.ddqn import DDQN, DDQNConfig
from drlurban.agents.algorithms import ALGOS, make_config
from drlurban.agents.algorithms import load
from drlurban.agents.envs import recorded_env
from drlurban.agents.evaluation import CHECKPOINT_NAMES, evaluate, run_episodes, summarize
from drlurban.agents.loop import train
from drlurban.agents.sac import SAC, SACConfig
from drlurban.agents.sac2019 import SAC2019
from drlurban.agents.td3 import TD3, TD3Config

__all__ = [
    "ALGOS", "CHECKPOINT_NAMES", "DDPG", "DDPGConfig", "DDQN", "DDQNConfig", "ReplayBuffer", "SAC", "SAC2019", "SACConfig",
    "TD3", "TD3Config", "evaluate", "load", "make_config", "recorded_env", "run_episodes", "summarize", "train",
]
