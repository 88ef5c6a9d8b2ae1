"""Config plumbing shared by every stage: plain dicts from Hydra configs, unknown-key checks."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any


def as_dict(cfg: Any, section: str) -> dict[str, Any]:
    """A plain, resolved ``dict`` from a DictConfig or mapping (``section`` names it in errors)."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return dict(OmegaConf.to_container(cfg, resolve=True))  # type: ignore[arg-type]
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{section} config must be a mapping, got {type(cfg).__name__}")
    return dict(cfg)


def check_keys(cfg: Mapping[str, Any], valid: Iterable[str], section: str) -> None:
    """Raise a ValueError naming every unknown key of ``cfg`` and listing the valid ones.

    ``_target_`` (Hydra instantiation) is always allowed.
    """
    valid = set(valid)
    unknown = sorted(str(k) for k in cfg if k not in valid and k != "_target_")
    if unknown:
        raise ValueError(
            f"unknown key(s) {', '.join(f'{section}.{u}' for u in unknown)}; "
            f"valid keys: {', '.join(sorted(valid))}"
        )
