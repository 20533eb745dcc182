"""ReasonNet (Shao et al., CVPR 2023): a readable PyTorch reference implementation."""

from .config import ReasonNetConfig, config_names, get_config
from .losses import consistency_loss, reasonnet_loss
from .model.global_reasoning import GATLayer, GlobalReasoning
from .model.reasonnet import ReasonNet
from .model.temporal import MemoryBank, TemporalReasoning, l2_readout

__all__ = [
    "GATLayer",
    "GlobalReasoning",
    "MemoryBank",
    "ReasonNet",
    "ReasonNetConfig",
    "TemporalReasoning",
    "config_names",
    "consistency_loss",
    "get_config",
    "l2_readout",
    "reasonnet_loss",
]
