"""vista-exp: reproduce, ablate and extend VISTA (track-following DPO + latent distillation for VLAs)."""

__version__ = "0.1.0"
