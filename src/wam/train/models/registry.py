"""The model registry: names to world-model classes, and the config that rebuilds a model."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from wam.errors import InputError

__all__ = ["MODELS", "ModelConfig", "ParameterCount", "build_model", "count_parameters", "register_model"]

MODELS: dict[str, type[nn.Module]] = {}


def register_model(name: str) -> Callable[[type[nn.Module]], type[nn.Module]]:
    """Class decorator: register a world model under ``name`` (lower case, e.g. ``"dignet-l"``).

    The class takes ``in_channels`` as its first argument, has a class attribute ``paper_params`` and
    returns ``(delta_h_n [B, R, R], volume_n [B])`` from ``forward(x [B, C_in, R, R])``.
    """

    def decorate(cls: type[nn.Module]) -> type[nn.Module]:
        if name in MODELS and MODELS[name] is not cls:
            raise ValueError(f"model name {name!r} is already registered to {MODELS[name].__name__}")
        if not hasattr(cls, "paper_params"):
            raise TypeError(f"model {cls.__name__} must define the class attribute paper_params")
        MODELS[name] = cls
        cls.model_name = name
        return cls

    return decorate


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a registered model: its name, input channels and options.

    ``to_dict``/``from_dict`` round-trip through JSON (the checkpoint's config).
    """

    name: str
    in_channels: int = 6
    options: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "in_channels": self.in_channels, "options": dict(self.options)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        try:
            return cls(str(data["name"]), int(data.get("in_channels", 6)), dict(data.get("options", {})))
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(
                f"model config {data!r}: needs 'name', optional 'in_channels' and 'options'"
            ) from err


def build_model(name: str | ModelConfig, /, *, in_channels: int = 6, seed: int | None = None,
                **options: Any) -> nn.Module:
    """Build the registered model ``name`` for ``in_channels`` inputs.

    ``name`` may be a :class:`ModelConfig` (its channels and options win). ``seed`` initialises the
    weights from a private generator state, leaving the global torch RNG untouched. The model gets a
    ``config`` attribute holding the :class:`ModelConfig` that rebuilds it.
    """
    config = name if isinstance(name, ModelConfig) else ModelConfig(name, in_channels, dict(options))
    key = config.name.lower()
    if key not in MODELS:
        raise InputError(f"unknown model {config.name!r}; known: {', '.join(sorted(MODELS))}")
    if config.in_channels < 1:
        raise InputError(f"model {config.name!r}: in_channels must be >= 1, got {config.in_channels}")
    cls = MODELS[key]
    if seed is None:
        model = cls(config.in_channels, **config.options)
    else:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = cls(config.in_channels, **config.options)
    model.config = ModelConfig(key, config.in_channels, dict(config.options))
    return model


@dataclass(frozen=True)
class ParameterCount:
    """Parameter count of a model: ``trained`` (the figure compared with the paper) and ``ema`` (the
    elements of an EMA target kept as buffers, which receive no gradients, e.g. Terrain-JEPA's target
    encoder)."""

    trained: int
    ema: int

    @property
    def total(self) -> int:
        return self.trained + self.ema


def count_parameters(model: nn.Module) -> ParameterCount:
    """Count ``model``'s parameters, and the EMA target elements it declares via ``ema_numel()``."""
    trained = sum(p.numel() for p in model.parameters())
    ema_numel = getattr(model, "ema_numel", None)
    return ParameterCount(trained, int(ema_numel()) if callable(ema_numel) else 0)
