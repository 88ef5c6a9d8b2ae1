"""What the rover sees of the ground truth (docs/concepts.md, Perception): the mast cameras' sensor
model (:mod:`.sensor`), the viewshed with occlusion, noise and ceilings of one view
(:mod:`.viewshed`), and the fusion of views into the rover's map (:mod:`.fusion`). The
dataset and the simulator both see through it."""

from mlnav.grid import CEILING_LAYER
from mlnav.perception.fusion import MAP_FUSION, FusionMethod, fuse
from mlnav.perception.sensor import PerceptionConfig
from mlnav.perception.viewshed import RANGE_LAYER, VARIANCE_LAYER, local_map_size, perceive

__all__ = [
    "CEILING_LAYER",
    "MAP_FUSION",
    "RANGE_LAYER",
    "VARIANCE_LAYER",
    "FusionMethod",
    "PerceptionConfig",
    "fuse",
    "local_map_size",
    "perceive",
]
