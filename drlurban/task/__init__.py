"""Stage 2, the task: the paper's roundabout task as a gymnasium env (route, checkpoints,
reward, termination), its vocabulary, the registry of its observation types, and the
scripted route follower.

Imports only the simulation. Observation types of later stages (the bird-view, the latent
state) reach the env through the registry in `observations`, by name.
"""
