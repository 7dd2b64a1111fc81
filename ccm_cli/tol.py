"""Tolerances, in one place (as trimesh's `constants.tol`)."""

#: Weights must sum to 1 within this (SPEC §3).
WEIGHT_SUM = 1e-6
#: A vertex is rigid (fixed) when one weight is at least 1 - RIGID.
RIGID = 1e-9
#: Below this fraction of the rig's size a spline tangent has no direction.
TANGENT = 1e-12
#: A 2x2 linear part is singular when |det| <= SINGULAR * (its largest entry)^2.
SINGULAR = 1e-12
#: A frame's pose equals a named pose when every channel is within this.
POSE_MATCH = 1e-9
#: DQS: the linear part of a relative motion must be a rotation within this.
RIGID_MOTION = 1e-9
#: Pose-space RBF: the system (Phi + lambda D) is singular above this condition number.
RBF_CONDITION = 1e12
#: Positions beyond this are refused before writing: a view box over them would overflow.
MAX_COORDINATE = 1e150
