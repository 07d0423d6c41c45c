"""vista-exp: reproduce, ablate and extend VISTA (track-following DPO + latent distillation for VLAs)."""

__version__ = "0.1.0"

from os import environ as _environ
from pathlib import Path as _Path

# the config folder every command composes from (VISTA_CONF points the commands at another copy of conf/)
CONF_DIR = _Path(_environ.get("VISTA_CONF", _Path(__file__).resolve().parents[2] / "conf"))

# the config schema in Hydra's ConfigStore, before anything composes conf/ (every group file names its schema)
from vista_exp import schema as _schema  # noqa: E402,F401
