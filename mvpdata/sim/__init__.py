"""The pybullet side: a Franka Panda at a table inside the RLBench workspace, its cameras, the
tasks and their experts (keyframe discovery is mvpdata.ops.keyframes). Knows nothing of models or training."""
