"""Neural networks as plain nn.Modules (no data loading, no files): RVT's multi-view transformer
(its encoder E apart) and 3D-MVP's masked autoencoder around E."""

from mvpdata.configs.train import MaeConfig
from mvpdata.models.mae import MVTMAE
from mvpdata.models.rvt import ARCHS, RVTMVT, RVTConfig, RVTEncoder, arch_config

__all__ = ["RVTMVT", "RVTEncoder", "RVTConfig", "ARCHS", "arch_config", "MVTMAE", "MaeConfig"]
