"""drlurban: model-free deep RL for urban autonomous driving (Chen, Yuan, Tomizuka, 2019),
reproduced on highway-env's roundabout."""

__version__ = "0.1.0"
