"""pixnav_models: the seven policy variants of SSM-PixNav (plus two ablations),
a pure-PyTorch Mamba block, the loss and training. Imports ``pixnav_data`` only
for the loader and batch contract; never imports ``pixnav_bench``."""

from .registry import build, load, names, save

__all__ = ["build", "load", "names", "save"]
