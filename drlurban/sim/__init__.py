"""Stage 1, the simulation: highway-env's roundabout scene (road network, ego, traffic), an
exact faster simulation of it, and the lock-step harness that proves the two equal.

Imports nothing else of drlurban: the scene knows no task, route or reward.
"""
