"""Per-pose ACE-failure heuristics for MLNav's C_proxy (docs/concepts.md, The planner): none /
oracle / learned / sobel.

One interface, :meth:`Heuristic.failure_scores(local_map, rover_pose, poses_world) -> (U,)`,
scores in [0, 1] (1 = ACE surely fails there). Chosen by config (``conf/heuristic/*.yaml``,
key ``kind``) through :func:`build_heuristic`.

- ``none`` (Baseline ENav): zeros.
- ``oracle``: the true 8-heading ACE map of the *perceived* map (:meth:`Ace.map`), 0/1: the
  lower bound a learned heuristic can approach.
- ``learned``: the ONNX network (:class:`~mlnav.planner.heuristic_onnx.OnnxHeuristic`), one
  inference per cycle on the crop's heights relative to the ground under the rover.
- ``sobel``: the hand-made gradient heuristic of Abcouwer et al. 2020 ("Machine learning
  based path planning for improved rover navigation"): Sobel slope of the heights, averaged
  (or maxed) over the rover's footprint, divided by a slope limit; heading-independent.

The map-based heuristics work on one rover-centric, world-aligned crop of ``crop_size``
cells (:meth:`Grid.crop_centered`: channel k keeps meaning world heading k·45°), compute a
score map (K, S, S) once (K = 8 headings, or 1), and read every pose in one gather: the
pose's cell, and its heading's channel —

- ``heading_interpolation: nearest``: channel :func:`~mlnav.grid.channel_of_heading` (psi);
- ``heading_interpolation: linear``: (1 − t)·map[k] + t·map[k + 1] with psi = (k + t)·45°.

Poses outside the crop score 1 (nothing is known there). The score map is cached: a second
call on a crop with the same origin and contents (heights and layers; compared cell by cell,
so a map updated in place is never served stale) reuses it — one inference / one ACE map
per planning cycle.
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mlnav.ace import ACE_VERSION
from mlnav.config import as_dict, check_keys
from mlnav.grid import CEILING_LAYER, HEADING_STEP, N_HEADINGS, Grid, Pose, channel_of_heading
from mlnav.heuristic_contract import calibrated_probability

log = logging.getLogger(__name__)

HEADING_INTERPOLATIONS = ("nearest", "linear")
OUTSIDE_SCORE = 1.0  # a pose off the crop: nothing known, assume it fails


class Heuristic(ABC):
    """Predicted ACE failure of poses: ``failure_scores(...)`` (U,) float64 in [0, 1]."""

    name: str = "heuristic"

    @abstractmethod
    def failure_scores(
        self, local_map: Grid, rover_pose: Pose, poses_world: np.ndarray
    ) -> np.ndarray:
        """Scores of ``poses_world`` (U, 3) world (x, y, psi) on ``local_map`` (the rover's
        map, NaN unknown) seen from ``rover_pose``."""

    def clear_cache(self) -> None:  # noqa: B027 - a no-op default, not an abstract hook
        """Forget any per-map result kept between calls (no-op without a cache)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class NoHeuristic(Heuristic):
    """Baseline ENav: every pose scores 0 (C_proxy = 0)."""

    name = "none"

    def failure_scores(
        self, local_map: Grid, rover_pose: Pose, poses_world: np.ndarray
    ) -> np.ndarray:
        return np.zeros(len(np.asarray(poses_world).reshape(-1, 3)), np.float64)


def lookup_scores(
    score_map: np.ndarray,
    crop: Grid,
    poses_world: np.ndarray,
    interpolation: str = "nearest",
    outside: float = OUTSIDE_SCORE,
    transform: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """(U,) scores of world poses from a (K, S, S) score map on ``crop`` (K = 8 or 1).

    Cell: the crop cell containing (x, y) (:meth:`Grid.world_to_cell`). Channel: see the
    module docstring (ignored when K = 1). Off the crop: ``outside``. ``transform``: an
    elementwise map from the map's values to scores, applied to the values read (before
    the heading interpolation), so a map of logits is turned into probabilities only at
    the poses asked for.
    """
    f = (lambda v: v) if transform is None else transform
    poses = np.asarray(poses_world, dtype=np.float64).reshape(-1, 3)
    k_maps, rows, cols = score_map.shape
    r, c = crop.world_to_cell(poses[:, 0], poses[:, 1])
    inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    r, c = np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)
    if k_maps == 1:
        s = f(score_map[0, r, c]).astype(np.float64)
    elif k_maps != N_HEADINGS:
        raise ValueError(f"score map must have 1 or {N_HEADINGS} channels, got {k_maps}")
    elif interpolation == "nearest":
        s = f(score_map[channel_of_heading(poses[:, 2]), r, c]).astype(np.float64)
    elif interpolation == "linear":
        t = np.mod(poses[:, 2], 2 * np.pi) / HEADING_STEP
        k0 = np.floor(t).astype(np.int64)
        frac = t - k0
        k0 %= N_HEADINGS
        k1 = (k0 + 1) % N_HEADINGS
        s0 = f(score_map[k0, r, c]).astype(np.float64)
        s1 = f(score_map[k1, r, c]).astype(np.float64)
        s = (1.0 - frac) * s0 + frac * s1
    else:
        raise ValueError(
            f"unknown heading_interpolation {interpolation!r}; "
            f"valid: {', '.join(HEADING_INTERPOLATIONS)}"
        )
    return np.where(inside, s, outside)


class MapHeuristic(Heuristic):
    """A heuristic that scores a rover-centric crop once and looks poses up in it.

    Subclasses implement :meth:`score_map`, a function of the crop alone (so it can be
    cached on the crop's contents). One whose scores are an elementwise function of a
    cheaper map (a network's logits) returns that map from :meth:`raw_map` and the function
    from :meth:`scores_of`: the planner caches the raw map and turns only the looked-up
    values into scores.
    """

    def __init__(self, crop_size: int, resolution: float, heading_interpolation: str = "nearest"):
        if int(crop_size) != crop_size or crop_size <= 0:
            raise ValueError(f"crop_size must be a positive number of cells, got {crop_size!r}")
        if not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"resolution must be a positive m/cell, got {resolution!r}")
        if heading_interpolation not in HEADING_INTERPOLATIONS:
            raise ValueError(
                f"unknown heading_interpolation {heading_interpolation!r}; "
                f"valid: {', '.join(HEADING_INTERPOLATIONS)}"
            )
        self.crop_size = int(crop_size)
        self.resolution = float(resolution)
        self.heading_interpolation = heading_interpolation
        self._cached: tuple[Grid, np.ndarray] | None = None
        self.outside_score = OUTSIDE_SCORE  # poses off the crop (heuristic.outside_score)
        self.n_score_maps = 0  # score maps computed (inferences / ACE maps), for tests and logs

    @abstractmethod
    def score_map(self, crop: Grid) -> np.ndarray:
        """(K, S, S) float scores of the crop's cells, K = 8 headings or 1."""

    def raw_map(self, crop: Grid) -> np.ndarray:
        """(K, S, S): the map :meth:`scores_of` turns into :meth:`score_map` (default: it)."""
        return self.score_map(crop)

    def scores_of(self, raw: np.ndarray) -> np.ndarray:
        """Scores of values of :meth:`raw_map`, elementwise (default: the values)."""
        return raw

    def crop(self, local_map: Grid, rover_pose: Pose) -> Grid:
        if not math.isclose(local_map.resolution, self.resolution, rel_tol=1e-6):
            raise ValueError(
                f"{self.name} heuristic is set up for {self.resolution} m/cell maps, the map has "
                f"{local_map.resolution} m/cell; set heuristic.resolution (and crop_size) to "
                "the planner map's"
            )
        return local_map.crop_centered(rover_pose.x, rover_pose.y, self.crop_size)

    def clear_cache(self) -> None:
        self._cached = None

    def cached_raw_map(self, crop: Grid) -> np.ndarray:
        if self._cached is not None and _same_crop(self._cached[0], crop):
            return self._cached[1]
        raw = np.asarray(self.raw_map(crop))
        self.n_score_maps += 1
        self._cached = (crop, raw)
        return raw

    def failure_scores(
        self, local_map: Grid, rover_pose: Pose, poses_world: np.ndarray
    ) -> np.ndarray:
        crop = self.crop(local_map, rover_pose)
        raw = self.cached_raw_map(crop)
        return lookup_scores(
            raw, crop, poses_world, self.heading_interpolation, self.outside_score, self.scores_of
        )


def _same_crop(a: Grid, b: Grid) -> bool:
    if a.origin != b.origin or a.shape != b.shape or a.layers.keys() != b.layers.keys():
        return False
    if not np.array_equal(a.height, b.height, equal_nan=True):
        return False
    return all(
        np.array_equal(a.layers[k], b.layers[k], equal_nan=a.layers[k].dtype.kind == "f")
        for k in a.layers
    )


class OracleHeuristic(MapHeuristic):
    """ACE itself on the perceived crop: 1 where :meth:`Ace.map` fails, else 0."""

    name = "oracle"

    def __init__(self, ace: Any, crop_size: int, heading_interpolation: str = "nearest"):
        super().__init__(crop_size, ace.resolution, heading_interpolation)
        self.ace = ace

    def score_map(self, crop: Grid) -> np.ndarray:
        return self.ace.map(crop, bounds=False).fail.astype(np.float32)


def reference_height(crop: Grid, radius_m: float) -> float:
    """Height (m) of the ground under the rover at the crop's centre cell, robustly.

    Median of the known cells within ``radius_m`` of that cell's centre (the rover's own
    footprint is often unseen, so a ring of neighbours is used); if none, the median of the
    crop's known cells; if none, 0.
    """
    h = crop.height
    known = np.isfinite(h)
    if not known.any():
        return 0.0
    s_r, s_c = h.shape
    rows, cols = np.ogrid[:s_r, :s_c]
    d2 = ((rows - s_r // 2) ** 2 + (cols - s_c // 2) ** 2) * crop.resolution**2
    near = known & (d2 <= radius_m**2)
    return float(np.median(h[near] if near.any() else h[known]))


class LearnedHeuristic(MapHeuristic):
    """The ONNX network: P(ACE fails) per cell and heading channel, one inference per crop.

    Input: the crop's heights and the ceilings of its occluded cells, both minus
    :func:`reference_height` (NaN unknown), as in training. ``model`` is an
    :class:`OnnxHeuristic` (or anything with ``metadata.crop_size``, ``metadata.resolution``,
    ``metadata.pos_weight`` and ``predict_logits(height (S, S), ceiling (S, S) | None) ->
    (8, S, S)``). The planner keeps the logits and calibrates only the poses it looks up
    (:func:`calibrated_probability`, elementwise): the same scores as the whole map's.
    """

    name = "learned"

    def __init__(
        self, model: Any, heading_interpolation: str = "nearest", reference_radius_m: float = 1.5
    ):
        super().__init__(model.metadata.crop_size, model.metadata.resolution, heading_interpolation)
        if not reference_radius_m > 0:
            raise ValueError(f"reference_radius_m must be positive, got {reference_radius_m}")
        self.model = model
        self.reference_radius_m = float(reference_radius_m)

    def raw_map(self, crop: Grid) -> np.ndarray:
        z_ref = np.float32(reference_height(crop, self.reference_radius_m))
        ceiling = crop.layers.get(CEILING_LAYER)
        return self.model.predict_logits(
            crop.height - z_ref, None if ceiling is None else ceiling - z_ref
        )

    def scores_of(self, raw: np.ndarray) -> np.ndarray:
        return calibrated_probability(raw, self.model.metadata.pos_weight)

    def score_map(self, crop: Grid) -> np.ndarray:
        return self.scores_of(self.raw_map(crop))


def sobel_slope(height: np.ndarray, resolution: float) -> np.ndarray:
    """|∇z| (tan of the slope) by 3×3 Sobel: NaN where the 3×3 stencil touches unknown.

    cv2.Sobel's 3×3 kernel sums 8 · res · ∂z/∂x over a plane, hence the 1 / (8 · res).
    """
    h = np.asarray(height, dtype=np.float64)
    unknown = ~np.isfinite(h)
    # Explicit mask: OpenCV may skip a kernel's zero taps, so a NaN would not always spread.
    touched = cv2.dilate(unknown.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    z = np.where(unknown, 0.0, h)
    gx = cv2.Sobel(z, cv2.CV_64F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(z, cv2.CV_64F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return np.where(touched, np.nan, np.hypot(gx, gy) / (8.0 * resolution))


class SobelHeuristic(MapHeuristic):
    """Abcouwer et al. 2020's gradient heuristic, heading-independent (1 channel).

    score = clip(atan(|Sobel ∇z|) / slope_limit, 0, 1) per cell, unknown cells (or cells
    whose 3×3 stencil touches one) ``unknown_score``; then the ``footprint_filter`` ("mean"
    or "max") over a ``footprint_m`` square (0: per cell).
    """

    name = "sobel"

    def __init__(
        self,
        crop_size: int,
        resolution: float,
        slope_limit_deg: float = 25.0,
        footprint_m: float = 2.0,
        footprint_filter: str = "mean",
        unknown_score: float = 0.5,
    ):
        super().__init__(crop_size, resolution, "nearest")
        if not 0 < slope_limit_deg < 90:
            raise ValueError(f"slope_limit_deg must be in (0, 90), got {slope_limit_deg}")
        if footprint_filter not in ("mean", "max"):
            raise ValueError(f"unknown footprint_filter {footprint_filter!r}; valid: mean, max")
        if not 0 <= unknown_score <= 1:
            raise ValueError(f"unknown_score must be in [0, 1], got {unknown_score}")
        if not footprint_m >= 0:
            raise ValueError(f"footprint_m must be >= 0, got {footprint_m}")
        self.slope_limit = math.radians(slope_limit_deg)
        self.footprint_m = float(footprint_m)
        self.footprint_filter = footprint_filter
        self.unknown_score = float(unknown_score)

    def score_map(self, crop: Grid) -> np.ndarray:
        g = sobel_slope(crop.height, crop.resolution)
        with np.errstate(invalid="ignore"):
            s = np.clip(np.arctan(g) / self.slope_limit, 0.0, 1.0)
        s = np.where(np.isfinite(s), s, self.unknown_score).astype(np.float32)
        k = 2 * int(round(self.footprint_m / crop.resolution / 2)) + 1
        if k > 1:
            if self.footprint_filter == "mean":
                s = cv2.blur(s, (k, k), borderType=cv2.BORDER_REPLICATE)
            else:
                s = cv2.dilate(s, np.ones((k, k), np.uint8), borderType=cv2.BORDER_REPLICATE)
        return s[None]


# --- factory ------------------------------------------------------------------------------
def _build_none(cfg: dict[str, Any], ace: Any) -> Heuristic:
    check_keys(cfg, ["kind"], "heuristic")
    return NoHeuristic()


def _check_resolution(cfg: dict[str, Any], resolution: float, what: str) -> None:
    if "resolution" in cfg and not math.isclose(float(cfg["resolution"]), resolution, rel_tol=1e-6):
        raise ValueError(
            f"heuristic.resolution is {cfg['resolution']} m/cell but {what} is for {resolution} "
            "m/cell; use the same resolution for the map, ACE and the heuristic"
        )


def _build_oracle(cfg: dict[str, Any], ace: Any) -> Heuristic:
    check_keys(cfg, ["kind", "crop_size", "resolution", "heading_interpolation"], "heuristic")
    if ace is None:
        raise ValueError(
            "the oracle heuristic needs the planner's ACE: build_heuristic(cfg, ace=Ace(...))"
        )
    _check_resolution(cfg, ace.resolution, "ACE")
    return OracleHeuristic(
        ace, int(cfg.get("crop_size", 320)), cfg.get("heading_interpolation", "nearest")
    )


# The exported model a checkout trains (pipelines.export, from the working directory) and the
# one shipped with the code (pretrained/, written by pipelines.release).
TRAINED_MODEL = Path("models/heuristic.onnx")
PRETRAINED_MODEL = Path(__file__).resolve().parents[2] / "pretrained" / "heuristic.onnx"


def resolve_model_path(value: str | Path) -> Path:
    """The ONNX file ``heuristic.model_path`` names: ``auto`` is this checkout's trained model
    (``models/heuristic.onnx``) when there is one, else the shipped ``pretrained/heuristic.onnx``;
    any other value is that path."""
    if str(value) != "auto":
        return Path(value)
    if TRAINED_MODEL.is_file():
        return TRAINED_MODEL
    if PRETRAINED_MODEL.is_file():
        return PRETRAINED_MODEL
    raise FileNotFoundError(
        f"heuristic.model_path=auto found neither a trained {TRAINED_MODEL} nor the shipped "
        f"{PRETRAINED_MODEL}: run `make demo` (trains and exports one) or give "
        "heuristic.model_path=<an ONNX file from pipelines.export>"
    )


def _build_learned(cfg: dict[str, Any], ace: Any) -> Heuristic:
    from mlnav.planner.heuristic_onnx import OnnxHeuristic

    valid = ["kind", "model_path", "threads", "crop_size", "resolution", "heading_interpolation",
             "reference_radius_m"]  # fmt: skip
    check_keys(cfg, valid, "heuristic")
    missing = [k for k in ("model_path", "threads") if cfg.get(k) is None]
    if missing:
        raise ValueError(
            f"learned heuristic config lacks {', '.join(missing)}: set heuristic.model_path "
            "(an ONNX file from pipelines.export) and heuristic.threads (ONNX Runtime threads)"
        )
    model = OnnxHeuristic(
        resolve_model_path(cfg["model_path"]),
        threads=int(cfg["threads"]),
        expected_resolution=None if cfg.get("resolution") is None else float(cfg["resolution"]),
        expected_crop_size=None if cfg.get("crop_size") is None else int(cfg["crop_size"]),
        expected_ace_version=ACE_VERSION,  # a network of another ACE's labels is stale
    )
    return LearnedHeuristic(
        model,
        heading_interpolation=cfg.get("heading_interpolation", "nearest"),
        reference_radius_m=float(cfg.get("reference_radius_m", 1.5)),
    )


def _build_sobel(cfg: dict[str, Any], ace: Any) -> Heuristic:
    valid = ["kind", "crop_size", "resolution", "slope_limit_deg", "footprint_m",
             "footprint_filter", "unknown_score"]  # fmt: skip
    check_keys(cfg, valid, "heuristic")
    if ace is not None:
        _check_resolution(cfg, ace.resolution, "ACE")
    return SobelHeuristic(
        crop_size=int(cfg.get("crop_size", 320)),
        resolution=float(cfg.get("resolution", 0.05)),
        slope_limit_deg=float(cfg.get("slope_limit_deg", 25.0)),
        footprint_m=float(cfg.get("footprint_m", 2.0)),
        footprint_filter=str(cfg.get("footprint_filter", "mean")),
        unknown_score=float(cfg.get("unknown_score", 0.5)),
    )


HEURISTICS = {
    "none": _build_none,
    "oracle": _build_oracle,
    "learned": _build_learned,
    "sobel": _build_sobel,
}


def build_heuristic(cfg: Mapping[str, Any] | None, *, ace: Any = None) -> Heuristic:
    """The heuristic named by ``cfg["kind"]`` (``conf/heuristic/<kind>.yaml``).

    ``ace``: the planner's :class:`~mlnav.ace.ace.Ace` (needed by ``oracle``; checked against
    the configured resolution by ``sobel`` when given). ``None`` config means ``none``.
    """
    cfg = {"kind": "none"} if cfg is None else as_dict(cfg, "heuristic")
    cfg.pop("_target_", None)
    kind = cfg.get("kind")
    if kind not in HEURISTICS:
        raise ValueError(
            f"unknown heuristic kind {kind!r}; valid kinds: {', '.join(sorted(HEURISTICS))} "
            "(choose with heuristic=<kind>, conf/heuristic/<kind>.yaml)"
        )
    outside = cfg.pop("outside_score", None)
    heuristic = HEURISTICS[kind](cfg, ace)
    if outside is not None:
        if not isinstance(heuristic, MapHeuristic):
            raise ValueError(
                "heuristic.outside_score applies to the map heuristics (learned, oracle, "
                f"sobel), not to {kind!r}; remove it"
            )
        if not 0.0 <= float(outside) <= 1.0:
            raise ValueError(f"heuristic.outside_score must be in [0, 1], got {outside!r}")
        heuristic.outside_score = float(outside)
    return heuristic
