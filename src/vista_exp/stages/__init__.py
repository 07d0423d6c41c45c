"""Training stages as LightningModules over one VLA."""

from vista_exp.stages.sft import SFTModule

__all__ = ["SFTModule"]
