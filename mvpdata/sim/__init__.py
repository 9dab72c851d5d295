"""The pybullet side: a Franka Panda at a table inside the RLBench workspace, its cameras, and
keyframe discovery. Knows nothing of models or training."""
