"""`ReasonNetAgent`: a trained ReasonNet checkpoint driving a DOS env through the benchmark's Agent API.

    dos-bench --agent reasonnet                                          # the shipped reasonnet_agent/weights/cpu.pt
    dos-bench --agent reasonnet --agent-kwargs '{"checkpoint": "runs/cpu_stage2/model.pt"}'
    dos-bench --agent reasonnet-memory-wipe                              # the same, its memory emptied every frame

It drives from the observation and one number of map knowledge, the route's speed limit (the perception
view's `free_speed`, which caps the speed the controller asks for), streaming one frame per 10 Hz step with the
model's memory reset in `reset()`. The env must render the sensors the checkpoint was trained with: the agent
declares them (`env_config_for`, read by the runner), and an observation of another size is an error naming
both. A checkpoint drives at the stage it was trained to: a stage-1 one from its single-frame plan and stage-1
BEV map (no memory, no occupancy), a quick look at a perception before the hour its stage 2 takes; loaded as
stage 2 it would drive with reasoning modules that were never trained.
"""
from __future__ import annotations

from importlib.resources import files
from typing import Any

import numpy as np
import torch

from dos_envs.agent import PERCEPTION_KEY, Agent
from dos_envs.contract import CAMERA_NAMES

from .checkpoint import load_model, read_checkpoint
from .controller import Controller, ControllerConfig
from .panels import prediction_panels

# package data (pyproject's package-data), so that `--agent reasonnet` drives from an installed wheel too
DEFAULT_CHECKPOINT = str(files(__package__) / "weights" / "cpu.pt")


class ReasonNetAgent(Agent):
    privileged = False

    def __init__(self, checkpoint: str = DEFAULT_CHECKPOINT, threads: int = 1, controller: dict[str, Any] | None = None,
                 wipe_memory: bool = False):
        torch.set_num_threads(threads)
        self.wipe_memory = wipe_memory
        self.model, meta = load_model(checkpoint)  # at its own stage
        self.sensors = meta["sensors"]
        self.controller = Controller(self.model.cfg, ControllerConfig.from_dict(controller or {}))
        self.checked = False
        self.outputs: dict[str, torch.Tensor] = {}  # the last step's model outputs

    @classmethod
    def artifacts_for(cls, checkpoint: str = DEFAULT_CHECKPOINT, **_: Any) -> list[str]:
        return [checkpoint]

    @classmethod
    def env_config_for(cls, checkpoint: str = DEFAULT_CHECKPOINT, **_: Any) -> dict[str, Any]:
        """The env config this agent needs: the checkpoint's sensors."""
        return {"sensors": read_checkpoint(checkpoint)["sensors"]}

    def reset(self) -> None:
        self.model.reset()
        self.controller.reset()

    def check_observation(self, obs: dict[str, np.ndarray]) -> None:
        expected = {name: (self.sensors[name]["height"], self.sensors[name]["width"], 3) for name in CAMERA_NAMES}
        expected["lidar"] = (self.sensors["lidar"]["points"], 4)
        for key, shape in expected.items():
            got = tuple(np.shape(obs[key])) if key in obs else None
            if got != shape:
                raise ValueError(f"observation {key!r} is {got}, the checkpoint was trained with {shape}: make the env "
                                 f"with the checkpoint's sensors (ReasonNetAgent.env_config_for)")
        self.checked = True

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        if not self.checked:
            self.check_observation(obs)
        if self.wipe_memory:  # an inference-time intervention: every frame reads an empty memory bank
            self.model.memory = None
        self.outputs = self.model.step(obs)
        view = info.get(PERCEPTION_KEY)
        return self.controller.step(self.outputs, speed=float(np.asarray(obs["speed"]).reshape(-1)[0]),
                                    speed_limit=None if view is None else view.free_speed)

    def dashboard_panels(self, focus: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The last step's predictions (BEV map, waypoints, signs, occupancy), the memory attention of the
        BEV cell at the ego-frame point `focus` and the recalled object heat (`panels.py`)."""
        temporal = self.model.temporal
        return prediction_panels(self.outputs, self.model.cfg, temporal.attention, focus, temporal.recalled)


class MemoryWipedReasonNetAgent(ReasonNetAgent):
    """The same checkpoint with its memory bank emptied before every frame (`reasonnet-memory-wipe`): the most
    direct test of whether the model's driving uses its memory."""

    def __init__(self, checkpoint: str = DEFAULT_CHECKPOINT, threads: int = 1, controller: dict[str, Any] | None = None):
        super().__init__(checkpoint, threads, controller, wipe_memory=True)
