"""Neural networks as plain nn.Modules (no data loading, no files): the MVT encoder and its MAE."""

from mvpdata.models.mae import MVTMAE, MaeConfig
from mvpdata.models.mvt import MODEL_SIZES, MVTConfig, MVTEncoder

__all__ = ["MVTEncoder", "MVTConfig", "MODEL_SIZES", "MVTMAE", "MaeConfig"]
