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


def dataclass_from_config(cls: type, cfg: Any, section: str) -> Any:
    """An instance of dataclass ``cls`` from a dict or Hydra ``DictConfig`` (``cfg`` itself if
    it already is one, the defaults if None): missing keys take the defaults, an unknown key
    is a ValueError naming it (``_target_`` is dropped)."""
    from dataclasses import fields

    if cfg is None:
        return cls()
    if isinstance(cfg, cls):
        return cfg
    cfg = as_dict(cfg, section)
    valid = [f.name for f in fields(cls)]
    check_keys(cfg, valid, section)
    return cls(**{k: v for k, v in cfg.items() if k in valid})
