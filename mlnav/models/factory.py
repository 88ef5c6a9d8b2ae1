"""Architecture name → class. Every model maps (B, 3, H, W) inputs to (B, 8, H, W) logits."""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

import torch.nn as nn

from mlnav.heuristic_contract import N_INPUT_CHANNELS, N_OUTPUT_CHANNELS


def _registry() -> dict[str, type[nn.Module]]:
    from mlnav.models.components.segnet import SegNet
    from mlnav.models.components.smp_models import DeepLabV3Plus, PSPNet
    from mlnav.models.components.unet import UNet

    return {"unet": UNet, "segnet": SegNet, "deeplabv3plus": DeepLabV3Plus, "pspnet": PSPNet}


MODEL_NAMES = ("unet", "segnet", "deeplabv3plus", "pspnet")


def build_model(name: str, **kwargs: Any) -> nn.Module:
    """Build architecture ``name`` (in 3 channels, out 8 heading logits) with its kwargs."""
    registry = _registry()
    if name not in registry:
        raise ValueError(
            f"unknown model {name!r}; valid models: {', '.join(MODEL_NAMES)} "
            "(choose with model=<name>)"
        )
    kwargs.setdefault("in_channels", N_INPUT_CHANNELS)
    kwargs.setdefault("out_channels", N_OUTPUT_CHANNELS)
    cls = registry[name]
    params = inspect.signature(cls).parameters
    unknown = sorted(set(kwargs) - set(params))
    if unknown and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        raise ValueError(
            f"model.kwargs of {name} has no {', '.join(unknown)}; valid: {', '.join(params)} "
            f"(conf/model/{name}.yaml)"
        )
    return cls(**kwargs)


def build_network(
    name: str, kwargs: Mapping[str, Any] | None = None, refiner: Mapping[str, Any] | None = None
) -> nn.Module:
    """The network a checkpoint holds: architecture ``name`` with its ``kwargs``, wrapped in a
    :class:`~mlnav.models.components.refined_unet.RefinedUNet` when ``refiner`` gives a
    :class:`~mlnav.models.components.pose_refiner.PoseRefiner`'s arguments (U-Net only)."""
    model = build_model(name, **dict(kwargs or {}))
    if not refiner:
        return model
    from mlnav.models.components.pose_refiner import PoseRefiner
    from mlnav.models.components.refined_unet import RefinedUNet

    if name != "unet":
        raise ValueError(f"a pose refiner follows a U-Net, not {name}: refine a U-Net checkpoint")
    try:
        return RefinedUNet(model, PoseRefiner(**dict(refiner)))
    except TypeError as e:
        raise ValueError(
            f"refiner: {e}; pipelines.refine writes these arguments (tau, hidden, layers, the "
            "dataset's geometry)"
        ) from e
