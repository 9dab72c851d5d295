"""RVT-1's policy in one room: what the trainer (mvpdata.train.policy), eval (mvpdata.stages.eval),
the analyses and export share about it. The network itself is mvpdata.models.rvt; its settings
PolicyParams live with the other settings (mvpdata.configs.stages).

- inputs: demos samples into batches, the fused clouds into the five virtual views, RVT's SE(3)
  augmentation and image noise, the proprioception as the network takes it;
- heads: RVT's training targets, its loss, and the action its agent decodes from the heads;
- files: building the network (fresh, from train mae's encoder, or from whole weights), policy.pt
  and encoder.pt, the settings and text encoder a trained policy needs;
- rvt_io: RVT's own checkpoints (`mvt1.` keys), read and written;
- actor: a trained policy acting in the simulator (fuse, render, predict, decode).
"""
