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
    """act(observation, step) for a trained policy: fuse, render, predict, decode (RVT's act).

    rows: the number of rows of every forward (act_batch pads its observations to it). On a CPU a
    row's output depends, in its last bits, on how many rows the forward has and on nothing else
    (not on the other rows, nor on its place among them), so padding to a fixed count makes each
    episode's actions a function of its own observations and `rows` alone: the same for any
    number of workers, any order of episodes and any resumption. rows 1 is the one-episode loop."""

    observes = True
    cloud_only = True  # it reads the fused cloud inside the scene bounds, nothing else of the frames

    def __init__(self, model, image_size: int, device="cpu", embed=None, time_input: bool = True, rows: int = 1):
        self.model, self.s, self.device = model.to(device).eval(), image_size, device
        self.embed = embed or hashed_embeddings
        self.time_input = time_input  # False: the policy was trained with the time held at 0 (--no-time)
        if rows < 1:
            raise ValueError(f"rows must be at least 1, got {rows}")
        self.rows = rows
        # keep_inputs: each act_batch keeps its rows' inputs, so that explain(i) can say what row i
        # saw and said (eval --save-frames); off, nothing is kept
        self.keep_inputs, self._last = False, None

    def __call__(self, obs: dict, step: int) -> np.ndarray:
        return self.act_batch([obs], [step])[0]

    @torch.no_grad()
    def act_batch(self, observations: list[dict], steps: list[int]) -> np.ndarray:
        """(n, 9) actions of n <= rows observations, one forward of `rows` rows (the first
        observation repeated in the rows left over)."""
        n = len(observations)
        if not 1 <= n <= self.rows:
            raise ValueError(f"{n} observations for a forward of {self.rows} rows")
        clouds = [actions.observation_cloud(o["rgb"], o["points"], o["depth"], contract.CAMERA_FAR) for o in observations]
        pad = [0] * (self.rows - n)
        img = render_batch([clouds[i][0] for i in range(n)], [clouds[i][1] for i in range(n)], self.s, self.device)
        prop = torch.from_numpy(np.stack([o["proprio"] for o in observations]))
        lang = self.embed([o["instruction"] for o in observations])
        if pad:  # repeat the first row: a row's output does not depend on the others
            img, prop, lang = img[[*range(n), *pad]], prop[[*range(n), *pad]], lang[[*range(n), *pad]]
        prop = model_proprio(prop, self.time_input).to(self.device)
        out = self.model(img, prop, lang.to(self.device))
        if self.keep_inputs:
            self._last = (img, prop, lang)
        return decode_action({k: v[:n] for k, v in out.items()})

    @torch.no_grad()
    def explain(self, i: int) -> dict:
        """What row i of the last act_batch saw and said: its five virtual views' rgb (5, 3, S, S)
        uint8 and translation heatmaps (5, S, S) float16 (softmax over each view). The heatmaps come
        from a forward of that row alone, so that they are the same bits whatever the batch it was
        acted in (a forward of more rows differs in the last bits; its action does not)."""
        if self._last is None:
            raise RuntimeError("explain() needs keep_inputs set before act_batch")
        img, prop, lang = (x[i:i + 1] for x in self._last)
        out = self.model(img, prop, lang.to(self.device))
        rgb = (img[0, :, contract.CH_RGB].clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
        v, s = out["trans"].shape[1], out["trans"].shape[-1]
        heat = torch.softmax(out["trans"][0].reshape(v, -1).float(), dim=-1).reshape(v, s, s)
        return {"views": rgb, "heatmaps": heat.cpu().numpy().astype(np.float16)}
