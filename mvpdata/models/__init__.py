"""Neural networks as plain nn.Modules (no data loading, no files): RVT's multi-view transformer
(its encoder E apart) and 3D-MVP's masked autoencoder around E."""

from mvpdata.configs.models import ARCHS, RVTConfig, arch_config
from mvpdata.configs.train import MaeConfig
from mvpdata.models.mae import MVTMAE
from mvpdata.models.rvt import RVTMVT, RVTEncoder

__all__ = ["RVTMVT", "RVTEncoder", "RVTConfig", "ARCHS", "arch_config", "MVTMAE", "MaeConfig"]
