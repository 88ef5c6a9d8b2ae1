# Baseline ENav: no heuristic; every pose scores 0, paths are ranked by C_goal alone.
kind: none
