"""ACE, the approximate clearance evaluation: the rover model, ACE's conservative bounds and
the reference implementation they are checked against.

``ACE_VERSION`` names the meaning of ACE's pass/fail labels. It goes into every dataset's
index and every exported heuristic, and the planner refuses a heuristic trained on another
version's labels. Bump it with any change that moves a label: the wheel model and its
kernels, the kinematics, the belly or the noise rules, what a limit means.
"""

ACE_VERSION = 1
