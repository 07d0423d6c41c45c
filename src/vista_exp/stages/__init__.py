"""Training stages as LightningModules over one VLA."""

from vista_exp.stages.distill import DistillModule
from vista_exp.stages.sft import SFTModule
from vista_exp.stages.track_dpo import TrackDPOModule

__all__ = ["DistillModule", "SFTModule", "TrackDPOModule"]
