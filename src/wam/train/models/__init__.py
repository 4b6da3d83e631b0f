"""World-model architectures, registered by name: ``build_model("dignet-l", in_channels=6)``.

Importing this package imports torch and registers the five models of the paper's Table IV.
"""

from __future__ import annotations

from wam.train.models import dignet, resunet, terrain_jepa, unet  # noqa: F401  (registers the models)
from wam.train.models.registry import (
    MODELS,
    ModelConfig,
    ParameterCount,
    build_model,
    count_parameters,
    register_model,
)

__all__ = ["MODELS", "ModelConfig", "ParameterCount", "build_model", "count_parameters", "register_model"]
