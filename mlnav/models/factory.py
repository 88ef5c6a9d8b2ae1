"""Architecture name → class. Every model maps (B, 3, H, W) inputs to (B, 8, H, W) logits."""

from __future__ import annotations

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
    return registry[name](**kwargs)
