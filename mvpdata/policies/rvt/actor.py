"""A trained policy acting in the simulator: fuse the cameras, render, predict, decode (RVT's act)."""

from __future__ import annotations

import numpy as np
import torch

from mvpdata import contract
from mvpdata.models.language import hashed_embeddings
from mvpdata.ops import actions
from mvpdata.policies.rvt.heads import decode_action
from mvpdata.policies.rvt.inputs import model_proprio, render_batch


class PolicyActor:
    """act(observation, step) for a trained policy: fuse, render, predict, decode (RVT's act)."""

    def __init__(self, model, image_size: int, device="cpu", embed=None, time_input: bool = True):
        self.model, self.s, self.device = model.to(device).eval(), image_size, device
        self.embed = embed or hashed_embeddings
        self.time_input = time_input  # False: the policy was trained with the time held at 0 (--no-time)

    @torch.no_grad()
    def __call__(self, obs: dict, step: int) -> np.ndarray:
        xyz, rgb = actions.observation_cloud(obs["rgb"], obs["points"], obs["depth"], contract.CAMERA_FAR)
        img = render_batch([xyz], [rgb], self.s, self.device)
        prop = model_proprio(torch.from_numpy(obs["proprio"])[None], self.time_input)
        out = self.model(img, prop.to(self.device),
                         self.embed([obs["instruction"]]).to(self.device))
        return decode_action(out)[0]
