"""Learning contact points and forces from video with the simulator in the training loop.

``learn`` imports ``forceopt`` (data, geometry, simulator, wrench, viz), never the reverse. Modules:
config (presets, modes), data (clips -> one typed batch), backbone + features (frozen CNN and its
on-disk feature cache), parts + model (the network assembled from a mode), simulate (the ONE module
that calls the simulator), losses, metrics, baselines, train, evaluate.
"""
