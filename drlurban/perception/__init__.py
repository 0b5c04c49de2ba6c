"""Stage 3, what the agent sees: the rasterizer, the paper's bird-view image, the front-view
camera of the baseline, and the picture of the whole scene for people.

Imports the task (its registry and settings helpers) and the simulation; no stage after it.
"""
